"""The layering of docs/ARCHITECTURE.md, checked from the source itself.

The rule: a module imports only from its own layer or the layers below it,

    navhd_msgs  <  navhd core  <  navhd.ros  <  navhd.nodes       (the robot side)
                   navhd core  <  navhd.ros  <  navhd_sim         (the simulator uses both)
                   everything  <  navhd_bringup                   (scenarios, runner, CLI)

and the ROS-free parts (the navhd core, the simulator but its node) import no rclpy. Imports are
read with `ast` from every module, function-local ones included (they hid cycles before), so a
cycle or an upward import fails here whether or not it runs at import time. package.xml must
declare what the code imports from the workspace and nothing the rule forbids.
"""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ROOTS = {  # top-level Python package -> the folder holding it
    "navhd": REPO / "src",
    "navhd_sim": REPO / "sim_node",
    "navhd_bringup": REPO / "bringup",
}
PACKAGE_XML = {"navhd": "src", "navhd_sim": "sim_node", "navhd_bringup": "bringup"}
ROS_PREFIXES = ("rclpy", "rcl_interfaces")
SIM_NODE = "navhd_sim.sim_node"  # the simulator's one ROS module


def layer(module: str) -> str:
    if module.startswith("navhd.ros.") or module == "navhd.ros":
        return "ros"
    if module.startswith("navhd.nodes.") or module == "navhd.nodes":
        return "nodes"
    if module == SIM_NODE:
        return "sim_node"
    return module.split(".")[0].replace("navhd_", "") if module.startswith("navhd_") else "core"


# layer -> the layers it may import from (its own included)
ALLOWED = {
    "core": {"core"},
    "ros": {"core", "ros"},
    "nodes": {"core", "ros", "nodes"},
    "sim": {"core", "sim"},
    "sim_node": {"core", "ros", "sim", "sim_node"},
    "bringup": {"core", "ros", "nodes", "sim", "sim_node", "bringup"},
}
ROS_FREE = {"core", "sim"}


def module_files() -> dict[str, Path]:
    out = {}
    for pkg, root in ROOTS.items():
        for path in sorted((root / pkg).rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out[".".join(parts)] = path
    return out


MODULES = module_files()


def imports_of(module: str, path: Path) -> set[str]:
    """Every module name `module` imports, anywhere in its body (relative ones resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.add(target)
            # `from pkg import submodule` imports pkg.submodule
            found.update(f"{target}.{alias.name}" for alias in node.names
                         if f"{target}.{alias.name}" in MODULES)
    return found


def workspace_edges() -> dict[str, set[str]]:
    """module -> the workspace modules it imports (parents included: importing a.b runs a).

    A module's own ancestors are left out: Python has run them before the module itself, so
    `navhd.bags.datasets` importing `navhd.bags.join` does not re-enter `navhd/bags/__init__`.
    """
    edges: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        targets = set()
        for name in imports_of(module, path):
            parts = name.split(".")
            for i in range(1, len(parts) + 1):
                prefix = ".".join(parts[:i])
                if prefix in MODULES and prefix != module and not module.startswith(prefix + "."):
                    targets.add(prefix)
        edges[module] = targets
    return edges


EDGES = workspace_edges()


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))
    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_checker_sees_every_package_and_resolves_relative_imports():
    assert {m.split(".")[0] for m in MODULES} == set(ROOTS)
    assert "navhd.layout" in EDGES["navhd_sim.geometry"]  # absolute
    assert "navhd_sim.world" in EDGES["navhd_sim.env"]  # relative (`from .world import`)
    assert "navhd.wire.messages" in EDGES["navhd.actions"]


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_among_the_projects_modules():
    found = cycles(EDGES)
    assert not found, "import cycles (function-local imports count):\n" + "\n".join(
        " <-> ".join(c) for c in found
    )


def test_every_import_follows_the_layer_rule():
    wrong = []
    for module, targets in EDGES.items():
        for target in targets:
            if layer(target) not in ALLOWED[layer(module)]:
                wrong.append(f"{module} ({layer(module)}) imports {target} ({layer(target)})")
    assert not wrong, "imports against the layer rule:\n" + "\n".join(sorted(wrong))


def test_the_ros_free_layers_import_no_rclpy():
    wrong = []
    for module, path in MODULES.items():
        if layer(module) in ROS_FREE:
            for name in imports_of(module, path):
                if name.split(".")[0] in ROS_PREFIXES:
                    wrong.append(f"{module} imports {name}")
    assert not wrong, "\n".join(sorted(wrong))


def _exec_depends(package: str) -> set[str]:
    root = ET.parse(REPO / PACKAGE_XML[package] / "package.xml").getroot()
    return {e.text.strip() for e in root if e.tag in ("exec_depend", "depend") and e.text}


@pytest.mark.parametrize("package", sorted(PACKAGE_XML))
def test_package_xml_declares_what_the_code_imports_and_nothing_against_the_rule(package):
    imported = {
        target.split(".")[0]
        for module, targets in EDGES.items() if module.split(".")[0] == package
        for target in targets
    } - {package}
    declared = _exec_depends(package) & set(PACKAGE_XML)
    assert imported <= declared, f"{package} imports {imported - declared} undeclared"
    order = ["navhd", "navhd_sim", "navhd_bringup"]
    above = set(order[order.index(package) + 1:])
    assert not (declared & above), f"{package}/package.xml depends on {declared & above} above it"
