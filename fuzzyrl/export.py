"""Export policies: TorchScript and ``torch.export`` programs that need only torch to run.

A robot's onboard computer, a C++ host through libtorch (``torch::jit::load``), or another Python
process runs the exported file; none of them imports fuzzyrl.

* :func:`to_torchscript` / :func:`load_torchscript`: a TorchScript program saved with
  ``torch.jit.save``. Input ``[*P, *B, I]``: any number of leading batch dims (after the
  population dims ``*P`` of a population controller, which are fixed); the input width ``I`` is
  checked inside the program, with a message naming the expected width. The program is frozen
  (``torch.jit.freeze``: parameters become constants, attribute lookups vanish).
* :func:`to_exported` / :func:`load_exported`: ``torch.export`` with a dynamic batch dim, a
  ``.pt2`` archive. Input ``[*P, B, I]`` (rank fixed: one batch dim after the population dims),
  shapes checked by the program's own guards. :func:`load_exported` never unpickles (see there).

What gets exported is a *snapshot* (:func:`snapshot`): a deep copy with gradients off, in eval
mode. The caller's module keeps its parameters, its ``requires_grad`` flags and its
train/eval mode; later training does not change an exported program.

Policies accepted: any ``nn.Module`` mapping ``[..., I] -> [..., O]`` (``FuzzyController``,
``HierarchicalController`` such as :func:`~fuzzyrl.algorithms.online_fcs.hflc.p1_hflc`, an
MLP), and TensorDict policies (``TensorDictModule``, ``ProbabilisticActor``, a
``TensorDictSequential``): their program takes the ``in_keys`` observations concatenated along
the last dim, in ``in_keys`` order, cast to the example's float dtype (bool and integer
observations as 0/1 and their values), and returns ``out_key`` (default ``"action"``) computed
deterministically (``ExplorationType.DETERMINISTIC``: a ``ProbabilisticActor``'s mode or mean).
A :func:`~fuzzyrl.actors.fuzzy_actor` over vector observations of one float dtype skips the
TensorDict round trip: one gather and one ``addcmul`` map the keys to the controller's inputs.

Speed where robots run them: unbatched fuzzy controllers with piecewise-linear sets --
weighted average (flat or hierarchical), singleton COA or the exact Mamdani centroid (flat) --
are first rewritten by :func:`~fuzzyrl.export_compact.compact` into one flat rule table: every
set of every behaviour and of the context evaluated in one pass, every rule fired by one gather,
behaviours and fusion (or the centroid's level integrals) by a few batched ops and small matrix
products -- about 30 ops instead of a hundred to several hundred, checked against the original
on random inputs before export (see :mod:`fuzzyrl.export_compact`).

Files are written atomically.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import sys
import warnings
import zipfile
from pathlib import Path

import torch
from torch import Tensor, nn

from .export_compact import CompactFuzzy, compact
from .runs import atomic_write_bytes

__all__ = [
    "ExportError",
    "snapshot",
    "compact",
    "CompactFuzzy",
    "to_torchscript",
    "load_torchscript",
    "to_exported",
    "load_exported",
]


class ExportError(ValueError):
    """A policy cannot be exported as asked, or a file is refused on load."""


# ---------------------------------------------------------------------------------- snapshot
def snapshot(policy: nn.Module) -> nn.Module:
    """A detached deep copy of ``policy``: gradients off, eval mode; the original is untouched."""
    copy_ = copy.deepcopy(policy)
    for p in copy_.parameters():
        p.requires_grad_(False)
    return copy_.eval()


def _is_td_module(policy) -> bool:
    if "tensordict" not in sys.modules:  # a TensorDict policy implies tensordict was imported
        return False
    from tensordict.nn import TensorDictModuleBase

    return isinstance(policy, TensorDictModuleBase)


# ---------------------------------------------------------------------------------- programs
class _TensorDictCore(nn.Module):
    """``x [N, D]`` = the in_keys concatenated -> the TensorDict policy's ``out_key`` (deterministic)."""

    def __init__(self, module: nn.Module, keys: list, shapes: list, dtypes: list, out_key):
        super().__init__()
        self.module, self.keys, self.shapes, self.dtypes, self.out_key = module, keys, shapes, dtypes, out_key
        self.widths = [int(torch.Size(s).numel()) for s in shapes]

    def forward(self, x: Tensor) -> Tensor:
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        n = x.shape[0]
        parts = torch.split(x, self.widths, dim=-1)
        data = {k: p.reshape(n, *s).to(dt) for k, p, s, dt in zip(self.keys, parts, self.shapes, self.dtypes)}
        td = TensorDict(data, batch_size=[n])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.module(td).get(self.out_key)


