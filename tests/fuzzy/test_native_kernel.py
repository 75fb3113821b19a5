"""The native C backend of ControllerKernel against the eager module, on random controllers.

Each controller is drawn from a seed: 1-4 inputs with 1-5 sets each (so padded set tables),
every input kind (triangles, trapezoids, shoulders, gaussians, vertical edges), rules with
don't-care inputs and weights, 1-2 outputs, min or product t-norm, each defuzzifier the kernel
supports, alone or as a population of 3 with per-member sets and consequents.
"""

import copy

import pytest
import torch
from fuzzy_cases import reference_controller

from fuzzyrl import FuzzyController, Variable
from fuzzyrl.fuzzy import membership as mf
from fuzzyrl.fuzzy import native
from fuzzyrl.fuzzy.rules import RuleBase

pytest.importorskip("warp")  # kernel.py imports Warp (the other backend)
from fuzzyrl.fuzzy.kernel import ControllerKernel  # noqa: E402

needs_native = pytest.mark.skipif(not native.native_available(), reason="no C compiler: native kernel not built")
DEFUZZ = ["weighted_average", "singleton_coa", "centroid"]


def _term(gen: torch.Generator, name: str, lo: float, span: float, linear_only: bool, kind: int | None = None) -> mf.Term:
    """A random set on ``[lo, lo + span]`` of kind ``kind`` (0-5, see below; None: random)."""
    u = lambda n: (lo + span * torch.rand(n, generator=gen, dtype=torch.float64)).sort().values.tolist()  # noqa: E731
    if kind is None:
        kind = int(torch.randint(0, 4 if linear_only else 6, (), generator=gen))
    if kind == 0:
        return mf.triangle(name, *u(3))
    if kind == 1:
        return mf.trapezoid(name, *u(4))
    if kind == 2:
        return mf.left_shoulder(name, *u(2)) if bool(torch.rand((), generator=gen) < 0.5) else mf.right_shoulder(name, *u(2))
    if kind == 3:  # a vertical rising edge (a step at a)
        a, c, d = u(3)
        return mf.trapezoid(name, a, a, c, d)
    if kind == 4:
        return mf.gaussian(name, u(1)[0], 0.05 * span + 0.3 * span * float(torch.rand((), generator=gen)))
    return mf.triangle(name, *u(3))


def random_controller(seed: int, defuzz: str, tnorm: str, pop: tuple = (), dtype=torch.float32) -> FuzzyController:
    gen = torch.Generator().manual_seed(seed)
    n_in, n_out = 1 + seed % 4, 1 + seed % 2  # seeds 0-5 cover 1-4 inputs, 1-2 outputs
    ins = []
    for i in range(n_in):
        lo, span = float(torch.randn((), generator=gen)), 0.5 + 2 * float(torch.rand((), generator=gen))
        m = int(torch.randint(1, 6, (), generator=gen))
        kinds = [seed % 6 if i == k == 0 else None for k in range(m)]  # seeds 0-5 cover every kind
        ins.append(Variable(f"x{i}", [_term(gen, f"s{k}", lo, span, False, kinds[k]) for k in range(m)], (lo, lo + span)))
    outs = []
    for o in range(n_out):
        k = int(torch.randint(1, 6, (), generator=gen))
        outs.append(Variable(f"y{o}", [_term(gen, f"t{j}", -1.0, 2.0, defuzz == "centroid") for j in range(k)], (-1.0, 1.0)))
    sizes = torch.tensor([len(v.terms) for v in ins])
    n_rules = int(torch.randint(1, 31, (), generator=gen))
    ante = (torch.rand(n_rules, n_in, generator=gen) * sizes).long()
    ante = torch.where(torch.rand(n_rules, n_in, generator=gen) < 0.2, -1, ante)
    k_out = torch.tensor([len(v.terms) for v in outs])
    cons = (torch.rand(n_rules, n_out, generator=gen) * k_out).long()
    weights = torch.where(torch.rand(n_rules, generator=gen) < 0.3, 0.2 + 0.8 * torch.rand(n_rules, generator=gen), 1.0)
    rules = RuleBase(ante, consequents=cons, weights=weights)
    default = (torch.rand(n_out, generator=gen) - 0.5).tolist()
    learn_values = defuzz == "weighted_average" and bool(pop) and seed % 2 == 0
    flc = FuzzyController(ins, outs, rules, tnorm=tnorm, defuzz=defuzz, default=default, batch_shape=pop,
                          learn_mf=bool(pop), learn_output_mf=bool(pop), learn_consequents=learn_values, dtype=dtype)
    if pop:  # members differ: their own sets, consequents (and consequent values)
        with torch.no_grad():
            flc.input_sets.raw.add_(0.3 * torch.randn(flc.input_sets.raw.shape, generator=gen, dtype=dtype))
            flc.output_sets.raw.add_(0.3 * torch.randn(flc.output_sets.raw.shape, generator=gen, dtype=dtype))
            flc.consequents.copy_((torch.rand(flc.consequents.shape, generator=gen) * k_out).long())
            if flc.consequent_values is not None:
                flc.consequent_values.add_(torch.randn(flc.consequent_values.shape, generator=gen, dtype=dtype))
    return flc


