"""One-way dependencies (issue 13): the first-party import graph, read statically.

Every `import`/`from ... import` in rat_hil/, export/, calibration/ and mujoco_twin/ counts,
at module level and inside functions (a local import is still a dependency, only a later
one). Imports under `if TYPE_CHECKING:` are left out: they never run, and that is the
standard way to name a type without depending on its module at run time.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("rat_hil", "export", "calibration", "mujoco_twin")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            if "generated" in path.parts or "build" in path.parts:
                continue
            mods[_module_name(path)] = path
    return mods


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imported_names(tree: ast.AST, module: str, is_pkg: bool) -> list[str]:
    """Dotted names imported anywhere in the tree, TYPE_CHECKING blocks skipped."""
    names: list[str] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join([*base, node.module] if node.module else base)
            else:
                prefix = node.module or ""
            # `from pkg import sub` may name a submodule; resolved against the module set
            names.extend(f"{prefix}.{alias.name}" for alias in node.names)
            names.append(prefix)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return names


def _resolve(name: str, mods: dict[str, Path]) -> str | None:
    """The longest first-party module a dotted name points into."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in mods:
            return candidate
        parts.pop()
    return None


def _edges(tree: ast.AST, mod: str, is_pkg: bool, mods: dict[str, Path]) -> set[str]:
    edges = set()
    for name in _imported_names(tree, mod, is_pkg):
        target = _resolve(name, mods)
        # a module importing its own package's __init__ (`from . import x`) is not an edge
        if target is not None and target != mod and not mod.startswith(target + "."):
            edges.add(target)
    return edges


def import_graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        graph[mod] = _edges(tree, mod, path.name == "__init__.py", mods)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def test_graph_sees_known_edges() -> None:
    # guards the parser itself: a graph with no edges would pass every check below
    graph = import_graph()
    assert "rat_hil.core.contract" in graph
    assert {"rat_hil.robot.base", "rat_hil.core.cluster", "mujoco_twin"} <= graph[
        "rat_hil.robot.sim"
    ]
    assert graph["rat_hil.policy.export"] == {"rat_hil.policy.export"}


def test_cycle_finder_finds_a_deliberate_cycle() -> None:
    # guards _cycles: a finder that never reports would make test_no_import_cycles pass always
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_no_import_cycles() -> None:
    cycles = _cycles(import_graph())
    assert cycles == [], "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


#: the robot's backends and what is under them: deploy and calibration reach a robot only
#: through the interface (rat_hil.robot.base, .capabilities) and the factory (.factory)
ROBOT_BACKENDS = ("rat_hil.link", "rat_hil.robot.link", "rat_hil.robot.link", "rat_hil.robot.sim")
#: the control session's modules (the deploy side) and the calibration procedures
INTERFACE_ONLY = (
    "rat_hil.deploy.session",
    "rat_hil.deploy",
    "rat_hil.deploy.control",
    "rat_hil.deploy.pilot",
    "rat_hil.deploy.safety",
    "calibration",
)


def _within(mod: str, prefixes: tuple[str, ...]) -> bool:
    return any(mod == p or mod.startswith(p + ".") for p in prefixes)


def backend_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every import (module- or function-level) of a backend by deploy or calibration."""
    return sorted(
        f"{mod} -> {dep}"
        for mod, deps in graph.items()
        if _within(mod, INTERFACE_ONLY)
        for dep in deps
        if _within(dep, ROBOT_BACKENDS)
    )


def test_deploy_and_calibration_use_only_the_robot_interface() -> None:
    bad = backend_imports(import_graph())
    assert bad == [], "deploy/calibration import a robot backend:\n" + "\n".join(bad)


def test_the_interface_rule_fails_on_a_deliberate_violation() -> None:
    # guards backend_imports and the parser: a module of each side that names a backend,
    # at module level and inside a function, must be caught
    mods = _modules()
    graph = import_graph()
    violations = {
        "rat_hil.deploy.session": "import rat_hil.link.transport\n",
        "calibration.upload": "def f():\n    from rat_hil.robot.link import LinkRobot\n",
        "rat_hil.deploy.pilot": "def g():\n    from rat_hil.robot import link\n",
    }
    for mod, source in violations.items():
        graph[mod] = graph[mod] | _edges(ast.parse(source), mod, False, mods)
    assert backend_imports(graph) == [
        "calibration.upload -> rat_hil.robot.link",
        "rat_hil.deploy.session -> rat_hil.link.transport",
        "rat_hil.deploy.pilot -> rat_hil.robot.link",
    ]


def test_rat_hil_does_not_import_export() -> None:
    graph = import_graph()
    bad = sorted(
        f"{mod} -> {dep}"
        for mod, deps in graph.items()
        if mod.split(".")[0] == "rat_hil"
        for dep in deps
        if dep.split(".")[0] == "export"
    )
    assert bad == [], "rat_hil imports export:\n" + "\n".join(bad)


def test_deploy_does_not_import_gymnasium() -> None:
    code = (
        "import sys, rat_hil.deploy.session, rat_hil.deploy.control, rat_hil.deploy.pilot, "
        "rat_hil.robot.link;"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('gymnasium', 'export', 'torch', 'stable_baselines3'));"
        "assert not bad, bad"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_documented_gym_make_paths_register_the_env() -> None:
    # README: `import gymnasium; import rat_hil.sim.env`; and the older `import gymnasium;
    # import rat_hil` order. Each in a fresh interpreter, since registration is global.
    for imports in ("import gymnasium as gym, rat_hil.sim.env", "import gymnasium as gym, rat_hil"):
        code = f"{imports}; env = gym.make('rat_hil/Rat-v0', n_step=1); env.reset(seed=0)"
        proc = subprocess.run(
            [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=False
        )
        assert proc.returncode == 0, (imports, proc.stderr[-2000:])
