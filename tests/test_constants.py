"""One owner per constant (issue 27 item 5, docs/architecture.md "Constants").

The robot's timing and counts are owned by rat_hil/core/config.py, the firmware's limits by
rat_hil/protocol/limits.py (read from the dialect the C core checks its own against at compile
time), the shared exit codes by rat_hil/core/exits.py, the link's default baud rate by
rat_hil/link/transport.py. An AST scan of rat_hil/, calibration/
and export/ (mujoco_twin knows nothing of rat_hil and keeps its own twin constants) fails on a
restatement: a module-level definition of an owned name (or a variant such as CLUSTER_N_STEP)
as a literal, an owned value written as a literal where the owned quantity is bound (a
parameter default, a dataclass field, a keyword argument, an argparse default, a comparison,
a dict lookup's fallback), and a power of two standing in for "no limit". Each rule has a
twin that builds a violation on purpose and checks that the scan catches it.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from rat_hil import protocol
from rat_hil.core import config, exits
from rat_hil.link.transport import DEFAULT_BAUD
from rat_hil.native import binding, structs
from rat_hil.native.firmware import Firmware
from rat_hil.protocol import dialect, limits

REPO = Path(__file__).resolve().parents[1]
SCANNED = ("rat_hil", "calibration", "export")
CONFIG = "rat_hil/core/config.py"
LIMITS = "rat_hil/protocol/limits.py"
EXITS = "rat_hil/core/exits.py"
TRANSPORT = "rat_hil/link/transport.py"

#: module-level names that only their owner defines; a name that ends in one of these
#: (CLUSTER_N_STEP, TICK_HZ) is the same quantity under another name
OWNED_SUFFIXES: dict[str, str] = {
    "TICK_HZ": CONFIG,
    "TICK_S": CONFIG,  # derived: TimingConfig.tick_s (1 / DEFAULT_TICK_HZ)
    "N_STEP": CONFIG,
    "EPISODE_TICKS": CONFIG,
    "N_SERVOS": CONFIG,
    "N_FEET": CONFIG,
    "STATE_SIZE": CONFIG,
    "WATCHDOG_TICKS_MIN": LIMITS,
    "WATCHDOG_TICKS_MAX": LIMITS,
    "WATCHDOG_TICKS_DEFAULT": LIMITS,
    "MAX_DELTA_PER_TICK": LIMITS,
    "MAX_DELTA_PER_TICK_MILLI": LIMITS,
    "DEFAULT_BAUD": TRANSPORT,
}
#: owned quantities the owner gives as a derived value, not a module constant
DERIVED = frozenset({"TICK_S"})
#: the exit codes every verb that drives a robot shares: the same name means the same code
OWNED_EXITS = frozenset(name for name in vars(exits) if name.startswith("EXIT_"))

#: the owned values, as they may be bound to a parameter, field or keyword of this name
OWNED_VALUES: dict[str, frozenset[float]] = {
    "tick_hz": frozenset({config.DEFAULT_TICK_HZ}),
    "n_step": frozenset({config.DEFAULT_N_STEP}),
    "episode_ticks": frozenset({config.DEFAULT_EPISODE_TICKS}),
    "baud": frozenset({DEFAULT_BAUD}),
    "watchdog_ticks": frozenset(
        {limits.WATCHDOG_TICKS_MIN, limits.WATCHDOG_TICKS_DEFAULT, limits.WATCHDOG_TICKS_MAX}
    ),
}
#: 2**EXP with EXP at least this is a stand-in for "unlimited" (say None / a named constant)
HUGE_EXPONENT = 48


def _literal(node: ast.expr) -> float | None:
    """The number a literal expression (1.0 / 60.0, -5, 2 * 4) evaluates to; None otherwise."""
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return float(node.value)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        v = _literal(node.operand)
        return None if v is None else (-v if isinstance(node.op, ast.USub) else v)
    if isinstance(node, ast.BinOp):
        a, b = _literal(node.left), _literal(node.right)
        if a is None or b is None:
            return None
        ops = {ast.Add: a + b, ast.Sub: a - b, ast.Mult: a * b}
        if isinstance(node.op, ast.Div | ast.FloorDiv):
            return None if b == 0 else (a / b if isinstance(node.op, ast.Div) else a // b)
        if isinstance(node.op, ast.Pow):
            return float(a**b) if b < HUGE_EXPONENT else float("inf")
        return ops.get(type(node.op))
    return None


def _owner_of(name: str) -> str | None:
    if name in OWNED_EXITS:
        return EXITS
    for suffix, owner in OWNED_SUFFIXES.items():
        if re.fullmatch(rf"(?:[A-Z0-9]+_)*{suffix}", name):
            return owner
    return None


def _bound_name(node: ast.expr) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def _restates(name: str | None, value: ast.expr | None) -> bool:
    if name not in OWNED_VALUES or value is None:
        return False
    v = _literal(value)
    return v is not None and v in OWNED_VALUES[name]


def _targets(node: ast.Assign | ast.AnnAssign) -> Iterator[tuple[ast.expr, ast.expr | None]]:
    """(target, value) pairs, tuple assignments (EXIT_OK, EXIT_USAGE = 0, 2) unpacked."""
    targets = node.targets if isinstance(node, ast.Assign) else [node.target]
    for target in targets:
        if (
            isinstance(target, ast.Tuple)
            and isinstance(node.value, ast.Tuple)
            and len(target.elts) == len(node.value.elts)
        ):
            yield from zip(target.elts, node.value.elts, strict=True)
        else:
            yield target, node.value


def _module_level(tree: ast.Module) -> Iterator[ast.stmt]:
    """Module-level statements, also inside if/try blocks (a guarded import's fallback)."""
    todo: list[ast.stmt] = list(tree.body)
    while todo:
        node = todo.pop(0)
        yield node
        if isinstance(node, ast.If | ast.Try):
            todo.extend(node.body + node.orelse)
            if isinstance(node, ast.Try):
                todo.extend(node.finalbody)
                for handler in node.handlers:
                    todo.extend(handler.body)


def restatements(source: str, rel: str) -> list[str]:
    """Every restated owned constant in one module's source (rel: its repo-relative path)."""
    tree = ast.parse(source, rel)
    found: list[str] = []

    def hit(node: ast.AST, what: str) -> None:
        found.append(f"{rel}:{getattr(node, 'lineno', 0)}: {what}")

    for node in _module_level(tree):
        if not isinstance(node, ast.Assign | ast.AnnAssign):
            continue
        for target, value in _targets(node):
            name = _bound_name(target)
            owner = _owner_of(name) if isinstance(target, ast.Name) and name else None
            if owner and owner != rel and value is not None and _literal(value) is not None:
                hit(node, f"{name} defined as a literal (import it from {owner})")

    for node in ast.walk(tree):
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            exponent = _literal(node.right)
            if exponent is not None and exponent >= HUGE_EXPONENT:
                hit(node, "a huge power as a limit (say 'no limit': None or a named constant)")
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            a = node.args
            positional = a.posonlyargs + a.args
            with_default = positional[len(positional) - len(a.defaults) :]
            pairs = list(zip(with_default, a.defaults, strict=True))
            kw_pairs = zip(a.kwonlyargs, a.kw_defaults, strict=True)
            pairs += [(arg, d) for arg, d in kw_pairs if d is not None]
            for arg, default in pairs:
                if _restates(arg.arg, default):
                    hit(default, f"parameter {arg.arg} defaults to a literal owned value")
        elif isinstance(node, ast.ClassDef):
            for stmt in node.body:
                if isinstance(stmt, ast.Assign | ast.AnnAssign):
                    for target, value in _targets(stmt):
                        if _restates(_bound_name(target), value):
                            hit(stmt, f"field {_bound_name(target)} is a literal owned value")
        elif isinstance(node, ast.Assign):
            for target, value in _targets(node):
                if isinstance(target, ast.Attribute) and _restates(target.attr, value):
                    hit(node, f"{target.attr} set to a literal owned value")
        elif isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            for x, y in zip(sides, sides[1:], strict=False):
                if _restates(_bound_name(x), y) or _restates(_bound_name(y), x):
                    hit(node, "compared with a literal owned value")
        elif isinstance(node, ast.Call):
            for kw in node.keywords:
                if _restates(kw.arg, kw.value):
                    hit(kw.value, f"keyword {kw.arg} given a literal owned value")
            func = node.func
            if isinstance(func, ast.Attribute) and func.attr == "get" and len(node.args) == 2:
                key = node.args[0]
                is_name = isinstance(key, ast.Constant) and isinstance(key.value, str)
                if is_name and _restates(key.value, node.args[1]):
                    hit(node, f".get({key.value!r}, ...) falls back to a literal owned value")
            if isinstance(func, ast.Attribute) and func.attr == "add_argument":
                for opt in node.args:
                    if not (isinstance(opt, ast.Constant) and isinstance(opt.value, str)):
                        continue
                    dest = opt.value.lstrip("-").replace("-", "_")
                    for kw in node.keywords:
                        if kw.arg == "default" and _restates(dest, kw.value):
                            hit(kw.value, f"{opt.value} defaults to a literal owned value")
    return found


def _python_files() -> Iterator[Path]:
    for top in SCANNED:
        for path in sorted((REPO / top).rglob("*.py")):
            if "generated" in path.parts or "build" in path.parts:
                continue
            yield path


def test_no_owned_constant_is_restated_in_the_tree() -> None:
    found: list[str] = []
    n = 0
    for path in _python_files():
        n += 1
        rel = path.relative_to(REPO).as_posix()
        found += restatements(path.read_text(encoding="utf-8"), rel)
    assert n > 100, f"the scan saw only {n} files: is the tree where this test looks?"
    assert found == [], "restated constants (one owner, the rest import it):\n" + "\n".join(found)


def test_the_owners_define_what_the_scan_protects() -> None:
    """The owners are where the scan says (a renamed owner would exempt nothing)."""
    for suffix, owner in OWNED_SUFFIXES.items():
        if suffix in DERIVED:
            continue
        tree = ast.parse((REPO / owner).read_text(encoding="utf-8"))
        names = {
            _bound_name(t)
            for node in _module_level(tree)
            if isinstance(node, ast.Assign | ast.AnnAssign)
            for t, _ in _targets(node)
        }
        assert any(n is not None and n.endswith(suffix) for n in names), (suffix, owner)
    assert {"EXIT_OK", "EXIT_USAGE", "EXIT_INTERRUPTED"} <= OWNED_EXITS


# ---- the twins: a violation built on purpose is caught ---------------------------------------
@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("TICK_HZ = 60.0\n", "TICK_HZ defined as a literal"),
        ("N_SERVOS = 8  # not imported: keeps this module light\n", "N_SERVOS defined"),
        ("CLUSTER_N_STEP = 5\n", "CLUSTER_N_STEP defined"),
        ("TICK_S = 1.0 / 60.0\n", "TICK_S defined"),
        ("WATCHDOG_TICKS_MAX: int = 30\n", "WATCHDOG_TICKS_MAX defined"),
        ("EXIT_OK, EXIT_ABORTED, EXIT_USAGE = 0, 1, 2\n", "EXIT_OK defined"),
        ("try:\n    import x\nexcept ImportError:\n    N_FEET = 4\n", "N_FEET defined"),
        ("def f(n_step: int = 5, *, tick_hz: float = 60.0) -> None: ...\n", "parameter n_step"),
        ("def f(*, episode_ticks: int = 2000) -> None: ...\n", "parameter episode_ticks"),
        ("class C:\n    tick_hz: float = 60.0\n", "field tick_hz"),
        ("env = make(episode_ticks=2**62)\n", "a huge power"),
        ("env = make('plane', n_step=5)\n", "keyword n_step"),
        ("robot = connect(watchdog_ticks=30)\n", "keyword watchdog_ticks"),
        ("p.add_argument('--episode-ticks', type=int, default=2000)\n", "--episode-ticks"),
        ("ok = opt.tick_hz != 60.0\n", "compared with"),
        ("hz = info.get('tick_hz', 60.0)\n", ".get('tick_hz'"),
        ("p.add_argument('--baud', type=int, default=1_000_000)\n", "--baud defaults"),
        ("self.n_step = 5\n", "n_step set to"),
    ],
)
def test_a_restatement_built_on_purpose_is_caught(source: str, expected: str) -> None:
    found = restatements(source, "rat_hil/some/module.py")
    assert len(found) >= 1 and any(expected in f for f in found), found