def random_inputs(flc: FuzzyController, n: int, seed: int, dtype=torch.float32) -> torch.Tensor:
    """``[*P, n, I]`` inputs over the input ranges widened by 20 % on each side."""
    gen = torch.Generator().manual_seed(10_000 + seed)
    lo = torch.tensor([v.range[0] for v in flc.inputs], dtype=torch.float64)
    hi = torch.tensor([v.range[1] for v in flc.inputs], dtype=torch.float64)
    u = torch.rand(*flc.batch_shape, n, flc.num_inputs, generator=gen, dtype=torch.float64)
    return (lo - 0.2 * (hi - lo) + 1.4 * (hi - lo) * u).to(dtype)


@needs_native
@pytest.mark.parametrize("pop", [(), (3,)], ids=["single", "population"])
@pytest.mark.parametrize("tnorm", ["min", "product"])
@pytest.mark.parametrize("defuzz", DEFUZZ)
@pytest.mark.parametrize("seed", range(6))
def test_native_matches_module(seed, defuzz, tnorm, pop):
    flc = random_controller(seed, defuzz, tnorm, pop)
    kernel = ControllerKernel(flc, backend="native")
    assert kernel.backend == "native"
    with torch.no_grad():
        for n in (1, 10_000):
            x = random_inputs(flc, n, seed)
            ref = flc.infer(x)
            out, fired = kernel.infer(x)
            assert out.shape == ref.output.shape and out.dtype == torch.float32
            assert (out - ref.output).abs().max().item() <= 1e-6
            assert torch.equal(fired, ref.fired)
            assert (kernel.step(x) - ref.output).abs().max().item() <= 1e-6


@needs_native
@pytest.mark.parametrize("defuzz", DEFUZZ)
def test_native_float64(defuzz):
    flc = random_controller(7, defuzz, "min", (2,), dtype=torch.float64)
    kernel = ControllerKernel(flc, backend="native")
    x = random_inputs(flc, 500, 7, torch.float64)
    with torch.no_grad():
        out = kernel(x)
        assert out.dtype == torch.float64
        assert (out - flc(x)).abs().max().item() <= 1e-12
        # float32 inputs are converted to the kernel's dtype
        assert (kernel(x.float()) - flc(x.float().double())).abs().max().item() <= 1e-12


@needs_native
@pytest.mark.parametrize("variant", ["mamdani_centroid", "ts0_prod", "singleton_coa"])
def test_auto_picks_native_on_cpu_and_agrees_with_warp(variant):
    flc = reference_controller(variant)
    auto, warp = ControllerKernel(flc), ControllerKernel(flc, backend="warp")
    assert auto.backend == "native" and warp.backend == "warp"
    x = random_inputs(flc, 3000, 1)
    assert (auto(x) - warp(x)).abs().max().item() <= 1e-6


@needs_native
def test_native_step_reuses_its_buffer_and_takes_any_input():
    flc = random_controller(3, "singleton_coa", "min")
    kernel = ControllerKernel(flc, backend="native")
    x = random_inputs(flc, 8, 3)
    with torch.no_grad():
        ref = flc(x)
    first = kernel.step(x[:1])
    kept = first.clone()
    second = kernel.step(x[1:2])
    assert second is first  # the preallocated buffer, overwritten in place
    assert torch.allclose(kept, ref[:1], atol=1e-6) and torch.allclose(second, ref[1:2], atol=1e-6)
    # a non-contiguous, float64, gradient-requiring input of a cached shape is converted
    wide = torch.cat([x, x], -1)[:2, : x.shape[-1]]
    assert not wide.is_contiguous()
    assert torch.allclose(kernel.step(wide), ref[:2], atol=1e-6)
    xg = x[2:3].double().requires_grad_()
    assert torch.allclose(kernel.step(xg), ref[2:3], atol=1e-6)
    c = kernel(x[:1])
    assert c is not kernel.step(x[:1])  # __call__ copies the small-batch buffer out


@needs_native
def test_native_refresh_and_threads():
    pop = random_controller(5, "weighted_average", "product", (3,))
    kernel = ControllerKernel(pop, backend="native")
    x = random_inputs(pop, 40_000, 5)  # 120 000 samples: split over threads when allowed
    with torch.no_grad():
        pop.input_sets.raw.add_(0.2)
        pop.consequents.copy_(pop.consequents.flip(-2))
        ref = pop(x)
    kernel.refresh()
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = kernel(x)
        torch.set_num_threads(3)
        three = kernel(x)
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(one, three)  # the split does not change a bit
    assert (one - ref).abs().max().item() <= 1e-6


def test_backend_errors():
    flc = reference_controller("ts0_prod")
    with pytest.raises(ValueError, match="backend: 'fast' is not one of 'auto', 'warp', 'native'"):
        ControllerKernel(flc, backend="fast")
    with pytest.raises(ValueError, match="'native' runs on the CPU only"):
        ControllerKernel(flc, device="cuda", backend="native")


