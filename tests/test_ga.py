"""Real-valued GA operators of fuzzyrl.ga (P0): hand cases, elitism, invalid FLCs, increments,
batched == loop over populations, determinism, a sphere(100) run, bad input.

Shapes: G populations (independent GA runs), N individuals, L genes. The binary operators (P1)
are tested in tests/algorithms/test_fcs.py.
"""

import math

import pytest
import torch

from fuzzyrl import ga
from fuzzyrl.rng import KeyedRNG

INF = math.inf


def sphere(x):
    """Fitness to maximise: minus the sphere function, [G, N, L] -> [G, N]."""
    return -(x * x).sum(-1)


def run(members, generations, config, seed=3, n=12, L=6):
    """Populations ``members`` evolved together on sphere(L); returns the final state."""
    rng = KeyedRNG(seed, torch.as_tensor(members))
    genes = ga.init_around(torch.zeros(L), 2.0, rng.uniform((n, L)))
    state = ga.RealGAState(genes, sphere(genes), 0)
    for _ in range(generations):
        state = ga.ga_generation(state, sphere, rng, config, low=-3.0, high=3.0)
    return state


# ---------------------------------------------------------------- hand cases


def test_tournament_hand_case():
    # valid ranks (best first): 0 -> ind 0 (f=3), 1 -> ind 2 (f=2), 2 -> ind 1 (f=1); ind 3
    # (-inf) is invalid, so n_valid = 3 and rank = floor(3 u):
    #   u = (0.1, 0.9) -> ranks (0, 2) -> best 0 -> ind 0
    #   u = (0.5, 0.7) -> ranks (1, 2) -> best 1 -> ind 2
    #   u = (0.99, 0.99) -> ranks (2, 2) -> ind 1 (never ind 3, even at u -> 1)
    fitness = torch.tensor([[3.0, 1.0, 2.0, -INF]])
    u = torch.tensor([[[0.1, 0.9], [0.5, 0.7], [0.99, 0.99]]])
    assert ga.select_tournament(fitness, u).tolist() == [[0, 2, 1]]


def test_roulette_hand_case_windowed():
    # valid fitness (-3, -1, 1), ind 3 invalid; windowed weights f - min = (0, 2, 4) -> roulette
    # gives the worst 1e-6, so cumulative (1e-6, 2, 6, 6): u = 0.2 -> 1.2 -> ind 1;
    # u = 0.5 -> 3.0 -> ind 2; u = 0.99 -> 5.94 -> ind 2; u = 0.1 -> 0.6 -> ind 1
    fitness = torch.tensor([[-3.0, -1.0, 1.0, -INF]])
    u = torch.tensor([[0.2, 0.5, 0.99, 0.1]])
    assert ga.select_roulette(fitness, u).tolist() == [[1, 2, 2, 1]]
    # unwindowed (P1 style): negatives count 1e-6, so only ind 2 (f = 1) has weight
    assert ga.select_roulette(fitness, u, window=False).tolist() == [[2, 2, 2, 2]]


def test_blx_hand_case():
    # alpha = 0.5: gamma = 2 u - 0.5 = (0, 1, -0.5, 0.5) for u = (0.25, 0.75, 0, 0.5);
    # a = 0, b = 1: c1 = a + gamma (b - a) = gamma, c2 = b - gamma = (1, 0, 1.5, 0.5)
    a, b = torch.zeros(1, 4), torch.ones(1, 4)
    u = torch.tensor([[0.25, 0.75, 0.0, 0.5]])
    c1, c2 = ga.crossover_blx(a, b, torch.tensor([True]), u, alpha=0.5)
    assert c1.tolist() == [[0.0, 1.0, -0.5, 0.5]]
    assert c2.tolist() == [[1.0, 0.0, 1.5, 0.5]]
    c1, c2 = ga.crossover_blx(a, b, torch.tensor([False]), u, alpha=0.5)
    assert torch.equal(c1, a) and torch.equal(c2, b)


