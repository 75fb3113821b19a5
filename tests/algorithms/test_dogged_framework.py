"""P3 Dogged Learning: arbitration matrix, learner confidence, presence, batched == loop,
determinism, bad input, and a learning test (approach ball from the scripted teacher)."""

import io

import pytest
import torch

from fuzzyrl.algorithms.dogged import (
    DoggedLearning,
    DoggedParams,
    KeyPresence,
    LearnerParams,
    PresenceParams,
    PresenceSchedule,
    Source,
    arbitrate,
    confidences,
)
from fuzzyrl.algorithms.dogged.learner import GPLearner
from fuzzyrl.config import ConfigError

T, L, D = int(Source.TEACHER), int(Source.LEARNER), int(Source.DEFAULT)


# ------------------------------------------------------------------ arbitration matrix (P3 table I)
@pytest.mark.parametrize(
    "present, learner_conf, source, asks",
    [
        (True, 0.95, T, False),  # teacher present, learner high -> demonstrator controls
        (True, 0.02, T, False),  # teacher present, learner low -> demonstrator controls
        (False, 0.95, L, False),  # absent, learner high -> learner controls
        (False, 0.02, D, True),  # absent, learner low -> default controls, demonstration requested
        (False, 0.10, L, False),  # learner exactly at the default's 10 %: not "< 10 %", learner wins the tie
        (True, 1.00, T, False),  # tie at 100 %: the teacher wins
        (False, 0.0, D, True),  # an empty learner asks
    ],
)
def test_arbitration_matrix(present, learner_conf, source, asks):
    outs = torch.tensor([[[10.0, 11.0], [20.0, 21.0], [30.0, 31.0]]])  # teacher, learner, default
    conf = confidences(torch.tensor([present]), torch.tensor([learner_conf]), 0.1)
    a, s, r = arbitrate(outs, conf)
    assert s.tolist() == [source] and r.tolist() == [asks]
    assert a.tolist() == [[10.0 * (source + 1), 10.0 * (source + 1) + 1]]


def test_confidences_values():
    c = confidences(torch.tensor([True, False]), torch.tensor([0.3, 0.7]), 0.1, 1.0)
    torch.testing.assert_close(c, torch.tensor([[1.0, 0.3, 0.1], [0.0, 0.7, 0.1]]))


def test_arbitrate_bad_shapes():
    with pytest.raises(ValueError, match=r"\[P, 3, O\]"):
        arbitrate(torch.zeros(2, 2, 1), torch.zeros(2, 2))
    with pytest.raises(ValueError, match="conf"):
        arbitrate(torch.zeros(2, 3, 1), torch.zeros(3, 3))


# ------------------------------------------------------------------ learner
def test_learner_confidence_hand_values():
    # one stored point x0 = 0, y0 = 2, s2 = 0.1: C = 1.1, k(x0, x0) = 1
    # at x0: mean = 2 / 1.1 = 1.81818, latent var = 1 - 1/1.1 = 0.0909 -> confidence 1/1.1 = 0.90909
    # at x = 1 (l = 1): k = exp(-1/2) = 0.60653; confidence = k^2 / 1.1 = 0.33444; mean = 2 k / 1.1 = 1.10279
    lrn = GPLearner(1, 1, 1, LearnerParams(capacity=4, lengthscale=1.0, noise=0.1))
    lrn.learn(torch.zeros(1, 1, dtype=torch.float64), torch.full((1, 1), 2.0, dtype=torch.float64))
    a, c = lrn.propose(torch.tensor([[0.0]], dtype=torch.float64))
    assert a.item() == pytest.approx(2 / 1.1, abs=1e-12) and c.item() == pytest.approx(1 / 1.1, abs=1e-12)
    a, c = lrn.propose(torch.tensor([[1.0]], dtype=torch.float64))
    assert c.item() == pytest.approx(0.60653066 ** 2 / 1.1, abs=1e-7)
    assert a.item() == pytest.approx(2 * 0.60653066 / 1.1, abs=1e-7)


