"""P1: an on-line GA fuzzy classifier system that learns a hierarchical fuzzy controller.

* :mod:`.hflc` -- P1's HFLC and its sensor layout (defined once);
* :mod:`.blame` -- eq 3-6 shares, blame and fitness, the sensor-narrowed direction, eq 10;
* :mod:`.memory` -- the long-term memory of rule chunks;
* :mod:`.learner` -- :class:`OnlineFCS`, the learning cycle as a batched state machine.
"""

from .hflc import P1_BEHAVIOUR_SENSORS, P1_BEHAVIOURS, P1_LEARNED, P1_SENSORS, P1_SONARS, p1_hflc
from .learner import DONE, FCSParams, Observation, OnlineFCS

__all__ = [
    "P1_BEHAVIOUR_SENSORS",
    "P1_BEHAVIOURS",
    "P1_LEARNED",
    "P1_SENSORS",
    "P1_SONARS",
    "p1_hflc",
    "DONE",
    "FCSParams",
    "Observation",
    "OnlineFCS",
]
