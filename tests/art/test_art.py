"""Fuzzy ART (fuzzyrl.art): hand-computed steps, artlib parity, batched == loop, capacity, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fuzzyrl import art
from fuzzyrl.art import ARTCapacityError, FuzzyART, complement_code, fuzzy_art_learn_

BACKENDS = [
    "torch",
    pytest.param(
        "native", marks=pytest.mark.skipif(not art.native_available(), reason="no C compiler")
    ),
]


def _state(rows, capacity, width=4, dtype=torch.float64):
    """One network ([1, K, 2M] weights, [1] count) holding the given complement-coded rows."""
    rows = torch.tensor(rows, dtype=dtype).reshape(-1, width)
    w = torch.ones(1, capacity, width, dtype=dtype)
    w[0, : len(rows)] = rows
    return w, torch.tensor([len(rows)])


# ---------------------------------------------------------------------------------------------
# Hand-computed steps on 2-D inputs (M = 2, so |I| = 2)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_p4_create_then_resonate_then_create(backend):
    # rho = 0.9, beta = 0 (P4). a1 = (.2, .2): no category yet -> create 0, w0 = I1 = (.2, .2, .8, .8).
    # a2 = (.25, .2): I2 = (.25, .2, .75, .8); I2 ^ w0 = (.2, .2, .75, .8), |.| = 1.95;
    #   match 1.95 / 2 = .975 >= .9 -> resonate 0; beta = 0 leaves w0 as it is.
    # a3 = (.8, .8): I3 = (.8, .8, .2, .2); I3 ^ w0 = (.2, .2, .2, .2) -> match .4 < .9 -> create 1.
    net = FuzzyART(2, capacity=4, rho=0.9, beta=0.0, backend=backend, dtype=torch.float64)
    r = net.learn(torch.tensor([[0.2, 0.2], [0.25, 0.2], [0.8, 0.8]], dtype=torch.float64))
    assert r.category.tolist() == [0, 0, 1]
    assert r.created.tolist() == [True, False, True]
    assert r.resonated.tolist() == [False, True, False]
    assert int(net.count) == 2
    torch.testing.assert_close(
        net.weights[:2],
        torch.tensor([[0.2, 0.2, 0.8, 0.8], [0.8, 0.8, 0.2, 0.2]], dtype=torch.float64),
    )
    torch.testing.assert_close(net.mask, torch.tensor([True, True, False, False]))


@pytest.mark.parametrize("backend", BACKENDS)
def test_p4_update_is_eq5(backend):
    # beta = .5, P4 eq 5: w0 <- .5 I2 + .5 w0 = .5 (.25, .2, .75, .8) + .5 (.2, .2, .8, .8)
    #                                         = (.225, .2, .775, .8)
    net = FuzzyART(2, capacity=4, rho=0.9, beta=0.5, backend=backend, dtype=torch.float64)
    net.learn(torch.tensor([[0.2, 0.2], [0.25, 0.2]], dtype=torch.float64))
    torch.testing.assert_close(
        net.weights[0], torch.tensor([0.225, 0.2, 0.775, 0.8], dtype=torch.float64)
    )


def test_choice_and_match_values():
    # Category A: the box [0, 1] x [0, .5], w_A = (0, 0, 1 - 1, 1 - .5) = (0, 0, 0, .5), |w_A| = .5.
    # Category B: the point (.6, .4),        w_B = (.6, .4, .4, .6),                |w_B| = 2.
    # Input a = (.5, .4): I = (.5, .4, .5, .6).
    #   I ^ w_A = (0, 0, 0, .5)     -> |.| = .5:  T_A = .5 / .5 = 1,   match .5 / 2 = .25
    #   I ^ w_B = (.5, .4, .4, .6)  -> |.| = 1.9: T_B = 1.9 / 2 = .95, match .95
    # With alpha = .5: T_A = .5 / 1 = .5, T_B = 1.9 / 2.5 = .76.
    w = torch.tensor([[0.0, 0.0, 0.0, 0.5], [0.6, 0.4, 0.4, 0.6]], dtype=torch.float64)
    i = complement_code(torch.tensor([0.5, 0.4], dtype=torch.float64))
    torch.testing.assert_close(i, torch.tensor([0.5, 0.4, 0.5, 0.6], dtype=torch.float64))
    torch.testing.assert_close(
        art.category_choice(i, w), torch.tensor([1.0, 0.95], dtype=torch.float64)
    )
    torch.testing.assert_close(
        art.category_choice(i, w, 0.5), torch.tensor([0.5, 0.76], dtype=torch.float64)
    )
    torch.testing.assert_close(
        art.match_ratio(i, w), torch.tensor([0.25, 0.95], dtype=torch.float64)
    )


@pytest.mark.parametrize("backend", BACKENDS)
def test_textbook_searches_past_a_reset_where_p4_creates(backend):
    # The two categories above, rho = .8, alpha = 0, beta = 1, input (.5, .4):
    # both variants rank A first (T_A = 1 > T_B = .95); A fails vigilance (.25 < .8).
    # P4: no search -> create category 2 with w = I.
    # textbook: reset A, try B: .95 >= .8 -> resonate B; w_B <- I ^ w_B = (.5, .4, .4, .6),
    #   the box grows to [.5, .6] x [.4, .4].
    rows = [[0.0, 0.0, 0.0, 0.5], [0.6, 0.4, 0.4, 0.6]]
    x = complement_code(torch.tensor([[0.5, 0.4]], dtype=torch.float64))
    w, n = _state(rows, 4)
    r = fuzzy_art_learn_(w, n, x, 0.8, 1.0, 0.0, variant="p4", backend=backend)
    assert (r.category.item(), r.created.item(), int(n)) == (2, True, 3)
    torch.testing.assert_close(w[0, 2], x[0])
    w, n = _state(rows, 4)
    r = fuzzy_art_learn_(w, n, x, 0.8, 1.0, 0.0, variant="textbook", backend=backend)
    assert (r.category.item(), r.resonated.item(), int(n)) == (1, True, 2)
    torch.testing.assert_close(w[0, 1], torch.tensor([0.5, 0.4, 0.4, 0.6], dtype=torch.float64))
    torch.testing.assert_close(w[0, 0], torch.tensor(rows[0], dtype=torch.float64))


@pytest.mark.parametrize("backend", BACKENDS)
def test_choice_ties_go_to_the_lower_index(backend):
    # Both boxes contain a = (.25, .25): box 0 = [0, 1] x [0, .5] (|w| = .5), box 1 = [0, .5]^2
    # (|w| = 1). alpha = 0: T = |w| / |w| = 1 for both, a tie -> the lower index, 0.
    # alpha = .1: T_0 = .5 / .6 = .833 < T_1 = 1 / 1.1 = .909 -> 1.
    rows = [[0.0, 0.0, 0.0, 0.5], [0.0, 0.0, 0.5, 0.5]]
    x = complement_code(torch.tensor([[0.25, 0.25]], dtype=torch.float64))
    for alpha, want in ((0.0, 0), (0.1, 1)):
        w, n = _state(rows, 4)
        r = fuzzy_art_learn_(w, n, x, 0.0, 1.0, alpha, variant="textbook", backend=backend)
        assert r.category.item() == want, alpha
    # A box covering the whole cube (w = 0, |w| = 0) has T = 1 at alpha = 0 (0 / 0 taken as 1:
    # every input lies in it) but match 0. P4, rho = .5: with the cube first it wins the tie and
    # fails vigilance -> create; with the small box first, the box wins and resonates.
    small = [0.2, 0.2, 0.7, 0.7]  # box [.2, .3]^2 around a: match (.2 + .2 + .7 + .7) / 2 = .9
    for rows, want in (([[0.0] * 4, small], (2, True)), ([small, [0.0] * 4], (0, False))):
        w, n = _state(rows, 4)
        r = fuzzy_art_learn_(w, n, x, 0.5, 0.0, 0.0, variant="p4", backend=backend)
        assert (r.category.item(), r.created.item()) == want


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("where", [5, 17])  # in the kernel's SIMD tiles (16 wide) / its scalar tail
def test_full_cube_category_among_many(backend, where):
    # 20 one-point categories near (.9, .9) and, at index `where`, the whole cube (w = 0).
    # Input (.1, .1): a point category (u, u) gives I ^ w = (.1, .1, 1 - u, 1 - u), so
    # T = (.2 + 2 (1 - u)) / 2 < 1 for u > .1, while the cube has T = 1 (alpha = 0) and match 0.
    # P4, rho = .5: the cube wins and fails vigilance -> create category 20.
    # textbook, rho = 0: every category passes; the cube has the largest T -> resonate `where`.
    u = torch.linspace(0.8, 0.95, 20, dtype=torch.float64)
    rows = torch.stack([u, u, 1 - u, 1 - u], -1)
    rows[where] = 0.0
    x = complement_code(torch.tensor([[0.1, 0.1]], dtype=torch.float64))
    w, n = _state(rows.tolist(), 24)
    r = fuzzy_art_learn_(w, n, x, 0.5, 0.0, 0.0, variant="p4", backend=backend)
    assert (r.category.item(), r.created.item()) == (20, True)
    w, n = _state(rows.tolist(), 24)
    r = fuzzy_art_learn_(w, n, x, 0.0, 1.0, 0.0, variant="textbook", backend=backend)
    assert (r.category.item(), r.resonated.item()) == (where, True)


# ---------------------------------------------------------------------------------------------
# Parity with artlib (textbook variant)
# ---------------------------------------------------------------------------------------------

PARITY_CASES = [
    (0.5, 0.0, 1.0),
    (0.75, 1e-3, 1.0),
    (0.8, 0.01, 0.5),
    (0.6, 0.1, 0.25),
    (0.9, 0.0, 0.75),
]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("rho,alpha,beta", PARITY_CASES)
def test_textbook_matches_artlib(backend, rho, alpha, beta):
    artlib = pytest.importorskip("artlib")
    from artlib.optimized.backends.cpp.FuzzyART import FuzzyART as CppFuzzyART

    rng = np.random.default_rng(int(rho * 100 + beta * 10))
    a = rng.random((400, 4))
    x = np.hstack([a, 1 - a])
    refs = {
        "python": artlib.FuzzyART(rho=rho, alpha=alpha, beta=beta).fit(x),
        "c++": CppFuzzyART(rho=rho, alpha=alpha, beta=beta).fit(x),
    }
    net = FuzzyART(
        4,
        capacity=400,
        rho=rho,
        alpha=alpha,
        beta=beta,
        variant="textbook",
        backend=backend,
        dtype=torch.float64,
    )
    r = net.learn(torch.from_numpy(a))
    for name, ref in refs.items():
        assert int(net.count) == len(ref.W), name
        np.testing.assert_array_equal(r.category.numpy(), ref.labels_, err_msg=name)
        np.testing.assert_allclose(
            net.weights[: int(net.count)].numpy(),
            np.asarray(ref.W),
            rtol=0,
            atol=1e-12,
            err_msg=name,
        )
    # predict (no learning) = artlib's predict: argmax T over the categories
    b = rng.random((200, 4))
    cat, _ = net.predict(torch.from_numpy(b))
    cat_p4, _ = art.fuzzy_art_predict(
        net.weights[None], net.count[None], complement_code(torch.from_numpy(b)), rho, alpha
    )
    np.testing.assert_array_equal(cat_p4[0].numpy(), refs["c++"].predict(np.hstack([b, 1 - b])))
    assert cat.shape == (200,)


@pytest.mark.parametrize("backend", BACKENDS)
def test_textbook_matches_artlib_float32_dims(backend):
    # a higher input dimension and float32 prototypes: same categories as artlib's float64 run
    artlib = pytest.importorskip("artlib")
    rng = np.random.default_rng(7)
    a = rng.random((300, 12)).astype(np.float32).astype(np.float64)  # exactly representable
    x = np.hstack([a, 1 - a])
    ref = artlib.FuzzyART(rho=0.7, alpha=1e-3, beta=1.0).fit(x)
    net = FuzzyART(
        12, capacity=300, rho=0.7, alpha=1e-3, beta=1.0, variant="textbook", backend=backend
    )
    r = net.learn(torch.from_numpy(a).float())
    assert int(net.count) == len(ref.W)
    np.testing.assert_array_equal(r.category.numpy(), ref.labels_)
    np.testing.assert_allclose(net.weights[: int(net.count)].numpy(), np.asarray(ref.W), atol=1e-6)


# ---------------------------------------------------------------------------------------------
# Batched == loop, backends agree, blocks and call splits do not matter
# ---------------------------------------------------------------------------------------------


def _walks(p, b, m, seed):
    """Correlated inputs (random walks in [0, 1]) so that winners repeat and prototypes change."""
    g = torch.Generator().manual_seed(seed)
    steps = 0.05 * torch.randn(p, b, m, generator=g, dtype=torch.float64)
    start = torch.rand(p, 1, m, generator=g, dtype=torch.float64)
    return (start + steps.cumsum(1)).remainder(2.0).sub(1.0).abs()  # reflect into [0, 1]


@pytest.mark.parametrize("variant", ["p4", "textbook"])
def test_batched_equals_loop_and_backends_agree(variant):
    p, b, m, k = 6, 300, 3, 300
    x = _walks(p, b, m, seed=1)
    rho = torch.linspace(0.7, 0.95, p, dtype=torch.float64)
    beta = torch.tensor([0.0, 0.1, 0.5, 1.0, 0.3, 0.9], dtype=torch.float64)
    alpha = torch.tensor([0.0, 1e-3, 0.1, 0.0, 0.5, 1e-2], dtype=torch.float64)
    backends = ["torch"] + (["native"] if art.native_available() else [])
    results = {}
    for backend in backends:
        net = FuzzyART(
            m,
            capacity=k,
            batch_shape=(p,),
            rho=rho,
            beta=beta,
            alpha=alpha,
            variant=variant,
            backend=backend,
            dtype=torch.float64,
        )
        results[backend] = (net.learn(x), net.weights.clone(), net.count.clone())
        # each network alone
        for i in range(p):
            one = FuzzyART(
                m,
                capacity=k,
                rho=rho[i],
                beta=beta[i],
                alpha=alpha[i],
                variant=variant,
                backend=backend,
                dtype=torch.float64,
            )
            r = one.learn(x[i])
            assert torch.equal(r.category, results[backend][0].category[i]), (backend, i)
            assert torch.equal(r.created, results[backend][0].created[i])
            assert torch.equal(one.weights, results[backend][1][i])
            assert int(one.count) == int(results[backend][2][i])
    ref = results["torch"]
    for backend in backends[1:]:
        assert torch.equal(results[backend][0].category, ref[0].category), backend
        assert torch.equal(results[backend][0].resonated, ref[0].resonated)
        assert torch.equal(results[backend][2], ref[2])
        torch.testing.assert_close(results[backend][1], ref[1], rtol=0, atol=1e-12)
    assert (ref[0].resonated & ~ref[0].created).any() and ref[0].created.any()


@pytest.mark.skipif(not art.native_available(), reason="no C compiler")
@pytest.mark.parametrize("variant", ["p4", "textbook"])
def test_native_block_size_and_call_splits_do_not_matter(variant):
    p, b, m = 4, 257, 5
    x = complement_code(_walks(p, b, m, seed=2))
    rho, beta, alpha = torch.tensor([0.8, 0.85, 0.9, 0.75], dtype=torch.float64), 0.5, 1e-3
    outs = []
    for block in (1, 3, 32, 300):
        w = torch.ones(p, 2 * m, b, dtype=torch.float64).transpose(1, 2)  # [P, K, 2M], K contiguous
        n = torch.zeros(p, dtype=torch.long)
        r = fuzzy_art_learn_(
            w, n, x, rho, beta, alpha, variant=variant, backend="native", block=block
        )
        outs.append((r.category, w.clone(), n.clone()))
    # the same stream fed one input per call, and in uneven chunks, to a contiguous [P, K, 2M]
    for chunks in ([1] * b, [100, 7, 150]):
        w = torch.ones(p, b, 2 * m, dtype=torch.float64)
        n = torch.zeros(p, dtype=torch.long)
        cats, t = [], 0
        for c in chunks:
            cats.append(
                fuzzy_art_learn_(
                    w, n, x[:, t : t + c], rho, beta, alpha, variant=variant, backend="native"
                ).category
            )
            t += c
        outs.append((torch.cat(cats, 1), w, n))
    # and the networks split over 1 or 2 threads
    threads = torch.get_num_threads()
    try:
        for th in (1, 2):
            torch.set_num_threads(th)
            w = torch.ones(p, b, 2 * m, dtype=torch.float64)
            n = torch.zeros(p, dtype=torch.long)
            r = fuzzy_art_learn_(w, n, x, rho, beta, alpha, variant=variant, backend="native")
            outs.append((r.category, w, n))
    finally:
        torch.set_num_threads(threads)
    for cat, w, n in outs[1:]:
        assert torch.equal(cat, outs[0][0])
        assert torch.equal(n, outs[0][2])
        assert torch.equal(w, outs[0][1])


def test_shared_inputs_and_two_network_dims():
    # [B, M] inputs go to every network; batch_shape (R, N) with inputs [R, 1, B, M]
    x = torch.rand(2, 50, 3, generator=torch.Generator().manual_seed(3))
    rho = torch.tensor([[0.8, 0.9, 0.95], [0.7, 0.85, 0.9]])
    net = FuzzyART(3, capacity=50, batch_shape=(2, 3), rho=rho)
    r = net.learn(x[:, None])
    assert r.category.shape == (2, 3, 50) and net.count.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            one = FuzzyART(3, capacity=50, rho=float(rho[i, j]))
            assert torch.equal(one.learn(x[i]).category, r.category[i, j])
    shared = FuzzyART(3, capacity=50, batch_shape=(3,), rho=rho[0])
    assert torch.equal(shared.learn(x[0]).category, r.category[0])


def test_active_mask_reset_and_state_dict():
    x = torch.rand(3, 40, 2, generator=torch.Generator().manual_seed(4))
    net = FuzzyART(2, capacity=40, batch_shape=(3,), rho=0.9)
    net.learn(x[:, :20])
    before = net.weights[1].clone(), int(net.count[1])
    r = net.learn(x[:, 20:], active=torch.tensor([True, False, True]))
    assert (r.category[1] == -1).all() and not r.created[1].any()
    assert torch.equal(net.weights[1], before[0]) and int(net.count[1]) == before[1]
    # a checkpoint restores the state exactly; learning goes on identically
    copy = FuzzyART(2, capacity=40, batch_shape=(3,), rho=0.5)
    copy.load_state_dict(net.state_dict())
    more = torch.rand(3, 10, 2, generator=torch.Generator().manual_seed(5))
    assert torch.equal(copy.learn(more).category, net.learn(more).category)
    torch.testing.assert_close(copy.rho, torch.full((3,), 0.9))
    net.reset(torch.tensor([False, True, False]))
    assert net.count.tolist()[1] == 0 and net.count[0] > 0 and net.count[2] > 0
    net.reset()
    assert (net.count == 0).all()


def test_rho_beta_alpha_raw_transform():
    net = FuzzyART(2, capacity=4, batch_shape=(2,), rho=[0.2, 0.9], beta=1.0, alpha=0.01)
    torch.testing.assert_close(net.rho, torch.tensor([0.2, 0.9]))
    net.raw_rho.add_(torch.tensor([-5.0, 5.0]))  # e.g. a GA mutation on the raw value
    torch.testing.assert_close(net.rho, torch.tensor([0.0, 1.0]))
    net.raw_alpha.fill_(-1.0)
    torch.testing.assert_close(net.alpha, torch.zeros(2))


# ---------------------------------------------------------------------------------------------
# Capacity
# ---------------------------------------------------------------------------------------------

# (0, 0), (1, 1), (0, 1), (1, 0) are pairwise far apart (match .5 at rho .9); .05 is near (0, 0)
FAR = [[0.0, 0.0], [1.0, 1.0], [0.0, 1.0], [1.0, 0.0], [0.05, 0.0]]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("variant", ["p4", "textbook"])
def test_capacity_error_leaves_state_unchanged(backend, variant):
    net = FuzzyART(
        2,
        capacity=3,
        batch_shape=(2,),
        rho=0.9,
        beta=1.0,
        variant=variant,
        backend=backend,
        dtype=torch.float64,
    )
    net.learn(torch.tensor(FAR[:2], dtype=torch.float64))
    w0, n0 = net.prototypes.clone(), net.count.clone()
    x = torch.tensor(
        [FAR[2:4], [FAR[4], FAR[0]]], dtype=torch.float64
    )  # network 0 needs a 4th category
    with pytest.raises(
        ARTCapacityError, match=r"K=3 full: 1 network\(s\).*network 0 at input 1 of 2"
    ):
        net.learn(x)
    assert torch.equal(net.prototypes, w0) and torch.equal(net.count, n0)
    net.learn(x[1:])  # network 1 alone fits: (.05, 0) resonates with (0, 0), (0, 0) too


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("variant", ["p4", "textbook"])
def test_capacity_winner_assigns_without_learning(backend, variant):
    # K = 2 holds (0, 0) and (1, 1). Then (0, 1) would need a third: full -> winner.
    # I = (0, 1, 1, 0); w0 = (0, 0, 1, 1): I ^ w0 = (0, 0, 1, 0) -> T = 1/2 (alpha = 0);
    # w1 = (1, 1, 0, 0): I ^ w1 = (0, 1, 0, 0) -> T = 1/2: a tie -> category 0. Then (.95, .9)
    # is close to (1, 1): match (.95 + .9 + 0 + 0) / 2 = .925 >= .9 -> resonates with 1.
    net = FuzzyART(
        2,
        capacity=2,
        rho=0.9,
        beta=1.0,
        variant=variant,
        on_full="winner",
        backend=backend,
        dtype=torch.float64,
    )
    r = net.learn(torch.tensor(FAR[:3] + [[0.95, 0.9]], dtype=torch.float64))
    assert r.category.tolist() == [0, 1, 0, 1]
    assert r.created.tolist() == [True, True, False, False]
    assert r.resonated.tolist() == [False, False, False, True]
    assert int(net.count) == 2
    torch.testing.assert_close(
        net.weights[0], torch.tensor([0.0, 0.0, 1.0, 1.0], dtype=torch.float64)
    )  # untouched


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [1.5, -0.1, float("nan")])
def test_inputs_outside_unit_interval(bad):
    net = FuzzyART(2, capacity=4, rho=0.9)
    x = torch.tensor([[0.2, 0.3], [0.4, bad]])
    with pytest.raises(ValueError, match=r"inputs must lie in \[0, 1\].*index \(1, 1\)"):
        net.learn(x)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        net.predict(x)
    assert int(net.count) == 0
    w, n = _state([], 4)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        fuzzy_art_learn_(w, n, complement_code(x.double()), 0.9, 1.0)


def test_wrong_shapes_and_dtypes():
    net = FuzzyART(2, capacity=4, batch_shape=(3,), rho=0.9)
    with pytest.raises(
        ValueError, match=r"inputs must be \[\*\(3,\), B, 2\] or \[B, 2\], got \(5, 3\)"
    ):
        net.learn(torch.rand(5, 3))
    with pytest.raises(ValueError, match=r"inputs must be"):
        net.learn(torch.rand(5))
    with pytest.raises(ValueError, match=r"do not broadcast"):
        net.learn(torch.rand(4, 5, 2))
    with pytest.raises(ValueError, match=r"active must be"):
        net.learn(torch.rand(5, 2), active=torch.ones(2, dtype=torch.bool))
    w = torch.ones(3, 4, 5)
    with pytest.raises(ValueError, match="2M"):
        fuzzy_art_learn_(w, torch.zeros(3, dtype=torch.long), torch.rand(2, 5), 0.9, 1.0)
    w = torch.ones(3, 4, 4)
    with pytest.raises(ValueError, match=r"count must be \[\*P\]"):
        fuzzy_art_learn_(w, torch.zeros(2, dtype=torch.long), torch.rand(2, 4), 0.9, 1.0)
    with pytest.raises(ValueError, match="int64"):
        fuzzy_art_learn_(w, torch.zeros(3, dtype=torch.int32), torch.rand(2, 4), 0.9, 1.0)
    with pytest.raises(ValueError, match=r"inputs must be \[\*P, B, 4\]"):
        fuzzy_art_learn_(w, torch.zeros(3, dtype=torch.long), torch.rand(2, 6), 0.9, 1.0)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"rho": 1.2}, r"rho must lie in \[0.0, 1.0\]"),
        ({"rho": -0.1}, r"rho must lie in \[0.0, 1.0\]"),
        ({"rho": [0.5, 1.5, 0.5]}, r"rho must lie in"),
        ({"rho": [0.5, 0.5]}, r"rho must be a float or have one value per network \(3\)"),
        ({"rho": 0.9, "beta": 2.0}, r"beta must lie in \[0.0, 1.0\]"),
        ({"rho": 0.9, "alpha": -1.0}, r"alpha must lie in \[0.0, inf\]"),
        ({"rho": 0.9, "variant": "fast"}, r"variant: 'fast' is not one of \('p4', 'textbook'\)"),
        ({"rho": 0.9, "on_full": "grow"}, r"on_full: 'grow' is not one of \('error', 'winner'\)"),
        ({"rho": 0.9, "backend": "cuda"}, r"backend: 'cuda' is not one of"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FuzzyART(2, capacity=4, batch_shape=(3,), **kwargs)


def test_bad_parameter_setters_and_capacity():
    net = FuzzyART(2, capacity=4, rho=0.9)
    with pytest.raises(ValueError, match=r"rho must lie in \[0.0, 1.0\]"):
        net.rho = 1.01
    torch.testing.assert_close(net.rho, torch.tensor(0.9))
    with pytest.raises(ValueError, match="capacity must be >= 1"):
        FuzzyART(2, capacity=0, rho=0.9)
    w, n = _state([], 4)
    x = complement_code(torch.rand(3, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"rho must lie in"):
        fuzzy_art_learn_(w, n, x, 1.5, 1.0)
    with pytest.raises(ValueError, match=r"on_full: 'x'"):
        fuzzy_art_learn_(w, n, x, 0.5, 1.0, on_full="x")
