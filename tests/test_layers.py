"""Imports run one way (``docs/development.md``, "Layers"): the package's import graph has no
cycle, and no module imports one of a higher layer.

The graph is read from the source (an AST walk over ``hgrail_bench/``, ``envs/`` and
``agents/``), not from what an import happens to load: every ``import`` and ``from ...
import`` of the package's own modules counts, at module level and inside functions alike, so
that an import moved into a function to dodge a cycle is still a cycle. Imports under ``if
TYPE_CHECKING:`` do not run and do not count (they only name types for annotations).
Modules imported by a string (``importlib.import_module``: the systems' registry, a config's
``module:Class``) are not edges.
"""

from __future__ import annotations

import ast
import fnmatch
import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the folders of the package and the module each one is (the symlinks hgrail_bench/envs and
#: hgrail_bench/agents make envs/ and agents/ its subpackages)
FOLDERS = {
    "hgrail_bench": "hgrail_bench",
    "envs": "hgrail_bench.envs",
    "agents": "hgrail_bench.agents",
}
PACKAGE = "hgrail_bench"

#: The layers, lowest first: a module may import its own layer's modules and lower layers',
#: never a higher layer's. Names are relative to ``hgrail_bench`` ("" is the package itself,
#: which registers the Gymnasium environments); patterns (fnmatch) apply after exact names.
LAYERS: list[tuple[str, list[str]]] = [
    ("errors, records and the kernel switch", ["errors", "kernels", "records", "records.*"]),
    # the package's __init__ imports envs (registration) and nothing else
    ("world", ["", "envs", "envs.*"]),
    # the options environment's options are agents' skills (agents/option_skills.py)
    ("agents", ["agents", "agents.*", "envs.options"]),
    # metrics (scoring) is here: every run stores its summary.json (summary.write_summary)
    ("harness", ["harness", "harness.*"]),
    ("analysis", ["analysis", "analysis.*"]),
    ("leaderboard", ["leaderboard", "leaderboard.*"]),
    ("command line", ["cli", "cli.*", "__main__"]),
]

Graph = dict[str, dict[str, list[int]]]  # importer -> imported -> line numbers


def find_modules(root: Path, folders: Mapping[str, str]) -> dict[str, Path]:
    """Module name -> file, for every ``.py`` file under each folder (recursively; a linked
    folder, as hgrail_bench/envs, is walked as the folder it links to)."""
    found: dict[str, Path] = {}
    for folder, package in folders.items():
        for path in sorted((root / folder).rglob("*.py")):
            parts = path.relative_to(root / folder).with_suffix("").parts
            linked = any(
                (root / folder).joinpath(*parts[:i]).is_symlink() for i in range(1, len(parts))
            )
            if linked or "__pycache__" in parts:
                continue
            name = parts[:-1] if parts[-1] == "__init__" else parts
            found[".".join([package, *name])] = path
    return found


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement that can run: anywhere but under ``if TYPE_CHECKING:``."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def _targets(module: str, is_package: bool, node: ast.Import | ast.ImportFrom) -> list[str]:
    """What ``node`` (in ``module``) imports: module names, and for ``from X import name``
    the submodule ``X.name`` where ``name`` is one, else ``X``."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[: len(base) - node.level + 1]
        source = ".".join([*base, *([node.module] if node.module else [])])
    else:
        source = node.module or ""
    return [f"{source}.{alias.name}" for alias in node.names] + [source]


def import_graph(modules: Mapping[str, Path]) -> Graph:
    """Who imports whom among ``modules``, with the lines of the imports."""
    graph: Graph = {name: {} for name in modules}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        for node in _imports(ast.parse(path.read_text(), str(path))):
            targets = _targets(name, is_package, node)
            if isinstance(node, ast.ImportFrom):
                *named, source = targets
                targets = [t for t in named if t in modules]
                if len(targets) < len(named):
                    targets.append(source)  # some names are the module's own (not submodules)
            for target in targets:
                if target in modules and target != name:
                    graph[name].setdefault(target, []).append(node.lineno)
    return graph


def find_cycle(graph: Graph) -> list[str] | None:
    """One import cycle as ``[a, b, ..., a]``, or ``None`` when the graph has none."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for target in sorted(graph.get(node, {})):
            if state.get(target) == 1:
                return [*path[path.index(target) :], target]
            if target not in state and (cycle := visit(target)) is not None:
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)) is not None:
            return cycle
    return None


def cyclic_groups(graph: Graph) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan): each holds at
    least one cycle, and every cycle lies in one of them."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups: list[set[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for target in sorted(graph.get(node, {})):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            group = set()
            while (member := stack.pop()) != node:
                group.add(member)
            group.add(node)
            if len(group) > 1:
                groups.append(group)

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return groups


def describe_cycle(cycle: Sequence[str], graph: Graph, modules: Mapping[str, Path]) -> str:
    steps = [
        f"{a} (line {', '.join(map(str, graph[a][b]))} of {modules[a].name}) imports {b}"
        for a, b in itertools.pairwise(cycle)
    ]
    return "import cycle: " + "; ".join(steps)


