r"""When the demonstrator is present: schedules for runs without a person, and a key toggle.

P3's teacher is a hand-coded controller whose *presence* a person toggles. Without a person,
:class:`PresenceSchedule` stands in for one, per robot and batched *(choice: P3 describes a
person, not a rule)*:

* present for the first ``initial_steps`` steps of the session (the first demonstration);
* then absent, and called back by the robot: when the learner has requested a demonstration
  (default in control, learner below the default's confidence) on ``request_delay`` consecutive
  steps, the teacher comes for ``demo_steps`` steps (the person's reaction time, then a short
  demonstration);
* optionally the person also corrects errant behaviour (P3 §IV-C, D: "the user reactivated the
  teacher to correct these mistakes"): with ``correct_threshold > 0`` the teacher also comes
  after ``request_delay`` consecutive steps on which the executed output differed from what the
  teacher would have done by more than the threshold (RMS over the outputs);
* ``budget_steps`` caps the teacher's total presence per robot (0: no cap), so that two
  conditions can be compared at the same teacher budget.

:class:`KeyPresence` is the person: a key on a text stream (a terminal, or a pipe in tests)
toggles the teacher's presence for every robot; read at most one key per step, so a piped
string is a deterministic schedule (``"t...t"``: present at step 0, absent from step 4).

>>> import torch
>>> s = PresenceSchedule(2, PresenceParams(initial_steps=2, request_delay=1, demo_steps=3))
>>> seen = []
>>> for t in range(7):
...     seen.append(s.present.tolist())
...     _ = s.update(request=torch.tensor([t == 3, False]))
>>> [p[0] for p in seen], s.demos.tolist(), s.used.tolist()
([True, True, False, False, True, True, True], [2, 1], [5, 2])
"""

from __future__ import annotations

import os
import select
import sys
from dataclasses import dataclass
from typing import TextIO

import torch
from torch import Tensor

from fuzzyrl.config import check_choice, check_range

__all__ = ["PresenceParams", "PresenceSchedule", "KeyPresence", "PRESENCE_MODES"]

PRESENCE_MODES = ("schedule", "always", "never", "keys")


@dataclass
class PresenceParams:
    """The stand-in person (see the module docstring; every rule here is *(choice)*)."""

    mode: str = "schedule"
    """'schedule' (initial, then on request / correction), 'always', 'never', or 'keys' (a
    person toggles presence with a key on stdin)"""
    initial_steps: int = 300
    """steps the teacher is present at the start of the session"""
    request_delay: int = 15
    """consecutive request (or error) steps before the teacher comes (the person's reaction)"""
    demo_steps: int = 60
    """length of a demonstration given on request"""
    budget_steps: int = 0
    """total teacher steps per robot (0: no cap)"""
    correct_threshold: float = 0.0
    """> 0: the teacher also comes to correct outputs this far (RMS) from its own"""
    toggle_key: str = "t"
    """keys mode: the key that toggles presence ('q' ends the session)"""

    def __post_init__(self):
        check_choice("mode", self.mode, PRESENCE_MODES)
        for k in ("initial_steps", "demo_steps", "budget_steps"):
            check_range(k, getattr(self, k), 0, 10**9)
        check_range("request_delay", self.request_delay, 0, 10**9)
        check_range("correct_threshold", self.correct_threshold, 0.0, 100.0)
        if len(self.toggle_key) != 1 or self.toggle_key in "q\n":
            from fuzzyrl.config import ConfigError

            raise ConfigError(f"toggle_key: {self.toggle_key!r} must be one character other than 'q' or newline")


