"""fuzzyrl.export: snapshots, any batch rank, width checks, compact rule tables, TensorDict
policies, exported files run in a process without fuzzyrl, and a .pt2 that would run code is refused."""

import json
import os
import subprocess
import sys
import zipfile

import pytest
import torch

from fuzzyrl.algorithms.online_fcs import p1_hflc
from fuzzyrl.export import (
    CompactFuzzy,
    ExportError,
    compact,
    load_exported,
    snapshot,
    to_exported,
    to_torchscript,
)
from fuzzyrl.fuzzy import FuzzyController
from fuzzyrl.fuzzy.membership import Variable, trapezoid, triangle
from fuzzyrl.fuzzy.rules import parse_rules


def learned_hflc() -> torch.nn.Module:
    """P1's HFLC with random learned consequents (so outputs depend on the inputs)."""
    h = p1_hflc()
    g = torch.Generator().manual_seed(1)
    for n in h.behaviour_names[:3]:
        b = h.behaviours[n]
        b.consequents.copy_(torch.randint(0, 4, b.consequents.shape, generator=g))
    return h


def sensors(n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 8, generator=g) * 2.5
    x[:, 7] = (torch.rand(n, generator=g) - 0.5) * 6
    return x


def centroid_flc(**kw) -> FuzzyController:
    err = Variable("err", [triangle("neg", -2, -1, 0), triangle("zero", -1, 0, 1), triangle("pos", 0, 1, 2)], (-1, 1))
    out = Variable("u", [triangle("down", -2, -1, 0), triangle("hold", -1, 0, 1), triangle("up", 0, 1, 2)], (-1, 1))
    rules = parse_rules("IF err IS neg THEN u IS up\nIF err IS zero THEN u IS hold\nIF err IS pos THEN u IS down",
                        [err], [out])
    return FuzzyController([err], [out], rules, tnorm="min", defuzz="centroid", **kw)


def test_snapshot_leaves_the_caller_alone():
    flc = centroid_flc(learn_mf=True, learn_output_mf=True).train()
    x = torch.linspace(-1, 1, 7).unsqueeze(-1)
    prog = to_torchscript(flc, example=x)
    assert flc.training and all(p.requires_grad for p in flc.parameters())
    before = prog(x)
    with torch.no_grad():
        flc.output_sets.raw.add_(0.3)  # later training does not reach the exported program
    torch.testing.assert_close(prog(x), before)
    assert not torch.allclose(flc(x), before)
    s = snapshot(flc)
    assert not s.training and not any(p.requires_grad for p in s.parameters()) and flc.training


def test_centroid_with_learnable_output_sets_exports():
    # used to fail: GuardOnDataDependentSymNode in centroid_plan (cache skipped while params need grad)
    flc = centroid_flc(learn_mf=True, learn_output_mf=True)
    x = torch.linspace(-1.2, 1.2, 9).unsqueeze(-1)
    ep = to_exported(flc, example=x)
    with torch.no_grad():
        torch.testing.assert_close(ep.module()(x), flc(x))


def test_any_leading_rank_and_a_clear_width_error():
    h = learned_hflc()
    prog = to_torchscript(h, example=sensors(2))
    x = sensors(1000).view(10, 100, 8)
    with torch.no_grad():
        torch.testing.assert_close(prog(x), h(x.reshape(-1, 8)).view(10, 100, 2), rtol=0, atol=1e-6)
        assert prog(x[0, 0]).shape == (2,)
    with pytest.raises(Exception, match=r"last dim = the 8 inputs\), got \[3, 7\]"):
        prog(torch.rand(3, 7))
    ep = to_exported(h, example=sensors(4))
    with pytest.raises(Exception, match=r"x.size\(\)\[1\] == 8"):
        ep.module()(torch.rand(3, 7))


def test_population_program_keeps_its_population_dims():
    pop = p1_hflc(batch_shape=(3,))
    prog = to_torchscript(pop, example=sensors(6).view(3, 2, 8))
    x = sensors(60).view(3, 4, 5, 8)
    with torch.no_grad():
        torch.testing.assert_close(prog(x), pop(x))
    with pytest.raises(Exception, match="population"):
        prog(sensors(8).view(2, 4, 8))


