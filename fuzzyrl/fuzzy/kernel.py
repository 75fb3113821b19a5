"""A :class:`~fuzzyrl.fuzzy.controller.FuzzyController` compiled into one fused kernel (inference only).

The torch module is the reference and the differentiable path; this is its fast twin for
rollouts, evaluation and robot control steps, with no gradients: one fused kernel, the same
maths as :mod:`fuzzyrl.fuzzy.inference` (min/product t-norm; weighted average, singleton COA,
exact centroid). It snapshots the controller's parameters: call
:meth:`ControllerKernel.refresh` after changing them.

>>> kernel = ControllerKernel(flc)          # doctest: +SKIP
>>> kernel(x)                               # same as flc(x), no autograd   # doctest: +SKIP

Two backends run the same packed controller:

* ``"warp"`` -- a Warp kernel, one thread per sample, on CPU or CUDA. Small batches take a
  recorded launch with preallocated buffers; large ones launch directly on the caller's tensors.
* ``"native"`` -- a C kernel (:mod:`fuzzyrl.fuzzy.native`, compiled on first use, CPU only),
  SIMD over blocks of samples; small batches are one ctypes call on preallocated buffers.
  float32, or float64 for a float64 controller.

``backend="auto"`` (the default) picks native on the CPU when it compiled and loaded
(``FUZZYRL_FUZZY_NATIVE=0`` disables it), else Warp; CUDA always runs Warp.

The Warp backend has builds (``build=``, :data:`BUILDS`):

* ``"generic"`` -- one kernel for every controller: sizes, tables and parameters read from the
  packed arrays, per-sample memberships, strengths and heights in a global scratch buffer;
* ``"static"`` -- a kernel generated for this controller (:mod:`.kernel_codegen`): sizes and
  the shared rule structure compiled in, straight-line code with every intermediate in
  registers (no scratch), each member's parameters and tables read from memory at compile-time
  offsets. ``refresh()`` after new parameters or consequents keeps the compiled kernel;
* ``"baked"`` -- as static, and a single controller's parameters and tables are compiled in as
  literals too (a population's are read, as in static). A ``refresh()`` that changes a single
  controller's parameters compiles a new kernel (about a second on CUDA; cached on disk);
* ``"baked_fast"`` -- baked with CUDA fast math (approximate division and exp).

``build="auto"`` (the default) is ``"baked"`` on CUDA until the first ``refresh()``, then
``"static"`` (compiled once, never again for new parameters), and ``"generic"`` on the CPU
(where the native backend is the default anyway). Measured on an H100 (2026-12-22,
``benchmarks/fuzzy_kernel_gpu.py``, batch 1e7, kernel time): height / singleton COA / exact
centroid 1.24e11 / 1.04e11 / 6.2e10 samples/s baked, 2.4e10 / 1.8e10 / 7.5e9 static, 1.35e9 /
1.21e9 / 1.29e9 generic; baked and static equal generic to 0 / 0 / 1.8e-7
(``tests/fuzzy/test_kernel_builds.py -m gpu``).

Warp is imported when this module is imported, never by ``import fuzzyrl``.
"""

from __future__ import annotations

import ctypes
import warnings

import torch
import warp as wp
from torch import Tensor

from . import kernel_codegen, native
from . import membership as mf
from .controller import FuzzyController

__all__ = ["ControllerKernel", "BACKENDS", "BUILDS", "auto_build"]


def auto_build(device: torch.device | str, backend: str = "warp") -> str:
    """The Warp build ``build="auto"`` starts with: ``"baked"`` on CUDA (a ``refresh()`` then
    moves it to ``"static"``), ``"generic"`` on the CPU or for the native backend."""
    return "baked" if backend == "warp" and torch.device(device).type == "cuda" else "generic"


_MODES = {"weighted_average": 0, "singleton_coa": 1, "centroid": 2}
BACKENDS = ("auto", "warp", "native")
BUILDS = ("auto", "generic", "static", "baked", "baked_fast")
_F_FIELDS = ("ea", "esr", "ecr", "ed", "esf", "ecf", "gm", "gs", "y", "val", "plan")
_SMALL = 64  # batches up to this many samples get preallocated buffers (the control-step path)


