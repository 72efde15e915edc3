"""The link's wire clock (rat_hil.robot.capabilities.WireTiming): a transport wrapper that
timestamps the bytes in and the first bytes out after mark(), and runs deferred work while
LinkRobot waits for the firmware. A LinkRobot built timed (from_port(timed=True)) has it."""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from rat_hil.link.transport import Transport, TransportWrapper


class TimedTransport(TransportWrapper):
    """Delegates to a transport and timestamps reads with data and the first write after
    mark(): the host's side of the deadline (state bytes in -> action bytes out).

    It also runs `pending` work (telemetry writes) at the start of a read: LinkRobot.step
    writes the action and then reads while the firmware runs the cluster, so the log of the
    previous cluster is written in that wait instead of delaying the next action.
    """

    def __init__(self, inner: Transport) -> None:
        super().__init__(inner)
        self.last_rx = math.nan  # perf_counter of the newest read that returned bytes
        self.first_tx = math.nan  # perf_counter of the first write after mark()
        self._marked = False
        self.pending: deque[Callable[[], Any]] = deque()
        self.pending_error: Exception | None = None  # the first failure of pending work
        self.pending_s: list[float] = []  # time of each batch of pending work run in a read

    def run_pending(self) -> None:
        t0 = time.perf_counter()
        ran = bool(self.pending)
        while self.pending:
            work = self.pending.popleft()
            try:
                work()
            except Exception as exc:  # noqa: BLE001 - reported by the session after the step
                if self.pending_error is None:
                    self.pending_error = exc
        if ran:
            self.pending_s.append(time.perf_counter() - t0)

    def mark(self) -> None:
        self._marked = True
        self.first_tx = math.nan

    def read(self, timeout_s: float) -> bytes:
        if self.pending:
            self.run_pending()
        data = self.inner.read(timeout_s)
        if data:
            self.last_rx = time.perf_counter()
        return data

    def write(self, data: bytes) -> None:
        if self._marked:
            self._marked = False
            self.first_tx = time.perf_counter()
        self.inner.write(data)