def test_learner_bad_input_leaves_model_unchanged():
    lrn = GPLearner(2, 1, 3, LearnerParams(capacity=5))
    lrn.learn(torch.rand(3, 2), torch.rand(3, 1))
    before = {k: v.clone() for k, v in lrn.state_dict().items()}
    y = torch.rand(3, 1)
    y[1, 0] = float("nan")
    with pytest.raises(ValueError, match="finite"):
        lrn.learn(torch.rand(3, 2), y)
    with pytest.raises(ValueError, match=r"x must be \[3, 2\]"):
        lrn.learn(torch.rand(3, 4), torch.rand(3, 1))
    with pytest.raises(ValueError, match=r"y must be \[3, 1\]"):
        lrn.learn(torch.rand(3, 2), torch.rand(3, 2))
    with pytest.raises(ValueError, match=r"x must be \[3, 2\]"):
        lrn.propose(torch.rand(2, 2))
    for k, v in lrn.state_dict().items():
        assert torch.equal(v, before[k]), k


@pytest.mark.parametrize("bad", [dict(capacity=0), dict(noise=0.0), dict(lengthscale=-1.0), dict(dtype="int8")])
def test_learner_params_bad(bad):
    with pytest.raises(ConfigError):
        LearnerParams(**bad)


def test_dogged_params_bad():
    with pytest.raises(ConfigError, match="learn_from"):
        DoggedParams(learn_from="everything")
    with pytest.raises(ConfigError, match="default_confidence"):
        DoggedParams(default_confidence=1.5)


# ------------------------------------------------------------------ framework: batched == loop, determinism
def _session(P, steps=40, seed=0, learn_from="teacher"):
    g = torch.Generator().manual_seed(seed)
    xs = torch.rand(steps, P, 2, generator=g, dtype=torch.float64)
    pres = torch.rand(steps, P, generator=g) < 0.4
    dl = DoggedLearning(2, 2, P, DoggedParams(learner=LearnerParams(capacity=12, lengthscale=0.4), learn_from=learn_from))
    out = []
    for t in range(steps):
        teacher = torch.stack([xs[t, :, 0] * 2 - 1, xs[t, :, 1].sin()], 1)
        r = dl.step(xs[t], teacher=teacher, present=pres[t], default=torch.zeros(P, 2, dtype=torch.float64))
        out.append(r)
    return out, dl


@pytest.mark.parametrize("learn_from", ["teacher", "executed"])
def test_batched_equals_loop(learn_from):
    P = 4
    batched, dlb = _session(P, learn_from=learn_from)
    g = torch.Generator().manual_seed(0)
    xs = torch.rand(40, P, 2, generator=g, dtype=torch.float64)
    pres = torch.rand(40, P, generator=g) < 0.4
    for i in range(P):
        dl = DoggedLearning(2, 2, 1, DoggedParams(learner=LearnerParams(capacity=12, lengthscale=0.4), learn_from=learn_from))
        for t in range(40):
            teacher = torch.stack([xs[t, i:i + 1, 0] * 2 - 1, xs[t, i:i + 1, 1].sin()], 1)
            r = dl.step(xs[t, i:i + 1], teacher=teacher, present=pres[t, i:i + 1], default=torch.zeros(1, 2, dtype=torch.float64))
            rb = batched[t]
            assert r.source.item() == rb.source[i].item() and r.request.item() == rb.request[i].item()
            torch.testing.assert_close(r.action[0], rb.action[i], rtol=0, atol=1e-12)
            torch.testing.assert_close(r.confidence[0], rb.confidence[i], rtol=0, atol=1e-12)
        assert dl.learner.count.item() == dlb.learner.count[i].item()
    # the case exercises every box and past-capacity replacement
    src = torch.stack([r.source for r in batched])
    assert set(src.unique().tolist()) == {0, 1, 2} or learn_from == "executed"
    assert int(dlb.learner.count.max()) == 12


def test_determinism():
    a, _ = _session(3, seed=5)
    b, _ = _session(3, seed=5)
    for ra, rb in zip(a, b):
        for fa, fb in zip(ra, rb):
            assert torch.equal(fa, fb)


