"""TorchScript and torch.export round trips; the inference kernel (Warp and native backends)
against the module (tests/fuzzy/test_native_kernel.py has the native backend on random controllers)."""

import pytest
import torch
from fuzzy_cases import reference_controller, reference_points

from fuzzyrl.algorithms.online_fcs import p1_hflc
from fuzzyrl.export import load_exported, load_torchscript, to_exported, to_torchscript

VARIANTS = ["mamdani_centroid", "ts0_prod", "singleton_coa"]


@pytest.mark.parametrize("variant", VARIANTS)
def test_torchscript_round_trip(tmp_path, variant):
    flc = reference_controller(variant)
    to_torchscript(flc, tmp_path / "p.pt")
    loaded = load_torchscript(tmp_path / "p.pt")
    _, x = reference_points(torch.float32)
    # weighted-average controllers export as a compact rule table: the same maths, other rounding
    assert torch.allclose(loaded(x), flc(x), atol=1e-6, rtol=1e-6)
    assert torch.allclose(loaded(x[:3]), flc(x[:3]), atol=1e-6, rtol=1e-6)  # another batch size


@pytest.mark.parametrize("variant", VARIANTS)
def test_torch_export_round_trip(tmp_path, variant):
    flc = reference_controller(variant)
    to_exported(flc, tmp_path / "p.pt2")
    program = load_exported(tmp_path / "p.pt2").module()
    _, x = reference_points(torch.float32)
    assert torch.allclose(program(x), flc(x), atol=1e-7)
    assert torch.allclose(program(x[:5]), flc(x[:5]), atol=1e-7)


def test_hflc_population_exports(tmp_path):
    h = p1_hflc(batch_shape=(3,))
    x = torch.rand(3, 4, 8)
    to_torchscript(h, tmp_path / "h.pt", example=x)
    to_exported(h, tmp_path / "h.pt2", example=x)
    y = torch.rand(3, 9, 8)
    assert torch.equal(load_torchscript(tmp_path / "h.pt")(y), h(y))
    assert torch.allclose(load_exported(tmp_path / "h.pt2").module()(y), h(y), atol=1e-7)


def _backend(name):
    """Skip the native backend where it did not build (no C compiler)."""
    pytest.importorskip("warp")
    from fuzzyrl.fuzzy import native

    if name == "native" and not native.native_available():
        pytest.skip(f"native kernel unavailable: {native.native_error()}")
    return name


BACKENDS = ["warp", "native"]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("variant", VARIANTS + ["ts0_min"])
def test_kernel_matches_module(variant, backend):
    from fuzzyrl.fuzzy.kernel import ControllerKernel

    flc = reference_controller(variant)
    kernel = ControllerKernel(flc, backend=_backend(backend))
    assert kernel.backend == backend
    _, x = reference_points(torch.float32)
    assert torch.allclose(kernel(x), flc(x), atol=2e-6)
    # the small-batch recorded-launch path, twice (buffers reused) and with a new input
    assert torch.allclose(kernel(x[:1]), flc(x[:1]), atol=2e-6)
    assert torch.allclose(kernel(x[1:2]), flc(x[1:2]), atol=2e-6)
    out, fired = kernel.infer(torch.tensor([[5.0, 5.0]]))
    assert not bool(fired[0]) and out.item() == 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_kernel_step_reuses_its_buffer(backend):
    from fuzzyrl.fuzzy.kernel import ControllerKernel

    flc = reference_controller("mamdani_centroid")
    kernel = ControllerKernel(flc, backend=_backend(backend))
    _, x = reference_points(torch.float32)
    first = kernel.step(x[:1])
    kept = first.clone()
    second = kernel.step(x[1:2])
    assert second is first  # the recorded launch's own buffer, overwritten in place
    assert torch.allclose(kept, flc(x[:1]), atol=2e-6) and torch.allclose(second, flc(x[1:2]), atol=2e-6)
    assert torch.allclose(kernel.step(x), flc(x), atol=2e-6)  # large batches: a fresh launch


@pytest.mark.parametrize("backend", BACKENDS)
def test_kernel_population_and_refresh(backend):
    from fuzzyrl.fuzzy.kernel import ControllerKernel

    pop = reference_controller("singleton_coa", batch_shape=(6,))
    with torch.no_grad():
        pop.consequents.copy_(torch.randint(0, 5, pop.consequents.shape))
    kernel = ControllerKernel(pop, backend=_backend(backend))
    x = torch.rand(6, 100, 2)
    assert torch.allclose(kernel(x), pop(x), atol=2e-6)
    with torch.no_grad():
        pop.consequents.copy_(torch.randint(0, 5, pop.consequents.shape))
    kernel.refresh()
    assert torch.allclose(kernel(x), pop(x), atol=2e-6)
