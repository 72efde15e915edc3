"""The first-party import graph, read statically, and the package graph it makes.

Every `import`/`from ... import` in rat_hil/, export/, calibration/ and mujoco_twin/ counts, at
module level and inside functions (a local import is still a dependency, only a later one).
Imports under `if TYPE_CHECKING:` are left out: they never run, and that is the standard way to
name a type without depending on its module at run time.

A package is a folder of rat_hil (rat_hil.core, rat_hil.robot, ...) or one of the other
top-level folders (calibration, export, mujoco_twin). The rules the tests hold the graph to are
in docs/architecture.md ("Dependency rules"); that file also carries the package picture this
module draws (a Mermaid graph, rendered by GitHub and most Markdown viewers):

    python -m rat_hil.bench.package_graph          # rewrite the picture in docs/architecture.md
    python -m rat_hil.bench.package_graph --check  # exit 1 if the picture is not current (CI)
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterable
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TOP_LEVEL = ("rat_hil", "export", "calibration", "mujoco_twin")
ARCHITECTURE_DOC = REPO / "docs" / "architecture.md"
BEGIN = "<!-- package-graph: begin (python -m rat_hil.bench.package_graph) -->"
END = "<!-- package-graph: end -->"

#: bottom to top: where each package sits in the picture; a package imports only packages
#: below it (test_import_rules checks the order is consistent with the graph)
LAYERS: tuple[tuple[str, ...], ...] = (
    ("mujoco_twin", "rat_hil.protocol"),
    ("rat_hil.core",),
    ("rat_hil.native", "rat_hil.policies"),
    ("rat_hil.link", "rat_hil.devices", "rat_hil.estimation", "rat_hil.policy"),
    ("rat_hil.robot",),
    ("calibration",),
    ("rat_hil.sim", "rat_hil.deploy"),
    ("rat_hil.identify", "rat_hil.training"),
    ("rat_hil.sweep",),
    ("rat_hil.cli",),
    # above the CLI: a bench measures the verbs themselves (the calibration report runs
    # `rat-hil calibrate` in-process with its scripted operator); export writes bench results
    ("rat_hil.bench",),
    ("export",),
    ("rat_hil",),
)


def module_name(path: Path, repo: Path = REPO) -> str:
    parts = list(path.relative_to(repo).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules(repo: Path = REPO) -> dict[str, Path]:
    """Every first-party module by its dotted name (generated code and build dirs left out)."""
    mods: dict[str, Path] = {}
    for pkg in TOP_LEVEL:
        for path in sorted((repo / pkg).rglob("*.py")):
            if "generated" in path.parts or "build" in path.parts:
                continue
            mods[module_name(path, repo)] = path
    return mods


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imported_names(tree: ast.AST, module: str, is_pkg: bool) -> list[str]:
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


def resolve(name: str, mods: dict[str, Path]) -> str | None:
    """The longest first-party module a dotted name points into."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in mods:
            return candidate
        parts.pop()
    return None


def edges(tree: ast.AST, mod: str, is_pkg: bool, mods: dict[str, Path]) -> set[str]:
    out = set()
    for name in imported_names(tree, mod, is_pkg):
        target = resolve(name, mods)
        # a module importing its own package's __init__ (`from . import x`) is not an edge
        if target is not None and target != mod and not mod.startswith(target + "."):
            out.add(target)
    return out


def third_party(tree: ast.AST, mod: str, is_pkg: bool) -> set[str]:
    """Top-level names of everything imported that is not first-party."""
    return {
        name.split(".")[0]
        for name in imported_names(tree, mod, is_pkg)
        if name and name.split(".")[0] not in TOP_LEVEL
    }


def import_graph(repo: Path = REPO) -> dict[str, set[str]]:
    """Module -> the first-party modules it imports."""
    mods = modules(repo)
    return {
        mod: edges(ast.parse(path.read_text(), str(path)), mod, path.name == "__init__.py", mods)
        for mod, path in mods.items()
    }


