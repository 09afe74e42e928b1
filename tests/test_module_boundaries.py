"""How the project's modules depend on each other, read from their source with `ast`: no module
imports one that imports it back (at module level, in a function, or under TYPE_CHECKING), and
no module reaches into another's private names (`_name`)."""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("envs", "workloads", "orchestrator")


def project_modules() -> dict[str, Path]:
    """{dotted module name: source file} of every module of the project's packages."""
    modules = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


MODULES = project_modules()


@dataclass(frozen=True)
class Imported:
    """One name an import statement brings in: the project module it comes from, and the name
    taken from that module (None for `import module` or a submodule imported by name)."""

    module: str
    name: str | None
    line: int


def _package_of(module: str) -> str:
    return module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]


def _absolute(importer: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = _package_of(importer).split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _project_module(dotted: str) -> str | None:
    """The project module `dotted` names, or the longest project module it is inside."""
    while dotted and dotted not in MODULES:
        dotted = dotted.rpartition(".")[0]
    return dotted or None


def imports_of(module: str, tree: ast.Module) -> list[Imported]:
    """Every project import of a module's source, wherever it is in the file."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = _project_module(alias.name)
                if target is not None:
                    found.append(Imported(target, None, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            source = _absolute(module, node)
            for alias in node.names:
                if f"{source}.{alias.name}" in MODULES:  # a submodule imported by name
                    found.append(Imported(f"{source}.{alias.name}", None, node.lineno))
                elif source in MODULES:
                    found.append(Imported(source, alias.name, node.lineno))
    return found


def _trees() -> dict[str, ast.Module]:
    return {module: ast.parse(path.read_text(), filename=str(path)) for module, path in MODULES.items()}


TREES = _trees()


def import_graph() -> dict[str, set[str]]:
    """{module: the project modules it imports}; a module importing its own package (its
    __init__ runs first anyway) is not an edge unless it takes a name defined there."""
    graph = {}
    for module, tree in TREES.items():
        graph[module] = {imported.module for imported in imports_of(module, tree) if imported.module != module}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (a path that returns to its start) through each strongly connected group of modules."""
    index, low, on_stack, stack, groups = {}, {}, set(), [], []

    def visit(node: str) -> None:  # Tarjan's algorithm
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for successor in sorted(graph[node]):
            if successor not in index:
                visit(successor)
                low[node] = min(low[node], low[successor])
            elif successor in on_stack:
                low[node] = min(low[node], index[successor])
        if low[node] == index[node]:
            group = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                group.append(member)
                if member == node:
                    break
            if len(group) > 1:
                groups.append(set(group))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return [_path_around(graph, group) for group in groups]


def _path_around(graph: dict[str, set[str]], group: set[str]) -> list[str]:
    start = min(group)
    paths = {start: [start]}
    frontier = [start]
    while frontier:  # breadth first: the shortest way back to the start
        following = []
        for node in frontier:
            for successor in sorted(graph[node] & group):
                if successor == start:
                    return [*paths[node], start]
                if successor not in paths:
                    paths[successor] = [*paths[node], successor]
                    following.append(successor)
        frontier = following
    raise AssertionError(f"{sorted(group)} has no cycle through {start}")


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_uses(module: str, tree: ast.Module) -> list[str]:
    """Where a module imports a private name of another project module or reads one as an
    attribute of a project module it imported (`module._name`)."""
    found = []
    bound: dict[str, str] = {}  # a local name -> the project module it is bound to
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.asname and alias.name in MODULES:
                    bound[alias.asname] = alias.name
                elif alias.name in MODULES:  # `import a.b` binds `a`
                    bound[alias.name.split(".")[0]] = alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            source = _absolute(module, node)
            for alias in node.names:
                if f"{source}.{alias.name}" in MODULES:
                    bound[alias.asname or alias.name] = f"{source}.{alias.name}"
    for imported in imports_of(module, tree):
        if imported.name is not None and _private(imported.name) and imported.module != module:
            found.append(
                f"{MODULES[module].relative_to(ROOT)}:{imported.line}: imports {imported.module}.{imported.name}"
            )
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and _private(node.attr)):
            continue
        dotted, value = [], node.value
        while isinstance(value, ast.Attribute):
            dotted.insert(0, value.attr)
            value = value.value
        if isinstance(value, ast.Name) and value.id in bound:
            owner = ".".join([bound[value.id], *dotted])
            if owner in MODULES and owner != module:
                found.append(f"{MODULES[module].relative_to(ROOT)}:{node.lineno}: uses {owner}.{node.attr}")
    return found


def test_every_package_of_the_project_is_read():
    assert {module.split(".")[0] for module in MODULES} == set(PACKAGES)
    assert "orchestrator.store.demo_store" in MODULES and "envs.core" in MODULES


def test_no_module_imports_one_that_imports_it_back():
    found = cycles(import_graph())
    assert not found, "import circles:\n" + "\n".join(" -> ".join(cycle) for cycle in found)


def test_no_module_uses_a_private_name_of_another():
    found = [use for module, tree in TREES.items() for use in private_uses(module, tree)]
    assert not found, "private names used across modules:\n" + "\n".join(found)


@pytest.mark.parametrize(
    ("graph", "expected"),
    [
        ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
        ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, [["a", "b", "c", "a"]]),
        ({"a": {"b"}, "b": {"a"}, "c": {"c"}}, [["a", "b", "a"]]),
    ],
    ids=["a chain", "a circle of three", "a circle of two (an import of itself is not one)"],
)
def test_the_circle_finder_finds_circles_and_only_circles(graph, expected):
    assert cycles(graph) == expected


def test_the_private_name_finder_sees_imports_and_reads_through_imported_modules():
    source = (
        "from orchestrator.config import _private_helper, to_plain\n"
        "from orchestrator.store import demo_store as store_module\n"
        "import orchestrator.store.files\n"
        "store_module._version(None)\n"
        "orchestrator.store.files._secret_parameter('key')\n"
        "store_module.__name__, to_plain(1)\n"
    )
    assert private_uses("orchestrator.cli", ast.parse(source)) == [
        "orchestrator/cli.py:1: imports orchestrator.config._private_helper",
        "orchestrator/cli.py:4: uses orchestrator.store.demo_store._version",
        "orchestrator/cli.py:5: uses orchestrator.store.files._secret_parameter",
    ]
