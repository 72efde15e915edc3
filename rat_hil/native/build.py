"""Building libratfw (the firmware core for the host, firmware/ports/host) with the firmware's
CMake, and where the builds go.

Finding the library, in this order (ensure_built):
  1. ``$RATFW_LIB``: path of a libratfw.so to use as is;
  2. in a source checkout (``firmware/`` beside the package, also an editable install):
     ``firmware/build/pylib/lib/libratfw.so``, built on demand with cmake (Release, tests off)
     when it is missing or older than the firmware sources;
  3. an installed package: ``rat_hil/_native/libratfw.so``, built by the wheel build
     (scikit-build-core runs firmware/CMakeLists.txt at ``pip install`` time).
  Nothing is ever built into site-packages at run time: builds of an installed package (the
  on-board-policy variants below) go to the user's cache directory (platformdirs), from the
  firmware sources the wheel carries in ``rat_hil/_native/firmware``. A build needs cmake, a C
  compiler and pymavlink (mavgen runs with the Python that runs this module).

A firmware with an on-board policy (autonomous mode) is a separate library:
``ensure_built(policy_dir=DIR)`` builds ``<build root>/pylib-policy-<hash>/`` with
``-DRATFW_WITH_POLICY=ON -DRATFW_POLICY_DIR=DIR`` (DIR: the output of ``rat-hil export ... --c``)
and ``Firmware(lib_path=...)`` (rat_hil.native.firmware) runs it. cmake_build builds the
firmware tree for the tests, tools and benchmarks.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1]
REPO_ROOT = PACKAGE_DIR.parent
#: what the wheel build installs: libratfw.so and a copy of the firmware sources
NATIVE_DIR = PACKAGE_DIR / "_native"
INSTALLED_LIB = NATIVE_DIR / "libratfw.so"
#: a source checkout (or an editable install of one) builds from its own firmware/ tree
SOURCE_CHECKOUT = (REPO_ROOT / "firmware" / "CMakeLists.txt").is_file()
FIRMWARE_DIR = REPO_ROOT / "firmware" if SOURCE_CHECKOUT else NATIVE_DIR / "firmware"
#: the Cortex-M4F cross compiler and the firmware's CMake toolchain file for it
CROSS_GCC = "arm-none-eabi-gcc"
ARM_TOOLCHAIN_FILE = FIRMWARE_DIR / "cmake" / "arm-none-eabi.cmake"
#: the emulator of the QEMU board port (ports/qemu-netduinoplus2) and its machine
QEMU = "qemu-system-arm"
QEMU_MACHINE = "netduinoplus2"


def _build_root() -> Path:
    """Where libratfw builds go: firmware/build in a checkout, else the user's cache."""
    if SOURCE_CHECKOUT:
        return FIRMWARE_DIR / "build"
    import platformdirs

    from rat_hil.core.version import __version__

    return Path(platformdirs.user_cache_dir("rat-hil")) / f"firmware-{__version__}"


BUILD_ROOT = _build_root()
BUILD_DIR = BUILD_ROOT / "pylib"
LIB_PATH = BUILD_DIR / "lib" / "libratfw.so"


def _sources(policy_dir: Path | None = None) -> list[Path]:
    protocol = FIRMWARE_DIR / "protocol"
    files = [
        FIRMWARE_DIR / "CMakeLists.txt",
        *sorted(protocol.glob("*.xml")),
        *sorted(protocol.glob("*.dbc")),
    ]
    subs = ["core", "ports/host"] + (["policy"] if policy_dir is not None else [])
    for sub in subs:
        files += [p for p in (FIRMWARE_DIR / sub).rglob("*") if p.suffix in (".c", ".h", ".txt")]
    if policy_dir is not None:
        files += [Path(policy_dir) / "policy.c", Path(policy_dir) / "policy.h"]
    return files


def _stale(lib: Path, policy_dir: Path | None = None) -> bool:
    if not lib.is_file():
        return True
    built = lib.stat().st_mtime
    return any(p.stat().st_mtime > built for p in _sources(policy_dir) if p.is_file())


