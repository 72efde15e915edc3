"""Opening a `--port` and saying why it did not open: one path for every verb that talks to a
robot (deploy, pair and run --backend link: open_robot), so a fault gives the same exit code
and message in each (docs/deploy.md, "Exit codes"):

- a port string no transport takes, a dead `rat-hil sitl --link` symlink: exit 2;
- a missing device, no permission, a busy port, a file that is not a tty: exit 3.

The busy-port message names the processes that hold the port, not the SITL that serves it.
"""

from __future__ import annotations

import errno
import glob
import os
import re
import stat
from collections.abc import Callable, Sequence
from pathlib import Path

from rat_hil.core.exits import EXIT_PORT, EXIT_USAGE, DeployError
from rat_hil.link.errors import LinkError
from rat_hil.link.transport import split_port
from rat_hil.robot.base import Robot
from rat_hil.robot.factory import robot_for

#: a holder's command line is cut at a word boundary past this many characters
COMMAND_CHARS = 120


def serial_devices() -> list[str]:
    return sorted(glob.glob("/dev/ttyUSB*") + glob.glob("/dev/ttyACM*"))


def command_line(argv: Sequence[str], limit: int = COMMAND_CHARS) -> str:
    """A process's argv as a person reads it: programs by their name, not their path; a Python
    script run by the interpreter (a venv's `rat-hil`) as the script; whole words only."""
    words = [w for w in argv if w]
    if not words:
        return "?"
    if len(words) > 1 and Path(words[0]).name.startswith("python") and words[1][:1] != "-":
        words = words[1:]  # `python .../bin/rat-hil deploy ...` is `rat-hil deploy ...`
    words[0] = Path(words[0]).name
    text = " ".join(words)
    if len(text) > limit:
        cut = text.rfind(" ", 0, limit)
        text = text[: cut if cut > 0 else limit] + " ..."
    return text


def _pty_index(path: str) -> int | None:
    """N of a pty slave /dev/pts/N, else None."""
    m = re.fullmatch(r"/dev/pts/(\d+)", path)
    return int(m.group(1)) if m else None


def _serves_pty(pid_dir: Path, index: int) -> bool:
    """Whether the process holds the master side of /dev/pts/<index>: the SITL or HITL (or any
    emulator) that serves the port, which is not a holder to close."""
    try:
        fds = list((pid_dir / "fd").iterdir())
    except OSError:
        return False
    for fd in fds:
        try:
            if os.path.basename(os.readlink(fd)) != "ptmx":
                continue
            info = (pid_dir / "fdinfo" / fd.name).read_text()
        except OSError:
            continue
        if re.search(rf"^tty-index:\s*{index}$", info, re.MULTILINE):
            return True
    return False