# Packed layout. Integers ``ip``: a header of sizes and offsets, then the shared rule
# antecedents and gaussian flags, then per-member int blocks (set tables, plan orders). Floats
# ``fp``: shared rule weights and defaults, then per-member float blocks (edge coefficients,
# gaussian parameters, consequents, set values, plan coefficients). Few kernel arguments keep a
# recorded launch cheap (its cost grows with the argument count).
_H_IN, _H_SETS, _H_RULES, _H_OUT, _H_TERMS, _H_SLOTS, _H_INT, _H_LINES, _H_MODE, _H_MIN = range(10)
_H_ANT, _H_GAUSS, _H_IBLOCK, _H_ISTRIDE, _H_TABLE, _H_ORDER = range(10, 16)
_H_RW, _H_DEF, _H_FBLOCK, _H_FSTRIDE = range(16, 20)
_H_EA, _H_ESR, _H_ECR, _H_ED, _H_ESF, _H_ECF, _H_GM, _H_GS, _H_Y, _H_VAL, _H_PLAN = range(20, 31)
_HEADER = 32


try:  # the ctypes struct of a Warp array argument (private; set on recorded launches)
    from warp._src.types import array_t as _ArrayCtype
except ImportError:  # older Warp
    from warp.types import array_t as _ArrayCtype


def _array_ctype(t: Tensor) -> _ArrayCtype:
    """The Warp kernel argument of a contiguous 1-D-viewable float32 or int32 tensor."""
    return _ArrayCtype(data=t.data_ptr(), grad=0, ndim=1, shape=(t.numel(),), strides=(t.element_size(),))


@wp.func
def _level(t: float, lo: float, inv_span: float, du: float, a1: float, a2: float) -> float:
    f = wp.clamp((t - lo) * inv_span, 0.0, 1.0)
    return du * wp.min(t, lo) + f * (a1 + a2 * f)


@wp.func
def _level_moment(t: float, lo: float, inv_span: float, m0: float, c1: float, c2: float, c3: float) -> float:
    f = wp.clamp((t - lo) * inv_span, 0.0, 1.0)
    return m0 * wp.min(t, lo) + f * (c1 + f * (c2 + c3 * f))


