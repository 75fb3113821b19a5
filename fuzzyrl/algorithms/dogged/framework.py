r"""Dogged Learning (P3, Grollman & Jenkins): the boxes wired together, for ``P`` robots at once.

Per control step and robot (P3 fig 1)::

    platform:     perceived state x [D]                       (the task; see fuzzyrl.envs.legged.p3_tasks)
    demonstrator: teacher output, confidence 1 if present else 0
    learner:      SOGP mean, confidence from its variance      (.learner)
    default:      self-protective output, confidence 0.1
    arbitrator:   the most confident output goes to the platform (.arbitration)
    learner:      updates its mapping with (x, output)         (learn_from, below)

``learn_from`` *(choice)*: ``"teacher"`` (default) stores only the steps the teacher controlled:
the demonstrations; ``"executed"`` stores every executed output, as P3's figure 1 draws it (the
arbitrator's output goes "back to the platform and the learner"), which also teaches the
learner its own and the default's outputs.

The batch is the population: ``P`` robots, each with its own SOGP (one
:class:`~fuzzyrl.gp.SparseOnlineGP` with ``batch_shape (P,)``), one teacher presence each;
:meth:`DoggedLearning.step` handles all of them in a few batched calls, with no loop over robots.

>>> import torch
>>> dl = DoggedLearning(1, 1, num_robots=2, params=DoggedParams(learner=LearnerParams(capacity=8)))
>>> x = torch.zeros(2, 1)
>>> r = dl.step(x, teacher=torch.ones(2, 1), present=torch.tensor([True, False]), default=torch.zeros(2, 1))
>>> r.source.tolist(), r.request.tolist(), r.action.squeeze(-1).tolist(), dl.learner.count.tolist()
([0, 2], [False, True], [1.0, 0.0], [1, 0])
>>> r = dl.step(x, teacher=torch.ones(2, 1), present=torch.tensor([False, False]), default=torch.zeros(2, 1))
>>> r.source.tolist(), r.request.tolist()            # robot 0 learned x -> 1 and now controls
([1, 2], [False, True])
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import Tensor

from fuzzyrl.config import check_choice, check_range

from .arbitration import Source, arbitrate, confidences
from .learner import GPLearner, LearnerParams

__all__ = ["DoggedParams", "DoggedLearning", "StepRecord"]


@dataclass
class DoggedParams:
    """Dogged Learning's parameters (P3 values where P3 gives them)."""

    learner: LearnerParams = field(default_factory=LearnerParams)
    """the SOGP learning box"""
    teacher_confidence: float = 1.0
    """the demonstrator's confidence when present (P3: 100 %)"""
    default_confidence: float = 0.1
    """the self-protective default's confidence (P3: 10 %)"""
    learn_from: str = "teacher"
    """'teacher': learn the demonstrated steps only; 'executed': every executed output *(choice)*"""

    def __post_init__(self):
        check_range("teacher_confidence", self.teacher_confidence, 0.0, 1.0)
        check_range("default_confidence", self.default_confidence, 0.0, 1.0)
        check_choice("learn_from", self.learn_from, ("teacher", "executed"))


class StepRecord(NamedTuple):
    """What one arbitrated step did, per robot: ``action [P, O]`` executed; ``source [P]``
    (long into :data:`~.arbitration.SOURCES`) who controlled; ``request [P]`` the learner
    requested a demonstration; ``learner_action [P, O]`` and ``confidence [P]`` the learner's
    proposal; ``stored [P]`` the step was added to the learner."""

    action: Tensor
    source: Tensor
    request: Tensor
    learner_action: Tensor
    confidence: Tensor
    stored: Tensor


class DoggedLearning:
    """Learner + arbitrator for ``P`` robots (the platform, teacher and default are the caller's:
    they are task code; here they are tensors).

    Args:
        input_dim: ``D``. output_dim: ``O``. num_robots: ``P``. params: :class:`DoggedParams`.
    """

    def __init__(self, input_dim: int, output_dim: int, num_robots: int, params: DoggedParams | None = None,
                 device: torch.device | str = "cpu"):
        self.params = params or DoggedParams()
        self.learner = GPLearner(input_dim, output_dim, num_robots, self.params.learner, device=device)
        self.num_robots = num_robots
        self.frozen = False

    def step(self, x: Tensor, *, teacher: Tensor, present: Tensor, default: Tensor) -> StepRecord:
        """One arbitrated step for every robot.

        Args:
            x: ``[P, D]`` perceived state. teacher: ``[P, O]`` the demonstrator's output (its
                content; whether it counts is ``present``). present: ``[P]`` bool.
            default: ``[P, O]`` the default box's output.

        Returns:
            :class:`StepRecord`; the learner has been updated (unless :attr:`frozen`).
        """
        p = self.params
        la, lc = self.learner.propose(x)
        outs = torch.stack([teacher, la, default], 1)
        conf = confidences(present, lc, p.default_confidence, p.teacher_confidence)
        action, source, request = arbitrate(outs, conf)
        learn = source == Source.TEACHER if p.learn_from == "teacher" else torch.ones_like(present)
        if self.frozen:
            stored = torch.zeros_like(present)
        else:
            stored = self.learner.learn(x, action, learn)
        return StepRecord(action, source, request, la, lc, stored)
