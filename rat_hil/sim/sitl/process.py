"""`rat-hil sitl --events` (or `rat-hil hitl`) as a child process: its pty path and its JSON
events read in threads, for tests, benchmarks and scripts."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable

from rat_hil.sim.sitl.options import Event


class SitlProcess:
    """`rat-hil sitl --events` as a child process (tests, benchmarks, scripts).

    with SitlProcess("plane") as sitl:
        robot = LinkRobot(sitl.path).connect()
        ...
        sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED")
    """

    #: the rat-hil verb it runs (rat_hil.sim.hitl.HitlProcess: "hitl")
    verb = "sitl"

    def __init__(
        self,
        terrain: str = "plane",
        *args: str,
        link: str | None = None,
        start_timeout_s: float = 60.0,
    ) -> None:
        self.argv = [
            sys.executable,
            "-m",
            "rat_hil.cli.main",
            self.verb,
            "--terrain",
            terrain,
            "--events",
            *args,
        ]
        if link is not None:
            self.argv += ["--link", str(link)]
        self.start_timeout_s = start_timeout_s
        #: the SITL's CAN link (--can): the host's port is slcan://<pty>
        self.can = "--can" in args
        self.path = ""
        self.events: list[Event] = []
        self.stderr: list[str] = []
        self._cond = threading.Condition()
        self.proc: subprocess.Popen[str] | None = None

    @property
    def port(self) -> str:
        """The --port a host gives for this SITL (the pty, or slcan://pty with --can)."""
        return f"slcan://{self.path}" if self.can else self.path

    def __enter__(self) -> SitlProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> str:
        self.proc = subprocess.Popen(
            self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1
        )
        threading.Thread(target=self._read_stdout, daemon=True).start()
        threading.Thread(target=self._read_stderr, daemon=True).start()
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self.path or self.proc.poll() is not None, self.start_timeout_s
            )
        if not self.path:
            self.stop()
            raise RuntimeError(
                f"{self.verb} did not start (ok={ok}): {''.join(self.stderr)[-2000:]}"
            )
        return self.path

    def _read_stdout(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.strip()
            with self._cond:
                if not self.path and line and not line.startswith("{"):
                    self.path = line
                elif line.startswith("{"):
                    self.events.append(json.loads(line))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def _read_stderr(self) -> None:
        assert self.proc is not None and self.proc.stderr is not None
        for line in self.proc.stderr:
            self.stderr.append(line)

    def wait_event(
        self, accept: Callable[[Event], bool], timeout_s: float = 5.0, after: int = 0
    ) -> Event:
        """The first event (from index `after`) that `accept`s; TimeoutError if none comes."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for event in self.events[after:]:
                    if accept(event):
                        return event
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(
                        f"no such {self.verb} event within {timeout_s} s; events: "
                        f"{self.events[-5:]}"
                    )
                self._cond.wait(left)

    def signal(self, sig: int) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)

    def unplug(self) -> None:
        """Pull the cable: SIGUSR1 makes the SITL close its pty (the firmware runs on)."""
        self.signal(signal.SIGUSR1)

    def stop(self, timeout_s: float = 10.0) -> int | None:
        proc = self.proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout_s)
        return proc.returncode
