"""labelgen's import graph, read statically from every `import` and `from` statement (function-level ones and those
under TYPE_CHECKING included): no cycle between modules, and packages layered as docs/architecture.md "Layers"
draws them, each importing only packages of lower layers (so no cycle between packages either).

A package is labelgen.X's first component; each top-level module (labelgen/X.py) is a node of its own, and the
package __init__ "labelgen" too. The command modules (labelgen/cli.py and those its COMMAND_MODULES names) are the
top layer, "cli": they wire packages together (labelgen train's validation takes eval's pose scorer) and nothing
imports them. Modules named in strings (COMMAND_MODULES, a teacher's "module:factory", the forkserver's preload)
are loaded by name at run time and are no edge here."""
import ast
import itertools
from dataclasses import dataclass
from pathlib import Path

from labelgen.cli import COMMAND_MODULES

ROOT = Path(__file__).resolve().parents[1] / "labelgen"
CLI = "cli"
# bottom first; a package imports only packages of lower layers
LAYERS = (
    ("errors", "_version", "output_layout"),
    ("spec", "structured", "device", "progress", "files", "process_memory"),
    ("ops", "labelgen"),
    ("fields", "taxonomy"),
    ("labels", "io", "testing"),
    ("shards", "demo", "teachers"),
    ("input_kinds", "report"),
    ("engine", "train"),
    ("eval",),
    (CLI,),
)


@dataclass(frozen=True)
class Edge:
    source: str        # importing module, dotted
    target: str        # imported module, dotted
    where: str         # path:line of the statement


def module_files(root: Path) -> dict[str, Path]:
    """Dotted module name -> file of every module under the package folder `root` (a package is its __init__)."""
    modules = {}
    for path in root.rglob("*.py"):
        parts = (root.name, *path.relative_to(root).with_suffix("").parts)
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def _imported(module: str, node: ast.AST, modules: dict[str, Path]) -> list[str]:
    """The modules an import statement of `module` loads: `from P import x` is P.x when that is a module (so
    `from . import x` is the sibling module x), else P itself."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    package = module if modules[module].name == "__init__.py" else module.rpartition(".")[0]
    base = package
    for _ in range(node.level - 1):
        base = base.rpartition(".")[0]
    if node.level == 0:
        base = node.module
    elif node.module:
        base = f"{base}.{node.module}"
    return [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]


def import_edges(root: Path) -> list[Edge]:
    """Every import of a module under `root` by a module under `root`, once per statement and target."""
    modules = module_files(root)
    edges = []
    for module, path in sorted(modules.items()):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                where = f"{path.relative_to(root.parent)}:{node.lineno}"
                edges += [Edge(module, target, where) for target in _imported(module, node, modules)
                          if target in modules and target != module]
    return edges


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle [a, b, ..., a] through each strongly connected component of more than one node (Tarjan's)."""
    index, low, stack, on_stack, components = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for after in sorted(graph.get(node, ())):
            if after not in index:
                visit(after)
                low[node] = min(low[node], low[after])
            elif after in on_stack:
                low[node] = min(low[node], index[after])
        if low[node] == index[node]:
            component = set()
            while node not in component:
                component.add(stack.pop())
            on_stack.difference_update(component)
            if len(component) > 1:
                components.append(component)

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return [_cycle_in(graph, component) for component in components]


def _cycle_in(graph: dict[str, set[str]], component: set[str]) -> list[str]:
    """The shortest way from the component's first node back to itself, inside the component."""
    start = min(component)
    paths, seen = [[start]], set()
    while paths:
        path = paths.pop(0)
        for after in sorted(graph[path[-1]] & component):
            if after == start:
                return [*path, start]
            if after not in seen:
                seen.add(after)
                paths.append([*path, after])
    raise AssertionError(f"no cycle in the component {sorted(component)}")