@pytest.mark.parametrize(
    "source",
    [
        "from rat_hil.core.config import DEFAULT_N_STEP\nCLUSTER_N_STEP = DEFAULT_N_STEP\n",
        "def f(n_step: int = DEFAULT_N_STEP, tick_hz: float = DEFAULT_TICK_HZ) -> None: ...\n",
        "env = make('plane', n_step=1)\n",  # an N_step = 1 baseline is a choice, not the default
        "env = make(episode_ticks=None)\n",  # no episode limit, said as such
        "seed = rng.integers(0, 2**31 - 1)\n",
        "robot = connect(watchdog_ticks=0)\n",  # off: a debug build's own value
        "N_SERVOS = 8\n",  # in the owner itself (below)
    ],
)
def test_what_is_not_a_restatement_passes(source: str) -> None:
    assert restatements(source, CONFIG) == []


def test_the_owner_itself_may_define_its_names() -> None:
    source = (REPO / CONFIG).read_text(encoding="utf-8")
    assert restatements(source, CONFIG) == []
    assert any("N_SERVOS defined" in f for f in restatements(source, "rat_hil/other.py"))


# ---- the values the C core owns, read from one Python place and checked against C -----------
def test_the_firmware_defaults_are_the_owned_ones() -> None:
    """ratfw_config_default() (RATFW_TICK_HZ_DEFAULT, RATFW_N_STEP_DEFAULT, the watchdog's
    RATFW_WATCHDOG_TICKS_DEFAULT) is core.config's timing and protocol.limits' watchdog; the
    servo and foot counts are the struct mirrors' (their C layout: tests/test_firmware_abi.py).
    The watchdog range and the change limit the C core checks against the dialect at compile
    time (RATFW_SAME in ratfw_link_mavlink.c); protocol.limits reads the same dialect."""
    cfg = Firmware().config
    assert cfg["n_step"] == config.DEFAULT_N_STEP
    assert cfg["tick_hz"] == pytest.approx(config.DEFAULT_TICK_HZ)
    assert cfg["watchdog_ticks"] == limits.WATCHDOG_TICKS_DEFAULT
    assert len(structs.ServoOut().pulse_us) == config.N_SERVOS
    assert structs.abi_mismatches(binding.load()) == []