@wp.kernel
def _infer(
    x: wp.array(dtype=wp.float32),  # [P*N*I]
    n_per: int,
    ip: wp.array(dtype=wp.int32),
    fp: wp.array(dtype=wp.float32),
    scratch: wp.array(dtype=wp.float32),  # [P*N*(I*M + R + O*K)]
    out: wp.array(dtype=wp.float32),  # [P*N*O]
    fired: wp.array(dtype=wp.int32),  # [P*N]
):
    tid = wp.tid()
    p = tid // n_per
    n_in = ip[_H_IN]
    n_sets = ip[_H_SETS]
    n_rules = ip[_H_RULES]
    n_out = ip[_H_OUT]
    n_terms = ip[_H_TERMS]
    n_mu = n_in * n_sets
    fb = ip[_H_FBLOCK] + p * ip[_H_FSTRIDE]
    ib = ip[_H_IBLOCK] + p * ip[_H_ISTRIDE]
    s_mu = tid * (n_mu + n_rules + n_out * n_terms)
    s_w = s_mu + n_mu
    s_h = s_w + n_rules
    o_ea = fb + ip[_H_EA]
    o_esr = fb + ip[_H_ESR]
    o_ecr = fb + ip[_H_ECR]
    o_ed = fb + ip[_H_ED]
    o_esf = fb + ip[_H_ESF]
    o_ecf = fb + ip[_H_ECF]
    o_gauss = ip[_H_GAUSS]
    finite = int(1)  # a dynamic (mutable) Warp variable: a NaN/inf input fires nothing
    for i in range(n_in):
        xi = x[tid * n_in + i]
        if not wp.isfinite(xi):
            finite = 0
            xi = 0.0
        for m in range(n_sets):
            k = i * n_sets + m
            rise = fp[o_ecr + k] + (xi - fp[o_ea + k]) * fp[o_esr + k]
            fall = fp[o_ecf + k] + (fp[o_ed + k] - xi) * fp[o_esf + k]
            v = wp.clamp(wp.min(rise, fall), 0.0, 1.0)
            if ip[o_gauss + k] == 1:
                z = (xi - fp[fb + ip[_H_GM] + k]) / fp[fb + ip[_H_GS] + k]
                v = wp.exp(-0.5 * z * z)
            scratch[s_mu + k] = v
    use_min = ip[_H_MIN]
    ant = ip[_H_ANT]
    rw = ip[_H_RW]
    total = float(0.0)  # a dynamic (mutable) Warp variable
    for r in range(n_rules):
        s = float(1.0)  # a dynamic (mutable) Warp variable
        for i in range(n_in):
            j = ip[ant + r * n_in + i]
            if j >= 0:
                v = scratch[s_mu + i * n_sets + j]
                if use_min == 1:
                    s = wp.min(s, v)
                else:
                    s = s * v
        s = s * fp[rw + r]
        scratch[s_w + r] = s
        total += s
    if finite == 0:
        total = 0.0  # the default output, as the module gives a non-finite sample
    fired[tid] = wp.where(total > 0.0, 1, 0)
    mode = ip[_H_MODE]
    dflt = ip[_H_DEF]
    if mode == 0:
        y = fb + ip[_H_Y]
        for o in range(n_out):
            num = float(0.0)  # a dynamic (mutable) Warp variable
            for r in range(n_rules):
                num += scratch[s_w + r] * fp[y + r * n_out + o]
            out[tid * n_out + o] = wp.where(total > 0.0, num / wp.where(total > 0.0, total, 1.0), fp[dflt + o])
        return
    n_slots = ip[_H_SLOTS]
    table = ib + ip[_H_TABLE]
    for o in range(n_out):
        for kk in range(n_terms):
            best = float(0.0)  # a dynamic (mutable) Warp variable
            for sl in range(n_slots):
                r = ip[table + (o * n_terms + kk) * n_slots + sl]
                if r >= 0:
                    best = wp.max(best, scratch[s_w + r])
            scratch[s_h + o * n_terms + kk] = best
    n_int = ip[_H_INT]
    n_lines = ip[_H_LINES]
    order = ib + ip[_H_ORDER]
    plan = fb + ip[_H_PLAN]
    n_plan = n_out * n_int * n_lines
    val = fb + ip[_H_VAL]
    for o in range(n_out):
        num = float(0.0)  # a dynamic (mutable) Warp variable
        den = float(0.0)  # a dynamic (mutable) Warp variable
        if mode == 1:
            for kk in range(n_terms):
                hk = scratch[s_h + o * n_terms + kk]
                num += hk * fp[val + o * n_terms + kk]
                den += hk
        else:
            for j in range(n_int):
                run = float(0.0)  # a dynamic (mutable) Warp variable
                for l in range(n_lines):
                    q = (o * n_int + j) * n_lines + l
                    hk = scratch[s_h + o * n_terms + ip[order + q]]
                    new = wp.max(run, hk)
                    lo = fp[plan + q]
                    inv = fp[plan + n_plan + q]
                    du = fp[plan + 2 * n_plan + q]
                    a1 = fp[plan + 3 * n_plan + q]
                    a2 = fp[plan + 4 * n_plan + q]
                    den += _level(new, lo, inv, du, a1, a2) - _level(run, lo, inv, du, a1, a2)
                    m0 = fp[plan + 5 * n_plan + q]
                    c1 = fp[plan + 6 * n_plan + q]
                    c2 = fp[plan + 7 * n_plan + q]
                    c3 = fp[plan + 8 * n_plan + q]
                    num += _level_moment(new, lo, inv, m0, c1, c2, c3) - _level_moment(run, lo, inv, m0, c1, c2, c3)
                    run = new
        ok = den > 0.0 and total > 0.0
        out[tid * n_out + o] = wp.where(ok, num / wp.where(ok, den, 1.0), fp[dflt + o])


