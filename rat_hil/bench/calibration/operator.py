"""A scripted operator for the calibration procedures, and the SITL it works on (used by the
tests and by the calibration report, `python -m rat_hil.bench.calibration`).

It "looks at the leg" by reading the twin's truth, the angle each servo is holding (the
slewed set point of the twin's servo, not the loaded joint: a robot on its stand), and
presses keys as a careful human would: one coarse step to see which way the servo turns,
coarse steps while far, fine steps when near, "ok" within half a fine step. It has no other
knowledge of the injected errors.

For the STOP poses (the servo's range) it watches the leg itself, the joint's angle
(Twin.servo_positions, what a human sees): coarse steps in the pose's sense while a step
moves the leg by at least FOLLOW_FRACTION of what the first one did, then fine steps back
until one moves it by half a fine step's worth: ok. On the twin the leg stops following where
the servo's set point does, at the servo's travel end (+-pi/2: the twin clips the command);
no joint of the default ("legacy") legs has a stop inside it (the hips' are at +-1.75 rad, the
reels' at +-1.92).

It "places the robot" (IMU faces, feet lifted, standing) with the SITL's own test stand,
Sitl.hold (SITL-only, no firmware has it): the trunk held still in the air at the
placement's orientation, or back on its feet.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

from calibration.operator import Placement, Pose
from calibration.servos import COARSE_STEP, FINE_STEP, OK
from rat_hil.sim.sitl import Fixture, Sitl, SitlOptions

#: a coarse step that moves the leg by less than this fraction of the first one: at the stop
FOLLOW_FRACTION = 0.25


class ScriptedOperator:
    def __init__(
        self,
        truth: Callable[[], np.ndarray],
        answers: Iterable[bool] = (True, True),
        sitl: Any = None,
        misplace: dict[str, Placement] | None = None,
        leg: Callable[[], np.ndarray] | None = None,
        misjudge: dict[int, float] | None = None,
    ) -> None:
        """sitl: the bridge whose test stand places the robot; misplace: placements done as
        another one (a careless operator: e.g. {"lifted": STANDING}); leg: the joint angles
        watched at the STOP poses (default: sitl's twin's); misjudge: servo -> rad by which
        this operator sees that servo's reference poses wrongly (a leg judged vertical that
        is not)."""
        self.truth = truth
        self.misjudge = misjudge or {}
        self.leg = leg if leg is not None or sitl is None else sitl.twin.servo_positions
        self._stop: dict[tuple[int, str], dict[str, Any]] = {}
        self.answers = list(answers)
        self.sitl = sitl
        self.misplace = misplace or {}
        self.placed: list[str] = []
        self.questions: list[str] = []
        self.said: list[str] = []
        self.presses = 0
        self._gain: dict[int, float] = {}  # servo -> rad per "++" (signed)
        self._last_fine: dict[int, str] = {}  # servo -> its last fine key at this pose
        self._probe: tuple[int, float] | None = None

    def say(self, text: str) -> None:
        self.said.append(text)

    def confirm(self, question: str, idle: Callable[[float], None]) -> bool:
        self.questions.append(question)
        return self.answers.pop(0)

    def key(self, servo: int, name: str, pose: Pose, idle: Callable[[float], None]) -> str:
        if pose.stop:
            return self._stop_key(servo, pose)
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
        target = pose.angle_rad + self.misjudge.get(servo, 0.0)
        steps = (target - q) / fine  # signed, in "+" presses
        if abs(steps) >= COARSE_STEP / FINE_STEP:
            return self._press("++" if steps > 0 else "--")
        if abs(steps) >= 0.5:
            key = "+" if steps > 0 else "-"
            # a fine step finer than the pulse's 1 us (a table of fewer than 800 us per pi/2)
            # cannot always land within half of it: back and forth, it is as near as it gets
            if self._last_fine.get(servo) == {"+": "-", "-": "+"}[key]:
                self._last_fine.pop(servo)
                return OK
            self._last_fine[servo] = key
            return self._press(key)
        self._last_fine.pop(servo, None)
        return OK

    def _stop_key(self, servo: int, pose: Pose) -> str:
        if self.leg is None:
            raise RuntimeError("this ScriptedOperator has no leg to watch for the STOP poses")
        q = float(self.leg()[servo])
        st = self._stop.get((servo, pose.name))
        if st is None:  # which way does it turn?
            self._stop[(servo, pose.name)] = {"q": q, "phase": "probe"}
            return self._press("++")
        dq, st["q"] = q - st["q"], q
        if st["phase"] == "probe":
            if abs(dq) < 1e-4:  # not moving on the first step: already at that stop
                st["phase"], st["step"], st["out"] = "back", 0.0, "++"
                return self._press("-")
            st["out"] = "++" if dq * pose.stop > 0 else "--"
            st["step"], st["phase"] = abs(dq), "out"
            return self._press(st["out"])
        back = "-" if st["out"] == "++" else "+"
        if st["phase"] == "out":
            if dq * pose.stop >= FOLLOW_FRACTION * st["step"]:
                return self._press(st["out"])  # still following
            st["phase"] = "back"
            return self._press(back)
        if abs(dq) >= 0.5 * st["step"] * FINE_STEP / COARSE_STEP:
            return OK  # it moves again: just inside the stop
        return self._press(back)

    def place(self, placement: Placement, idle: Callable[[float], None]) -> None:
        if self.sitl is None:
            raise RuntimeError("this ScriptedOperator has no SITL to place the robot with")
        self.placed.append(placement.name)
        p = self.misplace.get(placement.name, placement)
        self.sitl.hold(Fixture.facing(p.up) if p.lifted else None)

    def _press(self, key: str) -> str:
        self.presses += 1
        return key


@contextlib.contextmanager
def sitl_in_thread(bridge: type = Sitl, **options: Any) -> Iterator[tuple[Any, str, list[dict]]]:
    """The SITL (or, bridge=rat_hil.sim.hitl.Hitl, the HITL) in this process (its twin is the
    truth the operator looks at), on its pty."""
    events: list[dict] = []
    sitl = bridge(SitlOptions(terrain="plane", **options), on_event=events.append)
    path = sitl.open_pty()
    thread = threading.Thread(target=sitl.run, daemon=True)
    thread.start()
    try:
        yield sitl, path, events
    finally:
        sitl.stop()
        thread.join(10)
        sitl.close()
