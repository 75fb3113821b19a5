"""P3: Dogged Learning -- learning from demonstration with sparse online GPs and confidence
arbitration between teacher, learner and a self-protective default.

* :mod:`.arbitration` -- :func:`arbitrate`, :func:`confidences`, :data:`SOURCES` (P3 table I);
* :mod:`.learner` -- :class:`GPLearner`: one SOGP per robot, confidence from its variance;
* :mod:`.presence` -- :class:`PresenceSchedule` (runs without a person) and :class:`KeyPresence`
  (a key toggles the teacher);
* :mod:`.framework` -- :class:`DoggedLearning`: the boxes wired for ``P`` robots at once.

The platform, teacher and default of P3's soccer skills are task code:
:mod:`fuzzyrl.envs.legged.p3_tasks`; the trainer is ``fuzzyrl.trainers.dogged``.
"""

from .arbitration import SOURCES, Source, arbitrate, confidences
from .framework import DoggedLearning, DoggedParams, StepRecord
from .learner import GPLearner, LearnerParams
from .presence import PRESENCE_MODES, KeyPresence, PresenceParams, PresenceSchedule

__all__ = [
    "SOURCES",
    "Source",
    "arbitrate",
    "confidences",
    "DoggedLearning",
    "DoggedParams",
    "StepRecord",
    "GPLearner",
    "LearnerParams",
    "PresenceParams",
    "PresenceSchedule",
    "KeyPresence",
    "PRESENCE_MODES",
]