class ControllerKernel:
    """Inference of a :class:`FuzzyController` (or a population of them) in one fused kernel.

    Inference only: no gradients flow through it (the module is the differentiable path).

    Args:
        controller: the controller to snapshot (piecewise-linear or gaussian input sets; for
            ``defuzz="centroid"`` only ``centroid="exact"``).
        device: torch device for the kernel's buffers (default: the controller's).
        backend: ``"warp"`` (the Warp kernel, CPU or CUDA), ``"native"`` (the C kernel of
            :mod:`fuzzyrl.fuzzy.native`, CPU only: SIMD over samples, and a direct ctypes call
            for control steps) or ``"auto"`` (native on the CPU when it compiled and loaded,
            else Warp). :attr:`backend` says which one runs.
        build: the Warp backend's build, one of :data:`BUILDS` (see the module docstring):
            ``"auto"`` (:func:`auto_build`: baked on CUDA until the first ``refresh()``, then static;
            generic on the CPU), ``"generic"``, ``"static"``,
            ``"baked"`` or ``"baked_fast"``. :attr:`build` says which one runs.

    ``__call__(x: [*P, *B, I]) -> [*P, *B, O]`` (no gradients; float32, or float64 for a float64
    controller on the native backend); :meth:`step` is the same without the copy of the result,
    for control loops.
    """

    def __init__(
        self,
        controller: FuzzyController,
        device: torch.device | str | None = None,
        backend: str = "auto",
        build: str = "auto",
    ):
        if not isinstance(controller, FuzzyController):
            raise TypeError(
                f"ControllerKernel compiles a FuzzyController, not a {type(controller).__name__}: the "
                "general engine's features (curved or Discrete sets, OR/NOT/hedges, other norms, "
                "TSK-1, Tsukamoto, chained outputs, lock-previous, midpoint-rule defuzzifiers) have "
                "no kernel; run the FuzzyEngine module itself"
            )
        if controller.defuzz == "centroid" and controller.centroid != "exact":
            raise ValueError("ControllerKernel supports the exact centroid only (centroid='exact')")
        if backend not in BACKENDS:
            raise ValueError(f"backend: {backend!r} is not one of {', '.join(map(repr, BACKENDS))}")
        if build not in BUILDS:
            raise ValueError(f"build: {build!r} is not one of {', '.join(map(repr, BUILDS))}")
        self.controller = controller
        self.device = torch.device(device) if device is not None else controller.default.device
        self._cuda = self.device.type == "cuda"
        if backend == "native" and self.device.type != "cpu":
            raise ValueError(f"backend: 'native' runs on the CPU only, not on device {self.device}; use 'warp'")
        if backend == "auto":
            backend = "native" if self.device.type == "cpu" and native.native_available(warn=True) else "warp"
        self.backend = backend
        if build != "auto" and build != "generic" and backend != "warp":
            raise ValueError(f"build: {build!r} is a Warp build; the {backend!r} backend has none (use 'auto')")
        self._auto = build == "auto"
        if build == "auto":
            build = auto_build(self.device, backend)
        self.build = build
        self._native_lib = native.library() if backend == "native" else None  # raises with the reason
        if backend == "warp":
            from fuzzyrl.warp_util import init, warp_device

            init()
            self._wp_device = warp_device(self.device)
        params_dtype = controller.input_sets.params.dtype
        self._dtype = torch.float64 if backend == "native" and params_dtype == torch.float64 else torch.float32
        self._launch_cache: dict[torch.Size, tuple] = {}
        self._large_cache: dict[tuple, object] = {}
        self._streams: dict[int, object] = {}
        self.refresh()

    @torch.no_grad()
    def refresh(self) -> None:
        """Re-read the controller's parameters (after a GA step, an optimiser step, ...).

        A ``baked`` single controller whose parameters changed gets a new kernel (compiled
        once per distinct controller and process; Warp caches it on disk)."""
        if self._auto and self.build == "baked" and hasattr(self, "_source"):
            self.build = "static"  # refreshed: new parameters would recompile a baked kernel
        c = self.controller
        dev, dt = self.device, self._dtype
        P = c.batch_shape
        self.batch_shape = P
        n_pop = int(torch.Size(P).numel())
        sets = c.input_sets
        n_in, n_sets = sets.kind.shape
        n_rules, n_out = c.num_rules, c.num_outputs
        mode = _MODES[c.defuzz]
        params = sets.params.detach().to(dt).reshape(n_pop, n_in, n_sets, 4)
        coef = mf.edge_coefficients(params, sets.kind, sets.valid)
        sigma = params[..., 1]
        member_f = [coef.a, coef.sr, coef.cr, coef.d, coef.sf, coef.cf, params[..., 0],
                    torch.where(sigma > 0, sigma, torch.ones_like(sigma))]
        member_i: list[Tensor] = []
        n_terms = n_slots = n_int = n_lines = 1
        y = torch.zeros(n_pop, 1, dtype=dt)
        values = torch.zeros(n_pop, 1, dtype=dt)
        plan_f = torch.zeros(n_pop, 1, dtype=dt)
        table = order = torch.zeros(n_pop, 1, dtype=torch.long)
        if mode == 0:
            y = c.rule_outputs().detach().to(dt).reshape(n_pop, n_rules * n_out)
        else:
            n_terms = c.output_sets.kind.shape[-1]
            t = c._term_table().reshape(n_pop, n_out, n_terms, -1)
            n_slots = t.shape[-1]
            table = torch.where(t >= n_rules, -1, t).reshape(n_pop, -1)
            values = c.output_sets.peaks().detach().to(dt).reshape(n_pop, -1)
        if mode == 2:
            plan = c._centroid_plan()
            n_int, n_lines = plan.order.shape[-2:]
            shape = (n_pop, n_out * n_int * n_lines)
            order = plan.order.expand(*P, *plan.order.shape[-3:]).reshape(shape)
            plan_f = torch.cat([f.detach().to(dt).expand(*P, *f.shape[-3:]).reshape(shape) for f in plan[1:]], -1)
        member_f += [y, values, plan_f]
        member_i = [table, order]
        # float block per member, and the offsets of its fields
        f_parts = [m.reshape(n_pop, -1).cpu() for m in member_f]  # packed on the CPU, moved once
        f_off = torch.tensor([0] + [t.shape[-1] for t in f_parts]).cumsum(0).tolist()
        f_block = torch.cat(f_parts, -1)
        i_parts = [m.reshape(n_pop, -1).to(torch.int32).cpu() for m in member_i]
        i_off = torch.tensor([0] + [t.shape[-1] for t in i_parts]).cumsum(0).tolist()
        i_block = torch.cat(i_parts, -1)
        shared_f = torch.cat([c.rule_weights.to(dt), c.default.to(dt)]).cpu()
        gauss = ((sets.kind == mf.GAUSSIAN) & sets.valid).to(torch.int32).reshape(-1).cpu()
        ant = c.antecedents.to(torch.int32).reshape(-1).cpu()
        head = torch.zeros(_HEADER, dtype=torch.int32)
        i_shared = _HEADER
        head[[_H_IN, _H_SETS, _H_RULES, _H_OUT, _H_TERMS, _H_SLOTS, _H_INT, _H_LINES, _H_MODE, _H_MIN]] = torch.tensor(
            [n_in, n_sets, n_rules, n_out, n_terms, n_slots, n_int, n_lines, mode, int(c.tnorm == "min")], dtype=torch.int32
        )
        head[_H_ANT] = i_shared
        head[_H_GAUSS] = i_shared + ant.numel()
        head[_H_IBLOCK] = i_shared + ant.numel() + gauss.numel()
        head[_H_ISTRIDE] = i_block.shape[-1]
        head[_H_TABLE], head[_H_ORDER] = i_off[0], i_off[1]
        head[_H_RW], head[_H_DEF] = 0, n_rules
        head[_H_FBLOCK], head[_H_FSTRIDE] = shared_f.numel(), f_block.shape[-1]
        fields = (_H_EA, _H_ESR, _H_ECR, _H_ED, _H_ESF, _H_ECF, _H_GM, _H_GS, _H_Y, _H_VAL, _H_PLAN)
        for h, off in zip(fields, f_off):
            head[h] = off
        self._ip = torch.cat([head, ant, gauss, i_block.reshape(-1)]).to(dev).contiguous()
        self._fp = torch.cat([shared_f, f_block.reshape(-1)]).to(dev).contiguous()
        self._n_in, self._n_out = n_in, n_out
        self._n_pop = n_pop
        self._launch_cache.clear()
        self._large_cache.clear()
        if self.backend == "native":
            self._block = native.block_size(self._native_lib, self._ip, dt)
            self._native_fn = self._native_lib.infer[dt]
            return
        self._ip_wp, self._fp_wp = wp.from_torch(self._ip), wp.from_torch(self._fp)
        self._scratch_per = n_in * n_sets + n_rules + n_out * n_terms
        self._kernel = _infer
        if self.build == "generic":
            return
        # a specialised build: the controller's sizes and structure (and, for a single
        # controller with build="baked*", its parameters) compiled into the kernel
        cons = order_np = None
        i_parts = []
        if mode != 0:
            cons = c.consequents.reshape(n_pop, n_rules, n_out).to(torch.int32).cpu()
            i_parts.append(cons.reshape(n_pop, -1))
        if mode == 2:
            order_np = order.to(torch.int32).cpu().reshape(n_pop, -1)
            i_parts.append(order_np)
        bk_ip = torch.cat(i_parts, -1) if i_parts else torch.zeros(n_pop, 1, dtype=torch.int32)
        spec = kernel_codegen.BakedSpec(
            n_in=n_in, n_sets=n_sets, n_rules=n_rules, n_out=n_out, n_terms=n_terms, n_int=n_int,
            n_lines=n_lines, n_pop=n_pop, mode=mode, use_min=c.tnorm == "min",
            ant=c.antecedents.cpu().numpy(), gauss=gauss.reshape(n_in, n_sets).numpy().astype(bool),
            rule_weights=c.rule_weights.detach().float().cpu().numpy(), default=c.default.detach().float().cpu().numpy(),
            member_f=f_block.numpy(), f_index=dict(zip(_F_FIELDS, f_off)), fb0=shared_f.numel(),
            f_stride=f_block.shape[-1], rw0=0, def0=n_rules,
            cons=None if cons is None else cons.numpy(), order=None if order_np is None else order_np.numpy(),
            ib0=0, i_stride=bk_ip.shape[-1], i_order=n_rules * n_out,
            inline=self.build.startswith("baked"),
        )
        self._source = kernel_codegen.kernel_source(spec)
        if self._source.count("\n") > kernel_codegen.MAX_STATEMENTS:
            warnings.warn(
                f"ControllerKernel: build {self.build!r} would be a {self._source.count(chr(10))}-line kernel "
                f"(> {kernel_codegen.MAX_STATEMENTS}); this controller runs the generic kernel",
                stacklevel=2,
            )
            self.build = "generic"
            return
        self._kernel = kernel_codegen.baked_kernel(self._source, fast_math=self.build.endswith("_fast"))
        self._bk_ip = bk_ip.reshape(-1).to(dev).contiguous()
        self._bk_ip_wp = wp.from_torch(self._bk_ip)

    def _stream(self):
        if not self._cuda:
            return None
        ts = torch.cuda.current_stream(self.device)
        hit = self._streams.get(ts.cuda_stream)  # one Warp wrapper per torch stream
        if hit is None:
            hit = self._streams[ts.cuda_stream] = wp.stream_from_torch(ts)
        return hit

    def _launch(self, x: Tensor, n_per: int, total: int, record: bool, want_fired: bool = True):
        out = torch.empty(total * self._n_out, device=self.device)
        if self._kernel is _infer:
            scratch = torch.empty(total * self._scratch_per, device=self.device)
            fired = torch.empty(total, device=self.device, dtype=torch.int32)
            inputs = [wp.from_torch(x.reshape(-1)), n_per, self._ip_wp, self._fp_wp, wp.from_torch(scratch),
                      wp.from_torch(out), wp.from_torch(fired)]
        else:  # no scratch; ``fired`` written only when asked for
            scratch = None
            fired = torch.empty(total if want_fired else 1, device=self.device, dtype=torch.int32)
            inputs = [wp.from_torch(x.reshape(-1)), n_per, self._fp_wp, self._bk_ip_wp, wp.from_torch(out),
                      wp.from_torch(fired), int(want_fired)]
        cmd = wp.launch(self._kernel, dim=total, inputs=inputs, device=self._wp_device, stream=self._stream(),
                        record_cmd=record)
        return cmd, (scratch, out, fired)

    def _launch_large(self, x: Tensor, n_per: int, total: int, want_fired: bool) -> tuple[Tensor, Tensor]:
        """A large batch: fresh output buffers, launched through a launch recorded per batch size
        with its array arguments replaced (``wp.from_torch`` and ``wp.launch`` cost tens of
        microseconds per call; this costs a few)."""
        generic = self._kernel is _infer
        key = (total, n_per, want_fired or generic)
        cmd = self._large_cache.get(key)
        if cmd is None:
            cmd, (_, out, fired) = self._launch(x, n_per, total, record=True, want_fired=want_fired)
            cmd.launch(stream=self._stream())
            if len(self._large_cache) >= 8:
                self._large_cache.pop(next(iter(self._large_cache)))
            self._large_cache[key] = cmd
            return out, fired
        out = torch.empty(total * self._n_out, device=self.device)
        fired = torch.empty(total if key[2] else 1, device=self.device, dtype=torch.int32)
        cmd.set_param_at_index_from_ctype(0, _array_ctype(x))
        if generic:
            scratch = torch.empty(total * self._scratch_per, device=self.device)  # freed stream-ordered
            cmd.set_param_at_index_from_ctype(4, _array_ctype(scratch))
            cmd.set_param_at_index_from_ctype(5, _array_ctype(out))
            cmd.set_param_at_index_from_ctype(6, _array_ctype(fired))
        else:
            cmd.set_param_at_index_from_ctype(4, _array_ctype(out))
            cmd.set_param_at_index_from_ctype(5, _array_ctype(fired))
        cmd.launch(stream=self._stream())
        return out, fired

    def _check(self, x: Tensor) -> tuple[torch.Size, int]:
        P = self.batch_shape
        if x.dim() < len(P) + 1 or x.shape[-1] != self._n_in or x.shape[: len(P)] != P:
            raise ValueError(f"input must be [*batch_shape={tuple(P)}, ..., I={self._n_in}], got {tuple(x.shape)}")
        b_shape = x.shape[len(P) : -1]
        return b_shape, int(torch.Size(b_shape).numel())

    def _job(self, out: Tensor, fired: Tensor | None, n_per: int, scratch: Tensor | None) -> native.Job:
        return native.Job(self._ip.data_ptr(), self._fp.data_ptr(), out.data_ptr(),
                          None if fired is None else fired.data_ptr(),
                          None if scratch is None else scratch.data_ptr(), n_per, 0, 0, self._block)

    def _run_native(self, x: Tensor, want_fired: bool = True) -> tuple[Tensor, Tensor | None]:
        """The native backend's :meth:`_run` (``fired`` is None unless ``want_fired``)."""
        dt = self._dtype
        if x.dtype != dt or not x.is_contiguous() or not x.is_cpu:
            x = x.detach().to("cpu", dt).contiguous()
        hit = self._launch_cache.get(x.shape)
        if hit is not None:  # control-step path: preallocated buffers and job, one ctypes call
            fn, job, out, fired = hit[:4]
            if fn(x.data_ptr(), job):
                raise MemoryError("fuzzyrl.fuzzy: the native kernel could not allocate its scratch memory")
            return out, fired
        b_shape, n_per = self._check(x)
        total = n_per * self._n_pop
        lead = x.shape[:-1]
        if total == 0:
            return x.new_zeros(*lead, self._n_out), x.new_zeros(lead, dtype=torch.int32)
        out = torch.empty(*lead, self._n_out, dtype=dt)
        if total <= _SMALL:
            fired = torch.empty(lead, dtype=torch.int32)
            n_scratch = int(self._native_lib.scratch_len(self._ip.data_ptr(), self._block))
            scratch = torch.empty(n_scratch, dtype=dt)
            job = self._job(out, fired, n_per, scratch)
            job.start, job.end = 0, total
            ref = ctypes.addressof(job)
            self._launch_cache[x.shape] = (self._native_fn, ref, out, fired, job, scratch)
            return self._run_native(x, want_fired)
        fired = torch.empty(lead, dtype=torch.int32) if want_fired else None
        native.run_jobs(self._native_lib, x, self._job(out, fired, n_per, None), total)
        return out, fired

    def _run(self, x: Tensor, want_fired: bool = True) -> tuple[Tensor, Tensor]:
        """Run on ``x``: ``(out [*x.shape[:-1], O], fired [*x.shape[:-1]] int32)``.

        For small batches the two tensors are the recorded launch's (or the native job's) own
        buffers, overwritten by the next call of the same shape (the public methods copy what
        they return).
        """
        if self.backend == "native":
            return self._run_native(x, want_fired)
        hit = self._launch_cache.get(x.shape)
        if hit is not None:  # control-step path: recorded launch on preallocated buffers
            xbuf, cmd, out, fired = hit
            xbuf.copy_(x.detach() if x.requires_grad else x)
            cmd.launch(stream=self._stream())
            return out, fired
        b_shape, n_per = self._check(x)
        total = n_per * self._n_pop
        lead = x.shape[:-1]
        if total == 0:
            return x.new_zeros(*lead, self._n_out), x.new_zeros(lead, dtype=torch.int32)
        small = total <= _SMALL
        xin = torch.empty(x.shape, device=self.device) if small else x.detach().to(self.device, torch.float32).contiguous()
        if not small:
            out, fired = self._launch_large(xin, n_per, total, want_fired)
            return out.view(*lead, self._n_out), (fired.view(lead) if fired.numel() == total else None)
        xin.copy_(x.detach())
        want_fired = True  # a recorded launch serves infer() too
        cmd, (_, out, fired) = self._launch(xin, n_per, total, record=small, want_fired=want_fired)
        out = out.view(*lead, self._n_out)
        fired = fired.view(lead) if fired.numel() == total else None
        if small:
            self._launch_cache[x.shape] = (xin, cmd, out, fired)
            cmd.launch(stream=self._stream())
        return out, fired

    def infer(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """``x: [*P, *B, I] -> (out [*P, *B, O], fired [*P, *B] bool)``."""
        out, fired = self._run(x)
        return out.clone(), fired.bool()

    def __call__(self, x: Tensor) -> Tensor:
        """``x: [*P, *B, I] -> [*P, *B, O]`` (no gradients)."""
        out = self._run(x, want_fired=False)[0]
        small = x.shape in self._launch_cache  # a small batch's result is the cached buffer
        return out.clone() if small else out

    def step(self, x: Tensor) -> Tensor:
        """The control-loop call: like ``__call__`` but returns the kernel's own output buffer.

        For small batches (<= 64 samples) a shape's first call preallocates (native: the
        output buffers and the C job; Warp: a recorded launch); later calls run with no
        allocation (native: one ctypes call reading ``x`` in place when it is a contiguous CPU
        tensor of the kernel's dtype; Warp: copy ``x`` in and replay). The returned tensor is
        overwritten by the next call with the same shape: ``.clone()`` it to keep it.
        """
        hit = self._launch_cache.get(x.shape)
        if hit is None:
            return self._run(x)[0]
        if self._native_lib is not None:
            if x.dtype is self._dtype and x.is_cpu and x.is_contiguous():
                if hit[0](x.data_ptr(), hit[1]):
                    raise MemoryError("fuzzyrl.fuzzy: the native kernel could not allocate its scratch memory")
                return hit[2]
            return self._run_native(x)[0]
        xbuf, cmd, out, _ = hit
        xbuf.copy_(x.detach())
        cmd.launch(stream=self._stream() if self._cuda else None)
        return out