def _graph(edges: list[Edge], node) -> tuple[dict[str, set[str]], dict[tuple[str, str], Edge]]:
    """The graph of node(module) over `edges`, and one statement standing for each of its edges."""
    graph, witness = {}, {}
    for edge in edges:
        source, target = node(edge.source), node(edge.target)
        graph.setdefault(target, set())
        if source != target:
            graph.setdefault(source, set()).add(target)
            witness.setdefault((source, target), edge)
    return graph, witness


def _described(cycle: list[str], witness: dict[tuple[str, str], Edge]) -> str:
    steps = [witness[step] for step in itertools.pairwise(cycle)]
    return " -> ".join(cycle) + "".join(f"\n    {edge.where}: {edge.source} imports {edge.target}" for edge in steps)


def package_of(module: str, commands=frozenset(COMMAND_MODULES) | {"labelgen.cli"}) -> str:
    """The node of a module in the package graph: CLI for a command module, else labelgen.X's X."""
    return CLI if module in commands else (module.split(".")[1] if "." in module else module)


def _cycle_report(edges: list[Edge], node) -> str:
    graph, witness = _graph(edges, node)
    return "\n".join(_described(cycle, witness) for cycle in _cycles(graph))


def test_no_module_imports_one_that_imports_it_back():
    found = _cycle_report(import_edges(ROOT), lambda module: module)
    assert not found, f"import cycles between modules (move what both need into a module below them):\n{found}"


def test_no_package_imports_one_that_imports_it_back():
    found = _cycle_report(import_edges(ROOT), package_of)
    assert not found, f"import cycles between packages (docs/architecture.md 'Layers'):\n{found}"


def test_each_package_imports_only_lower_layers():
    layer = {package: height for height, packages in enumerate(LAYERS) for package in packages}
    graph, witness = _graph(import_edges(ROOT), package_of)
    unplaced = sorted(set(graph) - set(layer))
    assert not unplaced, f"in no layer: {unplaced}; add them to LAYERS here and to docs/architecture.md 'Layers'"
    upward = [f"{edge.where}: {edge.source} imports {edge.target}: {source} (layer {layer[source]}) may import "
              f"only layers below it, not {target} (layer {layer[target]})"
              for (source, target), edge in sorted(witness.items()) if layer[source] <= layer[target]]
    assert not upward, "imports against the layering (docs/architecture.md 'Layers'):\n" + "\n".join(upward)


def test_the_file_plumbing_imports_only_the_errors():
    below = {edge.target for edge in import_edges(ROOT) if package_of(edge.source) == "files"}
    assert {package_of(target) for target in below} <= {"files", "errors"}, sorted(below)


def test_nothing_imports_a_command_module():
    importers = [f"{edge.where}: {edge.target}" for edge in import_edges(ROOT) if package_of(edge.target) == CLI]
    assert not importers, f"a command module is the top: only labelgen.cli loads it, by name: {importers}"


def test_the_analysis_finds_cycles_through_every_kind_of_import(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("")
    (package / "a.py").write_text("from .sub import b\n")
    (package / "sub" / "b.py").write_text("def f():\n    from .. import c\n")     # function-level, `from . import`
    (package / "c.py").write_text("import pkg.d\n")
    (package / "d.py").write_text("from pkg.a import name\n")              # a name of module a: the module a
    (package / "e.py").write_text("from . import name_of_the_package\n")   # the package itself
    edges = import_edges(package)
    assert {(edge.source, edge.target) for edge in edges} == {
        ("pkg.a", "pkg.sub.b"), ("pkg.sub.b", "pkg.c"), ("pkg.c", "pkg.d"), ("pkg.d", "pkg.a"), ("pkg.e", "pkg")}
    report = _cycle_report(edges, lambda module: module)
    assert report.splitlines()[0] == "pkg.a -> pkg.sub.b -> pkg.c -> pkg.d -> pkg.a"
    assert "pkg/sub/b.py:2: pkg.sub.b imports pkg.c" in report
    assert _cycle_report([edge for edge in edges if edge.source != "pkg.d"], lambda module: module) == ""
    by_top = _cycle_report(edges, lambda module: "sub" if ".sub" in module else "top")
    assert by_top.splitlines()[0] == "sub -> top -> sub"
