"""P1 mechanisms on constructed cases: blame, fitness, LTM, GA operators, sensor narrowing, eq 9/10."""

import math

import pytest
import torch

from fuzzyrl import ga
from fuzzyrl.algorithms.online_fcs import blame
from fuzzyrl.algorithms.online_fcs.memory import LongTermMemory
from fuzzyrl.rng import KeyedRNG


def test_rule_shares_and_blame_on_a_known_firing_pattern():
    # 2 learners, 5 rules, 2 outputs. Learner 0: rules 1 and 3 dominate; rule 4 is not learnable.
    contribution = torch.tensor(
        [
            [[0.0, 0.0], [0.30, 0.10], [0.05, 0.05], [0.10, 0.30], [0.55, 0.55]],
            [[0.20, 0.20], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.80, 0.80]],
        ]
    )
    output = contribution.sum(-2)  # [1.0, 1.0] for both
    share = blame.rule_shares(contribution, output)
    assert share[0].tolist() == pytest.approx([0.0, 0.2, 0.05, 0.2, 0.55])
    fired = contribution.abs().sum(-1) > 0
    learnable = torch.tensor([True, True, True, True, False])
    blamed = blame.blame(share, fired, learnable, k=2)
    assert sorted(blamed[0].tolist()) == [1, 3]
    assert blamed[1].tolist() == [0, -1]  # only one learnable rule fired
    literal = blame.rule_shares(contribution, output, literal=True)
    assert literal[0, 1].item() == pytest.approx(0.8)


def test_fitness_equations_5_and_6():
    share = torch.tensor([[0.1, 0.4]])
    assert blame.first_fitness(share, constant=1.0).tolist() == [pytest.approx([0.9, 0.6])]
    # improvement of 0.5 m: more contribution, more fitness; degradation reverses it
    up = blame.fitness(share, torch.tensor([1.5]), torch.tensor([1.0]))
    down = blame.fitness(share, torch.tensor([0.5]), torch.tensor([1.0]))
    assert up.tolist() == [pytest.approx([1.05, 1.2])] and down.tolist() == [pytest.approx([0.95, 0.8])]


def test_adaptive_mutation_equation_9():
    d_old = torch.tensor([1.0, 1.0, 1.0, 1.0])
    d_new = torch.tensor([0.5, 1.0, 1.15, 2.0])
    pm = ga.adaptive_mutation_rate(d_new, d_old, robot_length=0.3)
    # no gain -> 0.5; gain 0.15 m = half a robot length -> 0.25; gain >= length -> 0
    assert pm.tolist() == pytest.approx([0.5, 0.5, 0.25, 0.0])


def test_binary_coding_round_trip_and_p1_codes():
    codes = ga.encode_bits(torch.tensor([[0, 1], [2, 3]]), bits=2)
    assert codes.int().tolist() == [[0, 0, 0, 1], [1, 0, 1, 1]]  # VL=00 L=01 | M=10 H=11
    all_pairs = torch.cartesian_prod(torch.arange(4), torch.arange(4))
    assert torch.equal(ga.decode_bits(ga.encode_bits(all_pairs, 2), 2), all_pairs)


def test_roulette_frequencies_follow_fitness():
    rng = KeyedRNG(0, torch.arange(1))
    fitness = torch.tensor([[1.0, 3.0, 0.0, 6.0]])
    valid = torch.tensor([[True, True, False, True]])
    idx = ga.roulette(fitness, valid, rng.uniform((40_000,)))
    freq = torch.bincount(idx[0], minlength=4).float() / 40_000
    assert freq[2].item() == 0.0
    assert freq.tolist() == pytest.approx([0.1, 0.3, 0.0, 0.6], abs=0.01)


def test_crossover_and_mutation():
    a = torch.tensor([[True, True, True, True]])
    b = torch.tensor([[False, False, False, False]])
    c1, c2 = ga.one_point_crossover(a, b, torch.tensor([True]), torch.tensor([1]))
    assert c1.int().tolist() == [[1, 0, 0, 0]] and c2.int().tolist() == [[0, 1, 1, 1]]
    c1, c2 = ga.one_point_crossover(a, b, torch.tensor([False]), torch.tensor([1]))
    assert torch.equal(c1, a) and torch.equal(c2, b)
    u = torch.tensor([[0.1, 0.6, 0.4, 0.9]])
    assert ga.bit_flip_mutation(a, 0.5, u).int().tolist() == [[0, 1, 0, 1]]
    assert torch.equal(ga.bit_flip_mutation(a, 0.0, u), a)
    assert torch.equal(ga.bit_flip_mutation(a, 1.0, u), ~a)  # pm = 1 only inverts (P1: no solution)


