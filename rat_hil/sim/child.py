"""The firmware's own process beside the twin (QEMU for the board image, ratfw-linux for the
Linux port): accepting its socket while it starts, its exit explained by its stderr, and
stopping it."""

from __future__ import annotations

import socket
import subprocess
import time


def exit_text(proc: subprocess.Popen[bytes]) -> str:
    """The end of a finished process's stderr (its exit code when it wrote nothing), for an
    error message; "(still running)" while it runs (reading its stderr would block)."""
    if proc.poll() is None or proc.stderr is None:
        return "(still running)"
    text = proc.stderr.read().decode(errors="replace")[-2000:]
    return text or f"exit {proc.returncode}"


def accept_from(
    listener: socket.socket, proc: subprocess.Popen[bytes], timeout_s: float, what: str
) -> socket.socket:
    """The connection the starting process makes to `listener` (which has a short accept
    timeout, so that a process that died or hangs is noticed); RuntimeError "WHAT did not
    start" after timeout_s or once it exited."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            conn, _ = listener.accept()
            return conn
        except TimeoutError:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{what} did not start: {exit_text(proc)}") from None


def stop(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM (the process shuts down cleanly: outputs off, files stored), SIGKILL after 5 s."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
