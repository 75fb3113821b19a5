"""Hierarchical controller (P1 eq 2) and P1's HFLC factory."""

import math

import pytest
import torch

from fuzzyrl.algorithms.online_fcs import P1_BEHAVIOURS, p1_hflc

FAR = 3.0  # every sonar far: context = goal seeking only


def sensors(lfs=FAR, mfs=FAR, rfs=FAR, lsf=FAR, lsb=FAR, rsf=FAR, rsb=FAR, bearing=0.0):
    return torch.tensor([[lfs, mfs, rfs, lsf, lsb, rsf, rsb, bearing]], dtype=torch.float64)


def test_structure_matches_p1():
    h = p1_hflc(dtype=torch.float64)
    assert h.behaviour_names == list(P1_BEHAVIOURS)
    assert [h.behaviours[n].num_rules for n in P1_BEHAVIOURS] == [27, 9, 9, 7]
    assert h.num_rules == 52 and h.rule_offsets == [0, 27, 36, 45, 52]
    # initial consequents of the learned behaviours: forward at normal speed (M, M)
    for n in P1_BEHAVIOURS[:3]:
        assert (h.behaviours[n].consequents == 2).all()


def test_goal_seeking_follows_table_1():
    h = p1_hflc(dtype=torch.float64)
    out = h.infer(sensors(bearing=0.0))
    assert out.behaviour_weights.tolist() == [[0.0, 0.0, 0.0, 1.0]]
    assert out.output[0].tolist() == pytest.approx([0.27, 0.27])  # Normal -> (VH, VH)
    # goal far on the right (P1 sign: positive = right) -> VVPos -> (VH, VL): turn right
    right = h(sensors(bearing=math.radians(120)))
    assert right[0, 0].item() == pytest.approx(0.27) and right[0, 1].item() == pytest.approx(0.03)
    # halfway between MNeg (-20 deg: L, M) and Normal (0: VH, VH)
    mid = h(sensors(bearing=math.radians(-10)))
    assert mid[0].tolist() == pytest.approx([0.5 * (0.09 + 0.27), 0.5 * (0.15 + 0.27)])


def test_context_weights_and_fusion_by_hand():
    h = p1_hflc(dtype=torch.float64)
    # front min 0.55 m: d1 LOW = (1.0 - 0.55) / 0.6 = 0.75, HIGH = 0.25; right side min 0.27:
    # d3 LOW = HIGH = 0.5; left far: d2 HIGH = 1. Goal seeking = min(0.25, 1, 0.5) = 0.25.
    out = h.infer(sensors(lfs=0.55, rsf=0.27, rsb=0.30))
    bw = out.behaviour_weights[0]
    assert bw.tolist() == pytest.approx([0.75, 0.0, 0.5, 0.25])
    # learned rules all say (M, M) = 0.15; goal seeking at bearing 0 says (VH, VH) = 0.27
    expected = (0.75 * 0.15 + 0.5 * 0.15 + 0.25 * 0.27) / 1.5
    assert out.output[0].tolist() == pytest.approx([expected, expected])


def test_contributions_sum_to_the_fused_output():
    torch.manual_seed(1)
    h = p1_hflc(batch_shape=(3,), dtype=torch.float64)
    for n in P1_BEHAVIOURS[:3]:
        cons = h.behaviours[n].consequents
        cons.copy_(torch.randint(0, 4, cons.shape))
    x = torch.rand(3, 50, 8, dtype=torch.float64) * 1.5
    x[..., 7] = (torch.rand(3, 50) * 2 - 1) * math.pi
    out = h.infer(x)
    assert out.contribution.shape == (3, 50, 52, 2)
    assert torch.allclose(out.contribution.sum(-2), out.output, atol=1e-12)
    # a rule that does not fire contributes nothing
    assert torch.all(out.contribution[out.firing == 0] == 0)
    # the behaviour outputs fused with the weights reproduce the output (eq 2)
    fused = (out.behaviour_weights.unsqueeze(-1) * out.behaviour_outputs).sum(-2) / out.behaviour_weights.sum(-1, keepdim=True)
    assert torch.allclose(fused, out.output, atol=1e-12)


def test_population_equals_members():
    torch.manual_seed(2)
    pop = p1_hflc(batch_shape=(4,))
    for n in P1_BEHAVIOURS[:3]:
        c = pop.behaviours[n].consequents
        c.copy_(torch.randint(0, 4, c.shape))
    x = torch.rand(4, 16, 8) * 1.2
    y = pop(x)
    for i in range(4):
        one = p1_hflc()
        for n in P1_BEHAVIOURS[:3]:
            one.behaviours[n].consequents.copy_(pop.behaviours[n].consequents[i])
        assert torch.allclose(one(x[i]), y[i], atol=1e-6)


def test_bad_factory_arguments():
    with pytest.raises(ValueError, match="initial"):
        p1_hflc(initial="backwards")
    with pytest.raises(ValueError, match="speeds"):
        p1_hflc(speeds=(0.1, 0.2))
