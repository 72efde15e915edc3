"""Waiting for what a test waits for (issue 27 item 8): a bounded poll on a condition, and a
marker that settles the SITL's event stream, in place of a sleep that hopes it was long
enough. The bounds are hang guards, never what a test asserts."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, TypeVar

from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

T = TypeVar("T")

#: the start-pose seed of the marker's episode (no test draws one with it)
MARK_SEED = 0x5EED


def until(get: Callable[[], T], what: str, timeout_s: float = 30.0, every_s: float = 0.05) -> T:
    """get()'s first truthy value; AssertionError naming `what` (and the last value) if none
    comes within timeout_s."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = get()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s:g} s (last: {value!r})")
        time.sleep(every_s)  # (the poll's pace, not a wait for the condition)


def events_before_mark(sitl: SitlProcess, after: int, port: str | None = None) -> list[Any]:
    """The SITL's events from index `after` that came before a marker of our own: a session
    that arms with MARK_SEED (its ARMED, then its "episode" event) and disarms. The SITL
    reports in the order it acted, so everything it did before the marker is in the list,
    whatever the pipe's delay. The marker's own events are left out; when this returns the
    SITL is DISARMED and its event stream has caught up."""
    with LinkRobot(port or sitl.port) as robot:
        robot.reset(seed=MARK_SEED)
    mark = sitl.wait_event(
        lambda e: e["event"] == "episode" and e.get("seed") == MARK_SEED, 10.0, after=after
    )
    k = next(i for i, e in enumerate(sitl.events) if e is mark)
    sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 10.0, after=k)
    before = sitl.events[after:k]
    # the marker's ARMED is the last state change before its episode
    (armed_at,) = [i for i, e in enumerate(before) if e["event"] == "state"][-1:]
    assert before[armed_at]["state"] == "ARMED", before[armed_at]
    return before[:armed_at] + before[armed_at + 1 :]