@contextlib.contextmanager
def exclusive_lock(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on the file `path` (created): one process at a time builds or
    generates what it guards (parallel test workers, two SITLs started together)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def dir_lock(directory: Path) -> contextlib.AbstractContextManager[None]:
    """exclusive_lock on `.<name>.lock` beside `directory`."""
    return exclusive_lock(directory.parent / f".{directory.name}.lock")


def policy_build_dir(policy_dir: str | os.PathLike[str]) -> Path:
    """Build directory of the libratfw that carries the policy in policy_dir (by content)."""
    import hashlib

    d = Path(policy_dir)
    missing = [n for n in ("policy.c", "policy.h") if not (d / n).is_file()]
    if missing:
        raise FileNotFoundError(
            f"{d}: no {', '.join(missing)}; generate the policy's C with "
            "`rat-hil export POLICY.onnx --c DIR` "
            "(or python -m rat_hil.policy.to_c POLICY.onnx DIR)"
        )
    h = hashlib.sha256((d / "policy.c").read_bytes() + (d / "policy.h").read_bytes())
    return BUILD_ROOT / f"pylib-policy-{h.hexdigest()[:12]}"


def build(build_dir: Path = BUILD_DIR, quiet: bool = True, policy_dir: Path | None = None) -> Path:
    """Configure and build libratfw with cmake (with policy_dir: an on-board policy, autonomous
    mode); returns the library path."""
    cmake = shutil.which("cmake")
    if cmake is None:
        raise RuntimeError("cmake not found: needed to build the firmware library libratfw")
    build_dir.mkdir(parents=True, exist_ok=True)
    out = subprocess.DEVNULL if quiet else None
    cmds = [
        [
            cmake,
            "-S",
            str(FIRMWARE_DIR),
            "-B",
            str(build_dir),
            "-DCMAKE_BUILD_TYPE=Release",
            "-DRATFW_BUILD_TESTS=OFF",
            "-DRATFW_BUILD_TOOLS=OFF",
            f"-DPython3_EXECUTABLE={sys.executable}",
            *(
                ["-DRATFW_WITH_POLICY=ON", f"-DRATFW_POLICY_DIR={Path(policy_dir).resolve()}"]
                if policy_dir is not None
                else []
            ),
        ],
        [cmake, "--build", str(build_dir), "--target", "ratfw"],
    ]
    for cmd in cmds:
        proc = subprocess.run(cmd, stdout=out, stderr=subprocess.PIPE, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"building libratfw failed: {' '.join(cmd)}\n{proc.stderr}")
    return build_dir / "lib" / "libratfw.so"


def forget_other_source(build_dir: Path) -> None:
    """Empty a build dir configured from another source tree (CMake refuses to reuse it).

    An installed package builds in the user's cache, keyed by version only: a second venv with
    the same version (or a reinstall to another path) finds the first one's CMakeCache.txt."""
    cache = build_dir / "CMakeCache.txt"
    if not cache.is_file():
        return
    for line in cache.read_text(errors="replace").splitlines():
        if line.startswith("CMAKE_HOME_DIRECTORY:"):
            home = Path(line.partition("=")[2])
            if home.resolve() != FIRMWARE_DIR.resolve():
                shutil.rmtree(build_dir)
            return


def cmake_build(
    build_dir: Path,
    *,
    build_type: str = "Debug",
    tests: bool = True,
    sanitize: bool = False,
    targets: Sequence[str] = (),
    extra: Sequence[str] = (),
) -> Path:
    """Configure (once) and build the firmware tree in build_dir; returns build_dir.

    Used by the pytest suites (ctest, golden-vector tool).  Serialised with a file lock so
    that parallel test workers do not build the same tree at once.
    """
    cmake = shutil.which("cmake")
    if cmake is None:
        raise RuntimeError("cmake not found")
    forget_other_source(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    configure = [
        cmake,
        "-S",
        str(FIRMWARE_DIR),
        "-B",
        str(build_dir),
        f"-DCMAKE_BUILD_TYPE={build_type}",
        f"-DRATFW_BUILD_TESTS={'ON' if tests else 'OFF'}",
        f"-DRATFW_SANITIZE={'ON' if sanitize else 'OFF'}",
        f"-DPython3_EXECUTABLE={sys.executable}",
        *extra,
    ]
    build_cmd = [cmake, "--build", str(build_dir), "--parallel"]
    for target in targets:
        build_cmd += ["--target", target]
    with dir_lock(build_dir):
        for cmd in (configure, build_cmd):
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
    return build_dir


def qemu_argv(elf: Path) -> list[str]:
    """QEMU running an image of the board port headless (no display, no monitor) with
    semihosting, the image's way out (its lines, its exit); the caller adds its serial
    ports and clock."""
    return [
        QEMU,
        "-M",
        QEMU_MACHINE,
        "-kernel",
        str(elf),
        "-display",
        "none",
        "-monitor",
        "none",
        "-semihosting-config",
        "enable=on,target=native",
    ]


def cross_build(build_dir: Path, targets: Sequence[str], *options: str) -> Path:
    """cmake_build for the Cortex-M4F: the toolchain file, MinSizeRel (the size the boards
    ship), no host library, tests or host tools; `options` are further -D settings."""
    return cmake_build(
        build_dir,
        build_type="MinSizeRel",
        tests=False,
        targets=targets,
        extra=[
            "--toolchain",
            str(ARM_TOOLCHAIN_FILE),
            "-DRATFW_BUILD_HOST=OFF",
            "-DRATFW_BUILD_TOOLS=OFF",
            *options,
        ],
    )


def ensure_built(rebuild: bool = False, policy_dir: str | os.PathLike[str] | None = None) -> Path:
    """Path of the library; builds it when missing or stale (or when rebuild is set).

    policy_dir: the library with that on-board policy ($RATFW_LIB does not apply).
    """
    if policy_dir is not None:
        pdir = Path(policy_dir)
        build_dir = policy_build_dir(pdir)
        lib = build_dir / "lib" / "libratfw.so"
        with exclusive_lock(build_dir / ".build.lock"):
            if rebuild or _stale(lib, pdir):
                build(build_dir, policy_dir=pdir)
        return lib
    env = os.environ.get("RATFW_LIB")
    if env:
        return Path(env)
    if not SOURCE_CHECKOUT and INSTALLED_LIB.is_file() and not rebuild:
        return INSTALLED_LIB  # built by pip install; the package's sources cannot change
    with exclusive_lock(BUILD_DIR / ".build.lock"):  # one builder at a time
        if rebuild or _stale(LIB_PATH):
            build()
    return LIB_PATH
