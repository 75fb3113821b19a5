"""The ``fuzzyrl`` command line, end to end in subprocesses."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


def run(*args, cwd=None, check=True):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", "fuzzyrl.cli", *args], cwd=cwd or ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"fuzzyrl {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def test_list_shows_configs_with_their_trainer():
    out = run("list").stdout
    configs = sorted(p.stem for p in (ROOT / "configs").glob("*.yaml"))
    for name in configs:
        assert name in out
    if not configs:
        assert "no configs found" in out


def test_unknown_config_and_benchmark_are_clear_errors():
    proc = run("train", "no-such-config", check=False)
    assert proc.returncode != 0 and "no config 'no-such-config'" in proc.stderr
    proc = run("bench", "nope", check=False)
    assert proc.returncode != 0 and "unknown benchmark 'nope' (one of: all, fuzzy" in proc.stderr
    proc = run("bench", "ppo", "--json", check=False)
    assert proc.returncode != 0 and "bench ppo: --json is not supported" in proc.stderr


def test_every_listed_benchmark_script_exists_and_takes_help():
    from fuzzyrl.cli import BENCH_ALL, BENCH_NO_JSON, BENCHMARKS

    assert set(BENCH_ALL) <= set(BENCHMARKS) and set(BENCH_NO_JSON) <= set(BENCHMARKS)
    listed = run("list", "benchmarks").stdout
    for name, script in BENCHMARKS.items():
        assert name in listed and (ROOT / "benchmarks" / script).is_file(), name
        takes_json = '"--json"' in (ROOT / "benchmarks" / script).read_text()
        assert takes_json == (name not in BENCH_NO_JSON), name


def test_bench_fuzzy_quick_json():
    proc = run("bench", "fuzzy", "--json", "--quick")
    data = json.loads(proc.stdout)
    rows = {(r["impl"], r["variant"], r["batch"]): r for r in data["rows"]}
    for variant in ("height", "coa", "centroid"):
        row = rows[("fuzzyrl-torch", variant, 1000)]
        assert row["samples_per_s"] > 0 and row["max_error"] < 1e-6
        assert rows[("fuzzyrl-kernel", variant, 1)]["latency_us"] > 0


@pytest.mark.skipif((ROOT / "configs" / "demo.yaml").is_file(), reason="the demo is a training run (tested with its trainer)")
def test_demo_writes_control_surfaces(tmp_path):
    out = run("demo", "--runs", str(tmp_path)).stdout
    png = Path(out.strip().split()[-1])
    assert png.is_file() and png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_version_and_help_stay_light():
    assert run("--version").stdout.strip() == "fuzzyrl 0.1.0"
    # neither the package (its names are imported on first access) nor cli.py loads torch, warp or
    # torchrl for --help: 0.2 s instead of 1.6-1.9 s
    code = ("import sys\nfrom fuzzyrl.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(k for k in sys.modules if k.split('.')[0] in ('torch', 'warp', 'torchrl')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "usage: fuzzyrl" in out.stdout and out.stdout.strip().endswith("[]"), out.stdout[-300:] + out.stderr


def test_list_show_and_their_errors():
    maps = run("list", "maps").stdout
    assert "p1_complex" in maps and "random_maze:ROWSxCOLS:SEED" in maps
    assert "fuzzyrl/Wheeled-v0" in run("list", "envs").stdout
    assert "ensemble_tbf" in run("list", "trainers").stdout and "p1_learning.py" in run("list", "benchmarks").stdout
    assert "p1_smoke" in run("list").stdout
    proc = run("list", "bogus", check=False)
    assert proc.returncode == 2 and proc.stderr.strip() == (
        "fuzzyrl: list: 'bogus' is not one of configs, maps, envs, benchmarks, trainers")
    shown = run("show", "p4_eq19", "runs=3").stdout.splitlines()
    runs_line = next(line for line in shown if line.startswith("runs "))
    assert "= 3" in runs_line and "[default: 30]" in runs_line
    assert any(line.startswith("ensemble.rho ") and "(0.8, 0.92)   [default: (0.86, 0.92)]" in line for line in shown)
    proc = run("show", "p4_eq19", "runs=-1", check=False)
    assert proc.returncode == 2 and "runs" in proc.stderr and "Traceback" not in proc.stderr


def test_user_error_is_one_line_exit_2_and_debug_shows_the_traceback(tmp_path):
    proc = run("train", "p1_smoke", "start_jitter=[nan,0.05]", "--runs", str(tmp_path), check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == ["fuzzyrl: p1_smoke.yaml: start_jitter[0]: nan is not in [0, 10]"]
    proc = run("--debug", "train", "p1_smoke", "start_jitter=[nan,0.05]", "--runs", str(tmp_path), check=False)
    assert proc.returncode != 0 and "Traceback" in proc.stderr and "UserError" in proc.stderr
    assert not list(tmp_path.iterdir())  # refused before the run directory was made


@pytest.mark.parametrize("override", ["eval_maps=[nope]", "eval_steps=0", "seeds=1000000000", "maps=[]",
                                      "trajectory_learners=-1", "log_every=0"])
def test_no_run_directory_for_a_refused_config(tmp_path, monkeypatch, capsys, override):
    from fuzzyrl import cli

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        cli.main(["train", "p1_smoke", override, "--runs", "runs"])
    assert exit_.value.code == 2 and override.split("=")[0].split(".")[0] in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_temporaries_cleaned_on_open_and_files_get_the_usual_mode(tmp_path):
    import torch

    from fuzzyrl.runs import RunDir, atomic_write_text, save_checkpoint

    run = RunDir(tmp_path / "r")
    atomic_write_text(run.config_path, "seeds: 1\n")
    save_checkpoint(run.checkpoint_path(), {"x": torch.ones(2)})
    left = [run.path / "checkpoints" / ".last.pt.k2j3.tmp", run.path / ".results.json.a1.tmp"]
    for p in left:  # what a kill -9 mid-write leaves
        p.write_bytes(b"partial")
    keep = run.path / "notes.tmp"  # not one of ours: kept
    keep.write_text("mine")
    assert sorted(RunDir.open(run.path).remove_temporaries()) == []  # open() already removed them
    assert not any(p.exists() for p in left) and keep.exists()
    umask = os.umask(0o022)
    os.umask(umask)
    for p in (run.config_path, run.checkpoint_path()):
        assert p.stat().st_mode & 0o777 == 0o666 & ~umask, (p, oct(p.stat().st_mode))


def test_checkpoint_bytes_depend_only_on_the_state(tmp_path):
    import torch

    from fuzzyrl.runs import load_checkpoint, save_checkpoint

    state = {"trials": [{"kind": "ga", "n": 1}], "t": torch.arange(3)}
    save_checkpoint(tmp_path / "a.pt", state)
    loaded = load_checkpoint(tmp_path / "a.pt")
    loaded["trials"].append({"kind": "ga", "n": 2})  # loaded strings next to new ones
    state["trials"].append({"kind": "g" + "a", "n": 2})
    save_checkpoint(tmp_path / "b.pt", loaded)
    save_checkpoint(tmp_path / "c.pt", state)
    assert (tmp_path / "b.pt").read_bytes() == (tmp_path / "c.pt").read_bytes()


def test_interpolation_never_reads_the_environment(tmp_path, monkeypatch):
    from fuzzyrl.config import ConfigError, read_preset

    monkeypatch.setenv("FUZZYRL_SECRET", "leaked")
    for text in ("device: ${oc.env:FUZZYRL_SECRET}\n", "device: \\${oc.env:FUZZYRL_SECRET}\n",
                 "device: ${oc.decode:'1'}\n", "a: ${${b}}\nb: oc.env:FUZZYRL_SECRET\n"):
        (tmp_path / "c.yaml").write_text(text)
        with pytest.raises(ConfigError, match="interpolation not allowed") as err:
            read_preset(tmp_path / "c.yaml")
        assert "leaked" not in str(err.value)
    (tmp_path / "c.yaml").write_text("seed: 3\nfcs: {pm: 0.5}\nother: ${seed}\n")
    assert read_preset(tmp_path / "c.yaml")["other"] == 3  # a reference to another key is fine


def test_warmup_builds_every_kernel():
    out = run("warmup").stdout
    assert out.count(": ok") == 9, out


def test_export_of_a_run_with_a_broken_checkpoint_is_one_line(tmp_path):
    from fuzzyrl.config import config_to_yaml
    from fuzzyrl.trainers import ensemble_tbf

    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "config.yaml").write_text(config_to_yaml(ensemble_tbf.Config(runs=2)))
    (run_dir / "trainer.txt").write_text("ensemble_tbf\n")
    (run_dir / "checkpoints" / "last.pt").write_bytes(b"not a checkpoint")
    proc = run("export", str(run_dir), check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-500:]
    assert "last.pt: refused: not a checkpoint of tensors and plain data" in proc.stderr


def test_json_output_is_strict_json():
    import json as _json

    from fuzzyrl.cli import _json_ready

    out = _json_ready({"a": float("nan"), "b": [1.5, float("inf"), {"c": torch.tensor(float("-inf"))}],
                       "d": torch.tensor(2.0), "e": "x", "f": None, "g": 3})
    assert out == {"a": None, "b": [1.5, None, {"c": None}], "d": 2.0, "e": "x", "f": None, "g": 3}
    _json.loads(_json.dumps(out, allow_nan=False))


def test_eval_band_is_checked_before_the_run_is_touched(tmp_path):
    from fuzzyrl.config import config_to_yaml
    from fuzzyrl.trainers import ensemble_tbf, online_fcs

    for name, module in (("p4", ensemble_tbf), ("p1", online_fcs)):
        d = tmp_path / name
        (d / "checkpoints").mkdir(parents=True)
        (d / "config.yaml").write_text(config_to_yaml(module.Config()))
        (d / "trainer.txt").write_text(module.__name__.rsplit(".", 1)[-1] + "\n")
        (d / "checkpoints" / "last.pt").write_bytes(b"never read")
    proc = run("eval", str(tmp_path / "p1"), "--band", "0.3", "1.0", check=False)
    assert proc.returncode == 2 and "eval --band: trainer online_fcs has no distance band" in proc.stderr, proc.stderr
    for near, far in (("1.0", "0.5"), ("-0.1", "1"), ("0.2", "nan")):
        proc = run("eval", str(tmp_path / "p4"), "--band", near, far, check=False)
        assert proc.returncode == 2 and "is not a band [m]: need 0 <= NEAR < FAR" in proc.stderr, proc.stderr
    assert not any((tmp_path / "p4").glob("eval_*"))  # nothing written
