"""Controller-specialised Warp kernels for :class:`~fuzzyrl.fuzzy.kernel.ControllerKernel`.

The generic kernel (``kernel._infer``) reads sizes, rule tables and parameters from packed
arrays at run time and keeps the memberships, rule strengths and set heights of each sample in
a global scratch buffer (``I*M + R + O*K`` floats per sample, written and read back). This
module writes the source of one kernel per controller instead, with everything known when
:meth:`~fuzzyrl.fuzzy.kernel.ControllerKernel.refresh` runs compiled in:

* the sizes, the t-norm and the defuzzifier: no loops and no branches on them;
* the shared rule structure (antecedents, gaussian flags, rule weights, defaults);
* for a single controller (``batch_shape == ()``) every parameter as a float32 literal (edge
  coefficients, consequents, set peaks, the exact-centroid plan and its set order), so the
  kernel reads nothing but ``x`` and writes nothing but the outputs; a population reads each
  member's parameters and tables from the packed arrays at offsets fixed at compile time (one
  warp-uniform load each) and picks set heights with selects instead of indexed loads;
* each membership, rule strength and set height is a named local (registers, no scratch).

The arithmetic is the generic kernel's, operation for operation, with only exact
simplifications: a shoulder's constant side (``c + (x - a) * 0 == c`` for finite ``x``), a rule
weight of one, a flat centroid line (``f == 0``), the zero level of the first rank, and the
padding lines of the centroid plan (they add ``du * min(t, 0) == 0``). Non-finite parameters
are never inlined (they are read from the packed array).

:func:`baked_kernel` returns the compiled kernel for a source text (cached per process; Warp
keeps the compiled module in its kernel cache on disk). Its launch inputs are
``x [total*I], n_per, fp, ip, out [total*O], fired [total], want_fired``.
"""

from __future__ import annotations

import hashlib
import linecache
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

__all__ = ["BakedSpec", "kernel_source", "baked_kernel", "MAX_STATEMENTS"]

MAX_STATEMENTS = 40_000
"""Largest generated kernel body (lines); bigger controllers keep the generic kernel."""

_KERNELS: dict[str, object] = {}


@dataclass
class BakedSpec:
    """What the generated kernel compiles in (CPU numpy arrays; floats are float32).

    Sizes ``I, M, R, O, K`` (output sets), ``J, L`` (centroid plan), ``P`` (population size).
    ``f_index`` maps a member float field to its offset in a member's block of the packed
    ``fp`` array (``fb0 + p * f_stride + offset``); ``member_f`` is ``[P, f_stride]``.
    """

    n_in: int
    n_sets: int
    n_rules: int
    n_out: int
    n_terms: int
    n_int: int
    n_lines: int
    n_pop: int
    mode: int  # 0 weighted average, 1 singleton COA, 2 exact centroid
    use_min: bool
    ant: np.ndarray  # [R, I] int, -1 = don't care
    gauss: np.ndarray  # [I, M] bool
    rule_weights: np.ndarray  # [R]
    default: np.ndarray  # [O]
    member_f: np.ndarray  # [P, f_stride]
    f_index: dict  # field -> offset in a member block
    fb0: int  # offset of member 0's block in fp
    f_stride: int
    rw0: int  # offsets of the shared rule weights and defaults in fp
    def0: int
    cons: np.ndarray | None  # [P, R, O] int: each rule's output set (modes 1 and 2)
    order: np.ndarray | None  # [P, O*J*L] int: centroid plan set order (mode 2)
    ib0: int = 0  # offsets of cons and order in the kernel's int array (populations)
    i_stride: int = 0
    i_order: int = 0
    inline: bool = True  # single controller: parameters and tables as literals


def _lit(v: float) -> str:
    """A float32 value as a literal that Warp parses back to the same float32."""
    s = repr(float(np.float32(v)))
    return s if ("." in s or "e" in s) else s + ".0"


class _Writer:
    def __init__(self):
        self.lines: list[str] = []

    def __call__(self, line: str, depth: int = 1):
        self.lines.append("    " * depth + line)