class _ActorCore(nn.Module):
    """A :func:`~fuzzyrl.actors.fuzzy_actor` without the TensorDict round trip: ``x [N, D]`` (the
    in_keys concatenated) -> the selected inputs ``* scale + shift`` (one gather, one
    ``addcmul``) -> the (compact) controller -> ``* out_scale + out_shift`` (skipped when 1, 0).
    The same numbers as the actor, about 12 ops fewer per call."""

    def __init__(self, controller: nn.Module, select: Tensor, scale: Tensor, shift: Tensor,
                 out_scale: Tensor, out_shift: Tensor):
        super().__init__()
        self.controller = controller
        self.register_buffer("select", select)
        self.register_buffer("scale", scale)
        self.register_buffer("shift", shift)
        self.register_buffer("out_scale", out_scale)
        self.register_buffer("out_shift", out_shift)
        self.identity_in = bool(torch.equal(select, torch.arange(select.numel())) and (scale == 1).all()
                                and (shift == 0).all())
        self.identity_out = bool((out_scale == 1).all() and (out_shift == 0).all())

    def forward(self, x: Tensor) -> Tensor:
        if not self.identity_in:
            x = torch.addcmul(self.shift, x.index_select(1, self.select), self.scale)
        y = self.controller(x)
        return y if self.identity_out else torch.addcmul(self.out_shift, y, self.out_scale)


def _actor_core(module, keys: list, shapes: list, dtypes: list, dtype, out_key) -> _ActorCore | None:
    """:class:`_ActorCore` of a (snapshot, compacted) ``fuzzy_actor`` whose observations are all
    vectors of the float ``dtype``; None for any other TensorDict policy."""
    from tensordict.nn import TensorDictModule

    from .actors import ControllerPolicy

    if not (type(module) is TensorDictModule and isinstance(module.module, ControllerPolicy)):
        return None
    cp = module.module
    if (cp.population or list(module.in_keys) != keys or list(module.out_keys) != [out_key]
            or any(len(s) != 1 for s in shapes) or any(d != dtype for d in dtypes)):
        return None
    offsets = torch.tensor([0] + [s[0] for s in shapes]).cumsum(0)
    select = torch.cat([cp.inputs.index(k) + offsets[k] for k in range(len(keys))])
    if bool((select >= offsets[-1]).any()):
        return None
    return _ActorCore(cp.controller, select, cp.inputs.scale.to(dtype), cp.inputs.shift.to(dtype),
                      cp.out_scale.to(dtype), cp.out_shift.to(dtype)).eval()


def _prepare(policy, example, out_key):
    """(snapshot core [N, I] -> [N, ...], flat example [*P, 2, I], width, population dims, out tail)."""
    if _is_td_module(policy):
        from tensordict import TensorDictBase

        if not isinstance(example, TensorDictBase):
            raise ExportError("a TensorDict policy needs an example TensorDict (e.g. env.reset())")
        n = example.batch_size.numel()
        ex = example.reshape(n)
        keys = list(dict.fromkeys(policy.in_keys))
        keys = [k for k in keys if k in ex.keys(include_nested=True)]
        shapes = [tuple(ex.get(k).shape[1:]) for k in keys]
        dtypes = [ex.get(k).dtype for k in keys]
        floats = [d for d in dtypes if d.is_floating_point]
        dtype = floats[0] if floats else torch.float32
        flat = torch.cat([ex.get(k).reshape(n, -1).to(dtype) for k in keys], -1)
        if n < 2:
            flat = flat.expand(2, -1).contiguous()
        module = compact(snapshot(policy))
        for m in module.modules():  # TanhNormal's safe tanh is a Python autograd.Function: not traceable
            if getattr(getattr(m, "distribution_class", None), "__name__", "") == "TanhNormal":
                m.distribution_kwargs = {**getattr(m, "distribution_kwargs", {}), "safe_tanh": False}
        core = _actor_core(module, keys, shapes, dtypes, dtype, out_key)
        if core is None:
            core = _TensorDictCore(module, keys, shapes, dtypes, out_key).eval()
        pop: tuple[int, ...] = ()
    else:
        if example is None:
            n_in = getattr(policy, "num_inputs", None)
            if not isinstance(n_in, int):
                n_in = _width_of(policy)
            if n_in is None:
                raise ExportError("give an example input for a policy without num_inputs")
            shape = tuple(getattr(policy, "batch_shape", ())) + (2, n_in)
            dtype = next((b.dtype for b in policy.buffers() if b.is_floating_point()), torch.float32)
            example = torch.rand(shape, dtype=dtype)
        pop = tuple(getattr(policy, "batch_shape", ()))
        if tuple(example.shape[: len(pop)]) != pop:
            raise ExportError(f"example must be [*batch_shape={pop}, ..., I], got {tuple(example.shape)}")
        flat = example.reshape(*pop, -1, example.shape[-1])
        if flat.shape[len(pop)] < 2:  # tracing/export specialise size-1 dims: use at least 2 rows
            flat = flat.expand(*pop, 2, flat.shape[-1]).contiguous()
        core = compact(snapshot(policy))
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        y = core(flat)  # also fills the controllers' caches outside any trace
    tail = list(y.shape[len(pop) + 1 :])
    return core, flat, int(flat.shape[-1]), pop, tail


