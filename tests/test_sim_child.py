"""rat_hil.sim.child: what QEMU's and the Linux port's bridges say when their process ends."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from rat_hil.sim.child import accept_from, exit_text, stop


def child(code: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )


def test_a_process_that_dies_before_connecting_is_explained_by_its_stderr(
    tmp_path: Path,
) -> None:
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(str(tmp_path / "sock"))
    listener.listen(1)
    listener.settimeout(0.05)
    proc = child("import sys; sys.stderr.write('no such board'); sys.exit(3)")
    try:
        with pytest.raises(RuntimeError, match="^the port did not start: no such board$"):
            accept_from(listener, proc, 600.0, "the port")
    finally:
        listener.close()
    assert proc.returncode == 3


def test_exit_text_says_running_then_the_exit_code_of_a_silent_process() -> None:
    proc = child("import sys; sys.exit(4)")
    proc.wait()
    assert exit_text(proc) == "exit 4"
    running = child("import time; time.sleep(600)")
    assert exit_text(running) == "(still running)"
    stop(running)
    assert running.returncode is not None and running.returncode != 0
