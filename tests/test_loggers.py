"""TorchRL loggers beside metrics.csv (fuzzyrl/loggers.py): mirrored scalars equal the metrics
columns, a resumed run's csv scalars hold no duplicated rows (byte-identical to an uninterrupted
run's), and a bad ``logger`` value is refused by every trainer's config, naming the key."""

from __future__ import annotations

import csv
import importlib
import importlib.util
import math
import re
from pathlib import Path

import pytest

from fuzzyrl import loggers
from fuzzyrl.config import ConfigError, load_config
from fuzzyrl.loggers import LOGGERS, MetricsLogger, check_logger
from fuzzyrl.runs import MetricsWriter, RunDir

ROOT = Path(__file__).resolve().parents[1]
LEARNING = ("online_fcs", "ensemble_tbf", "approach_ball", "dogged", "q_teaching")


def _files(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def _scalars(exp: Path) -> dict[str, list[tuple[int, float]]]:
    out = {}
    for f in sorted((exp / "scalars").rglob("*.csv")):
        name = str(f.relative_to(exp / "scalars"))[: -len(".csv")]
        out[name] = [(int(s), float(v)) for s, v in (ln.split(",") for ln in f.read_text().splitlines())]
    return out


def _columns(metrics: Path, step: str = "step", skip=()) -> dict[str, list[tuple[int, float]]]:
    """Every numeric, finite column of metrics.csv as (step, value) pairs."""
    out: dict[str, list] = {}
    with metrics.open(newline="") as fh:
        for row in csv.DictReader(fh):
            for k, v in row.items():
                if k == step or k in skip:
                    continue
                try:
                    x = float(v)
                except ValueError:
                    continue
                if math.isfinite(x):
                    out.setdefault(k, []).append((int(row[step]), x))
    return out


# ------------------------------------------------------------------------------ the writer
ROWS = [dict(step=10 * (i + 1), loss=0.5 / (i + 1), count=i, ok=i % 2 == 0, phase="a" if i < 3 else "b",
             gap=math.nan if i == 1 else 1.0 / 3) for i in range(6)]


def _writer(d: Path, **kw) -> MetricsWriter:
    return MetricsWriter(d / "metrics.csv", logger=MetricsLogger("csv", d / "logs", "exp", **kw))


def test_rows_are_mirrored_as_metrics_csv_holds_them(tmp_path):
    m = _writer(tmp_path)
    for r in ROWS:
        m.write(r)
    m.close()
    got = _scalars(tmp_path / "logs" / "exp")
    assert got == {**_columns(tmp_path / "metrics.csv"), "ok": [(10 * (i + 1), float(i % 2 == 0)) for i in range(6)]}
    assert "phase" not in got and len(got["gap"]) == 5  # text and NaN cells are not scalars
    assert (tmp_path / "logs/exp/scalars/loss.csv").read_text().splitlines()[1] == "20,0.25"


def test_truncate_rebuilds_the_csv_scalars_as_an_uninterrupted_run(tmp_path):
    full, cut = tmp_path / "full", tmp_path / "cut"
    m = _writer(full)
    for r in ROWS:
        m.write(r)
    m = _writer(cut)
    for r in ROWS[:5]:  # "killed" after row 5; its checkpoint was at step 30
        m.write(r)
    (cut / "logs/exp/scalars/late.csv").write_text("50,1.0\n")  # a column that appears after the checkpoint
    m = _writer(cut)  # the resumed process
    m.truncate(lambda row: int(row["step"]) <= 30)
    assert [ln.split(",")[0] for ln in (cut / "logs/exp/scalars/loss.csv").read_text().splitlines()] == ["10", "20", "30"]
    assert not (cut / "logs/exp/scalars/late.csv").exists()
    for r in ROWS[3:]:
        m.write(r)
    assert _files(cut) == _files(full)


def test_truncate_after_writes_in_the_same_process(tmp_path):
    m = _writer(tmp_path)
    for r in ROWS:
        m.write(r)
    m.truncate(lambda row: int(row["step"]) <= 20)  # closes the logger's open files first
    m.write(ROWS[2])
    assert [s for s, _ in _scalars(tmp_path / "logs/exp")["loss"]] == [10, 20, 30]


def test_reset_removes_the_logs_and_group_step_skip(tmp_path):
    m = _writer(tmp_path, step=lambda r: r["count"], group="phase", skip=("gap", "count"))
    for r in ROWS:
        m.write(r)
    got = _scalars(tmp_path / "logs/exp")
    assert sorted(got) == ["a/loss", "a/ok", "a/step", "b/loss", "b/ok", "b/step"]
    assert got["b/step"] == [(3, 40.0), (4, 50.0), (5, 60.0)]
    m.reset()
    assert not (tmp_path / "metrics.csv").exists() and not (tmp_path / "logs/exp").exists()


def test_docstring_example():
    import doctest

    result = doctest.testmod(loggers, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_no_logger_writes_no_logs(tmp_path):
    run = RunDir(tmp_path)
    m = run.metrics()
    assert m.logger is None
    m.write(ROWS[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.csv"]


def test_a_killed_rebuild_leaves_no_temporaries(tmp_path):
    (tmp_path / "config.yaml").write_text("seed: 0\n")
    tmp = tmp_path / "logs/exp/scalars/.loss.csv.x1y2.tmp"
    tmp.parent.mkdir(parents=True)
    tmp.write_text("10,0.5\n")
    assert RunDir.open(tmp_path).path == tmp_path and not tmp.exists()


def test_check_logger(monkeypatch):
    for kind in ("none", "csv"):
        check_logger("logger", kind)
    with pytest.raises(ConfigError, match="logger: 'csvv' is not one of 'none', 'csv', 'tensorboard', 'wandb', 'mlflow'"):
        check_logger("logger", "csvv")
    real = importlib.util.find_spec
    monkeypatch.setattr(loggers.importlib.util, "find_spec", lambda name, *a: None if name == "tensorboard" else real(name, *a))
    with pytest.raises(ConfigError, match="logger: 'tensorboard' needs the 'tensorboard' package, which is not "
                                          "installed \\(pip install tensorboard\\); or use logger=csv or logger=none"):
        check_logger("logger", "tensorboard")


@pytest.mark.parametrize("trainer", LEARNING)
def test_every_trainer_has_the_key(trainer):
    module = importlib.import_module(f"fuzzyrl.trainers.{trainer}")
    assert module.Config().logger == "none"  # run directories as without a TorchRL logger
    with pytest.raises(ConfigError, match="logger: 'nope' is not one of 'none', 'csv', 'tensorboard'"):
        load_config(module.Config, overrides=["logger=nope"])
    from fuzzyrl.catalog import show_config

    shown = show_config(module.Config, {})
    assert re.search(r"^logger\s+= 'none'   \(str\)$", shown, re.M), shown
    assert "TorchRL logger that mirrors metrics.csv" in " ".join(shown.split())
    assert set(LOGGERS) == {"none", "csv", "tensorboard", "wandb", "mlflow"}


# ----------------------------------------------------------------------- two trainers, csv
needs_warp = pytest.mark.skipif(importlib.util.find_spec("warp") is None, reason="needs warp (the simulators)")


def _p1(steps: int = 300):
    from fuzzyrl.trainers import online_fcs as p1

    return p1, load_config(p1.Config, ROOT / "configs/p1_smoke.yaml", [
        "seeds=2", f"steps={steps}", "log_every=50", "checkpoint_every=150", "export=false", "plots=false",
        "trajectory_learners=1", "logger=csv", f"maps=[{ROOT / 'configs/maps/p1_right_turn.json'}]"])


@pytest.fixture(scope="module")
def p1_full(tmp_path_factory):
    p1, config = _p1()
    p1.validate(config)
    run = RunDir.create("full", root=tmp_path_factory.mktemp("p1"))
    p1.train(config, run)
    return run.path


@needs_warp
def test_p1_csv_scalars_equal_the_metrics_columns(p1_full):
    got = _scalars(p1_full / "logs/online_fcs")
    want = _columns(p1_full / "metrics.csv")
    assert sorted(got) == sorted(want) == ["escaped", "generations_mean", "ltm_hits_mean", "sim_minutes",
                                           "situations_mean", "solved_mean"]
    assert got == want and len(got["escaped"]) == 6


class _Killed(Exception):
    pass


@needs_warp
def test_p1_resume_leaves_no_duplicated_rows(p1_full, tmp_path, monkeypatch):
    p1, config = _p1()
    run = RunDir.create("cut", root=tmp_path)
    real, calls = p1.learning_step, [0]

    def step(*a, **kw):  # "SIGKILL" at step 250: rows 200 and 250 are after the checkpoint at 150
        if calls[0] == 250:
            raise _Killed
        calls[0] += 1
        return real(*a, **kw)

    monkeypatch.setattr(p1, "learning_step", step)
    with pytest.raises(_Killed):
        p1.train(config, run)
    assert (run.path / "logs/online_fcs/scalars/escaped.csv").read_text().count("\n") == 5
    monkeypatch.setattr(p1, "learning_step", real)
    p1.train(config, run)  # resumes from step 150
    steps = [s for s, _ in _scalars(run.path / "logs/online_fcs")["escaped"]]
    assert steps == list(range(50, 301, 50))
    full, cut = _files(p1_full), _files(run.path)
    assert [k for k in full if k.startswith("logs/")] == [k for k in cut if k.startswith("logs/")]
    for k in ("metrics.csv", *(k for k in full if k.startswith("logs/"))):
        assert cut[k] == full[k], k


@needs_warp
def test_p4_csv_scalars_equal_the_metrics_columns(tmp_path):
    from fuzzyrl.trainers import ensemble_tbf as tbf

    config = load_config(tbf.Config, ROOT / "configs/p4_eq19.yaml", [
        "runs=2", "max_minutes=0.5", "log_every=20", "plots=false", "eval_maps=[]", "logger=csv"])
    run = RunDir.create("p4", root=tmp_path)
    tbf.train(config, run)
    got, want = _scalars(run.path / "logs/ensemble_tbf"), _columns(run.path / "metrics.csv")
    assert got == want and len(got["learned"]) == 5 and "full_learners" in got
