"""The controller-specialised Warp builds of ControllerKernel agree with the generic kernel.

``static`` and ``baked`` (:mod:`fuzzyrl.fuzzy.kernel_codegen`) are the generic kernel's
arithmetic with the controller compiled in; on the CPU they match it to float rounding (in
practice bit for bit) and the eager module within 1e-6. Each new controller is a fresh Warp
compile (a few seconds on a cold cache), so the random controllers here are a handful chosen to
cover gaussian and vertical-edge sets, don't-care inputs, rule weights, two outputs and
populations. The ``gpu`` test (skipped without CUDA) runs the builds on CUDA against the CPU
generic kernel.
"""

import pytest
import torch
from fuzzy_cases import reference_controller, reference_points
from test_native_kernel import random_controller, random_inputs

pytest.importorskip("warp")
from fuzzyrl.fuzzy import kernel_codegen  # noqa: E402
from fuzzyrl.fuzzy.kernel import BUILDS, ControllerKernel, auto_build  # noqa: E402

REFERENCE = ["ts0_prod", "ts0_min", "singleton_coa", "mamdani_centroid"]
# (seed, defuzz, tnorm, population): seed 4 has a gaussian, seed 3 a vertical edge, 5 two outputs
RANDOM = [
    (4, "weighted_average", "product", ()),
    (3, "singleton_coa", "min", ()),
    (5, "centroid", "min", ()),
    (1, "centroid", "product", (3,)),
    (2, "singleton_coa", "product", (3,)),
    (0, "weighted_average", "min", (3,)),
]


def _x(flc, n=400, seed=0):
    x = random_inputs(flc, n, seed)
    x[..., 0, 0] = float("nan")  # a non-finite sample fires nothing and gives the default
    x[..., 1, -1] = float("inf")
    return x


def _agree(flc, x, build, device="cpu", atol=1e-6):
    ref = ControllerKernel(flc, backend="warp", build="generic")
    out_g, fired_g = ref.infer(x)
    kernel = ControllerKernel(flc.to(device), device=device, backend="warp", build=build)
    assert kernel.build == build and kernel.backend == "warp"
    out, fired = kernel.infer(x.to(device))
    assert torch.equal(fired.cpu(), fired_g)
    assert (out.cpu() - out_g).abs().max().item() <= atol
    with torch.no_grad():
        module = flc.cpu()(x)
    assert (kernel(x.to(device)).cpu() - module).abs().max().item() <= 2e-6
    return kernel


@pytest.mark.parametrize("build", ["static", "baked"])
@pytest.mark.parametrize("variant", REFERENCE)
def test_builds_match_generic_on_reference(variant, build):
    flc = reference_controller(variant)
    _, x = reference_points(torch.float32)
    x = torch.cat([x, _x(flc)])
    kernel = _agree(flc, x, build)
    # the small-batch recorded launch (fired written too) and step()'s own buffer
    assert torch.allclose(kernel(x[:1]), flc(x[:1]), atol=2e-6)
    first = kernel.step(x[2:3])
    assert kernel.step(x[3:4]) is first and torch.allclose(first, flc(x[3:4]), atol=2e-6)
    out, fired = kernel.infer(torch.tensor([[5.0, 5.0]]))
    assert not bool(fired[0]) and out.item() == 0.0


@pytest.mark.parametrize("build", ["generic", "baked"])
def test_large_batches_reuse_their_recorded_launch(build):
    """Past 64 samples a launch is recorded per batch size and replayed with new arrays: each
    call returns its own fresh tensors, with or without ``fired``."""
    flc = reference_controller("mamdani_centroid")
    kernel = ControllerKernel(flc, backend="warp", build=build)
    xs = [_x(flc, 500, seed) for seed in range(3)]
    outs = [kernel(x) for x in xs]  # the first records, the others replay
    for x, out in zip(xs, outs):
        assert torch.allclose(out, flc(x), atol=2e-6)
    assert outs[0].data_ptr() != outs[1].data_ptr()
    for x in xs:
        out, fired = kernel.infer(x)
        ref = flc.infer(x)
        assert torch.equal(fired, ref.fired) and torch.allclose(out, ref.output, atol=2e-6)