def _width_of(policy) -> int | None:
    if hasattr(policy, "behaviour_names") and hasattr(policy, "context_groups"):
        top = int(policy.context_groups.max())
        for n in policy.behaviour_names:
            top = max(top, int(policy.behaviour_inputs(n).max()))
        return top + 1
    return None


class _Program(nn.Module):
    """Scripted shell around the traced core: checks the width, flattens any leading dims."""

    def __init__(self, core: nn.Module, width: int, population: list[int], tail: list[int]):
        super().__init__()
        self.core = core
        self.width = width
        self.population = population
        self.tail = tail

    def forward(self, x: Tensor) -> Tensor:
        shape = x.shape
        p = len(self.population)
        if x.dim() < p + 1 or shape[-1] != self.width:
            raise ValueError(
                f"policy input: expected shape [*{self.population}, ..., {self.width}] (last dim = the {self.width} inputs), got {shape}"
            )
        if p > 0 and shape[:p] != self.population:
            raise ValueError(f"policy input: expected leading population dims {self.population}, got {shape}")
        lead = shape[:-1]
        y = self.core(x.reshape(self.population + [-1, self.width]))
        return y.reshape(lead + self.tail)


# real types, not the strings `from __future__ import annotations` makes: TorchScript reads them
_Program.__annotations__ = {"population": list[int], "tail": list[int]}


def to_torchscript(policy: nn.Module, path: str | Path | None = None, example=None, *, freeze: bool = True,
                   out_key="action"):
    """A TorchScript program of a snapshot of ``policy``; saved to ``path`` (atomically) if given.

    Args:
        policy: a controller, any module ``[*P, *B, I] -> [*P, *B, O]``, or a TensorDict policy.
        example: an input ``[*P, B, I]`` (default: random ``[*P, 2, I]``), or for a TensorDict
            policy an example TensorDict (``env.reset()``).
        freeze: ``torch.jit.freeze`` the program (constants folded; faster, not trainable).
        out_key: the key a TensorDict policy's program returns.

    Returns:
        the ``torch.jit.ScriptModule``: input ``[*P, *B, I]`` with any number of ``*B`` dims,
        output ``[*P, *B, *O]``.
    """
    core, flat, width, pop, tail = _prepare(policy, example, out_key)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(core, (flat,), check_trace=False)
        program = torch.jit.script(_Program(traced, width, list(pop), tail)).eval()
        if freeze:
            program = torch.jit.freeze(program)
    if path is not None:
        buf = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.jit.save(program, buf)
        atomic_write_bytes(path, buf.getvalue())
    return program


