"""The realization names `--realize` accepts, known without importing JAX.

The names are declared once, by each realization class (`AbstractRealization.names`), and
collected by `jaxinterp.realize.registry()`, which needs the classes and so JAX. `--help` and
argument errors must not import JAX, so when `jaxinterp.realize` has not been imported yet the
built-in names are read from the `names = (...)` declarations in the source of
`jaxinterp/realize/` (parsed, not run). When it has (a program that defined a plug-in before
calling `main`), the registry itself is asked, plug-ins included.
"""

import ast
import pathlib
import sys

REALIZE_DIR = pathlib.Path(__file__).resolve().parents[1] / "realize"


def declared_names(folder: pathlib.Path = REALIZE_DIR) -> tuple[str, ...]:
    """The names declared by the classes in the modules of `folder` (a class-level
    `names = ("a", "b")`, annotated or not), sorted; `()` where the sources cannot be read."""
    found: set[str] = set()
    for path in sorted(folder.glob("*.py")):
        try:
            tree = ast.parse(path.read_text(encoding="utf-8"))
        except (OSError, SyntaxError, UnicodeDecodeError):
            continue
        for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
            for node in cls.body:
                target: ast.expr | None = None
                if isinstance(node, ast.AnnAssign):
                    target = node.target
                elif isinstance(node, ast.Assign) and len(node.targets) == 1:
                    target = node.targets[0]
                value = getattr(node, "value", None)
                if isinstance(target, ast.Name) and target.id == "names" and value is not None:
                    try:
                        names = ast.literal_eval(value)
                    except ValueError:
                        continue
                    found.update(n for n in names if isinstance(n, str))
    return tuple(sorted(found))


def realization_names() -> tuple[str, ...]:
    """The names `--realize` accepts: those of `jaxinterp.realize.registry()` if that package is
    imported (plug-ins included), else the built-in ones (`declared_names()`)."""
    realize = sys.modules.get("jaxinterp.realize")
    registry = getattr(realize, "registry", None)
    if registry is not None:
        return tuple(registry())
    return declared_names()