def _configure_watchdog(ticks: int) -> tuple[int, int]:
    """RAT_CONFIG_SET with this watchdog from a host in its session: (result, the firmware's
    watchdog after it); the firmware starts at a value inside the range that no case asks."""
    start = limits.WATCHDOG_TICKS_MIN + 1
    fw = Firmware(watchdog_ticks=start)
    mav = protocol.host_mavlink()
    for msg in (
        mav.rat_hello_encode(1, protocol.PROTOCOL_VERSION),
        mav.rat_config_set_encode(
            watchdog_ticks=ticks,
            n_step=config.DEFAULT_N_STEP,
            obs_mode=0,
            lockstep=0,
            telemetry=0,
            hil=0,
        ),
    ):
        assert fw.rx(msg.pack(mav)) == 1
        mav.seq = (mav.seq + 1) % 256
    fw.step({})
    rx = dialect.MAVLink(None)
    (ack,) = [m for m in rx.parse_buffer(fw.tx()) or [] if m.get_type() == "RAT_COMMAND_ACK"]
    return int(ack.result), int(fw.config["watchdog_ticks"])


def test_the_firmware_accepts_exactly_the_owned_watchdog_range() -> None:
    """The range protocol.limits gives is the one the C core enforces on RAT_CONFIG_SET: its
    ends and the default are taken, one step beyond either end is refused INVALID."""
    lo, hi = limits.WATCHDOG_TICKS_MIN, limits.WATCHDOG_TICKS_MAX
    for ticks in (lo, limits.WATCHDOG_TICKS_DEFAULT, hi):
        assert _configure_watchdog(ticks) == (protocol.RESULT_ACCEPTED, ticks)
    for ticks in (lo - 1, hi + 1):
        assert _configure_watchdog(ticks) == (protocol.RESULT_INVALID, lo + 1)