class PresenceSchedule:
    """Batched presence of ``P`` teachers. State: ``present [P]`` (for the coming step),
    ``left [P]`` steps of the current demonstration, ``waiting [P]`` consecutive request or error
    steps, ``used [P]`` teacher steps so far, ``demos [P]`` demonstrations started."""

    def __init__(self, num: int, params: PresenceParams | None = None, device: torch.device | str = "cpu"):
        self.params = p = params or PresenceParams()
        z = dict(dtype=torch.long, device=device)
        init = {"always": 1, "never": 0}.get(p.mode, int(p.initial_steps > 0))
        cap = p.initial_steps if p.budget_steps == 0 else min(p.initial_steps, p.budget_steps)
        self.left = torch.full((num,), cap if p.mode == "schedule" else 0, **z)
        self.present = torch.full((num,), bool(init) and (p.mode != "schedule" or cap > 0), dtype=torch.bool,
                                  device=device)
        self.waiting = torch.zeros(num, **z)
        self.used = torch.zeros(num, **z)
        self.demos = self.present.long().clone()

    def budget_left(self) -> Tensor:
        """``[P]`` teacher steps still available (a large number without a cap)."""
        b = self.params.budget_steps
        return (b - self.used) if b > 0 else torch.full_like(self.used, 1 << 40)

    def update(self, request: Tensor, error: Tensor | None = None) -> Tensor:
        """After a step: ``request [P]`` the learner asked for a demonstration, ``error [P]``
        the executed output was wrong (for corrections). Returns ``present [P]`` for the next step."""
        p = self.params
        self.used += self.present.long()
        if p.mode in ("always", "never", "keys"):
            if p.mode == "always" and p.budget_steps > 0:
                self.present = self.budget_left() > 0
            return self.present
        was = self.present
        self.left = (self.left - was.long()).clamp_min(0)
        self.present = was & (self.left > 0)
        call = request.clone()
        if error is not None and p.correct_threshold > 0:
            call |= error
        # only steps the teacher missed count toward calling it
        self.waiting = torch.where(call & ~was, self.waiting + 1, torch.zeros_like(self.waiting))
        room = self.budget_left()
        start = ~self.present & (self.waiting >= max(p.request_delay, 1)) & (room > 0) & (p.demo_steps > 0)
        self.left = torch.where(start, torch.minimum(room, torch.full_like(room, p.demo_steps)), self.left)
        self.present = self.present | start
        self.demos += start.long()
        self.waiting = torch.where(start, torch.zeros_like(self.waiting), self.waiting)
        return self.present

    def state_dict(self) -> dict:
        return {k: getattr(self, k).clone() for k in ("present", "left", "waiting", "used", "demos")}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            setattr(self, k, v.clone())


class KeyPresence(PresenceSchedule):
    """A person at a terminal: each ``toggle_key`` read from ``stream`` toggles the teacher for
    every robot; ``q`` ends the session (:attr:`quit`). One key per :meth:`poll`, never
    blocking: on a terminal the keys pressed since the last step (cbreak mode), from a pipe the
    next character. Requests are shown on ``out`` as they start (P3's robot signals them)."""

    def __init__(self, num: int, params: PresenceParams | None = None, *, stream: TextIO | None = None,
                 out: TextIO | None = None, present: bool = True, device: torch.device | str = "cpu"):
        params = params or PresenceParams(mode="keys")
        super().__init__(num, PresenceParams(**{**params.__dict__, "mode": "keys"}), device)
        self.present = torch.full((num,), present, dtype=torch.bool, device=device)
        self.demos = self.present.long().clone()
        self.stream = sys.stdin if stream is None else stream
        self.out = sys.stderr if out is None else out
        self.quit = False
        self.keys = 0
        self._asking = torch.zeros(num, dtype=torch.bool, device=device)
        self._tty = None
        try:
            fd = self.stream.fileno()
        except (AttributeError, OSError, ValueError):
            fd = None
        self._fd = fd
        if fd is not None and os.isatty(fd):
            import termios
            import tty

            self._tty = termios.tcgetattr(fd)
            tty.setcbreak(fd)

    def poll(self) -> str | None:
        """The next key, or None when none is waiting (or at end of input)."""
        if self.quit:
            return None
        if self._fd is not None:
            ready, _, _ = select.select([self._fd], [], [], 0)
            if not ready:
                return None
            ch = os.read(self._fd, 1).decode(errors="replace")
        else:
            ch = self.stream.read(1)
        return ch or None

    def update(self, request: Tensor, error: Tensor | None = None) -> Tensor:
        self.used += self.present.long()
        new = request & ~self._asking
        if bool(new.any()):
            ids = new.nonzero().squeeze(-1).tolist()
            print(f"[dogged] demonstration requested by robot(s) {ids[:8]}{' ...' if len(ids) > 8 else ''} "
                  f"(press {self.params.toggle_key!r})", file=self.out, flush=True)
        self._asking = request.clone()
        ch = self.poll()
        if ch == "q":
            self.quit = True
        elif ch == self.params.toggle_key:
            self.keys += 1
            self.present = ~self.present
            self.demos += self.present.long()
            print(f"[dogged] teacher {'present' if bool(self.present[0]) else 'absent'}", file=self.out, flush=True)
        return self.present

    def close(self) -> None:
        """Give the terminal back its mode."""
        if self._tty is not None:
            import termios

            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._tty)
            self._tty = None