def test_arithmetic_hand_case():
    # u = 0.25: c1 = 0.25 a + 0.75 b = 0.25 (0, 4) + 0.75 (4, 0) = (3, 1); c2 = (1, 3)
    a, b = torch.tensor([[0.0, 4.0]]), torch.tensor([[4.0, 0.0]])
    c1, c2 = ga.crossover_arithmetic(a, b, torch.tensor([True]), torch.tensor([0.25]))
    assert c1.tolist() == [[3.0, 1.0]] and c2.tolist() == [[1.0, 3.0]]
    c1, c2 = ga.crossover_arithmetic(a, b, torch.tensor([False]), torch.tensor([0.25]))
    assert torch.equal(c1, a) and torch.equal(c2, b)


def test_gaussian_mutation_hand_case():
    # pm = 0.2: a gene mutates iff u < 0.2, with z = Phi^-1(u / 0.2):
    #   u = 0.1 -> z = Phi^-1(0.5) = 0; u = 0.2 Phi(1) = 0.168268949 -> z = 1;
    #   u = 0.5 -> no mutation; u = 0.2 Phi(-2) = 0.0045500264 -> z = -2.
    # sigma = 0.5 on x = 1: (1, 1.5, 1, 0)
    x = torch.ones(1, 4)
    u = torch.tensor([[0.1, 0.168268949, 0.5, 0.0045500264]])
    out = ga.mutate_gaussian(x, u, pm=0.2, sigma=0.5)
    assert out[0].tolist() == pytest.approx([1.0, 1.5, 1.0, 0.0], abs=1e-4)
    # relative sigma 0.05 of the range [0, 10] is 0.5 again; high = 1.2 clamps the 1.5
    out = ga.mutate_gaussian(x, u, 0.2, 0.05, low=torch.zeros(4), high=torch.full((4,), 10.0),
                             relative=True)
    assert out[0].tolist() == pytest.approx([1.0, 1.5, 1.0, 0.0], abs=1e-4)
    clamped = ga.mutate_gaussian(x, u, 0.2, 0.5, high=1.2)
    assert clamped[0].tolist() == pytest.approx([1.0, 1.2, 1.0, 0.0], abs=1e-4)
    assert torch.equal(ga.mutate_gaussian(x, u, 0.0, 0.5), x)  # pm = 0: unchanged


def test_mutation_noise_is_standard_normal():
    u = KeyedRNG(0, torch.arange(1)).uniform((200_000,))
    z = ga.mutate_gaussian(torch.zeros_like(u), u, pm=0.25, sigma=1.0)
    hit = z != 0
    assert hit.float().mean().item() == pytest.approx(0.25, abs=0.005)
    assert z[hit].mean().item() == pytest.approx(0.0, abs=0.02)
    assert z[hit].std().item() == pytest.approx(1.0, abs=0.02)


def test_init_around_hand_case():
    # center + spread (2u - 1): u = (0, 0.5, 0.75) -> 10 + 2 (-1, 0, 0.5) = (8, 10, 11)
    u = torch.tensor([[[0.0, 0.5, 0.75]]])
    assert ga.init_around(torch.full((3,), 10.0), 2.0, u).tolist() == [[[8.0, 10.0, 11.0]]]
    centers = torch.tensor([[0.0, 0.0, 0.0], [5.0, 5.0, 5.0]])  # [G, L]: one per population
    x = ga.init_around(centers, 1.0, torch.full((2, 4, 3), 0.5))
    assert x.shape == (2, 4, 3) and torch.equal(x[1], torch.full((4, 3), 5.0))


# ---------------------------------------------------------------- elitism and invalid FLCs


def test_elitism_keeps_the_best_exactly():
    genes = torch.randn(2, 4, 3)
    fitness = torch.tensor([[1.0, 5.0, -INF, 3.0], [-INF, -INF, -INF, 0.5]])
    children = torch.randn(2, 4, 3)
    out = ga.elitism(genes, fitness, children, elite=2)
    assert torch.equal(out[0, 0], genes[0, 1]) and torch.equal(out[0, 1], genes[0, 3])
    assert torch.equal(out[1, 0], genes[1, 3])  # valid before invalid
    assert torch.equal(out[:, 2:], children[:, :2])


