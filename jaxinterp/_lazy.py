"""Lazy re-exports: a package's public names, listed once in its `__init__.pyi`, imported on
first use.

The stub holds the explicit re-exports (`from ._mesh import Mesh as Mesh`) that type checkers and
readers see; `attach` turns them into a module `__getattr__`, so that importing a package does
not import what it re-exports (the command line's `--help` must not import JAX). This is the
"stub" form of Scientific Python's SPEC 1 (lazy loading of submodules and functions).
"""

import ast
import importlib
import pathlib
from collections.abc import Callable


def _public_names(stub: pathlib.Path) -> dict[str, tuple[str, str | None]]:
    """`name -> (module, attribute)` from the relative re-exports of `stub` (attribute `None`:
    the name is a subpackage or module of its own)."""
    names: dict[str, tuple[str, str | None]] = {}
    for node in ast.parse(stub.read_text()).body:
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            for alias in node.names:
                name = alias.asname or alias.name
                if node.module is None:
                    names[name] = ("." + alias.name, None)
                else:
                    names[name] = ("." + node.module, alias.name)
    return names


def attach(package: str, init_file: str) -> tuple[Callable, Callable, list[str]]:
    """`(__getattr__, __dir__, __all__)` for the package `package` whose `__init__.py` is
    `init_file`, from the re-exports of the `__init__.pyi` beside it."""
    public = _public_names(pathlib.Path(init_file).with_name("__init__.pyi"))
    module_globals = importlib.import_module(package).__dict__

    def __getattr__(name: str):
        try:
            module, attribute = public[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = importlib.import_module(module, package)
        if attribute is not None:
            value = getattr(value, attribute)
        module_globals[name] = value  # later lookups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted(set(module_globals) | set(public))

    return __getattr__, __dir__, sorted(public)
