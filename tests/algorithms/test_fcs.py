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


# ---- the options of issue #15, on a learner without a simulator (synthetic observations) -----
def _learner(P=1, **per):
    """P learners of P1's HFLC on a 25 x 25 cm robot; ``per``: per-learner FCSParams values."""
    from fuzzyrl.algorithms.online_fcs import FCSParams, OnlineFCS, p1_hflc

    per = {k: torch.as_tensor(v) for k, v in per.items()}
    return OnlineFCS(p1_hflc(batch_shape=(P,)), FCSParams(), robot_width=0.25, robot_length=0.25,
                     members=torch.zeros(P, dtype=torch.long), per_learner=per)


def _obs(P, front=2.0, side=2.0, bumper=False, odometry=0.0):
    from fuzzyrl.algorithms.online_fcs import Observation

    s = torch.tensor([front] * 3 + [side] * 4 + [0.0]).expand(P, 8).clone()
    return Observation(s, torch.full((P,), bumper), torch.zeros(P, dtype=torch.bool),
                       torch.full((P,), float(odometry)), torch.zeros(P, 3))


def test_side_clearance_and_eq10_follow_l1_l2():
    from fuzzyrl.algorithms.online_fcs import FCSParams, OnlineFCS, p1_hflc

    diag = OnlineFCS(p1_hflc(batch_shape=(1,)), FCSParams(side_default="diagonal"), robot_width=0.25, robot_length=0.25)
    # sqrt(0.25^2 + 0.25^2) = 0.35355: X1 = X2 = 0.10355 m, eq 10 = 0.25 + pi 0.25 / 2 + 0.35355
    assert diag.x1.item() == pytest.approx(0.10355, abs=1e-5) and diag.x2.item() == pytest.approx(0.10355, abs=1e-5)
    assert diag.base_criterion.item() == pytest.approx(0.25 + math.pi * 0.125 + 0.35355, abs=1e-5)
    old = OnlineFCS(p1_hflc(batch_shape=(1,)), FCSParams(side_default="length"), robot_width=0.25, robot_length=0.25)
    assert old.x1.item() == 0.0 and old.base_criterion.item() == pytest.approx(0.25 + math.pi * 0.125 + 0.25)
    # the side condition binds: a 5 cm side reading is not clear with X = 0.10, clear with X = 0
    obs = _obs(1, front=1.0, side=0.05)
    assert not bool(diag._clear(obs.sensors, 0.25)[0]) and bool(old._clear(obs.sensors, 0.25)[0])


def test_ltm_chunk_holds_every_changed_rule_or_eight_written_ones():
    lrn = _learner(2, ltm_store_changed=[True, False], ltm_slots=[0, 8])
    lrn.phase[:] = 2  # TRIAL
    lrn.trial_kind[:] = 2  # a GA trial solved it
    cons = lrn.consequents().clone()
    changed = [0, 3, 5, 8, 11, 14, 20, 26, 27, 30, 40]  # 11 rules changed (OA 0..26, LWF 27.., RWF 36..)
    cons[:, changed, 0] = (cons[:, changed, 0] + 1) % 4
    lrn.set_consequents(cons, torch.ones(2, dtype=torch.bool))
    written = [1, 2] + changed  # the GA also wrote to rules 1 and 2 and left them as they were
    lrn.modified[:, written] = True
    lrn._solve(torch.ones(2, dtype=torch.bool))
    rules = lrn.ltm.rules[:, 0]
    assert sorted(r for r in rules[0].tolist() if r >= 0) == changed
    assert rules[1].tolist()[:8] == sorted(written)[:8] and (rules[1, 8:] == -1).all()
    assert torch.equal(lrn.ltm.consequents[0, 0, : len(changed)], cons[0, changed])


def test_wrong_turn_skip_mirror_allow_on_the_same_random_stream():
    # three learners, same member id (same GA stream), same state; direction left (+1)
    lrn = _learner(3, wrong_turn=[0, 1, 2])  # allow, mirror, skip
    P = 3
    fired = torch.zeros(P, lrn.R, dtype=torch.bool)
    fired[:, [0, 1, 4, 9, 13]] = True
    lrn.sb_fired, lrn.fb_fired = fired.clone(), fired.clone()
    cons = lrn.consequents().clone()
    cons[:, [0, 1, 4, 9, 13]] = torch.tensor([[3, 0], [2, 1], [0, 3], [1, 2], [3, 1]])  # mixed turns
    lrn.set_consequents(cons, torch.ones(P, dtype=torch.bool))
    lrn.blamed_sb[:] = torch.tensor([0, 1])
    lrn.blamed_fb[:] = torch.tensor([4, 9])
    lrn.direction[:] = 1
    lrn.sit_gen[:] = 3  # second replacement: 4 targets
    seen_wrong = {0: 0, 1: 0, 2: 0}
    differ = 0
    for _ in range(40):
        before = lrn.consequents().clone()
        lrn._ga_generation(torch.ones(P, dtype=torch.bool), torch.zeros(P, dtype=torch.bool), torch.full((P,), 0.1))
        after = lrn.consequents()
        t = [0, 1, 4, 9]
        turn = torch.sign(after[:, t, 1] - after[:, t, 0])  # + = left
        for k in range(3):
            seen_wrong[k] += int((turn[k] < 0).sum())
        # mirror = allow's offspring with left/right swapped where it turns right
        a, m = after[0, t], after[1, t]
        wrong = torch.sign(a[:, 1] - a[:, 0]) < 0
        assert torch.equal(m, torch.where(wrong.unsqueeze(-1), a.flip(-1), a))
        # skip: a rule whose every draw turned right keeps what it had
        kept = (after[2, t] == before[2, t]).all(-1)
        assert ((turn[2] >= 0) | kept).all()
        differ += int((after[2, t] != m).any(-1).sum())
        lrn.set_consequents(before, torch.ones(P, dtype=torch.bool))
    # measured on this stream: allow 63 of 160 offspring turn right, mirror and skip none; skip
    # differs from mirror (it draws again instead of swapping the wheels)
    assert seen_wrong[0] > 20 and seen_wrong[1] == 0 and seen_wrong[2] == 0 and differ > 10


