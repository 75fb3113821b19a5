r"""P3's arbitrator: the most confident box controls; its arbitration matrix (P3 table I).

Three boxes propose an output with a confidence: the demonstrator (teacher, 100 % when present,
0 % when absent), the learner (from its predictive variance, :mod:`.learner`) and the
self-protective default (10 %). The arbitrator passes on the output of the most confident one;
on a tie the earlier box in :data:`SOURCES` wins (teacher, then learner, then default), so a
learner exactly at the default's confidence still controls (P3: "Low (< 10 %)")::

                      teacher present (100 %)    teacher absent (0 %)
    learner high      teacher controls           learner controls
    learner < 10 %    teacher controls           default controls, demonstration requested

>>> import torch
>>> out = torch.tensor([[[1.0], [2.0], [3.0]]]).expand(4, 3, 1)          # teacher, learner, default
>>> present = torch.tensor([True, True, False, False])
>>> conf = torch.tensor([0.9, 0.05, 0.9, 0.05])                            # learner confidence
>>> action, source, request = arbitrate(out, confidences(present, conf, 0.1))
>>> action.squeeze(-1).tolist(), source.tolist(), request.tolist()
([1.0, 1.0, 2.0, 3.0], [0, 0, 1, 2], [False, False, False, True])
"""

from __future__ import annotations

from enum import IntEnum

import torch
from torch import Tensor

__all__ = ["SOURCES", "Source", "confidences", "arbitrate"]

SOURCES = ("teacher", "learner", "default")
"""The boxes that propose outputs, in tie-break order; a step's ``source`` indexes this."""
Source = IntEnum("Source", [(n.upper(), i) for i, n in enumerate(SOURCES)], module=__name__)


def confidences(present: Tensor, learner: Tensor, default: float = 0.1, teacher: float = 1.0) -> Tensor:
    """``[P, 3]`` confidences of (teacher, learner, default).

    Args:
        present: ``[P]`` bool, the teacher is present. learner: ``[P]`` learner confidence in
            [0, 1]. default: the default box's confidence (P3: 0.1). teacher: the teacher's when
            present (P3: 1.0; 0 when absent).
    """
    t = present.to(learner.dtype) * teacher
    return torch.stack([t, learner, torch.full_like(learner, default)], -1)


def arbitrate(outputs: Tensor, conf: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Pick the most confident box per robot.

    Args:
        outputs: ``[P, 3, O]`` proposals of (teacher, learner, default).
        conf: ``[P, 3]`` their confidences (:func:`confidences`).

    Returns:
        ``(action [P, O], source [P] long into SOURCES, request [P] bool)``: ``request`` is the
        learner's request for a demonstration: the default controls because the learner was less
        confident than it (the teacher being absent).
    """
    if outputs.dim() != 3 or outputs.shape[1] != 3 or conf.shape != outputs.shape[:2]:
        raise ValueError(f"outputs must be [P, 3, O] and conf [P, 3], got {list(outputs.shape)} and {list(conf.shape)}")
    source = conf.argmax(-1)  # first maximum: teacher > learner > default on ties
    action = outputs.gather(1, source.view(-1, 1, 1).expand(-1, 1, outputs.shape[-1])).squeeze(1)
    request = (source == Source.DEFAULT) & (conf[:, Source.LEARNER] < conf[:, Source.DEFAULT])
    return action, source, request
