"""The layering of services/, read from the code's own imports (issue 17).

- The lower layer, services.kernel, imports no other package of services/.
- The transport, services.bus, imports only the kernel.
- No circle of imports between modules, nor between packages.

Imports inside functions count: a circle hidden in a function body is still a circle.
"""

from __future__ import annotations

import ast
import functools
from collections import defaultdict
from pathlib import Path

import networkx as nx

SERVICES = Path(__file__).resolve().parents[1] / "services"


def _module_name(path: Path) -> str:
    parts = path.relative_to(SERVICES.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The services.* modules a file imports (relative imports resolved), anywhere in it."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            out.add(name)
            out.update(f"{name}.{alias.name}" for alias in node.names)  # "from pkg import module"
    return {name for name in out if name == "services" or name.startswith("services.")}


@functools.lru_cache(maxsize=1)
def import_graph() -> nx.DiGraph:
    """Module -> module edges of every import between services' own modules.

    Parsed once per test process (0.6 s) and shared by the tests below, which only read it.
    """
    files = sorted(SERVICES.rglob("*.py"))
    modules = {_module_name(p) for p in files}
    graph = nx.DiGraph()
    graph.add_nodes_from(modules)
    for path in files:
        for name in _imports(path):
            if name in modules and name != _module_name(path):
                graph.add_edge(_module_name(path), name)
    return graph


def package_of(module: str) -> str:
    """The top package under services/ ("services.kernel.step" -> "kernel"; "services.cli" -> "cli")."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def test_the_graph_sees_the_imports_it_checks() -> None:
    graph = import_graph()
    assert graph.has_edge("services.motion.motion_planner", "services.motion.primitives")
    assert graph.has_edge("services.planner.executive", "services.kernel.messages")
    assert len(graph) > 60 and graph.number_of_edges() > 150


def test_no_module_imports_itself_round_a_circle() -> None:
    cycles = list(nx.simple_cycles(import_graph()))
    assert cycles == [], f"import circles: {cycles[:5]}"


def test_no_package_imports_another_that_imports_it_back() -> None:
    packages: dict[str, set[str]] = defaultdict(set)
    for a, b in import_graph().edges:
        if package_of(a) != package_of(b) and package_of(a) != "services":
            packages[package_of(a)].add(package_of(b))
    graph = nx.DiGraph([(a, b) for a, targets in packages.items() for b in targets])
    assert list(nx.simple_cycles(graph)) == [], dict(packages)


def test_the_kernel_imports_no_service() -> None:
    leaks = sorted((a, b) for a, b in import_graph().edges
                   if package_of(a) == "kernel" and package_of(b) != "kernel")
    assert leaks == [], f"the lower layer imports a service package: {leaks}"


def test_the_bus_imports_only_the_kernel() -> None:
    leaks = sorted((a, b) for a, b in import_graph().edges
                   if package_of(a) == "bus" and package_of(b) not in ("bus", "kernel"))
    assert leaks == [], f"the transport imports a service package: {leaks}"