def port_holders(port: str, proc: Path = Path("/proc")) -> list[str]:
    """'PID (command)' of the other processes that have `port` open (best effort, no lsof
    needed), without the one serving it when it is a pty (its master side: the SITL)."""
    try:
        target = os.path.realpath(port)
    except OSError:
        return []
    index = _pty_index(target)
    me = os.getpid()
    out = []
    for fd_dir in sorted(proc.glob("[0-9]*/fd"), key=lambda d: int(d.parent.name)):
        pid = int(fd_dir.parent.name)
        if pid == me:
            continue
        try:
            holds = any(_readlink(fd) == target for fd in fd_dir.iterdir())
        except OSError:
            continue
        if not holds or (index is not None and _serves_pty(fd_dir.parent, index)):
            continue
        try:
            argv = (fd_dir.parent / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            argv = []
        out.append(f"{pid} ({command_line(argv)})")
    return out


def _readlink(path: Path) -> str:
    try:
        return os.readlink(path)
    except OSError:
        return ""


def dead_link_error(port: str) -> DeployError | None:
    """The exit-2 refusal of a port that is a symlink to nothing: what `rat-hil sitl --link`
    leaves behind when the SITL was killed (SIGKILL skips its cleanup). None otherwise."""
    if not os.path.islink(port) or os.path.exists(port):
        return None
    try:
        target = os.readlink(port)
    except OSError:
        target = "?"
    return DeployError(
        EXIT_USAGE,
        f"{port!r} is a dead SITL link: a symlink to {target}, which no longer exists (the "
        f"`rat-hil sitl --link {port}` that made it has stopped). Start the SITL again "
        f"(`rat-hil sitl --link {port}` replaces the old link) or give the robot's port",
        "dead link",
    )


def port_error(port: str, exc: BaseException) -> DeployError:
    """The exit-3 message for a port that did not open (the transport's error and its cause)."""
    cause = exc.__cause__ or exc
    code = getattr(cause, "errno", None)
    text = f"{exc} {cause}"
    if "no such CAN interface" in text:  # (socketcan://: no device file to list)
        return DeployError(EXIT_PORT, str(exc), "port missing")
    if code == errno.ENOENT or "No such file" in text or "no such port" in text:
        devices = serial_devices()
        found = (
            "serial devices present: " + ", ".join(devices)
            if devices
            else "no /dev/ttyUSB* or /dev/ttyACM* device is present"
        )
        return DeployError(
            EXIT_PORT,
            f"no such port {port!r} ({found}). Is the robot plugged in and powered "
            "(`dmesg | tail` shows the adapter)? For the SITL give the path that "
            "`rat-hil sitl` printed.",
            "port missing",
        )
    if code == errno.EACCES or code == errno.EPERM or "Permission denied" in text:
        owner = ""
        try:
            st = os.stat(port)
            import grp
            import pwd

            owner = (
                f" (owned by {pwd.getpwuid(st.st_uid).pw_name}:"
                f"{grp.getgrgid(st.st_gid).gr_name}, mode {stat.filemode(st.st_mode)})"
            )
        except (OSError, KeyError):
            pass
        return DeployError(
            EXIT_PORT,
            f"permission denied opening {port!r}{owner}. Serial ports belong to the dialout "
            "group: sudo usermod -aG dialout $USER, then log out and in again (or run "
            "`newgrp dialout`); `id` shows your groups.",
            "port permission",
        )
    if code in (errno.EBUSY, errno.EAGAIN) or "lock" in text or "busy" in text:
        holders = port_holders(port)
        who = ("held by PID " + "; PID ".join(holders)) if holders else "held by another program"
        return DeployError(
            EXIT_PORT,
            f"port {port!r} is busy: {who}. Close it (a second rat-hil, a serial console, "
            f"ModemManager?); `lsof {port}` or `fuser -v {port}` shows who holds it.",
            "port busy",
        )
    if code == errno.ENOTTY or "Inappropriate ioctl" in text:
        return DeployError(
            EXIT_PORT,
            f"{port!r} is not a serial port (not a tty): give the robot's serial device or the "
            "pty path that `rat-hil sitl` printed",
            "port error",
        )
    return DeployError(EXIT_PORT, f"cannot open port {port!r}: {cause}", "port error")


def dead_port_error(port: str) -> DeployError | None:
    """dead_link_error of a whole --port string: a serial path (bare or serial://) that is a
    dead SITL link; None for any other port (a URL has no symlink to go dead)."""
    scheme, path = split_port(port)
    return dead_link_error(path) if scheme == "serial" else None


def _open_checked(port: str, open_channel: Callable[[], None]) -> None:
    """Refuse a dead SITL link (exit 2), then open the channel; a port that does not open is
    port_error's DeployError (exit 3)."""
    dead = dead_port_error(port)
    if dead is not None:
        raise dead
    try:
        open_channel()
    except LinkError as exc:
        raise port_error(port, exc) from exc


def open_robot(port: str, **options: object) -> Robot:
    """The robot a --port string names (rat_hil.robot.factory.robot_for, `options` to its
    backend), its channel opened but not yet talked to; or DeployError with its exit code and
    the message that says what to do (exit 2: no backend takes the string, bad options, a dead
    SITL link; exit 3: the port does not open)."""
    try:
        robot = robot_for(port, **options)  # the port string picks the backend
    except (LinkError, ValueError) as exc:
        raise DeployError(EXIT_USAGE, str(exc), "usage") from exc
    _open_checked(port, robot.open)
    return robot
