"""Every validation error names what is wrong (field, value, allowed values) -- and loses nothing."""

import dataclasses

import pytest
import torch
from fuzzy_cases import two_rule

from fuzzyrl import (
    FuzzyController,
    MembershipFunctions,
    Variable,
    gaussian,
    parse_rules,
    trapezoid,
    triangle,
)
from fuzzyrl.config import ConfigError, check_choice, check_range, load_config
from fuzzyrl.fuzzy.membership import MembershipError
from fuzzyrl.fuzzy.rules import RuleBase, RuleSyntaxError
from fuzzyrl.runs import atomic_write_text, load_checkpoint, save_checkpoint

D1 = Variable("d1", [triangle("LOW", 0, 0, 1), triangle("HIGH", 0, 1, 1)])
LEFT = Variable("left", [triangle("VL", 0, 0, 1), triangle("H", 0, 1, 1)], (0, 1))


def test_unordered_set_names_variable_and_set():
    with pytest.raises(MembershipError, match=r"variable 'dist', set 'near'.*a <= b <= c <= d.*\(0.5, 0.2"):
        MembershipFunctions([Variable("dist", [trapezoid("near", 0.5, 0.2, 0.6, 0.9)])])


def test_nan_parameter():
    with pytest.raises(MembershipError, match="finite"):
        MembershipFunctions([Variable("x", [triangle("a", 0, float("nan"), 1)])])


def test_gaussian_sigma_must_be_positive():
    with pytest.raises(MembershipError, match="sigma > 0"):
        MembershipFunctions([Variable("x", [gaussian("g", 0.0, -1.0)])])


def test_bad_range_and_duplicate_sets():
    with pytest.raises(MembershipError, match="lo < hi"):
        Variable("x", [triangle("a", 0, 1, 2)], (1.0, 1.0))
    with pytest.raises(MembershipError, match="duplicate set names"):
        Variable("x", [triangle("a", 0, 1, 2), triangle("A", 1, 2, 3)])


def test_set_params_validates_population_member():
    mfs = MembershipFunctions([D1], batch_shape=(3,))
    p = mfs.params.clone()
    p[2, 0, 1] = torch.tensor([0.9, 0.1, 0.1, 1.0])
    with pytest.raises(MembershipError, match="population member 2"):
        mfs.set_params(p)
    assert torch.equal(mfs.params[2], MembershipFunctions([D1]).params)  # unchanged


@pytest.mark.parametrize(
    "text, message, line, column",
    [
        ("IF d2 IS LOW THEN left IS VL", "unknown input 'd2' (allowed: d1)", 1, 4),
        ("IF d1 IS MEDIUM THEN left IS VL", "no set 'MEDIUM' (allowed: LOW, HIGH)", 1, 10),
        ("IF d1 IS LOW left IS VL", "expected 'AND' or 'THEN', found 'left'", 1, 14),
        ("IF d1 IS LOW THEN left IS VL\nIF d1 IS LOW THEN left IS VL WITH 1.5", "weight 1.5 is not in [0, 1]", 2, 35),
        ("IF d1 IS LOW THEN left IS VL\nIF d1 IS HIGH THEN left IS 0.5", "mixing numeric and named", 2, 28),
        ("IF d1 IS LOW THEN left IS VL $", "unexpected '$' after the rule", 1, 30),
        ("IF d1 IS @ THEN left IS VL", "unexpected character '@'", 1, 10),
        ("d1 IS LOW THEN left IS VL", "expected 'IF', found 'd1'", 1, 1),
        ("IF d1 IS LOW AND d1 IS HIGH THEN left IS VL", "appears twice", 1, 18),
        ("IF d1 IS LOW THEN", "expected an output name, found end of line", 1, 18),
    ],
)
def test_rule_syntax_errors_name_line_and_column(text, message, line, column):
    with pytest.raises(RuleSyntaxError) as err:
        parse_rules(text, [D1], [LEFT])
    assert message in str(err.value)
    assert (err.value.line, err.value.column) == (line, column)


def test_empty_rule_text():
    with pytest.raises(RuleSyntaxError, match="no rules found"):
        parse_rules("# only a comment\n", [D1], [LEFT])


