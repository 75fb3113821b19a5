"""The bad-input corpus: every case in ``tests/bad_inputs/*.yaml`` is refused with a clear message.

Each data file holds ``cases:``, a list of mappings. Three kinds (keys in brackets are optional):

* ``{id, kind: cli, args: [...], [files: {name: text}], match, [code]}`` -- ``fuzzyrl.cli.main(args)``
  runs in-process with a fresh temp directory (holding ``files``) as the working directory. It
  must exit with ``code`` (default 2; ``code: nonzero`` accepts any non-zero code), print no
  ``Traceback`` and print a message matching ``match`` on stderr.
* ``{id, kind: python, code, error, match}`` -- ``code`` is executed with ``tmp_path``, ``torch``,
  ``marker`` (a path that must never be created) and ``sample`` (the corpus's small controller
  and map vocabulary, :class:`_Sample`) in scope. It must raise an exception with ``error`` among
  the names of its class's MRO and a message matching ``match``.
* ``{id, kind: file, loader, content | content_b64, error, match, [name]}`` -- the content is
  written to ``tmp_path / name`` (default ``bad.<loader>``; ``@MARKER@`` in text content becomes
  the marker path) and handed to the loader: ``fll`` (``load_fll``), ``fis`` (``load_fis``),
  ``map`` (``load_map``), ``checkpoint`` (``fuzzyrl.runs.load_checkpoint``), ``exported``
  (``fuzzyrl.export.load_exported``), ``torchscript`` (``fuzzyrl.export.load_torchscript``),
  ``rules`` (a :class:`FuzzyController` over :data:`_Sample` variables from the rule text),
  ``config`` (``fuzzyrl.config.read_preset``). Error and message as for ``python``.

``match`` is a regular expression searched (``re.search``) in the message, so every case pins the
wording, not only the type. After every case ``marker`` must not exist: no case may run code. A
data file with an unknown kind, a missing or unknown key, or a duplicate id fails the collection
loudly (see :func:`_check_case`).
"""

from __future__ import annotations

import base64
import contextlib
import io
import os
import re
from pathlib import Path

import pytest
import torch
import yaml

HERE = Path(__file__).parent / "bad_inputs"

_KEYS = {
    "cli": ({"id", "kind", "args", "match"}, {"files", "code", "note"}),
    "python": ({"id", "kind", "code", "error", "match"}, {"note"}),
    "file": ({"id", "kind", "loader", "error", "match"}, {"content", "content_b64", "name", "note"}),
}
_LOADERS = {"fll", "fis", "map", "checkpoint", "exported", "torchscript", "rules", "config"}


class CorpusError(Exception):
    """A malformed data file (not a failing case): raised at collection, so it cannot hide."""


def _check_case(case, where: str) -> None:
    if not isinstance(case, dict):
        raise CorpusError(f"{where}: a case must be a mapping, got {type(case).__name__}")
    kind = case.get("kind")
    if kind not in _KEYS:
        raise CorpusError(f"{where} ({case.get('id')!r}): unknown kind {kind!r} (one of: {', '.join(_KEYS)})")
    required, optional = _KEYS[kind]
    missing = required - case.keys()
    if missing:
        raise CorpusError(f"{where} ({case.get('id')!r}): missing key(s) {sorted(missing)}")
    unknown = case.keys() - required - optional
    if unknown:
        raise CorpusError(f"{where} ({case['id']!r}): unknown key(s) {sorted(unknown)}")
    try:
        re.compile(case["match"])
    except re.error as err:
        raise CorpusError(f"{where} ({case['id']!r}): match is not a valid regex: {err}") from None
    if kind == "file":
        if case["loader"] not in _LOADERS:
            raise CorpusError(f"{where} ({case['id']!r}): unknown loader {case['loader']!r} (one of: {sorted(_LOADERS)})")
        if ("content" in case) == ("content_b64" in case):
            raise CorpusError(f"{where} ({case['id']!r}): give exactly one of content, content_b64")
    if kind == "cli" and not (isinstance(case["args"], list) and all(isinstance(a, str) for a in case["args"])):
        raise CorpusError(f"{where} ({case['id']!r}): args must be a list of strings")


def _load_corpus() -> list:
    files = sorted(HERE.glob("*.yaml"))
    if not files:
        raise CorpusError(f"no data files in {HERE}")
    params, seen = [], {}
    for path in files:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or not isinstance(data.get("cases"), list) or set(data) != {"cases"}:
            raise CorpusError(f"{path.name}: must hold exactly one key, 'cases:', a list")
        for n, case in enumerate(data["cases"]):
            _check_case(case, f"{path.name} case {n}")
            cid = f"{path.stem}:{case['id']}"
            if cid in seen:
                raise CorpusError(f"{path.name}: duplicate id {case['id']!r}")
            seen[cid] = True
            params.append(pytest.param(case, id=cid))
    return params


CASES = _load_corpus()