@pytest.mark.parametrize(
    "sb, fb, expected",
    [
        ([1.0, 0.5, 0.8, 0.3], [0, 0, 0, 0], blame.LEFT),  # k1 > k2 and k3 > k5
        ([0.5, 1.0, 0.3, 0.8], [0, 0, 0, 0], blame.RIGHT),  # k2 > k1 and k5 > k3
        ([1.0, 0.5, 0.4, 0.4], [0, 0, 0, 0], blame.LEFT),  # k3 == k5: by k1 vs k2
        ([0.5, 1.0, 0.4, 0.4], [0, 0, 0, 0], blame.RIGHT),
        ([1.0, 0.5, 0.3, 0.8], [0.5, 1.0, 0.3, 0.8], blame.RIGHT),  # SB undecided: FB decides
        ([1.0, 0.5, 0.3, 0.8], [1.0, 0.5, 0.3, 0.8], blame.LEFT),  # nothing decides: left
    ],
)
def test_sensor_narrowed_turn_direction(sb, fb, expected):
    assert blame.turn_direction(torch.tensor([sb]), torch.tensor([fb])).tolist() == [expected]


def test_situation_distance_equation_10():
    # W = 0.25 m, L = 0.30 m: 0.25 + pi * 0.25 / 2 + 0.30
    assert blame.situation_distance(0.25, 0.30) == pytest.approx(0.25 + math.pi * 0.125 + 0.30)


def _chunk(rules, cons):
    r = torch.full((1, 4), -1)
    r[0, : len(rules)] = torch.tensor(rules)
    c = torch.zeros(1, 4, 2, dtype=torch.long)
    c[0, : len(cons)] = torch.tensor(cons)
    return r, c


def test_ltm_overlap_application_and_queue_order():
    ltm = LongTermMemory(1, capacity=4, slots=4)
    m = torch.tensor([True])
    ltm.store(m, *_chunk([1, 3, 6, 7], [[0, 3], [3, 0], [1, 1], [2, 2]]), difficulty=torch.tensor([5]))
    ltm.store(m, *_chunk([9], [[3, 3]]), difficulty=torch.tensor([1]))
    ltm.store(m, *_chunk([2, 3], [[1, 0], [0, 1]]), difficulty=torch.tensor([2]))
    blamed = torch.tensor([[1, 2, 3, 4]])
    cand = ltm.matching(blamed)
    assert cand.tolist() == [[True, False, True, False]]
    assert ltm.queue(cand)[0].tolist() == [2, 0, -1, -1]  # most recent first
    base = torch.full((1, 10, 2), 2)
    out = ltm.apply(base, torch.tensor([0]), blamed, m)
    # P1's example: rules 1, 3 change (in both), 2 and 4 keep theirs; 6, 7 are not blamed
    assert out[0, 1].tolist() == [0, 3] and out[0, 3].tolist() == [3, 0]
    assert out[0, 2].tolist() == [2, 2] and out[0, 6].tolist() == [2, 2]
    assert torch.equal(base, torch.full((1, 10, 2), 2))  # input untouched


def test_ltm_eviction_by_importance_then_lru():
    ltm = LongTermMemory(1, capacity=3, slots=4)
    m = torch.tensor([True])
    for rule, diff in [(0, 4), (1, 2), (2, 2)]:
        ltm.store(m, *_chunk([rule], [[1, 1]]), difficulty=torch.tensor([diff]))
    ltm.touch(torch.tensor([0]), m)  # chunk 0: freq 1 x diff 4 = 4
    ltm.touch(torch.tensor([1]), m)  # chunk 1: 1 x 2 = 2
    ltm.touch(torch.tensor([2]), m)  # chunk 2: 1 x 2 = 2 -> tie with chunk 1
    ltm.tick(m)
    ltm.touch(torch.tensor([2]), m)  # chunk 2 used again: freq 2 -> importance 4, age 0
    ltm.tick(m)
    # importances: 4, 2, 4 -> chunk 1 goes
    slot = ltm.store(m, *_chunk([5], [[0, 0]]), difficulty=torch.tensor([1]))
    assert slot.tolist() == [1]
    # now 4, 0 (new: freq 0), 4 -> the new chunk itself is least important
    ltm.touch(torch.tensor([1]), m)
    ltm.touch(torch.tensor([1]), m)
    ltm.touch(torch.tensor([1]), m)
    ltm.touch(torch.tensor([1]), m)  # importance 4 x 1 = 4: a three-way tie, oldest goes
    ltm.tick(m)
    ages = ltm.age[0].tolist()
    slot = ltm.store(m, *_chunk([6], [[0, 0]]), difficulty=torch.tensor([1]))
    assert slot.item() == max(range(3), key=lambda i: (ages[i], -i))
    assert ltm.count.tolist() == [3]


def test_keyed_rng_is_batch_invariant():
    big = KeyedRNG(3, torch.arange(64)).uniform((5,))
    small = KeyedRNG(3, torch.tensor([17, 40])).uniform((5,))
    assert torch.equal(big[[17, 40]], small)