def test_elitism_through_generations():
    cfg = ga.RealGAConfig(pc=0.5, pm=0.5, sigma=0.3, elite=2)
    rng = KeyedRNG(0, torch.arange(3))
    genes = ga.init_around(torch.zeros(5), 2.0, rng.uniform((10, 5)))
    state = ga.RealGAState(genes, sphere(genes), 0)
    for _ in range(20):
        best = state.fitness.argsort(dim=-1, descending=True, stable=True)[:, :2]
        kept = state.genes.gather(1, best.unsqueeze(-1).expand(3, 2, 5))
        new = ga.ga_generation(state, sphere, rng, cfg)
        assert torch.equal(new.genes[:, :2], kept)  # the two best, bit for bit, best first
        assert bool((new.fitness.amax(-1) >= state.fitness.amax(-1)).all())
        state = new


def test_invalid_never_selected_while_valid_exist():
    rng = KeyedRNG(1, torch.arange(2))
    fitness = torch.tensor([[5.0, -INF, 1.0, -INF, -2.0, -INF],
                            [-INF, -INF, -INF, -INF, -INF, 9.0]])
    invalid = torch.isinf(fitness)
    for idx in (ga.select_tournament(fitness, rng.uniform((5000, 3))),
                ga.select_roulette(fitness, rng.uniform((5000,)))):
        assert not bool(invalid.gather(1, idx).any())
        assert bool((idx[1] == 5).all())
    # NaN counts as invalid too; a population with none valid still draws from all N
    nan_row = torch.tensor([[float("nan"), 1.0, -INF, -INF]])
    assert bool((ga.select_tournament(nan_row, rng.uniform((200, 2))[:1]) == 1).all())
    none_valid = torch.full((1, 4), -INF)
    idx = ga.select_tournament(none_valid, rng.uniform((400, 2))[:1])
    assert set(idx.flatten().tolist()) == {0, 1, 2, 3}


def test_valid_quadruples_and_mask():
    q = torch.tensor([
        [[0.0, 1.0, 1.0, 2.0], [3.0, 3.0, 4.0, 5.0]],  # a triangle (b = c) and a trapezoid
        [[0.0, 1.0, 0.5, 2.0], [3.0, 3.0, 4.0, 5.0]],  # c < b in the first set
        [[0.0, 1.0, 1.0, 2.0], [3.0, float("nan"), 4.0, 5.0]],  # NaN
    ])  # [3 FLCs, Q = 2, 4]
    valid = ga.valid_quadruples(q)
    assert valid.tolist() == [True, False, False]
    genes = q.flatten(-2)  # [3, 8]: the layout an individual has
    assert torch.equal(ga.valid_quadruples(genes.unflatten(-1, (-1, 4))), valid)
    fit = ga.mask_invalid_fitness(torch.tensor([1.0, 7.0, 9.0]), valid)
    assert fit.tolist() == [1.0, -INF, -INF]


def test_p0_invalid_flcs_are_given_up():
    # P0: random FLCs around a structured one, some invalid; the invalid get -inf, so the
    # elites and (while valid ones exist) all parents are valid
    Q, G, N = 3, 2, 16
    center = torch.tensor([0.0, 1.0, 2.0, 3.0] * Q)
    executed = []

    def evaluate(x):
        valid = ga.valid_quadruples(x.unflatten(-1, (Q, 4)))
        executed.append(valid)
        return ga.mask_invalid_fitness(-((x - center) ** 2).sum(-1), valid)

    rng = KeyedRNG(5, torch.arange(G))
    genes = ga.init_around(center, 0.8, rng.uniform((N, 4 * Q)))
    state = ga.RealGAState(genes, evaluate(genes), 0)
    assert 0 < int(executed[0].sum()) < G * N  # some valid, some invalid
    cfg = ga.RealGAConfig(pc=0.2, pm=0.2, sigma=0.3, elite=2)
    for _ in range(10):
        state = ga.ga_generation(state, evaluate, rng, cfg)
        assert bool(ga.valid_quadruples(state.genes[:, :2].unflatten(-1, (Q, 4))).all())
        assert bool(torch.isinf(state.fitness[~executed[-1]]).all())