def fresh_kernel():
    """A copy of the kernel's build state that has not been tried yet (the loaded one is kept)."""
    k = copy.copy(native.KERNEL)
    k.reset()
    return k


@pytest.mark.parametrize("env", [{"FUZZYRL_FUZZY_NATIVE": "0"}, {"CC": "/nonexistent/cc"}], ids=["disabled", "no-compiler"])
def test_fallback_without_native(tmp_path, monkeypatch, env):
    """Disabled by the env var, or no working compiler (and an empty cache): auto runs Warp,
    native raises naming the reason."""
    monkeypatch.setattr(native, "KERNEL", fresh_kernel())
    monkeypatch.setenv("FUZZYRL_CACHE_DIR", str(tmp_path))
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    flc = reference_controller("singleton_coa")
    disabled = "FUZZYRL_FUZZY_NATIVE" in env
    if disabled:
        kernel = ControllerKernel(flc)
    else:
        with pytest.warns(UserWarning, match="native fuzzy inference kernel unavailable"):
            kernel = ControllerKernel(flc)
    assert kernel.backend == "warp" and not native.native_available()
    x = random_inputs(flc, 100, 0)
    assert torch.allclose(kernel(x), flc(x), atol=2e-6)
    reason = "disabled by FUZZYRL_FUZZY_NATIVE=0" if disabled else "nonexistent"
    with pytest.raises(RuntimeError, match=f"native fuzzy inference kernel is unavailable: .*{reason}"):
        ControllerKernel(flc, backend="native")


@needs_native
def test_native_builds_into_an_empty_cache(tmp_path, monkeypatch):
    monkeypatch.setattr(native, "KERNEL", fresh_kernel())
    monkeypatch.setenv("FUZZYRL_CACHE_DIR", str(tmp_path))
    assert native.native_available() and native.native_error() is None
    assert len(list(tmp_path.glob("fuzzy_inference_*.so"))) == 1
    flc = reference_controller("ts0_min")
    x = random_inputs(flc, 100, 0)
    assert torch.allclose(ControllerKernel(flc, backend="native")(x), flc(x), atol=1e-6)


@pytest.mark.parametrize("backend", ["warp", "native"])
@pytest.mark.parametrize("defuzz", DEFUZZ)
def test_nonfinite_sample_fires_nothing(backend, defuzz):
    """As the module: a sample with a NaN/inf input gives the default and fired=False, even where
    the rules that would fire do not read that input (don't-cares); the other samples are as before."""
    if backend == "native" and not native.native_available():
        pytest.skip("native kernel unavailable")
    for seed in range(6):
        flc = random_controller(seed, defuzz, "min", (2,))
        kernel = ControllerKernel(flc, backend=backend)
        x = random_inputs(flc, 300, seed)
        gen = torch.Generator().manual_seed(seed)
        bad = torch.rand(x.shape, generator=gen) < 0.1
        vals = torch.tensor([float("nan"), float("inf"), -float("inf")])[torch.randint(0, 3, x.shape, generator=gen)]
        x = torch.where(bad, vals, x)
        with torch.no_grad():
            ref = flc.infer(x)
        out, fired = kernel.infer(x)
        assert torch.equal(fired, ref.fired) and not fired[bad.any(-1)].any()
        assert (out - ref.output).abs().max().item() <= 1e-6
    # by hand: rule 1 reads only `a`, which is finite; `b` is NaN, so the sample still fires nothing
    a = Variable("a", [mf.triangle("lo", 0, 1, 2), mf.right_shoulder("hi", 1, 2)], (0, 3))
    b = Variable("b", [mf.triangle("lo", 0, 1, 2)], (0, 3))
    u = Variable("u", [mf.triangle("down", -2, -1, 0), mf.triangle("up", 0, 1, 2)], (-2, 2))
    flc = FuzzyController([a, b], [u], "IF a IS hi THEN u IS up\nIF b IS lo THEN u IS down", default=0.5,
                          tnorm="min", defuzz=defuzz)
    out, fired = ControllerKernel(flc, backend=backend).infer(torch.tensor([[2.5, float("nan")], [2.5, 5.0]]))
    assert fired.tolist() == [False, True] and out[0, 0].item() == 0.5 and out[1, 0].item() != 0.5


@needs_native
@pytest.mark.parametrize("defuzz", DEFUZZ)
def test_native_two_population_dims_and_batch_dims(defuzz):
    """``batch_shape=(2, 3)`` on ``[2, 3, 4, 5, I]`` inputs, and a batch of 0."""
    flc = random_controller(1, defuzz, "product", (2, 3))
    kernel = ControllerKernel(flc, backend="native")
    x = random_inputs(flc, 20, 1).reshape(2, 3, 4, 5, -1)
    with torch.no_grad():
        assert (kernel(x) - flc(x)).abs().max().item() <= 1e-6
    assert kernel(x[:, :, :0]).shape == (2, 3, 0, 5, flc.num_outputs)
    with pytest.raises(ValueError, match=r"input must be \[\*batch_shape=\(2, 3\), \.\.\., I="):
        kernel(x[:1])