class _Sample:
    """The vocabulary that ``rules`` cases and python snippets build on."""

    @staticmethod
    def inputs():
        from fuzzyrl import Variable, triangle

        return [
            Variable("d1", [triangle("LOW", 0, 0, 1), triangle("HIGH", 0, 1, 1)], (0, 1)),
            Variable("d2", [triangle("LOW", 0, 0, 1), triangle("HIGH", 0, 1, 1)], (0, 1)),
        ]

    @staticmethod
    def outputs():
        from fuzzyrl import Variable, triangle

        return [Variable("left", [triangle("VL", 0, 0, 1), triangle("H", 0, 1, 1)], (0, 1))]

    @classmethod
    def controller(cls, **kw):
        from fuzzyrl import FuzzyController

        rules = "IF d1 IS LOW THEN left IS H\nIF d1 IS HIGH AND d2 IS LOW THEN left IS VL\n"
        return FuzzyController(cls.inputs(), cls.outputs(), rules, **kw)

    @staticmethod
    def map_dict(**changes):
        data = {
            "name": "box",
            "segments": [[0, 0, 4, 0], [4, 0, 4, 4], [4, 4, 0, 4], [0, 4, 0, 0]],
            "start": [[2, 2, 0]],
        }
        data.update(changes)
        return data


def _load(loader: str, path: Path):
    if loader == "fll":
        from fuzzyrl.fuzzy.fll import load_fll

        return load_fll(path)
    if loader == "fis":
        from fuzzyrl.fuzzy.fis import load_fis

        return load_fis(path)
    if loader == "map":
        from fuzzyrl.envs.wheeled.maps import load_map

        return load_map(path)
    if loader == "checkpoint":
        from fuzzyrl.runs import load_checkpoint

        return load_checkpoint(path)
    if loader == "exported":
        from fuzzyrl.export import load_exported

        return load_exported(path)
    if loader == "torchscript":
        from fuzzyrl.export import load_torchscript

        return load_torchscript(path)
    if loader == "rules":
        from fuzzyrl import FuzzyController

        return FuzzyController(_Sample.inputs(), _Sample.outputs(), path.read_text(encoding="utf-8"))
    if loader == "config":
        from fuzzyrl.config import read_preset

        return read_preset(path)
    raise CorpusError(f"unknown loader {loader!r}")


def _assert_raised(case, err: BaseException | None) -> None:
    if err is None:
        pytest.fail(f"{case['id']}: accepted; expected {case['error']} matching {case['match']!r}")
    names = [c.__name__ for c in type(err).__mro__]
    assert case["error"] in names, f"{case['id']}: raised {type(err).__name__} ({err}), expected {case['error']}"
    assert re.search(case["match"], str(err)), f"{case['id']}: message {str(err)!r} does not match {case['match']!r}"


@pytest.mark.parametrize("case", CASES)
def test_bad_input(case, tmp_path, monkeypatch):
    marker = tmp_path / "MARKER"
    kind = case["kind"]
    if kind == "cli":
        from fuzzyrl import cli

        work = tmp_path / "cwd"
        work.mkdir()
        for name, text in (case.get("files") or {}).items():
            (work / name).parent.mkdir(parents=True, exist_ok=True)
            (work / name).write_text(str(text).replace("@MARKER@", str(marker)), encoding="utf-8")
        monkeypatch.chdir(work)
        out, errs = io.StringIO(), io.StringIO()
        code = 0
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(errs):
            try:
                code = cli.main(list(case["args"]))
            except SystemExit as exit_:
                code = exit_.code
                if isinstance(code, str):  # what the interpreter would print, exit status 1
                    print(code, file=errs)
                    code = 1
        stderr = errs.getvalue()
        want = case.get("code", 2)
        if want == "nonzero":
            assert code not in (0, None), f"{case['id']}: exit code {code!r}, expected non-zero; stderr: {stderr}"
        else:
            assert code == want, f"{case['id']}: exit code {code!r}, expected {want}; stderr: {stderr}"
        assert "Traceback" not in stderr, f"{case['id']}: traceback on stderr:\n{stderr}"
        assert re.search(case["match"], stderr), f"{case['id']}: stderr {stderr!r} does not match {case['match']!r}"
    elif kind == "python":
        scope = {"tmp_path": tmp_path, "torch": torch, "marker": marker, "sample": _Sample, "os": os}
        err = None
        try:
            exec(compile(case["code"], f"<{case['id']}>", "exec"), scope)
        except Exception as e:  # noqa: BLE001 -- the case names the type it expects
            err = e
        _assert_raised(case, err)
    else:
        path = tmp_path / case.get("name", f"bad.{case['loader']}")
        if "content" in case:
            path.write_text(str(case["content"]).replace("@MARKER@", str(marker)), encoding="utf-8")
        else:
            path.write_bytes(base64.b64decode(case["content_b64"]))
        err = None
        try:
            _load(case["loader"], path)
        except Exception as e:  # noqa: BLE001
            err = e
        _assert_raised(case, err)
    assert not marker.exists(), f"{case['id']}: code ran (the marker file was created)"


def test_corpus_size():
    """The issue asks for at least 100 cases across configs, maps, rules, FLL, checkpoints, tensors, CLI."""
    kinds = {c.values[0]["kind"] for c in CASES}
    assert len(CASES) >= 100 and kinds == {"cli", "python", "file"}, (len(CASES), kinds)