def kernel_source(s: BakedSpec, name: str = "fuzzy_baked") -> str:
    """The Warp source of the kernel specialised to ``s``."""
    single = s.n_pop == 1 and s.inline
    w = _Writer()
    I, M, R, O, K = s.n_in, s.n_sets, s.n_rules, s.n_out, s.n_terms
    mf = s.member_f

    def member(field: str, k: int) -> str:
        """A member float: a literal for a single controller (when finite), else a load."""
        off = s.f_index[field] + k
        if single:
            v = float(mf[0, off])
            if math.isfinite(v):
                return _lit(v)
            return f"fp[{s.fb0 + off}]"
        return f"fp[fb + {off}]"

    def shared(base: int, values: np.ndarray, k: int) -> str:
        v = float(values[k])
        return _lit(v) if math.isfinite(v) else f"fp[{base + k}]"

    w(f"def {name}(x: wp.array(dtype=wp.float32), n_per: int, fp: wp.array(dtype=wp.float32), "
      "ip: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.float32), fired: wp.array(dtype=wp.int32), "
      "want_fired: int):", 0)
    w("tid = wp.tid()")
    if not single:
        w("p = tid // n_per")
        w(f"fb = {s.fb0} + p * {s.f_stride}")
        if s.mode != 0:
            w(f"ib = {s.ib0} + p * {s.i_stride}")
    w("finite = int(1)")
    used = sorted({(i, int(s.ant[r, i])) for r in range(R) for i in range(I) if s.ant[r, i] >= 0})
    for i in range(I):
        w(f"x{i} = x[tid * {I} + {i}]")
        w(f"if not wp.isfinite(x{i}):")
        w("finite = 0", 2)
        w(f"x{i} = 0.0", 2)
    for i, m in used:
        k = i * M + m
        if s.gauss[i, m]:
            w(f"z = (x{i} - {member('gm', k)}) / {member('gs', k)}")
            w(f"mu{i}_{m} = wp.exp(-0.5 * z * z)")
            continue
        sr, sf = member("esr", k), member("esf", k)
        rise, fall = f"(x{i} - {member('ea', k)}) * {sr}", f"({member('ed', k)} - x{i}) * {sf}"
        cr, cf = member("ecr", k), member("ecf", k)
        if single:  # exact for finite x: c + (x - a) * 0 == c, and 0 + v == v but for the sign of a zero
            rise = cr if sr == "0.0" else (rise if cr == "0.0" else f"{cr} + {rise}")
            fall = cf if sf == "0.0" else (fall if cf == "0.0" else f"{cf} + {fall}")
        else:
            rise, fall = f"{cr} + {rise}", f"{cf} + {fall}"
        w(f"mu{i}_{m} = wp.clamp(wp.min({rise}, {fall}), 0.0, 1.0)")
    # rule strengths, in the generic kernel's order (s = 1; s = s (op) mu ...; s = s * weight)
    terms = []
    for r in range(R):
        expr = "1.0"
        for i in range(I):
            j = int(s.ant[r, i])
            if j < 0:
                continue
            mu = f"mu{i}_{j}"
            if expr == "1.0":
                expr = mu  # 1 * v == v and min(1, v) == v (memberships lie in [0, 1])
            else:
                expr = f"wp.min({expr}, {mu})" if s.use_min else f"{expr} * {mu}"
        wt = shared(s.rw0, s.rule_weights, r)
        if wt != "1.0":
            expr = f"({expr}) * {wt}"
        w(f"w{r} = {expr}")
        terms.append(f"w{r}")
    w("total = float(0.0)")
    for r in range(R):
        w(f"total = total + w{r}")
    w("if finite == 0:")
    w("total = 0.0", 2)
    w("if want_fired != 0:")
    w("fired[tid] = wp.where(total > 0.0, 1, 0)", 2)
    dflt = [shared(s.def0, s.default, o) for o in range(O)]
    if s.mode == 0:
        for o in range(O):
            w("num = float(0.0)")
            for r in range(R):
                w(f"num = num + w{r} * {member('y', r * O + o)}")
            w(f"out[tid * {O} + {o}] = wp.where(total > 0.0, num / wp.where(total > 0.0, total, 1.0), {dflt[o]})")
        return "\n".join(w.lines) + "\n"
    # set heights: the max strength of the rules concluding in each set
    for o in range(O):
        if single:
            for k in range(K):
                rules = [r for r in range(R) if int(s.cons[0, r, o]) == k]
                expr = "0.0"
                for r in rules:
                    expr = f"wp.max({expr}, w{r})"
                w(f"h{o}_{k} = {expr}")
        else:
            for k in range(K):
                w(f"h{o}_{k} = float(0.0)")
            for r in range(R):
                w(f"c = ip[ib + {r * O + o}]")
                for k in range(K):
                    w(f"h{o}_{k} = wp.where(c == {k}, wp.max(h{o}_{k}, w{r}), h{o}_{k})")
    J, L = s.n_int, s.n_lines
    n_plan = O * J * L
    for o in range(O):
        w("num = float(0.0)")
        w("den = float(0.0)")
        if s.mode == 1:
            for k in range(K):
                w(f"num = num + h{o}_{k} * {member('val', o * K + k)}")
                w(f"den = den + h{o}_{k}")
        else:
            for j in range(J):
                w("run = float(0.0)")
                for ln in range(L):
                    q = (o * J + j) * L + ln
                    if single:
                        w(f"new = wp.max(run, h{o}_{int(s.order[0, q])})")
                    else:
                        w(f"c = ip[ib + {s.i_order + q}]")
                        w(f"hk = h{o}_0")
                        for k in range(1, K):
                            w(f"hk = wp.where(c == {k}, h{o}_{k}, hk)")
                        w("new = wp.max(run, hk)")
                    pv = [member("plan", f * n_plan + q) for f in range(9)]
                    lo, inv, du, a1, a2, m0, c1, c2, c3 = pv
                    if single and all(v == "0.0" for v in (lo, inv, a1, a2, c1, c2, c3)):
                        w("run = new")  # a padding line: du * min(t, 0) - du * min(run, 0) == 0
                        continue
                    for t, tag in (("new", "n"), ("run", "r")):
                        if single and tag == "r" and ln == 0:
                            continue  # the zero level: f == 0 and min(0, lo) == 0 (lo >= 0)
                        if single and inv == "0.0":
                            w(f"b{tag} = wp.min({t}, {lo})")
                            w(f"a{tag} = {du} * b{tag}")
                            w(f"m{tag} = {m0} * b{tag}")
                        else:
                            w(f"f{tag} = wp.clamp(({t} - {lo}) * {inv}, 0.0, 1.0)")
                            w(f"b{tag} = wp.min({t}, {lo})")
                            w(f"a{tag} = {du} * b{tag} + f{tag} * ({a1} + {a2} * f{tag})")
                            w(f"m{tag} = {m0} * b{tag} + f{tag} * ({c1} + f{tag} * ({c2} + {c3} * f{tag}))")
                    if single and ln == 0:
                        w("den = den + (an - 0.0)")
                        w("num = num + (mn - 0.0)")
                    else:
                        w("den = den + (an - ar)")
                        w("num = num + (mn - mr)")
                    w("run = new")
        w("ok = den > 0.0 and total > 0.0")
        w(f"out[tid * {O} + {o}] = wp.where(ok, num / wp.where(ok, den, 1.0), {dflt[o]})")
    return "\n".join(w.lines) + "\n"


def baked_kernel(source: str, fast_math: bool = False, block_dim: int | None = None):
    """Compile (once per process) the kernel in ``source`` (from :func:`kernel_source`)."""
    key = hashlib.sha1(f"{source}|{fast_math}|{block_dim}".encode()).hexdigest()[:16]
    hit = _KERNELS.get(key)
    if hit is not None:
        return hit
    if source.count("\n") > MAX_STATEMENTS:
        raise ValueError(f"the specialised kernel would have {source.count(chr(10))} lines (> {MAX_STATEMENTS})")
    filename = f"<fuzzyrl-baked-{key}>"
    # Warp reads a kernel's source with inspect.getsource, which looks in linecache
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    ns = {"wp": wp}
    exec(compile(source, filename, "exec"), ns)
    func = ns["fuzzy_baked"]
    options = {"fast_math": fast_math, "max_unroll": 1}
    if block_dim is not None:
        options["block_dim"] = block_dim
    kernel = wp.kernel(func, enable_backward=False, module="unique", module_options=options)
    _KERNELS[key] = kernel
    return kernel