@pytest.mark.parametrize("case", RANDOM, ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}-P{len(c[3])}")
def test_baked_matches_generic_on_random_controllers(case):
    seed, defuzz, tnorm, pop = case
    flc = random_controller(seed, defuzz, tnorm, pop)
    assert _agree(flc, _x(flc), "baked").build == "baked"  # _agree asserts outputs and fired equal


def test_population_refresh_reuses_the_build():
    """A population reads its members' parameters and tables from memory: refresh() after a GA
    step (new sets, new consequents) keeps the compiled kernel and gives the new outputs."""
    pop = reference_controller("mamdani_centroid", batch_shape=(4,), learn_mf=True, learn_output_mf=True)
    kernel = ControllerKernel(pop, backend="warp", build="baked")
    x = torch.rand(4, 300, 2) * torch.tensor([1.0, 2.0]) - torch.tensor([0.0, 1.0])
    compiled = kernel._kernel
    with torch.no_grad():
        pop.consequents.copy_(torch.randint(0, 5, pop.consequents.shape))
        pop.input_sets.raw.add_(0.05 * torch.randn(pop.input_sets.raw.shape))
        expected = pop(x)
    kernel.refresh()
    assert kernel._kernel is compiled
    assert (kernel(x) - expected).abs().max().item() <= 2e-6


def test_single_controller_bakes_its_parameters():
    """A single controller's baked kernel holds its parameters as literals and reads no packed
    array; static reads them; both skip the scratch buffer."""
    flc = reference_controller("singleton_coa")
    baked = ControllerKernel(flc, backend="warp", build="baked")._source
    static = ControllerKernel(flc, backend="warp", build="static")._source
    assert "fp[" not in baked and "ip[" not in baked and "scratch" not in baked
    assert "fp[fb + " in static and "ip[ib + " in static


def test_build_errors():
    flc = reference_controller("ts0_prod")
    with pytest.raises(ValueError, match="build: 'fastest' is not one of"):
        ControllerKernel(flc, backend="warp", build="fastest")
    with pytest.raises(ValueError, match="is a Warp build"):
        ControllerKernel(flc, backend="native", build="baked")
    assert ControllerKernel(flc, backend="warp").build == "generic"  # auto on the CPU
    assert auto_build("cpu") == "generic" and auto_build("cuda:0") == "baked"
    assert auto_build("cuda", backend="native") == "generic"
    assert set(BUILDS) >= {"auto", "generic", "static", "baked"}
    with pytest.raises(ValueError, match="lines"):
        kernel_codegen.baked_kernel("\n" * (kernel_codegen.MAX_STATEMENTS + 2))


def test_too_large_a_controller_keeps_the_generic_kernel(monkeypatch):
    monkeypatch.setattr(kernel_codegen, "MAX_STATEMENTS", 50)
    flc = reference_controller("mamdani_centroid")
    with pytest.warns(UserWarning, match="runs the generic kernel"):
        kernel = ControllerKernel(flc, backend="warp", build="baked")
    assert kernel.build == "generic"
    x = torch.rand(100, 2)
    assert torch.allclose(kernel(x), flc(x), atol=2e-6)


@pytest.mark.gpu
@pytest.mark.parametrize("build", ["static", "baked", "baked_fast"])
def test_cuda_builds_agree_with_cpu(build):
    """Each build on CUDA against the generic kernel on the CPU (1e-6; fast math within 2e-6)."""
    atol = 2e-6 if build.endswith("_fast") else 1e-6
    for variant in REFERENCE:
        flc = reference_controller(variant)
        _agree(flc, torch.cat([reference_points(torch.float32)[1], _x(flc, 5000)]), build, "cuda", atol)
        auto = ControllerKernel(flc.to("cuda"), device="cuda")
        assert auto.build == "baked"
        auto.refresh()  # refreshed: static from now on, the same outputs
        assert auto.build == "static"
        x = _x(flc, 1000).to("cuda")
        assert torch.allclose(auto(x), ControllerKernel(flc, device="cuda", build="generic")(x), atol=atol)
        flc.cpu()
    for case in RANDOM:
        seed, defuzz, tnorm, pop = case
        flc = random_controller(seed, defuzz, tnorm, pop)
        _agree(flc, _x(flc, 3000), build, "cuda", atol)