def test_the_observation_modes_are_indexed_by_their_dialect_values() -> None:
    """core.config.OBS_MODES' order is the firmware's value of each mode (RAT_OBS_MODE_*; the
    C core checks its RATFW_OBS_* against the same enum); the binding's map derives from it."""
    for i, mode in enumerate(config.OBS_MODES):
        assert getattr(dialect, f"RAT_OBS_MODE_{mode.upper()}") == i, mode
    assert len(config.OBS_MODES) == dialect.RAT_OBS_MODE_ENUM_END
    for mode in config.OBS_MODES:  # the binding's names reach the C core as the dialect's values
        value = getattr(dialect, f"RAT_OBS_MODE_{mode.upper()}")
        assert Firmware(obs_mode=mode).config["obs_mode"] == value, mode


# ---- "no episode limit" is said as such ------------------------------------------------------
def test_no_episode_limit_is_none_and_an_episode_limit_holds_a_cluster() -> None:
    unlimited = config.TimingConfig(episode_ticks=None)
    assert unlimited.episode_ticks is None and unlimited.episode_clusters is None
    limited = config.TimingConfig()
    assert limited.episode_clusters == config.DEFAULT_EPISODE_TICKS // config.DEFAULT_N_STEP
    with pytest.raises(ValueError, match="None means no episode limit"):
        config.TimingConfig(episode_ticks=config.DEFAULT_N_STEP - 1)


def test_the_signing_key_length_is_the_c_cores() -> None:
    # KEY_LEN (rat_hil.protocol.limits) sizes every key the host writes, loads and sends; the
    # C core's RATFW_KEY_LEN sizes the one it keeps
    import re

    from rat_hil.native.build import FIRMWARE_DIR
    from rat_hil.protocol.limits import KEY_LEN

    header = (FIRMWARE_DIR / "core" / "include" / "ratfw" / "ratfw.h").read_text()
    found = re.search(r"#define RATFW_KEY_LEN (\d+)u", header)
    assert found is not None, "ratfw.h defines RATFW_KEY_LEN"
    assert int(found.group(1)) == KEY_LEN
