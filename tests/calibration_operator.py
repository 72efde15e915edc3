"""A scripted operator for the calibration procedures (a test helper, not part of rat-hil).

It "looks at the leg" by reading the twin's truth, the angle each servo is holding (the
slewed set point of the twin's servo, not the loaded joint: a robot on its stand), and
presses keys as a careful human would: one coarse step to see which way the servo turns,
coarse steps while far, fine steps when near, "ok" within half a fine step. It has no other
knowledge of the injected errors.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

from calibration.servos import COARSE_STEP, FINE_STEP, OK, Pose
from rat_hil.sitl import Sitl, SitlOptions


class ScriptedOperator:
    def __init__(self, truth: Callable[[], np.ndarray], answers: Iterable[bool] = (True, True)):
        self.truth = truth
        self.answers = list(answers)
        self.questions: list[str] = []
        self.said: list[str] = []
        self.presses = 0
        self._gain: dict[int, float] = {}  # servo -> rad per "++" (signed)
        self._probe: tuple[int, float] | None = None

    def say(self, text: str) -> None:
        self.said.append(text)

    def confirm(self, question: str, idle: Callable[[float], None]) -> bool:
        self.questions.append(question)
        return self.answers.pop(0)

    def key(self, servo: int, name: str, pose: Pose, idle: Callable[[float], None]) -> str:
        q = float(self.truth()[servo])
        if servo not in self._gain:
            if self._probe is None or self._probe[0] != servo:
                self._probe = (servo, q)
                return self._press("++")  # which way does it turn?
            dq = q - self._probe[1]
            if abs(dq) < 1e-4:  # not moving (at a stop): see once more
                self._probe = None
                return self._press("--")
            self._gain[servo] = dq
            self._probe = None
        fine = self._gain[servo] * FINE_STEP / COARSE_STEP  # rad per "+"
        steps = (pose.angle_rad - q) / fine  # signed, in "+" presses
        if abs(steps) >= COARSE_STEP / FINE_STEP:
            return self._press("++" if steps > 0 else "--")
        if abs(steps) >= 0.5:
            return self._press("+" if steps > 0 else "-")
        return OK

    def _press(self, key: str) -> str:
        self.presses += 1
        return key


@contextlib.contextmanager
def sitl_in_thread(**options: Any) -> Iterator[tuple[Sitl, str, list[dict]]]:
    """The SITL in this process (its twin is the truth the operator looks at), on its pty."""
    events: list[dict] = []
    sitl = Sitl(SitlOptions(terrain="plane", **options), on_event=events.append)
    path = sitl.open_pty()
    thread = threading.Thread(target=sitl.run, daemon=True)
    thread.start()
    try:
        yield sitl, path, events
    finally:
        sitl.stop()
        thread.join(10)
        sitl.close()
