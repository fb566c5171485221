"""jaxinterp: planar shape interpolation with logarithmic metric blending.

An implementation of Feldman & Ben-Chen, "On Planar Shape Interpolation With Logarithmic Metric
Blending" (SIGGRAPH 2025) in JAX: jit-compiled, vmapped over frames and differentiable with respect
to `t` and the vertices. Use float64 (`jax.config.update("jax_enable_x64", True)`).

The public names are listed in `__init__.pyi`, the one list (explicit re-exports, as in any
package) that type checkers read; here each is imported on first use, so that `import jaxinterp`
and the command line's `--help` and argument errors do not import JAX.
"""

import ast
import importlib
import pathlib

__version__ = "0.1.0"


def _public_names() -> dict[str, tuple[str, str | None]]:
    """`name -> (module, attribute)` from the re-exports of `__init__.pyi` (attribute `None`:
    the name is a subpackage or module of its own)."""
    tree = ast.parse(pathlib.Path(__file__).with_name("__init__.pyi").read_text())
    names: dict[str, tuple[str, str | None]] = {}
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            for alias in node.names:
                if node.module is None:
                    names[alias.asname or alias.name] = ("." + alias.name, None)
                else:
                    names[alias.asname or alias.name] = ("." + node.module, alias.name)
    return names


_PUBLIC = _public_names()
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    try:
        module, attribute = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = importlib.import_module(module, __name__)
    if attribute is not None:
        value = getattr(value, attribute)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