# ---------------------------------------------------------------- increments


def test_increments_round_trip_exact_on_a_binary_grid():
    g = torch.Generator().manual_seed(0)
    q = torch.sort(torch.randint(-64, 64, (50, 3, 4), generator=g).float() / 8, dim=-1).values
    r = ga.increments_from_quadruples(q)
    assert bool((r[..., 1:] >= 0).all())
    assert torch.equal(ga.quadruples_from_increments(r), q)
    assert torch.equal(ga.increments_from_quadruples(ga.quadruples_from_increments(r)), r)
    # arbitrary floats: within a few ulps
    q = torch.sort(torch.randn(50, 3, 4, generator=g) * 10, dim=-1).values
    assert torch.allclose(ga.quadruples_from_increments(ga.increments_from_quadruples(q)), q,
                          rtol=0, atol=1e-5)


def test_increments_never_invalid():
    g = torch.Generator().manual_seed(1)
    raw = torch.randn(1000, 4, 4, generator=g) * torch.tensor([1e6, 1e-7, 1.0, 1e3])
    assert bool(ga.valid_quadruples(ga.quadruples_from_increments(raw)).all())  # gaps < 0 too
    # a GA on increment genes, clamped by increments_low: raw gaps stay >= 0, sets stay valid
    Q = 4
    low = ga.increments_low(Q, start_low=-10.0)
    assert low.tolist() == [-10.0, 0.0, 0.0, 0.0] * Q
    rng = KeyedRNG(2, torch.arange(3))
    raw = ga.init_around(torch.tensor([0.0, 0.5, 0.2, 0.5] * Q), 0.5, rng.uniform((20, 4 * Q)),
                         low=low)
    cfg = ga.RealGAConfig(pc=0.9, pm=0.9, sigma=1.0, elite=1)
    state = ga.RealGAState(raw, torch.zeros(3, 20), 0)
    for _ in range(20):
        state = ga.ga_generation(state, lambda x: -x.abs().sum(-1), rng, cfg, low=low)
        assert bool((state.genes.unflatten(-1, (Q, 4))[..., 1:] >= 0).all())
        q = ga.quadruples_from_increments(state.genes.unflatten(-1, (Q, 4)))
        assert bool(ga.valid_quadruples(q).all())


# ---------------------------------------------------------------- batching, determinism


@pytest.mark.parametrize("selection", ["tournament", "roulette"])
@pytest.mark.parametrize("crossover", ["blx", "arithmetic"])
def test_batched_equals_loop(selection, crossover):
    cfg = ga.RealGAConfig(pc=0.5, pm=0.3, sigma=0.2, selection=selection, crossover=crossover,
                          elite=1)
    together = run(torch.arange(4), 8, cfg)
    for g in range(4):
        alone = run(torch.tensor([g]), 8, cfg)
        assert torch.equal(together.genes[g], alone.genes[0])
        assert torch.equal(together.fitness[g], alone.fitness[0])
    # population 2 is the same among 4 or as the first of a different set
    assert torch.equal(run(torch.tensor([2, 7]), 8, cfg).genes[0], together.genes[2])


def test_determinism():
    cfg = ga.RealGAConfig()
    a, b = run(torch.arange(3), 5, cfg, seed=11), run(torch.arange(3), 5, cfg, seed=11)
    assert torch.equal(a.genes, b.genes) and a.generation == b.generation == 5
    assert not torch.equal(run(torch.arange(3), 5, cfg, seed=12).genes, a.genes)


# ---------------------------------------------------------------- learning