def load_torchscript(path: str | Path, map_location: str | torch.device = "cpu"):
    """Load a program saved by :func:`to_torchscript` (TorchScript's own loader: it rebuilds only
    TorchScript types and tensors, never arbitrary Python objects)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"TorchScript program not found: {path}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return torch.jit.load(str(path), map_location=map_location)
        except RuntimeError as err:  # not a TorchScript archive (e.g. a plain torch.save or pickle file)
            first = " ".join(str(err).strip().splitlines()[0].split())[:200]
            raise ExportError(f"{path}: not a TorchScript program ({first})") from None


class _Exported(nn.Module):
    def __init__(self, core: nn.Module):
        super().__init__()
        self.core = core

    def forward(self, x: Tensor) -> Tensor:
        return self.core(x)


def to_exported(policy: nn.Module, path: str | Path | None = None, example=None, *, out_key="action"):
    """``torch.export`` a snapshot of ``policy`` with a dynamic batch dim; save a ``.pt2`` if ``path``.

    Input ``[*P, B, I]``: the population dims (if any), one batch dim of any size, the inputs
    (for a TensorDict policy: the in_keys concatenated). Run it as ``program.module()(x)``.

    Returns:
        the ``torch.export.ExportedProgram``.
    """
    core, flat, width, pop, tail = _prepare(policy, example, out_key)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        batch = torch.export.Dim("batch", min=1)
        program = torch.export.export(_Exported(core), (flat,), dynamic_shapes={"x": {len(pop): batch}}, strict=False)
    if path is not None:
        buf = io.BytesIO()
        torch.export.save(program, buf)
        atomic_write_bytes(path, buf.getvalue())
    return program


# ---------------------------------------------------------------------------------- safe load
def _check_pt2(path: Path) -> None:
    """Refuse a ``.pt2`` whose loading would unpickle anything (see :func:`load_exported`)."""
    from torch.export.pt2_archive import constants as C

    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as err:
        raise ExportError(f"{path}: not a torch.export archive ({err})") from None
    with zf:
        names = zf.namelist()
        root = names[0].split("/")[0] + "/" if names else ""
        rel = {n[len(root):]: n for n in names if n.startswith(root)}
        if C.ARCHIVE_VERSION_PATH not in rel:
            raise ExportError(f"{path}: refused: not a current torch.export archive (older formats load through pickle)")
        for r in rel:
            if r.startswith(C.AOTINDUCTOR_DIR):
                raise ExportError(f"{path}: refused: holds compiled AOTInductor code")
            if r.startswith((C.WEIGHTS_DIR, C.CONSTANTS_DIR)) and r.endswith(".pt"):
                raise ExportError(f"{path}: refused: legacy pickled weights or constants ({r})")
        for r, full in rel.items():
            if r.endswith(".json") and ("config" in Path(r).name):
                cfg = json.loads(zf.read(full))
                for fqn, meta in cfg.get("config", {}).items():
                    if meta.get("use_pickle") or not str(meta.get("path_name", "")).startswith(
                            (C.TENSOR_CONSTANT_FILENAME_PREFIX, "weight")):
                        raise ExportError(f"{path}: refused: entry {fqn!r} is stored as a pickled object")
            if r.startswith(C.SAMPLE_INPUTS_FILENAME_FORMAT.split("{}")[0]):
                data = zf.read(full)
                if data:
                    try:
                        torch.load(io.BytesIO(data), weights_only=True)
                    except Exception as err:
                        raise ExportError(f"{path}: refused: sample inputs are not plain tensors ({err})") from None


@contextlib.contextmanager
def _no_unpickling():
    """Inside: ``torch.load`` is forced to ``weights_only=True`` and ``pickle.loads`` of
    torch.export's loader raises (defence in depth behind :func:`_check_pt2`)."""
    import torch.export.pt2_archive._package as pkg

    real_load, real_pickle = torch.load, pkg.pickle

    def safe_load(*args, **kwargs):
        kwargs["weights_only"] = True
        return real_load(*args, **kwargs)

    class _Refuse:
        def __getattr__(self, name):
            def refuse(*a, **k):
                raise ExportError("refused: the archive asks to unpickle an object")

            return refuse

    torch.load, pkg.pickle = safe_load, _Refuse()
    try:
        yield
    finally:
        torch.load, pkg.pickle = real_load, real_pickle


def load_exported(path: str | Path):
    """Load a program saved by :func:`to_exported`; call it as ``program.module()(x)``.

    ``torch.export.load`` (torch 2.13) can run code from the file: pickled weights and constants
    go through ``torch.load(weights_only=False)``, opaque constants through ``pickle.loads``,
    the sample inputs fall back to ``weights_only=False`` when the safe load fails, and archives
    of the older format load through pickle. This loader first checks the archive (current
    format only, no pickled entries, no AOTInductor code, sample inputs loadable with
    ``weights_only=True``), refusing with :class:`ExportError` otherwise, then loads with
    ``torch.load`` forced to ``weights_only=True`` and pickling disabled.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"exported program not found: {path}")
    _check_pt2(path)
    with _no_unpickling():
        return torch.export.load(str(path))
