"""The modules of blocks/ import each other without a cycle (function-level imports count; those
under `if TYPE_CHECKING:` do not), but for one edge: Diagram.to_spec reads a Spec back."""

from __future__ import annotations

import ast
from pathlib import Path

BLOCKS = Path(__file__).resolve().parents[2] / "blocks"
ALLOWED = ("blocks.diagram", "blocks.spec")  # Diagram.to_spec: a Spec needs a Diagram to read into

Graph = dict[str, dict[str, bool]]  # module -> imported module -> whether at module level


def module_name(path: Path) -> str:
    """The dotted module name of a file under blocks/ (a package by its __init__.py)."""
    parts = path.relative_to(BLOCKS.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.AST) -> bool:
    """Whether `node` is an `if TYPE_CHECKING:` (or `typing.TYPE_CHECKING`) statement."""
    test = node.test if isinstance(node, ast.If) else None
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.Module) -> list[tuple[ast.Import | ast.ImportFrom, bool]]:
    """Every import statement outside `if TYPE_CHECKING:`, and whether it is at module level."""
    found: list[tuple[ast.Import | ast.ImportFrom, bool]] = []
    pending: list[tuple[ast.AST, bool]] = [(tree, True)]
    while pending:
        node, top = pending.pop()
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import | ast.ImportFrom):
                found.append((child, top))
            elif _is_type_checking(child):
                pending.append((ast.Module(body=child.orelse, type_ignores=[]), top))
            else:
                nested = isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
                pending.append((child, top and not nested))
    return found


def _targets(node: ast.Import | ast.ImportFrom, importer: str, is_package: bool) -> list[str]:
    """The modules an import statement names (for `from X import y`, X.y when y is a module)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if node.level:
        package = importer.split(".") if is_package else importer.split(".")[:-1]
        package = package[: len(package) - node.level + 1]
        base = ".".join([*package, node.module] if node.module else package)
    else:
        base = node.module or ""
    return [base, *(f"{base}.{alias.name}" for alias in node.names)]


def import_graph() -> Graph:
    """Every module of blocks/ and the modules of blocks/ it imports."""
    files = {module_name(path): path for path in BLOCKS.rglob("*.py")}
    graph: Graph = {name: {} for name in files}
    for name, path in files.items():
        tree = ast.parse(path.read_text(), str(path))
        for node, top in _imports(tree):
            for target in _targets(node, name, path.name == "__init__.py"):
                if target in files and target != name and not _is_parent(target, node, files):
                    graph[name][target] = graph[name].get(target, False) or top
    return graph


def _is_parent(target: str, node: ast.AST, files: dict[str, Path]) -> bool:
    """Whether `target` is only the package of a module named by `from target import module`."""
    return isinstance(node, ast.ImportFrom) and all(
        f"{target}.{alias.name}" in files for alias in node.names
    )


def find_cycle(graph: Graph) -> list[str] | None:
    """A cycle of modules (the first repeated at the end), or None when the graph is acyclic."""
    state: dict[str, int] = {}  # 1 on the current path, 2 finished
    for root in sorted(graph):
        if state.get(root):
            continue
        path, stack = [root], [iter(sorted(graph[root]))]
        state[root] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                stack.pop()
                state[path.pop()] = 2
            elif state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph.get(nxt, {}))))
    return None


def test_blocks_imports_form_a_dag_but_for_to_spec() -> None:
    graph = import_graph()
    importer, imported = ALLOWED
    assert imported in graph[importer], f"the allowed edge {importer} -> {imported} is gone"
    assert not graph[importer][imported], f"{importer} imports {imported} at module level"
    del graph[importer][imported]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle in blocks/: " + " -> ".join(cycle or [])


def test_the_graph_sees_function_level_imports_and_names_a_cycle() -> None:
    graph = import_graph()
    assert "blocks.layout" in graph["blocks.system"]  # module level
    assert graph["blocks.system"]["blocks.layout"]
    assert "blocks.library" in graph["blocks"]  # `from . import library`
    cycle = find_cycle({"a": {"b": True}, "b": {"c": False}, "c": {"a": True}, "d": {}})
    assert cycle == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b": True}, "b": {}, "c": {"a": False}}) is None