def external_imports(repo: Path = REPO) -> dict[str, set[str]]:
    """Module -> the third-party top-level packages it imports."""
    return {
        mod: third_party(ast.parse(path.read_text(), str(path)), mod, path.name == "__init__.py")
        for mod, path in modules(repo).items()
    }


def package_of(module: str) -> str:
    """rat_hil.robot.link.stepping -> rat_hil.robot; calibration.servos -> calibration."""
    parts = module.split(".")
    if parts[0] == "rat_hil" and len(parts) > 1 and (REPO / "rat_hil" / parts[1]).is_dir():
        return f"rat_hil.{parts[1]}"
    return parts[0]


def package_graph(graph: dict[str, set[str]]) -> dict[str, dict[str, list[str]]]:
    """Package -> imported package -> the module edges that make the arrow."""
    out: dict[str, dict[str, list[str]]] = {}
    for mod, deps in graph.items():
        src = package_of(mod)
        out.setdefault(src, {})
        for dep in deps:
            dst = package_of(dep)
            if dst != src:
                out[src].setdefault(dst, []).append(f"{mod} -> {dep}")
    return out


def cycles(graph: dict[str, Iterable[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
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
        for w in sorted(graph.get(v, ())):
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


def layer_of(package: str) -> int:
    for i, layer in enumerate(LAYERS):
        if package in layer:
            return i
    raise KeyError(f"{package} has no layer in rat_hil/bench/package_graph.py LAYERS")


def upward_imports(pkgs: dict[str, dict[str, list[str]]]) -> list[str]:
    """Module edges from a package to one in its own or a higher layer."""
    return sorted(
        edge
        for src, deps in pkgs.items()
        for dst, why in deps.items()
        if layer_of(dst) >= layer_of(src)
        for edge in why
    )


def _node(package: str) -> str:
    return package.replace(".", "_")


def _label(package: str) -> str:
    return package.removeprefix("rat_hil.") if package != "rat_hil" else "rat_hil (root)"


def mermaid(pkgs: dict[str, dict[str, list[str]]]) -> str:
    """The package graph as a Mermaid flowchart, top layer first, an arrow per import."""
    lines = ["```mermaid", "flowchart TB"]
    for i, layer in reversed(list(enumerate(LAYERS))):
        present = [p for p in layer if p in pkgs]
        lines.append(f'  subgraph L{i}[" "]')
        lines.append("    direction LR")
        lines.extend(f'    {_node(p)}["{_label(p)}"]' for p in present)
        lines.append("  end")
    for src in sorted(pkgs):
        for dst in sorted(pkgs[src]):
            lines.append(f"  {_node(src)} --> {_node(dst)}")
    lines.append("```")
    return "\n".join(lines)


def section(pkgs: dict[str, dict[str, list[str]]]) -> str:
    n_edges = sum(len(d) for d in pkgs.values())
    return "\n".join(
        [
            BEGIN,
            f"{len(pkgs)} packages, {n_edges} package imports (an arrow: the upper package "
            "imports the lower one; module- and function-level imports both count).",
            "",
            mermaid(pkgs),
            END,
        ]
    )


def current_doc(doc: Path = ARCHITECTURE_DOC) -> tuple[str, str]:
    """(the document, the document with a freshly generated picture)."""
    text = doc.read_text()
    fresh = section(package_graph(import_graph()))
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        return text, head + fresh + tail
    return text, text.rstrip("\n") + "\n\n## Package graph\n\n" + fresh + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the picture is stale")
    a = ap.parse_args(argv)
    old, new = current_doc()
    if a.check:
        if old != new:
            print(
                "docs/architecture.md's package graph is not current: "
                "run python -m rat_hil.bench.package_graph",
                file=sys.stderr,
            )
            return 1
        print("docs/architecture.md's package graph is current")
        return 0
    ARCHITECTURE_DOC.write_text(new)
    print(f"wrote {ARCHITECTURE_DOC.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