def test_compact_equals_the_original():
    h = learned_hflc()
    c = compact(snapshot(h))
    assert isinstance(c, CompactFuzzy) and c.partition  # P1's sets are strong partitions
    x = sensors(5000, seed=4)
    x[:50] = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # every sensor at 0
    with torch.no_grad():
        torch.testing.assert_close(c(x), h(x), rtol=0, atol=1e-6)
    # a flat min-t-norm controller with rule weights and gaps between sets (no partition)
    a = Variable("a", [triangle("lo", 0, 1, 2), triangle("hi", 3, 4, 5)], (0, 5))
    b = Variable("b", [triangle("lo", -1, 0, 1), triangle("hi", 0, 1, 2)], (-1, 2))
    u = Variable("u", [triangle("n", -1, -0.5, 0), triangle("p", 0, 0.5, 1)], (-1, 1))
    rules = parse_rules("IF a IS lo AND b IS hi THEN u IS p WITH 0.5\nIF a IS hi THEN u IS n\nIF b IS lo THEN u IS p",
                        [a, b], [u])
    flc = FuzzyController([a, b], [u], rules, tnorm="min", defuzz="weighted_average", default=0.25)
    cf = compact(snapshot(flc))
    assert isinstance(cf, CompactFuzzy) and not cf.partition
    g = torch.Generator().manual_seed(2)
    x = torch.rand(2000, 2, generator=g) * torch.tensor([6.0, 4.0]) - torch.tensor([0.5, 1.5])
    with torch.no_grad():
        torch.testing.assert_close(cf(x), flc(x), rtol=0, atol=1e-6)


@pytest.mark.parametrize("tnorm", ["min", "product"])
def test_compact_singleton_coa_equals_the_original(tnorm):
    """Two outputs, a set no rule names, a missing grid cell (nothing fires there), weights."""
    tri = [triangle(f"s{k}", (k - 1) / 4, k / 4, (k + 1) / 4) for k in range(5)]
    a, b = Variable("a", tri, (0, 1)), Variable("b", tri, (0, 1))
    u = Variable("u", [triangle(f"o{k}", (k - 1) / 4, k / 4, (k + 1) / 4) for k in range(6)], (0, 1.25))
    v = Variable("v", [trapezoid("lo", -1, -1, 0, 0.5), triangle("hi", 0, 1, 2)], (-1, 2))
    text = "\n".join(f"IF a IS s{i} AND b IS s{j} THEN u IS o{(i + j) % 5} AND v IS {'lo' if i < 3 else 'hi'}"
                     + (" WITH 0.5" if j == 4 else "") for i in range(5) for j in range(5) if (i, j) != (2, 2))
    flc = FuzzyController([a, b], [u, v], parse_rules(text, [a, b], [u, v]), tnorm=tnorm,
                          defuzz="singleton_coa", default=[0.3, -0.2])
    c = compact(snapshot(flc))
    assert isinstance(c, CompactFuzzy) and c.singleton
    g = torch.Generator().manual_seed(5)
    x = torch.rand(4000, 2, generator=g) * 1.6 - 0.3  # beyond the sets too, where nothing fires
    x[:3] = torch.tensor([0.5, 0.5])  # the missing cell's peak: only its neighbours' edges at 0
    with torch.no_grad():
        want = flc(x)
        torch.testing.assert_close(c(x), want, rtol=0, atol=1e-6)
        prog = to_torchscript(flc, example=x[:2])
        torch.testing.assert_close(prog(x), want, rtol=0, atol=1e-6)
    assert len([n for n in prog.graph.nodes() if n.kind().startswith("aten::")]) <= 30


def test_compact_program_is_small():
    prog = to_torchscript(learned_hflc(), example=sensors(2))
    ops = [n for n in prog.graph.nodes() if n.kind().startswith("aten::")]
    assert len(ops) <= 40, len(ops)  # the plain trace of P1's HFLC has about 250


def test_tensordict_policies_export():
    from tensordict import TensorDict
    from torchrl.data import Bounded

    from fuzzyrl.actors import fuzzy_actor, fuzzy_probabilistic_actor

    h = learned_hflc()
    g = torch.Generator().manual_seed(5)
    td = TensorDict({"sonar": torch.rand(4, 7, generator=g) * 2, "beacon": torch.randn(4, 3, generator=g),
                     "bumper": torch.zeros(4, 1, dtype=torch.bool)}, batch_size=[4])
    actor = fuzzy_actor(h, {"sonar": list(range(7)), "beacon": [0]}, scale=[1.0] * 7 + [-1.0])
    prog = to_torchscript(actor, example=td)
    flat = torch.cat([td["sonar"], td["beacon"]], -1)  # the in_keys, concatenated in order
    with torch.no_grad():
        torch.testing.assert_close(prog(flat), actor(td.clone())["action"], rtol=0, atol=1e-6)
        assert prog(flat.view(2, 2, 10)).shape == (2, 2, 2)
    # a fuzzy_actor skips the TensorDict round trip: the compact HFLC plus a gather and an addcmul
    assert len([n for n in prog.graph.nodes() if n.kind().startswith("aten::")]) <= 40
    prob = fuzzy_probabilistic_actor(p1_hflc(learn_mf=True, learn_consequents=True), {"sonar": None, "beacon": [0]},
                                     Bounded(-0.3, 0.3, shape=(4, 2)), sizes={"sonar": 7}, scale=[1.0] * 7 + [-1.0])
    ep = to_exported(prob, example=td)
    with torch.no_grad():
        torch.testing.assert_close(ep.module()(flat), p1_hflc()(torch.cat([td["sonar"], -td["beacon"][:, :1]], -1)),
                                   rtol=0, atol=1e-4)