def test_minimises_sphere_100():
    # P0's settings on sphere(100) in [-5.12, 5.12]: pc = pm = 0.2, population 50, tournament
    # of 2, BLX-0.5, sigma = 0.1, one elite. The best of the random first generation is about
    # 700; after 200 generations it must be below 150 (seed 1 gives about 90).
    cfg = ga.RealGAConfig(pc=0.2, pm=0.2, sigma=0.1, elite=1)
    rng = KeyedRNG(1, torch.arange(1))
    genes = ga.init_around(torch.zeros(100), 5.12, rng.uniform((50, 100)))
    state = ga.RealGAState(genes, sphere(genes), 0)
    first = -state.fitness.max().item()
    for _ in range(200):
        state = ga.ga_generation(state, sphere, rng, cfg, low=-5.12, high=5.12)
    best = -state.fitness.max().item()
    assert first > 500 and best < 150, (first, best)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"pc": 1.5}, r"pc: must be a probability in \[0, 1\]"),
        ({"pm": -0.1}, r"pm: must be a probability in \[0, 1\]"),
        ({"sigma": 0.0}, r"sigma: must be > 0"),
        ({"selection": "rank"}, r"selection: must be 'tournament' or 'roulette'"),
        ({"crossover": "sbx"}, r"crossover: must be 'blx' or 'arithmetic'"),
        ({"tournament_size": 0}, r"tournament_size: must be >= 1"),
        ({"alpha": -1.0}, r"alpha: must be >= 0"),
        ({"elite": -1}, r"elite: must be >= 0"),
    ],
)
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ga.RealGAConfig(**kwargs)


def test_bad_input():
    rng = KeyedRNG(0, torch.arange(2))
    genes, fit = torch.zeros(2, 5, 3), torch.zeros(2, 5)
    with pytest.raises(ValueError, match=r"elite: must be in \[0, N\) = \[0, 5\), got 5"):
        ga.ga_offspring(genes, fit, rng, ga.RealGAConfig(elite=5))
    with pytest.raises(ValueError, match=r"fitness: shape \(2, 4\) must be \(2, 5\)"):
        ga.ga_offspring(genes, torch.zeros(2, 4), rng, ga.RealGAConfig())
    with pytest.raises(ValueError, match=r"rng: shape \(3, 4, 2\) must be \(2, 4, 2\)"):
        ga.ga_offspring(genes, fit, KeyedRNG(0, torch.arange(3)), ga.RealGAConfig())
    with pytest.raises(ValueError, match=r"low: must be a scalar or \[L\] = \[3\]"):
        ga.ga_offspring(genes, fit, rng, ga.RealGAConfig(), low=torch.zeros(4))
    with pytest.raises(ValueError, match=r"relative: .* needs both low and high"):
        ga.ga_offspring(genes, fit, rng, ga.RealGAConfig(sigma_relative=True))
    with pytest.raises(ValueError, match=r"u: shape \(3, 4, 2\) must be \[G, K, k\] with G = 2"):
        ga.select_tournament(fit, torch.rand(3, 4, 2))
    with pytest.raises(ValueError, match=r"u: shape \(2, 4, 2\) must be \[G, K\]"):
        ga.select_roulette(fit, torch.rand(2, 4, 2))
    with pytest.raises(ValueError, match=r"sigma: must be > 0"):
        ga.mutate_gaussian(genes, torch.rand(2, 5, 3), 0.2, -1.0)
    with pytest.raises(ValueError, match=r"pm: must be a probability in \[0, 1\], got 2"):
        ga.mutate_gaussian(genes, torch.rand(2, 5, 3), 2, 0.1)
    with pytest.raises(ValueError, match=r"center: shape \(4,\) must be \[L\] = \[3\]"):
        ga.init_around(torch.zeros(4), 1.0, torch.rand(2, 5, 3))
    with pytest.raises(ValueError, match=r"q: last dimension must be 4"):
        ga.valid_quadruples(torch.zeros(2, 3))
    with pytest.raises(ValueError, match=r"valid: shape \(3,\) must equal fitness's \(2,\)"):
        ga.mask_invalid_fitness(torch.zeros(2), torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"evaluate: shape \(2,\) must be \(2, 5\)"):
        ga.ga_generation(ga.RealGAState(genes, fit, 0), lambda x: x.sum((1, 2)), rng,
                         ga.RealGAConfig())
