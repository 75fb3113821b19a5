"""Every example engine shipped with the installed pyfuzzylite, against its ``.fld`` reference.

pyfuzzylite ships ``fuzzylite/examples/**/*.fll`` with a ``.fld`` of fuzzylite's outputs on
1 024 input rows each. Each engine is loaded with ``load_fll(path, engine="general")`` (the
:class:`FuzzyEngine`, fuzzylite's numerics: its midpoint-rule integrals) in float64 and run on
all 1 024 rows. With the default ``engine="auto"``, the 12 engines that fit the
:class:`FuzzyController` load as one; its centroid is the exact closed form, which differs from
fuzzylite's N-point midpoint rule by up to ``w / N`` (w the output range; shower.fll: 1e-3
relative near 0), so those are checked against that bound instead.

Match: NaN exactly where the reference is NaN, the same infinities, and elsewhere
``|got - ref| <= 1e-4 (|ref| + 1e-4)`` (relative 1e-4; the 1e-8 floor is below the .fld's 9
printed decimals). Where pyfuzzylite itself differs from its .fld by more than that (Discrete:
the C++ reference interpolates differently, 7.6e-5), the engine must instead give
pyfuzzylite's own outputs to 1e-9. The auto controller gives 0 where nothing fires (default
nan -> 0, reported in ``fired``); there the reference must be NaN.

Measured (pyfuzzylite 8.0.6, 61 engines): 61 load, 61 match (60 against the .fld, discrete.fll
against pyfuzzylite); 12 load as a FuzzyController, 49 as a FuzzyEngine. Worst relative error
7.3e-6 (tank.fll).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from fuzzyrl.fuzzy.controller import FuzzyController
from fuzzyrl.fuzzy.engine import FuzzyEngine
from fuzzyrl.fuzzy.fll import FllError, dump_fll, load_fll

fl = pytest.importorskip("fuzzylite")

ROOT = Path(fl.__file__).parent / "examples"
EXAMPLES = sorted(p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*.fll"))
MIN_MATCH = 61  # measured: every shipped engine loads and matches
RTOL = 1e-4


def _close(got: np.ndarray, ref: np.ndarray, rtol: float) -> tuple[bool, float]:
    nan_ok = np.array_equal(np.isnan(got), np.isnan(ref))
    inf = np.isinf(ref) | np.isinf(got)
    inf_ok = np.array_equal(got[inf], ref[inf])
    fin = ~np.isnan(ref) & ~np.isnan(got) & ~inf
    err = np.abs(got[fin] - ref[fin]) / (np.abs(ref[fin]) + 1e-4)
    worst = float(err.max()) if err.size else 0.0
    return bool(nan_ok and inf_ok and worst <= rtol), worst


def _pyfuzzylite(path: Path, x: np.ndarray) -> np.ndarray:
    engine = fl.FllImporter().from_file(path)
    engine.input_values = x
    engine.process()
    return np.asarray(engine.output_values, dtype=np.float64).reshape(len(x), -1)


def check(rel: str, engine: str = "general") -> tuple[str, str]:
    """-> (status, detail): status 'match', 'refused' or 'mismatch'."""
    path = ROOT / rel
    data = np.loadtxt(path.with_suffix(".fld"), skiprows=1, ndmin=2)
    try:
        model = load_fll(path, dtype=torch.float64, engine=engine)
    except FllError as err:
        return "refused", str(err).splitlines()[0]
    x = torch.tensor(data[:, : model.num_inputs])
    ref = data[:, model.num_inputs :]
    if isinstance(model, FuzzyController):
        res = model.infer(x)
        got = res.output.numpy().copy()
        got[~res.fired.numpy()] = np.nan  # default nan: fuzzylite's "nothing fired"
    else:
        got = model(x).detach().numpy()
    ok, worst = _close(got, ref, RTOL)
    kind = type(model).__name__
    if ok:
        return "match", f"{kind} rel {worst:.1e}"
    py = _pyfuzzylite(path, data[:, : model.num_inputs])
    if not _close(py, ref, RTOL)[0] and _close(got, py, 1e-9)[0]:
        return "match", f"{kind} = pyfuzzylite (which differs from the .fld: {_close(py, ref, 1)[1]:.1e})"
    return "mismatch", f"{kind} rel {worst:.1e}"


@pytest.fixture(scope="module")
def results():
    if not EXAMPLES:
        pytest.skip("this pyfuzzylite has no bundled examples")
    return {rel: check(rel) for rel in EXAMPLES}


def test_examples_are_shipped():
    assert len(EXAMPLES) >= 61 or not EXAMPLES


@pytest.mark.parametrize("rel", EXAMPLES)
def test_example(results, rel):
    """Each engine matches, or is refused with an FllError that names the feature."""
    status, detail = results[rel]
    assert status in ("match", "refused"), f"{rel}: {detail}"
    if status == "refused":
        assert "'" in detail, detail  # the message quotes the keyword it refuses


def test_counts(results, capsys):
    loaded = sum(s != "refused" for s, _ in results.values())
    matched = sum(s == "match" for s, _ in results.values())
    engines = sum("FuzzyEngine" in d for s, d in results.values() if s == "match")
    with capsys.disabled():
        print(f"\nfuzzylite examples: {len(results)} engines, {loaded} load, {matched} match "
              f"({matched - engines} FuzzyController, {engines} FuzzyEngine)")  # fmt: skip
        for rel, (s, d) in results.items():
            if s != "match":
                print(f"  {s}: {rel}: {d}")
    assert matched >= MIN_MATCH


def test_auto_controllers_within_the_midpoint_bound():
    """engine='auto' loads 12 examples as a FuzzyController; exact centroid vs fuzzylite's
    midpoint rule: |got - ref| <= w / N; weighted averages to 1e-9; NaN where nothing fired."""
    n_controllers = 0
    for rel in EXAMPLES:
        path = ROOT / rel
        model = load_fll(path, dtype=torch.float64)
        if not isinstance(model, FuzzyController):
            continue
        n_controllers += 1
        data = np.loadtxt(path.with_suffix(".fld"), skiprows=1, ndmin=2)
        res = model.infer(torch.tensor(data[:, : model.num_inputs]))
        got, ref = res.output.numpy(), data[:, model.num_inputs :]
        fired = res.fired.numpy()
        assert np.isnan(ref[~fired]).all(), rel
        if model.defuzz == "centroid":
            width = np.array([v.range[1] - v.range[0] for v in model.outputs])
            bound = width / 1000 + 1e-8
        else:
            bound = 1e-8
        assert (np.abs(got[fired] - ref[fired]) <= bound).all(), rel
    assert n_controllers == 12


def test_auto_picks_the_controller_where_it_fits():
    model = load_fll(ROOT / "mamdani/simple_dimmer.fll", dtype=torch.float64)
    assert isinstance(model, FuzzyController)
    model = load_fll(ROOT / "terms/bell.fll", dtype=torch.float64)
    assert isinstance(model, FuzzyEngine)


@pytest.mark.parametrize("rel", EXAMPLES)
def test_engine_fll_round_trip(rel):
    """dump_fll of the general engine: load -> dump -> load gives identical outputs on the 1 024
    .fld rows (NaN in the same places), the second dump is the same text, and pyfuzzylite runs
    the dumped text to the first load's outputs (1e-9 relative)."""
    path = ROOT / rel
    data = np.loadtxt(path.with_suffix(".fld"), skiprows=1, ndmin=2)
    first = load_fll(path, dtype=torch.float64, engine="general")
    x = data[:, : first.num_inputs]
    y1 = first(torch.tensor(x)).numpy()
    text = dump_fll(first)
    second = load_fll(text, dtype=torch.float64, engine="general")
    assert np.array_equal(second(torch.tensor(x)).numpy(), y1, equal_nan=True)
    assert dump_fll(second) == text
    py = fl.FllImporter().from_string(text)
    py.input_values = x
    py.process()
    ref = np.asarray(py.output_values, dtype=np.float64).reshape(len(x), -1)
    assert np.array_equal(np.isnan(ref), np.isnan(y1))
    ok = ~np.isnan(ref)
    np.testing.assert_allclose(y1[ok], ref[ok], rtol=1e-9, atol=1e-12)
