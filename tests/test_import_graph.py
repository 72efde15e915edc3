"""The dependency rules (issue 27 item 4, docs/architecture.md "Dependency rules"), over the
first-party import graph read statically by rat_hil.bench.package_graph: every import, at
module level and inside functions (TYPE_CHECKING blocks left out: they never run).

Each rule has a twin test that builds a violation on purpose and checks that it is caught, so
that a parser or a checker that sees nothing cannot pass.
"""

from __future__ import annotations

import ast
import subprocess
import sys

from rat_hil.bench import package_graph as pg

REPO = pg.REPO

#: the robot's backends and what is under them: deploy and calibration reach a robot only
#: through the interface (rat_hil.robot.base, .capabilities, .episode) and the factory
#: (.factory, .ports)
ROBOT_BACKENDS = ("rat_hil.link", "rat_hil.robot.link", "rat_hil.robot.sim")
#: the control session (deploy), the calibration procedures and the verbs that drive a robot
#: (bring-up, pairing, calibration, deployment): a robot from the factory, its parts by type
INTERFACE_ONLY = (
    "rat_hil.deploy",
    "calibration",
    "rat_hil.cli.doctor",
    "rat_hil.cli.pair",
    "rat_hil.cli.calibrate",
    "rat_hil.cli.deploy",
)
#: what the core (config, cluster, reward, state, contract, ...) never imports
CORE_FORBIDDEN = frozenset({"mujoco", "gymnasium", "torch"})


def _within(mod: str, prefixes: tuple[str, ...]) -> bool:
    return any(mod == p or mod.startswith(p + ".") for p in prefixes)


def backend_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every import of a backend by deploy, calibration or a robot-driving verb."""
    return sorted(
        f"{mod} -> {dep}"
        for mod, deps in graph.items()
        if _within(mod, INTERFACE_ONLY)
        for dep in deps
        if _within(dep, ROBOT_BACKENDS)
    )


def core_third_party(external: dict[str, set[str]]) -> list[str]:
    return sorted(
        f"{mod} -> {name}"
        for mod, names in external.items()
        if _within(mod, ("rat_hil.core",))
        for name in names & CORE_FORBIDDEN
    )


def _with_source(graph: dict[str, set[str]], violations: dict[str, str]) -> dict[str, set[str]]:
    mods = pg.modules()
    out = {k: set(v) for k, v in graph.items()}
    for mod, source in violations.items():
        out[mod] |= pg.edges(ast.parse(source), mod, False, mods)
    return out


def test_graph_sees_known_edges() -> None:
    # guards the parser itself: a graph with no edges would pass every check below
    graph = pg.import_graph()
    assert {"rat_hil.robot.base", "rat_hil.core.cluster", "mujoco_twin"} <= graph[
        "rat_hil.robot.sim"
    ]
    # a function-level import counts (rat_hil.robot.episode builds a SimRobot only on demand)
    assert "rat_hil.robot.sim" in graph["rat_hil.robot.episode"]
    packages = pg.package_graph(graph)
    assert "rat_hil.core" in packages["rat_hil.robot"]
    assert len(packages) >= 19


def test_cycle_finder_finds_a_deliberate_cycle() -> None:
    # guards cycles(): a finder that never reports would make the cycle tests pass always
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}}
    assert pg.cycles(graph) == [["a", "b", "c"]]


def test_no_module_cycles() -> None:
    cycles = pg.cycles(pg.import_graph())
    assert cycles == [], "module import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_no_package_cycles() -> None:
    packages = pg.package_graph(pg.import_graph())
    cycles = pg.cycles(packages)
    assert cycles == [], "package cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_every_package_imports_only_packages_below_it() -> None:
    # the layers of docs/architecture.md: link imports nothing above it, core nothing but
    # mujoco_twin's lazy top level and the protocol tables, and so on up to the CLI
    packages = pg.package_graph(pg.import_graph())
    for package in packages:
        pg.layer_of(package)  # every package has its place (KeyError names the one missing)
    bad = pg.upward_imports(packages)
    assert bad == [], "imports of a package at the same or a higher layer:\n" + "\n".join(bad)


def test_the_layer_rule_fails_on_a_deliberate_violation() -> None:
    graph = _with_source(
        pg.import_graph(),
        {
            "rat_hil.link.codec": "def f():\n    from rat_hil.deploy.session import X\n",
            "rat_hil.core.config": "import rat_hil.sim.env\n",
        },
    )
    packages = pg.package_graph(graph)
    bad = pg.upward_imports(packages)
    assert "rat_hil.link.codec -> rat_hil.deploy.session" in bad
    assert "rat_hil.core.config -> rat_hil.sim.env" in bad
    assert any("rat_hil.core" in c and "rat_hil.sim" in c for c in pg.cycles(packages))


def test_deploy_and_calibration_use_only_the_robot_interface() -> None:
    bad = backend_imports(pg.import_graph())
    assert bad == [], "interface-only modules import a robot backend:\n" + "\n".join(bad)


def test_the_interface_rule_fails_on_a_deliberate_violation() -> None:
    graph = _with_source(
        pg.import_graph(),
        {
            "rat_hil.deploy.session": "import rat_hil.link.transport\n",
            "calibration.upload": "def f():\n    from rat_hil.robot.link import LinkRobot\n",
            "rat_hil.deploy.pilot": "def g():\n    from rat_hil.robot import link\n",
            "rat_hil.cli.pair": "def h():\n    from rat_hil.link.pairing import pair\n",
            "rat_hil.cli.doctor": "def i():\n    from rat_hil.robot.sim import SimRobot\n",
        },
    )
    assert backend_imports(graph) == [
        "calibration.upload -> rat_hil.robot.link",
        "rat_hil.cli.doctor -> rat_hil.robot.sim",
        "rat_hil.cli.pair -> rat_hil.link.pairing",
        "rat_hil.deploy.pilot -> rat_hil.robot.link",
        "rat_hil.deploy.session -> rat_hil.link.transport",
    ]


def test_core_imports_no_mujoco_gymnasium_or_torch() -> None:
    assert core_third_party(pg.external_imports()) == []
    # and at run time: importing every core module loads none of them
    mods = sorted(m for m in pg.modules() if _within(m, ("rat_hil.core",)))
    code = (
        f"import sys, importlib; [importlib.import_module(m) for m in {mods!r}]; "
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {sorted(CORE_FORBIDDEN)!r}); "
        "assert not bad, bad"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_the_core_rule_fails_on_a_deliberate_violation() -> None:
    external = pg.external_imports()
    external["rat_hil.core.reward"] = external["rat_hil.core.reward"] | pg.third_party(
        ast.parse("def f():\n    import torch.nn\n"), "rat_hil.core.reward", False
    )
    assert core_third_party(external) == ["rat_hil.core.reward -> torch"]


def test_the_package_picture_is_current() -> None:
    # docs/architecture.md's picture is generated: `python -m rat_hil.bench.package_graph`
    old, new = pg.current_doc()
    assert old == new, "docs/architecture.md: run python -m rat_hil.bench.package_graph"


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