def test_rule_index_out_of_range():
    rb = RuleBase(torch.tensor([[5]]), consequents=torch.tensor([[0]]))
    with pytest.raises(ValueError, match=r"rule 0: input 'd1' set index 5 is not in -1 \(any\) .. 1"):
        FuzzyController([D1], [LEFT], rb)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(tnorm="max"), "tnorm: 'max' is not one of 'min', 'product'"),
        (dict(defuzz="bisector"), "defuzz: 'bisector' is not one of 'weighted_average', 'singleton_coa', 'centroid'"),
        (dict(defuzz="centroid", centroid="simpson"), "centroid: 'simpson' is not one of 'exact', 'grid'"),
        (dict(defuzz="centroid", centroid="grid", resolution=1), "resolution: 1 must be at least 2"),
    ],
)
def test_controller_option_errors(kwargs, message):
    with pytest.raises(ValueError) as err:
        two_rule(**kwargs)
    assert message in str(err.value)


def test_centroid_needs_range_and_piecewise_linear_sets():
    no_range = Variable("u", [triangle("a", 0, 1, 2)])
    with pytest.raises(ValueError, match="output 'u' needs a range"):
        FuzzyController([D1], [no_range], "IF d1 IS LOW THEN u IS a", defuzz="centroid")
    bell = Variable("u", [gaussian("a", 0, 1)], (-1, 1))
    with pytest.raises(ValueError, match="use centroid='grid'"):
        FuzzyController([D1], [bell], "IF d1 IS LOW THEN u IS a", defuzz="centroid")


def test_wrong_input_shape():
    flc = two_rule()
    with pytest.raises(ValueError, match=r"input must be \[\*batch_shape=\(\), \.\.\., I=2\], got \(4, 3\)"):
        flc(torch.zeros(4, 3))
    pop = two_rule(batch_shape=(5,))
    with pytest.raises(ValueError, match=r"batch_shape=\(5,\)"):
        pop(torch.zeros(4, 10, 2))


@dataclasses.dataclass
class _Demo:
    pm: float = 0.5
    """mutation probability, in [0, 1]"""
    selection: str = "roulette"
    """'roulette' or 'tournament'"""
    seeds: int = 4

    def __post_init__(self):
        check_range("pm", self.pm, 0.0, 1.0)
        check_choice("selection", self.selection, ["roulette", "tournament"])
        check_range("seeds", self.seeds, 1)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["pmm=0.1"], "Key 'pmm' not in '_Demo'. Did you mean: 'pm'?"),
        (["pm=1.5"], "pm: 1.5 is not in [0, 1]"),
        (["pm=abc"], "pm: Value 'abc' of type 'str' could not be converted to Float"),
        (["selection=rank"], "selection: 'rank' is not one of 'roulette', 'tournament'"),
        (["seeds=0"], "seeds: 0 is not in [1, inf)"),
        (["seeds"], "override 'seeds' is not of the form key=value"),
    ],
)
def test_config_errors_name_the_key(overrides, message):
    with pytest.raises(ConfigError) as err:
        load_config(_Demo, overrides=overrides)
    assert message in str(err.value)


def test_config_preset_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(_Demo, tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match="must hold a mapping"):
        load_config(_Demo, bad)
    good = tmp_path / "good.yaml"
    good.write_text("trainer: demo\npm: 0.25\n")
    assert load_config(_Demo, good, ["seeds=8"]) == _Demo(pm=0.25, seeds=8)


def test_atomic_write_keeps_old_file_on_failure(tmp_path):
    target = tmp_path / "metrics.csv"
    atomic_write_text(target, "old\n")

    class Boom:
        def encode(self, *_):
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write_text(target, Boom())  # type: ignore[arg-type]
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.csv"]  # no temp file left


def test_checkpoint_round_trip_and_missing(tmp_path):
    state = {"step": 7, "q": torch.arange(6.0).reshape(2, 3), "names": ["a", "b"]}
    save_checkpoint(tmp_path / "ck" / "last.pt", state)
    back = load_checkpoint(tmp_path / "ck" / "last.pt")
    assert back["step"] == 7 and torch.equal(back["q"], state["q"]) and back["names"] == ["a", "b"]
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        load_checkpoint(tmp_path / "nope.pt")