RUNNER = r"""
import json, sys, torch
assert "fuzzyrl" not in sys.modules
files, inputs, out = sys.argv[1], sys.argv[2], sys.argv[3]
x = torch.load(inputs, weights_only=True)
result = {}
for name, path in json.load(open(files)).items():
    if path.endswith(".pt2"):
        y = torch.export.load(path).module()(x[name])
    else:
        y = torch.jit.load(path)(x[name])
    result[name] = y.detach()
assert not any(m == "fuzzyrl" or m.startswith("fuzzyrl.") for m in sys.modules)
torch.save(result, out)
"""


def test_exported_files_run_without_fuzzyrl(tmp_path):
    h = learned_hflc()
    flc = centroid_flc(learn_output_mf=True)
    xs = {"hflc_ts": sensors(5), "hflc_ep": sensors(5), "centroid_ts": torch.linspace(-1, 1, 5).unsqueeze(-1),
          "centroid_ep": torch.linspace(-1, 1, 5).unsqueeze(-1), "hflc_rank3": sensors(12).view(3, 4, 8)}
    files = {"hflc_ts": tmp_path / "h.pt", "hflc_ep": tmp_path / "h.pt2", "centroid_ts": tmp_path / "c.pt",
             "centroid_ep": tmp_path / "c.pt2", "hflc_rank3": tmp_path / "h.pt"}
    to_torchscript(h, files["hflc_ts"], example=sensors(2))
    to_exported(h, files["hflc_ep"], example=sensors(2))
    to_torchscript(flc, files["centroid_ts"], example=xs["centroid_ts"])
    to_exported(flc, files["centroid_ep"], example=xs["centroid_ts"])
    (tmp_path / "files.json").write_text(json.dumps({k: str(v) for k, v in files.items()}))
    torch.save(xs, tmp_path / "inputs.pt")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    subprocess.run([sys.executable, "-c", RUNNER, str(tmp_path / "files.json"), str(tmp_path / "inputs.pt"),
                    str(tmp_path / "out.pt")], check=True, cwd=tmp_path, env=env, timeout=600)
    got = torch.load(tmp_path / "out.pt", weights_only=True)
    with torch.no_grad():
        want = {"hflc_ts": h(xs["hflc_ts"]), "hflc_ep": h(xs["hflc_ep"]), "centroid_ts": flc(xs["centroid_ts"]),
                "centroid_ep": flc(xs["centroid_ep"]), "hflc_rank3": h(xs["hflc_rank3"].view(-1, 8)).view(3, 4, 2)}
    for k in want:
        torch.testing.assert_close(got[k], want[k], rtol=0, atol=1e-5, msg=k)
    assert load_exported(files["hflc_ep"]).module()(xs["hflc_ep"]).shape == (5, 2)


class _Evil:
    def __reduce__(self):
        return (exec, ("open(__import__('os').environ['FUZZYRL_PWNED'], 'w').write('ran')",))


def _crafted(tmp_path):
    """A real .pt2 whose sample inputs are a pickle that writes a marker file when loaded."""
    good = tmp_path / "good.pt2"
    to_exported(learned_hflc(), good, example=sensors(2))
    bad = tmp_path / "bad.pt2"
    import io
    import pickle

    payload = io.BytesIO()
    pickle.dump(_Evil(), payload)
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if "sample_inputs" in item.filename:
                data = payload.getvalue()
            zout.writestr(item, data)
    return bad


def test_load_exported_refuses_a_file_that_would_run_code(tmp_path, monkeypatch):
    bad = _crafted(tmp_path)
    marker = tmp_path / "pwned"
    monkeypatch.setenv("FUZZYRL_PWNED", str(marker))
    with pytest.raises(ExportError, match="refused"):
        load_exported(bad)
    assert not marker.exists()
    # the threat is real: plain torch.export.load runs the payload (torch 2.13 falls back to
    # weights_only=False for sample inputs); checked in a child process
    code = ("import torch, sys\ntry:\n    torch.export.load(sys.argv[1])\nexcept Exception:\n    pass\n")
    subprocess.run([sys.executable, "-c", code, str(bad)], env={**os.environ, "FUZZYRL_PWNED": str(marker)},
                   timeout=600, capture_output=True)
    assert marker.exists(), "torch.export.load no longer unpickles sample inputs: the guard may be simplified"


