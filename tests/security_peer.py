"""A second process on the robot's port: writes the given MAVLink frames (hex, one per line on
stdin) into the pty, `interval` seconds apart, `repeat` times over. The frames are made by the
test with pymavlink's generated rat_hil dialect; this process only has the port, like any
other program on the machine would (tests/test_security.py)."""

from __future__ import annotations

import os
import sys
import time


def main() -> int:
    path, interval, repeat = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    frames = [bytes.fromhex(line.strip()) for line in sys.stdin if line.strip()]
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)  # a second open of the pty, never read
    try:
        for _ in range(repeat):
            for frame in frames:
                os.write(fd, frame)
                if interval > 0:
                    time.sleep(interval)
    finally:
        os.close(fd)
    return 0


if __name__ == "__main__":
    sys.exit(main())
