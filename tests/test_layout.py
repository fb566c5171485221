"""The package's layout: the data goes one way through the stages, no module imports itself back
(directly or around a circle), and no module is longer than a reader can hold (`MAX_LINES`).

Every import inside `jaxinterp` is read from the source (at module level and inside functions,
since a deferred import is still a dependency), resolved to the module it names, and checked:

- no circle among modules (an import for annotations only, under `if TYPE_CHECKING:`, counts
  too: a type that names its importer is a circle for the reader and the type checker);
- a module imports only from its own subpackage or from a lower stage (`STAGES`); the
  top-level package (all the public names) only from the command line.
"""

import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "jaxinterp"

#: The stages, lowest first; a module may import from its own stage's package or a lower stage.
#: Top-level modules (`_interpolate`, `_cache`, ...) are the frame stage.
STAGES = {
    "solve": 0,
    "geometry": 1,
    "blend": 2,
    "realize": 3,
    "": 4,  # the frame: jaxinterp._interpolate, _cache, _lazy
    "inputs": 4,
    "plot": 5,  # above inputs: its animations are written by the one atomic writer
    "poses": 5,
    "deform": 5,
    "_cli": 6,
}


def _module_name(path: pathlib.Path) -> str:
    parts = ["jaxinterp", *path.relative_to(PACKAGE).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, pathlib.Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(name: str, path: pathlib.Path, modules) -> set[str]:
    """The modules of the package that `name` imports."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("jaxinterp"):
                continue
            for alias in node.names:  # `from . import _plot` imports a module
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in modules else target)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("jaxinterp")}
    return {m for m in found if m in modules and m != name}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _stage(module: str) -> tuple[str, int]:
    parts = module.split(".")
    package = parts[1] if len(parts) > 2 or module.endswith("__init__") else ""
    if len(parts) == 2 and (PACKAGE / parts[1]).is_dir():
        package = parts[1]  # the subpackage itself (its __init__)
    if package not in STAGES:
        raise AssertionError(f"{module}: subpackage {package!r} has no stage in STAGES")
    return package, STAGES[package]


def test_the_graph_is_read(graph):
    # The reader sees the imports it must: a realization imports the base class, the frame the
    # realizations, the CLI the frame.
    assert "jaxinterp.realize._base" in graph["jaxinterp.realize._lscm"]
    assert "jaxinterp.realize" in graph["jaxinterp._interpolate"]
    assert len(graph) > 40


def test_no_circle_of_imports(graph):
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(module: str) -> None:
        state[module] = 1
        path.append(module)
        for dep in sorted(graph[module]):
            if state.get(dep) == 1:
                circle = path[path.index(dep) :] + [dep]
                raise AssertionError("circle of imports: " + " -> ".join(circle))
            if dep not in state:
                visit(dep)
        path.pop()
        state[module] = 2

    for module in sorted(graph):
        if module not in state and module != "jaxinterp":
            visit(module)


def test_no_import_from_a_higher_stage(graph):
    upward = []
    for module, deps in sorted(graph.items()):
        if module == "jaxinterp":
            continue
        package, level = _stage(module)
        for dep in sorted(deps):
            if dep == "jaxinterp":  # the public surface: only the command line is above it
                if package != "_cli":
                    upward.append(f"{module} -> {dep} (the top-level package)")
                continue
            dep_package, dep_level = _stage(dep)
            if dep_package != package and dep_level >= level:
                upward.append(f"{module} (stage {package or 'frame'}) -> {dep}")
    assert not upward, "imports from a higher or sibling stage:\n" + "\n".join(upward)


#: A module a reader can hold in mind.
MAX_LINES = 450


def test_no_module_is_longer_than_a_reader_can_hold():
    long = {
        name: n
        for name, path in _modules().items()
        if (n := len(path.read_text().splitlines())) > MAX_LINES
    }
    assert not long, f"modules over {MAX_LINES} lines: {long}"