def test_load_exported_refuses_junk(tmp_path):
    p = tmp_path / "junk.pt2"
    p.write_bytes(b"not a zip")
    with pytest.raises(ExportError, match="not a torch.export archive"):
        load_exported(p)
    with zipfile.ZipFile(tmp_path / "old.pt2", "w") as z:
        z.writestr("serialized_exported_program.json", "{}")
    with pytest.raises(ExportError, match="older formats"):
        load_exported(tmp_path / "old.pt2")


def test_p4_exported_ensembles_equal_the_live_frozen_ensembles(tmp_path, monkeypatch):
    """`fuzzyrl export` of a P4 run: the TorchScript file gives the wheel speeds the live, frozen
    ensembles give on the same laser + sonar readings (ties broken the same way: the live vote
    draws its tie-break u from a keyed stream, the export uses u = 0.5, so u is pinned here)."""
    from fuzzyrl.rng import KeyedRNG
    from fuzzyrl.runs import RunDir, load_checkpoint
    from fuzzyrl.trainers import ensemble_tbf as p4

    config = p4.Config(runs=3, max_minutes=1.0, log_every=50, checkpoint_every=200, plots=False)
    run = RunDir(tmp_path / "run")
    run.path.mkdir()
    p4.train(config, run)
    (path,) = p4.export(run, config)
    program = torch.jit.load(str(path))

    sim, _ = p4.make_world(config, config.map, seed_offset=7)
    learner = p4.build_learner(config, sim)
    learner.load_state_dict(load_checkpoint(run.checkpoint_path(), map_location="cpu")["learner"])
    learner.freeze()
    assert int(learner.categories().sum()) > 0, "the short run must have learned some categories"
    monkeypatch.setattr(KeyedRNG, "uniform", lambda self, shape, mask=None: torch.full(
        (len(mask), *shape), 0.5))
    track, every = sim.model.robot.wheel_track, torch.ones(config.runs, dtype=torch.bool)
    g = torch.Generator().manual_seed(3)
    compared, seen = 0, set()
    for _ in range(40):  # drive the robots around the room with random wheel speeds
        ranges = torch.cat([sim.group("laser"), sim.group("ring")], dim=1)
        states = learner.observe(p4.observe(sim, config), every)
        omega, _ = learner.act(states, every)
        live = p4.wheels(omega, config.speed, track)
        torch.testing.assert_close(program(ranges), live, rtol=0, atol=1e-6)
        compared += len(live)
        seen.update(map(tuple, live.tolist()))
        sim.step(torch.rand(config.runs, 2, generator=g) * 0.3 - 0.05)
    assert compared == 40 * config.runs
    assert len(seen) > 1, "the wheel speeds never changed: nothing was compared"


def test_non_finite_inputs_give_the_default_in_every_exported_form(tmp_path):
    """As the modules do: a sample with a NaN or +-inf entry fires nothing (default output)."""
    tri = [triangle(f"s{k}", (k - 1) / 4, k / 4, (k + 1) / 4) for k in range(5)]
    a, b = Variable("a", tri, (0, 1)), Variable("b", tri, (0, 1))
    u = Variable("u", [triangle(f"o{k}", (k - 1) / 4, k / 4, (k + 1) / 4) for k in range(5)], (0, 1))
    text = "\n".join(f"IF a IS s{i} AND b IS s{j} THEN u IS o{(i + j) % 5}" for i in range(5) for j in range(5))
    flat = {d: FuzzyController([a, b], [u], parse_rules(text, [a, b], [u]), tnorm="product", defuzz=d, default=0.7)
            for d in ("weighted_average", "singleton_coa")}
    cases = {"hflc": (learned_hflc(), sensors(6)), **{d: (c, torch.rand(6, 2)) for d, c in flat.items()}}
    for name, (policy, x) in cases.items():
        x[1, 0], x[2, -1], x[3, 0], x[3, -1] = float("nan"), float("inf"), -float("inf"), 0.5
        with torch.no_grad():
            want = policy(x)
            assert torch.isfinite(want).all() and (want[1] == want[2]).all(), name
            torch.testing.assert_close(compact(snapshot(policy))(x), want, rtol=0, atol=1e-6, msg=name)
            prog = to_torchscript(policy, example=x[:2])
            torch.testing.assert_close(prog(x), want, rtol=0, atol=1e-6, msg=name)
            to_exported(policy, tmp_path / f"{name}.pt2", example=x[:2])
            got = load_exported(tmp_path / f"{name}.pt2").module()(x)
            torch.testing.assert_close(got, want, rtol=0, atol=1e-6, msg=name)