def test_solve_clear_waits_until_out_of_the_situation():
    lrn = _learner(3, solve_clear=[False, True, True])
    lrn.phase[:] = 2
    lrn.trial_kind[:] = 2
    crit = float(lrn.base_criterion[0])
    lrn.trial_start[:] = 0.0
    # eq 10's distance gone, front 0.3 m (< 2 W): solved only without solve_clear
    lrn.react(_obs(3, front=0.3, odometry=crit + 0.01))
    assert lrn.phase.tolist() == [0, 2, 2]
    # clear again (front 0.6 m >= 2 W = 0.5 m): learner 1 solves; learner 2 still mid-turn...
    obs = _obs(3, front=0.6, odometry=crit + 0.2)
    obs.sensors[2, 0] = 0.3
    lrn.react(obs)
    assert lrn.phase.tolist() == [0, 0, 2]
    # ... until it has gone solve_cap (2) x eq 10's distance
    obs = _obs(3, front=0.3, odometry=2 * crit + 0.01)
    lrn.react(obs)
    assert lrn.phase.tolist() == [0, 0, 0] and lrn.solved.tolist() == [1, 1, 1]


def test_give_up_after_ends_a_hopeless_situation_where_it_crashed():
    lrn = _learner(2, give_up_after=[0, 5])
    lrn.phase[:] = 2
    lrn.trial_kind[:] = 2
    lrn.sit_gen[:] = 5
    base = lrn.consequents().clone()
    lrn.base_cons = base.clone()
    cons = base.clone()
    cons[:, 3] = torch.tensor([0, 3])
    lrn.set_consequents(cons, torch.ones(2, dtype=torch.bool))
    lrn.situations[:] = 1
    teleport, _ = lrn.react(_obs(2, front=0.1, bumper=True, odometry=1.0))
    assert teleport.tolist() == [True, False]  # learner 0 goes back to SB for its next trial
    assert lrn.phase.tolist() == [2, 1]  # learner 1 backs off from the crash: a new situation
    assert lrn.gave_up.tolist() == [0, 1] and lrn.situations.tolist() == [1, 2]
    assert torch.equal(lrn.consequents()[1], base[1])  # its rule base as the situation found it


def test_a_wedged_robot_stops_backing_after_max_backing_steps():
    from fuzzyrl.algorithms.online_fcs import FCSParams, OnlineFCS, p1_hflc

    lrn = OnlineFCS(p1_hflc(batch_shape=(2,)), FCSParams(max_backing_steps=20), robot_width=0.25, robot_length=0.25)
    lrn.phase[:] = 0
    lrn.react(_obs(2, front=0.1, bumper=True))  # a crash: both back off
    assert lrn.phase.tolist() == [1, 1]
    stages = []
    for _ in range(45):  # the robot cannot move: odometry stays 0, the front stays blocked
        lrn.record(torch.zeros(2, 2))
        lrn.react(_obs(2, front=0.1))
        stages.append(int(lrn.back_stage[0]) if int(lrn.phase[0]) == 1 else 2)
    # FB after 20 steps of backing; SB at once (2 x an FB of 0 m), then the first trial
    assert stages[:19] == [0] * 19 and stages[19:] == [2] * 26 and lrn.phase.tolist() == [2, 2]


def test_ltm_checkpoint_keeps_the_used_prefix_and_restores_exactly():
    ltm = LongTermMemory(3, capacity=50, slots=4)
    rules, cons = _chunk([1, 3], [[0, 3], [3, 0]])
    three = lambda t: t.expand(3, *t.shape[1:]).clone()  # noqa: E731
    ltm.store(torch.tensor([True, False, True]), three(rules), three(cons), difficulty=torch.tensor([5, 0, 2]))
    ltm.store(torch.tensor([True, False, False]), three(rules), three(cons), difficulty=torch.tensor([1, 0, 0]))
    ltm.touch(torch.tensor([1, 0, 0]), torch.tensor([True, False, False]))
    ltm.tick()
    state = ltm.state_dict()
    assert state["rules"].shape == (3, 2, 4) and state["capacity"] == 50  # the span, not capacity
    again = LongTermMemory(3, capacity=50, slots=4)
    again.load_state_dict(state)
    for k in ("rules", "consequents", "frequency", "difficulty", "age", "stamp", "count", "_clock"):
        assert torch.equal(getattr(again, k), getattr(ltm, k)), k
    full = {k: getattr(ltm, k).clone() for k in ("rules", "consequents", "frequency", "difficulty", "age", "stamp", "count", "_clock")}
    older = LongTermMemory(3, capacity=50, slots=4)
    older.load_state_dict(full)  # a checkpoint written before the cut (whole capacity) still loads
    assert torch.equal(older.rules, ltm.rules) and torch.equal(older.stamp, ltm.stamp)
    with pytest.raises(ValueError, match="ltm capacity"):
        LongTermMemory(3, capacity=40, slots=4).load_state_dict(state)