def test_p3_world_nan_commands_cannot_poison_the_state():
    """A NaN walk or head command is defined (no move / hold the joint), never a NaN pose (#16)."""
    from fuzzyrl.envs.legged.p3_world import P3World

    nan, inf = float("nan"), float("inf")
    w = P3World(3, seed=1)
    ref = P3World(3, seed=1)
    walk = torch.tensor([[nan, 0.2, nan], [0.5, 0.0, 0.1], [inf, -inf, 0.0]])
    head = torch.tensor([[nan, 0.1, 0.0], [0.0, nan, nan], [inf, 0.0, 0.0]])
    for _ in range(5):
        w.step(walk, head)
        ref.step(torch.tensor([[0.0, 0.2, 0.0], [0.5, 0.0, 0.1], [1.0, -1.0, 0.0]]),
                 torch.where(torch.isnan(head), ref.head, head))
    for name in ("pose", "ball", "head", "head_cmd"):
        assert torch.isfinite(getattr(w, name)).all(), name
        assert torch.equal(getattr(w, name), getattr(ref, name)), name


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"robot_pose": [[float("nan"), 0.0, 0.0]]}, r"robot_pose: row 0 \[nan, 0.0, 0.0\] must be finite on the field"),
        ({"robot_pose": [[140.0, 0.0, 0.0]]}, r"robot_pose: row 0 .* on the field \(\|x\| <= 1.7, \|y\| <= 1 m\)"),
        ({"ball_pos": [[0.0, float("inf")]]}, r"ball_pos: row 0 \[0.0, inf\] must be finite"),
        ({"ball_vel": [[float("nan"), 0.0]]}, r"ball_vel: row 0 \[nan, 0.0\] must be finite$"),
        ({"robot_pose": [[0.0, 0.0]]}, r"robot_pose: expected shape \[rows, 3\], got \(1, 2\)"),
    ],
)
def test_soccer_teleports_refuse_non_finite_or_off_field_values(kw, match):
    import torch

    from fuzzyrl.envs.legged import SoccerSim

    sim = SoccerSim(num_fields=1)
    sim.reset()
    before = sim.get_state()
    with pytest.raises(ValueError, match=match):
        sim.set_state(**{k: torch.tensor(v) for k, v in kw.items()})
    after = sim.get_state()
    assert all(torch.equal(before[k], after[k]) for k in before), "a refused teleport must change nothing"
    with pytest.raises(ValueError, match=r"jitter: nan must be a finite number >= 0"):
        sim.reset(jitter=float("nan"))


def test_memory_budget_from_the_environment(monkeypatch):
    from fuzzyrl.config import MEMORY_BUDGET_BYTES, check_memory, memory_budget

    monkeypatch.delenv("FUZZYRL_MEMORY_BUDGET_GIB", raising=False)
    assert memory_budget() == MEMORY_BUDGET_BYTES
    with pytest.raises(ConfigError, match=r"runs: 300 runs need about 18.8 GiB .* budget of 16 GiB; at most 256"):
        check_memory("runs", 300, 2**26, what="runs")
    monkeypatch.setenv("FUZZYRL_MEMORY_BUDGET_GIB", "20")
    assert memory_budget() == 20 * 2**30
    check_memory("runs", 300, 2**26, what="runs")  # fits the larger budget
    with pytest.raises(ConfigError, match="budget of 20 GiB; at most 320"):
        check_memory("runs", 400, 2**26, what="runs")
    for bad in ("0", "-3", "lots", "nan", "inf"):
        monkeypatch.setenv("FUZZYRL_MEMORY_BUDGET_GIB", bad)
        with pytest.raises(ConfigError, match=f"FUZZYRL_MEMORY_BUDGET_GIB: '{bad}' is not a positive number of GiB"):
            memory_budget()


def test_module_memory_checks_follow_the_budget(monkeypatch):
    """FuzzyART's and the sparse GP's allocation checks read the same budget as the configs."""
    from fuzzyrl.art import FuzzyART
    from fuzzyrl.gp import SparseOnlineGP

    monkeypatch.setenv("FUZZYRL_MEMORY_BUDGET_GIB", "0.001")  # 1 MiB
    FuzzyART(4, capacity=100, rho=0.7)  # 3.2 kB
    with pytest.raises(ValueError, match=r"need 0.00596 GiB of prototypes, more than the 0.001 GiB allowed"):
        FuzzyART(4, capacity=100, rho=0.7, batch_shape=(2000,))
    with pytest.raises(ValueError, match=r"more than the 0.001 GiB allowed \(FUZZYRL_MEMORY_BUDGET_GIB"):
        SparseOnlineGP(3, 2, capacity=400)