def test_learn_from_teacher_stores_only_demonstrations():
    recs, dl = _session(3, steps=10)
    stored = torch.stack([r.stored for r in recs])
    src = torch.stack([r.source for r in recs])
    assert not bool((stored & (src != T)).any())
    assert dl.learner.count.tolist() == (src == T).sum(0).clamp_max(12).tolist()


def test_frozen_learner_stores_nothing():
    dl = DoggedLearning(1, 1, 2, DoggedParams(learner=LearnerParams(capacity=4)))
    dl.frozen = True
    dl.step(torch.zeros(2, 1), teacher=torch.ones(2, 1), present=torch.ones(2, dtype=torch.bool), default=torch.zeros(2, 1))
    assert dl.learner.count.tolist() == [0, 0]


# ------------------------------------------------------------------ presence
def _run_schedule(params, requests, errors=None):
    s = PresenceSchedule(requests.shape[1], params)
    seen = []
    for t in range(requests.shape[0]):
        seen.append(s.present.clone())
        s.update(requests[t], None if errors is None else errors[t])
    return torch.stack(seen), s


def test_schedule_initial_then_request_after_delay():
    # present for 3 steps; robot 0 requests from step 4 on: after 2 request steps (4, 5) it comes at step 6 for 2 steps
    req = torch.zeros(12, 2, dtype=torch.bool)
    req[4:, 0] = True
    seen, s = _run_schedule(PresenceParams(initial_steps=3, request_delay=2, demo_steps=2), req)
    assert seen[:, 0].int().tolist() == [1, 1, 1, 0, 0, 0, 1, 1, 0, 0, 1, 1]
    assert seen[:, 1].int().tolist() == [1, 1, 1] + [0] * 9
    assert s.demos.tolist() == [3, 1] and s.used.tolist() == [7, 3]


def test_schedule_budget_and_corrections():
    req = torch.zeros(20, 1, dtype=torch.bool)
    err = torch.ones(20, 1, dtype=torch.bool)  # always wrong: with corrections the teacher keeps coming
    p = PresenceParams(initial_steps=2, request_delay=1, demo_steps=3, budget_steps=6, correct_threshold=0.1)
    seen, s = _run_schedule(p, req, err)
    assert int(s.used) == 6 and int(seen.sum()) == 6  # the budget caps the teacher
    assert seen[:, 0].int().tolist()[:10] == [1, 1, 0, 1, 1, 1, 0, 1, 0, 0]
    seen, s = _run_schedule(PresenceParams(initial_steps=2, request_delay=1, demo_steps=3), req, err)
    assert int(s.used) == 2  # corrections off (threshold 0): errors alone do not call the teacher


def test_schedule_always_never():
    req = torch.zeros(5, 2, dtype=torch.bool)
    seen, _ = _run_schedule(PresenceParams(mode="always"), req)
    assert bool(seen.all())
    seen, _ = _run_schedule(PresenceParams(mode="never"), req)
    assert not bool(seen.any())


def test_key_presence_from_a_stream():
    out = io.StringIO()
    k = KeyPresence(2, PresenceParams(mode="keys"), stream=io.StringIO("..t...tq"), out=out)
    seen = []
    req = torch.tensor([False, True])
    for _ in range(10):
        seen.append(bool(k.present[0]))
        k.update(req)
        if k.quit:
            break
    # one key per step: toggles after steps 2 and 6, 'q' at step 7
    assert seen == [True, True, True, False, False, False, False, True]
    assert k.keys == 2 and k.quit
    text = out.getvalue()
    assert text.count("demonstration requested by robot(s) [1]") == 1  # shown once, when the request starts
    assert "teacher absent" in text and "teacher present" in text


def test_presence_params_bad():
    with pytest.raises(ConfigError, match="mode"):
        PresenceParams(mode="sometimes")
    with pytest.raises(ConfigError, match="toggle_key"):
        PresenceParams(toggle_key="q")
    with pytest.raises(ConfigError, match="demo_steps"):
        PresenceParams(demo_steps=-1)
