"""The `--link PATH` symlink of a SITL's (or HITL's) pty, removed only by the SITL that made it.

`rat-hil sitl --link /tmp/rat` replaces an old symlink there (a SITL that was killed), so a
newer SITL may own the path while an older one is still running. When the older one stops
it must leave the newer one's link alone: it removes the path only if it is still the very
symlink it made (same inode) and still points at its own pty.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class PtyLink:
    path: Path
    #: the pty the link points at (os.ttyname of the slave side)
    target: str
    #: (st_dev, st_ino) of the symlink itself, from lstat: a replaced link has another inode
    identity: tuple[int, int]

    @classmethod
    def make(cls, path: str | os.PathLike[str], target: str, option: str = "--link") -> PtyLink:
        """Symlink `path` to `target`, replacing an old symlink; FileExistsError for any other
        file there (`option` names the command-line option in the message)."""
        p = Path(path)
        if p.is_symlink():
            p.unlink()
        elif p.exists():
            raise FileExistsError(f"{option} {p}: exists and is not a symlink; not replacing")
        p.symlink_to(target)
        st = os.lstat(p)
        return cls(p, target, (st.st_dev, st.st_ino))

    def is_ours(self) -> bool:
        """Whether the path is still the symlink this made, pointing at our pty."""
        try:
            st = os.lstat(self.path)
            return (st.st_dev, st.st_ino) == self.identity and os.readlink(self.path) == self.target
        except OSError:
            return False

    def remove(self) -> bool:
        """Remove the link if it is still ours (call it while the pty is still open, so no
        other process can hold a pty of the same number); returns whether it removed it."""
        if not self.is_ours():
            return False
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        return True