def layer_of(module: str, layers: Sequence[tuple[str, list[str]]] = LAYERS) -> int | None:
    """The index in ``layers`` of ``module`` (a full name), or ``None`` when it has none."""
    name = module.removeprefix(PACKAGE).removeprefix(".")
    for index, (_, names) in enumerate(layers):
        if name in names:
            return index
    for index, (_, names) in enumerate(layers):
        if any(fnmatch.fnmatchcase(name, pattern) for pattern in names if "*" in pattern):
            return index
    return None


def layer_violations(
    graph: Graph, layers: Sequence[tuple[str, list[str]]] = LAYERS
) -> dict[tuple[str, str], str]:
    """Every import of a higher layer's module: (importer, imported) -> a line saying so."""
    found = {}
    for importer, targets in sorted(graph.items()):
        low = layer_of(importer, layers)
        for target, lines in sorted(targets.items()):
            high = layer_of(target, layers)
            if low is not None and high is not None and high > low:
                found[importer, target] = (
                    f"{importer} ({layers[low][0]}) imports {target} ({layers[high][0]}) at "
                    f"line {', '.join(map(str, lines))}"
                )
    return found


@pytest.fixture(scope="module")
def package() -> tuple[dict[str, Path], Graph]:
    modules = find_modules(ROOT, FOLDERS)
    return modules, import_graph(modules)


def test_the_walk_sees_the_package(package: tuple[dict[str, Path], Graph]) -> None:
    modules, graph = package
    assert {"hgrail_bench.cli.main", "hgrail_bench.envs.task", "hgrail_bench.agents.base"} <= set(
        modules
    )
    assert not any(".envs.envs" in m or ".agents.agents" in m for m in modules)
    # module-level, function-level and relative imports are all edges
    assert "hgrail_bench.harness.config" in graph["hgrail_bench.harness.protocol"]
    assert "hgrail_bench.harness.runner" in graph["hgrail_bench.cli.run"]  # inside cmd_run
    assert "hgrail_bench.agents.compiled" in graph["hgrail_bench.agents.kernels"]  # numba
    assert "hgrail_bench.envs.task" in graph["hgrail_bench.agents.base"]


def test_the_package_has_no_import_cycle(package: tuple[dict[str, Path], Graph]) -> None:
    modules, graph = package
    cycle = find_cycle(graph)
    assert cycle is None, describe_cycle(cycle, graph, modules)
    assert cyclic_groups(graph) == []


def test_every_module_has_a_layer(package: tuple[dict[str, Path], Graph]) -> None:
    modules, _ = package
    missing = sorted(m for m in modules if layer_of(m) is None)
    assert not missing, f"add these modules to LAYERS in tests/test_layers.py: {missing}"


def test_no_module_imports_a_higher_layer(package: tuple[dict[str, Path], Graph]) -> None:
    _, graph = package
    violations = layer_violations(graph)
    assert not violations, "\n".join(violations.values())


def _tree(root: Path, files: Mapping[str, str]) -> dict[str, Path]:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return find_modules(root, {"hgrail_bench": "hgrail_bench", "envs": "hgrail_bench.envs"})


def test_the_checker_catches_a_planted_cycle(tmp_path: Path) -> None:
    """A cycle through a function-level import and a subpackage is found and named; the
    same import under ``if TYPE_CHECKING:`` is not a cycle."""
    modules = _tree(
        tmp_path,
        {
            "hgrail_bench/__init__.py": "",
            "hgrail_bench/config.py": "from .envs import task\n",
            "hgrail_bench/systems.py": "def f():\n    from .config import X\n",
            "envs/__init__.py": "",
            "envs/task.py": "import hgrail_bench.systems\n",
        },
    )
    graph = import_graph(modules)
    cycle = find_cycle(graph)
    assert cycle is not None and cycle[0] == cycle[-1]
    assert set(cycle) == {"hgrail_bench.config", "hgrail_bench.envs.task", "hgrail_bench.systems"}
    assert cyclic_groups(graph) == [set(cycle)]
    message = describe_cycle(cycle, graph, modules)
    assert "hgrail_bench.systems (line 2 of systems.py) imports hgrail_bench.config" in message

    typed = "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .config import X\n"
    (tmp_path / "hgrail_bench" / "systems.py").write_text(typed)
    assert find_cycle(import_graph(modules)) is None


def test_the_checker_catches_a_planted_upward_import(tmp_path: Path) -> None:
    modules = _tree(
        tmp_path,
        {
            "hgrail_bench/__init__.py": "",
            "hgrail_bench/cli.py": "from .envs.task import Task\n",
            "envs/__init__.py": "",
            "envs/task.py": "class Task:\n    def run(self):\n        from ..cli import main\n",
        },
    )
    violations = layer_violations(import_graph(modules))
    assert violations == {
        ("hgrail_bench.envs.task", "hgrail_bench.cli"): (
            "hgrail_bench.envs.task (world) imports hgrail_bench.cli (command line) at line 3"
        )
    }
