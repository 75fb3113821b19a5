"""fuzzyrl.catalog: config keys with their docs, maps, envs, warm-up."""

import dataclasses

import pytest

from fuzzyrl import catalog


@dataclasses.dataclass
class Inner:
    rho: float = 0.9
    """vigilance, in [0, 1]"""
    gate: bool = True


@dataclasses.dataclass
class Outer:
    runs: int = 30
    """independent runs
    (seeds)"""
    band: list = dataclasses.field(default_factory=lambda: [0.3, 1.0])
    inner: Inner = dataclasses.field(default_factory=Inner)
    """nested"""


def test_config_fields_flatten_nested_dataclasses_with_their_docs():
    rows = {r.key: r for r in catalog.config_fields(Outer)}
    assert list(rows) == ["runs", "band", "inner.rho", "inner.gate"]
    assert rows["runs"].doc == "independent runs (seeds)" and rows["runs"].default == 30
    assert rows["inner.rho"].doc == "vigilance, in [0, 1]" and rows["inner.gate"].doc == ""
    assert rows["band"].default == [0.3, 1.0] and rows["inner.rho"].type == "float"


def test_show_config_marks_what_the_preset_changes_and_unknown_keys():
    text = catalog.show_config(Outer, {"trainer": "x", "runs": 3, "inner": {"gate": False}, "oops": 1})
    lines = text.splitlines()
    runs = next(line for line in lines if line.startswith("runs"))
    assert "= 3" in runs and "[default: 30]" in runs
    gate = next(line for line in lines if line.startswith("inner.gate"))
    assert "= false" in gate and "[default: true]" in gate
    rho = next(line for line in lines if line.startswith("inner.rho"))
    assert "default" not in rho
    assert lines[-1].endswith("oops")


def test_show_config_of_every_trainer_documents_every_key():
    import importlib

    from fuzzyrl.cli import TRAINERS

    for name in TRAINERS:
        cls = importlib.import_module(f"fuzzyrl.trainers.{name}").Config
        rows = catalog.config_fields(cls)
        undocumented = [r.key for r in rows if not r.doc]
        assert rows and not undocumented, f"{name}: keys without a doc string: {undocumented}"


def test_maps_and_envs():
    maps = {m["name"]: m for m in catalog.maps()}
    assert {"p1_complex", "p1_tight", "p4_room", "p4_room_unseen"} <= set(maps)
    assert maps["p1_complex"]["walls"] == 39 and maps["p1_complex"]["description"]
    names = [e["name"] for e in catalog.envs()]
    assert "fuzzyrl/Wheeled-v0" in names and "fuzzyrl/Soccer-v0" in names


def test_warmup_builds_everything():
    seen = []
    report = catalog.warmup(progress=seen.append)
    assert [r[0] for r in report] == seen and len(report) == 9
    failed = [r for r in report if r[2] != "ok"]
    assert not failed, failed


def test_warmup_reports_a_failure_and_goes_on(monkeypatch):
    from fuzzyrl.art import native

    monkeypatch.setattr(native, "native_available", lambda *a, **k: False)
    report = {what: status for what, _, status in catalog.warmup()}
    assert report["native Fuzzy ART library"].startswith("failed: RuntimeError")
    assert report["native Q(lambda) library"] == "ok"


def test_config_fields_refuses_a_non_dataclass():
    with pytest.raises(TypeError, match="not a dataclass"):
        catalog.config_fields(dict)
