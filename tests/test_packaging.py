"""pyproject.toml lists every package of the three source folders (else an install drops it)."""

from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_is_listed():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    roots = {"fuzzyrl": ROOT / "fuzzyrl", "fuzzyrl.envs": ROOT / "envs", "fuzzyrl.trainers": ROOT / "trainers"}
    assert {k: ROOT / v for k, v in meta["package-dir"].items()} == roots
    found = set()
    for name, folder in roots.items():
        for init in folder.rglob("__init__.py"):
            rel = init.parent.relative_to(folder).parts
            found.add(".".join((name, *rel)))
    assert sorted(meta["packages"]) == sorted(found)


def test_test_files_have_unique_names():
    """pytest imports test modules by file name (rootdir-relative folders have no __init__.py)."""
    names = [p.name for p in (ROOT / "tests").rglob("test_*.py")]
    assert sorted(n for n in set(names) if names.count(n) > 1) == []
