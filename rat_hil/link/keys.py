"""Per-robot MAVLink 2 signing keys on the host (`rat-hil pair` writes them, LinkRobot reads them).

A key lives in the user's data directory (platformdirs), one directory per robot, beside the
robot's calibration: ``<data dir>/robots/<robot id, 8 hex digits>/signing.key`` (32 bytes,
mode 0600). ``$RAT_HIL_DATA_DIR`` replaces the data directory (tests, several users on one
machine). The SITL reports robot id 0, so every SITL shares ``robots/00000000``.
"""

from __future__ import annotations

import os
import secrets
import time
from pathlib import Path

from rat_hil.protocol.limits import KEY_LEN

#: MAVLink signing timestamps count 10 us units since 2015-01-01 00:00:00 UTC.
_EPOCH_2015 = 1420070400
DATA_DIR_ENV = "RAT_HIL_DATA_DIR"


def data_dir() -> Path:
    env = os.environ.get(DATA_DIR_ENV)
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_data_dir("rat-hil", appauthor=False))


def robot_dir(robot_id: int) -> Path:
    """Where this host keeps what belongs to one robot (signing key, calibration)."""
    return data_dir() / "robots" / f"{int(robot_id) & 0xFFFFFFFF:08x}"


def key_path(robot_id: int) -> Path:
    return robot_dir(robot_id) / "signing.key"


def load_key(robot_id: int) -> bytes | None:
    """The key this host paired with the robot, or None."""
    path = key_path(robot_id)
    try:
        key = path.read_bytes()
    except FileNotFoundError:
        return None
    if len(key) != KEY_LEN:
        raise ValueError(f"{path} is not a signing key ({len(key)} bytes, expected {KEY_LEN})")
    return key


def save_key(robot_id: int, key: bytes) -> Path:
    """Store a key (owner read/write only), atomically."""
    path = key_path(robot_id)
    return _write_key(path, path.with_suffix(".tmp"), key)


def _write_key(path: Path, tmp: Path, key: bytes) -> Path:
    """Write a key to `tmp` (0600: a secret), then rename it onto `path` (atomic: a reader
    sees the old key or the new one, never half of one)."""
    if len(key) != KEY_LEN:
        raise ValueError(f"a signing key has {KEY_LEN} bytes, got {len(key)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key)
    os.replace(tmp, path)
    return path


def pending_key_path(robot_id: int) -> Path:
    """A new key `rat-hil pair` sent but the robot has not yet proved (key rotation is a
    transaction: signing.key stays the current key until the robot accepted a hello signed
    with the new one)."""
    return robot_dir(robot_id) / "signing.key.new"


def load_pending_key(robot_id: int) -> bytes | None:
    try:
        key = pending_key_path(robot_id).read_bytes()
    except FileNotFoundError:
        return None
    return key if len(key) == KEY_LEN else None


def save_pending_key(robot_id: int, key: bytes) -> Path:
    """Write the pending key (0600, atomically) beside the current one, which stays."""
    path = pending_key_path(robot_id)
    return _write_key(path, path.with_suffix(".new.tmp"), key)


def commit_pending_key(robot_id: int) -> Path:
    """The robot proved the pending key: it becomes the current one (one rename)."""
    final = key_path(robot_id)
    os.replace(pending_key_path(robot_id), final)
    return final


def drop_pending_key(robot_id: int) -> None:
    pending_key_path(robot_id).unlink(missing_ok=True)


def new_key() -> bytes:
    return secrets.token_bytes(KEY_LEN)


def signing_timestamp_now() -> int:
    """The MAVLink signing timestamp of this moment (10 us units since 2015)."""
    return int((time.time() - _EPOCH_2015) * 100_000)


#: RAT_AUTH counters reserved per write of the counter file (docs/can.md)
AUTH_COUNTER_BLOCK = 1024


def auth_counter_path(key: bytes) -> Path:
    """Where this host keeps the CAN link's RAT_AUTH counter of a key (named by a digest of
    the key, not the key)."""
    import hashlib

    return data_dir() / "can-auth" / hashlib.sha256(b"rat-hil can counter" + key).hexdigest()[:16]


def reserve_auth_counters(key: bytes, above: int = 0) -> tuple[int, int]:
    """(first, limit): counters first..limit-1 are this process's to use with `key`; every
    counter an earlier reservation handed out is below first. Persisted before returning, so
    a crash never reuses one (the firmware refuses a counter it has seen)."""
    path = auth_counter_path(key)
    try:
        stored = int(path.read_text().strip() or 0)
    except (OSError, ValueError):
        stored = 0
    first = max(stored, int(above))
    limit = min(first + AUTH_COUNTER_BLOCK, 0xFFFFFFFF)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(f"{limit}\n")
    os.replace(tmp, path)
    return first, limit
