r"""Traced frame programs kept on disk, so that a later process neither traces nor lowers them.

With JAX's persistent compilation cache warm, what is left of a process's first frame is
Python: tracing the frame program (the modules, the checks, the alignment) and lowering it to
StableHLO, which the cache needs before it can look the executable up. A `ProgramStore` keeps
every checked frame program that `jaxinterp.Programs` traces as a `jax.export.Exported` (its
StableHLO module and calling convention) in the folder `jaxinterp-programs` of the compilation
cache (`jaxinterp.use_compilation_cache`), with the messages of its run-time checks. A later
process that meets the same program loads it and calls it (`jax.jit(exported.call)`), and the
compilation cache gives its executable. A program traced here runs through its own
`exported.call` too, so that both processes compile, and the cache keeps, the same module.

An entry's name is the SHA-256 of everything its trace depends on (`ProgramStore.key`):

- the package's source (every `.py` file of `jaxinterp`) and the versions of JAX, jaxlib,
  equinox, lineax, optimistix, jaxtyping and NumPy;
- JAX's options (all but those of caches and logging) and equinox's `EQX_ON_ERROR`;
- the frame function (a function of `jaxinterp`, with its bound keyword arguments);
- the interpolator's tree structure with its static values, the shapes and dtypes of its
  arrays and of `t`;
- the XLA compiler options, the backend and the device kind.

A structure that holds anything else (a realization, solver or alignment class defined outside
the package, a callable, a value without a canonical form) is never stored: its programs are
traced in every process. The key cannot see a function of the package replaced at run time
(monkeypatching): clear the folder after such a change. An entry that cannot be read or called
is traced again and written anew. Removing the folder (or the whole compilation cache folder)
clears the store; `Programs(store=False)` does without it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import json
import os
import pathlib
import pickle
import tempfile
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

#: The folder of the store inside the compilation cache folder.
FOLDER = "jaxinterp-programs"
#: The layout of an entry; a new layout changes every key.
_FORMAT = 1
_PACKAGES = ("jax", "jaxlib", "equinox", "lineax", "optimistix", "jaxtyping", "numpy")
#: JAX options that change what is cached or logged, never what a trace gives.
_OPTION_WORDS = ("cache", "log", "explain", "mock_gpu", "topology_timeout")
#: The modules whose classes may appear in a stored structure.
_MODULES = ("jaxinterp.", "equinox.", "builtins")


class NotStorable(Exception):
    """A structure (or function) without a canonical form: its programs are not stored."""


def store_folder() -> pathlib.Path | None:
    """`jaxinterp-programs` in JAX's compilation cache folder, `None` when the cache is off."""
    folder = getattr(jax.config, "jax_compilation_cache_dir", None)
    return pathlib.Path(folder) / FOLDER if folder else None


def _qualified(cls: type) -> str:
    name = f"{cls.__module__}.{cls.__qualname__}"
    if not any(name.startswith(m) for m in _MODULES) or "<locals>" in name:
        raise NotStorable(name)
    return name


def _canonical(x: Any) -> Any:
    """A JSON form of a static value: equal forms for values that trace alike."""
    if x is None or isinstance(x, bool | int | float | str | np.generic):
        return [type(x).__name__, repr(x)]
    if isinstance(x, np.dtype):
        return ["dtype", str(x)]
    if isinstance(x, tuple | list | frozenset):
        items = [_canonical(v) for v in x]
        return [
            type(x).__name__,
            sorted(items, key=json.dumps) if isinstance(x, frozenset) else items,
        ]
    if isinstance(x, dict):
        items = [[_canonical(k), _canonical(v)] for k, v in x.items()]
        return ["dict", sorted(items, key=json.dumps)]
    if isinstance(x, type):
        return ["type", _qualified(x)]
    name = _qualified(type(x))
    if name == "jaxinterp._programs.Programs":
        return [name]  # what it changes in a program (compiler options) is in the key
    if name == "equinox._module._flatten._Missing":
        return [name]
    if dataclasses.is_dataclass(x):
        fields = [[f.name, _canonical(getattr(x, f.name))] for f in dataclasses.fields(x)]
        return [name, fields]
    raise NotStorable(name)


def _structure(treedef: Any) -> Any:
    """The canonical form of a tree structure: node types, static data, children."""
    if treedef.num_nodes == 1 and treedef.num_leaves == 1:
        return "*"
    node_type, aux = treedef.node_data()
    return [_qualified(node_type), _canonical(aux), [_structure(c) for c in treedef.children()]]


def _function(fn: Callable) -> Any:
    """The canonical form of a frame function: a module-level function of the package, or a
    `functools.partial` of one with canonical arguments."""
    if isinstance(fn, functools.partial):
        return ["partial", _function(fn.func), _canonical(fn.args), _canonical(fn.keywords)]
    module, name = getattr(fn, "__module__", None), getattr(fn, "__qualname__", None)
    if not (isinstance(module, str) and module.startswith("jaxinterp.") and name):
        raise NotStorable(repr(fn))
    if "<locals>" in name:
        raise NotStorable(name)
    return ["function", module, name]


def _source_digest() -> str:
    """SHA-256 of the package's Python source, file by file in order of their paths."""
    root = pathlib.Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _versions() -> dict[str, str]:
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def _options() -> dict[str, str]:
    return {
        k: repr(v)
        for k, v in sorted(jax.config.values.items())
        if not any(word in k for word in _OPTION_WORDS)
    }


@dataclasses.dataclass
class Entry:
    """A stored program: the exported function of the flat arguments `(arrays, t)` to the flat
    results, the results' layout (`jaxinterp._programs`) and the check messages."""

    exported: Any
    layout: Any
    messages: list


class ProgramStore:
    """The traced programs in `folder` (see the module). The process's part of each key (the
    package's source, versions, JAX's options) is computed once, on the first key."""

    def __init__(self, folder: pathlib.Path):
        self.folder = pathlib.Path(folder)
        self._process: str | None = None

    def key(
        self,
        fn: Callable,
        treedef: Any,
        static: Sequence[Any],
        avals: Sequence[tuple[tuple[int, ...], str]],
        compiler_options: dict | None,
        on_error: str,
    ) -> str | None:
        """The entry's name for this program, or `None` when it is not storable."""
        try:
            program = [
                _function(fn),
                _structure(treedef),
                [_canonical(x) for x in static],
                [[list(shape), dtype] for shape, dtype in avals],
                _canonical(compiler_options),
            ]
        except Exception:  # noqa: BLE001  (NotStorable, or a structure it cannot read)
            return None
        if self._process is None:
            device = jax.devices()[0]
            process = [
                _FORMAT,
                _source_digest(),
                _versions(),
                _options(),
                on_error,
                jax.default_backend(),
                device.device_kind,
            ]
            self._process = json.dumps(process, sort_keys=True)
        text = self._process + json.dumps(program, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    def load(self, key: str) -> Entry | None:
        """The stored entry, or `None` when there is none or it cannot be read (then it is
        traced and written again)."""
        path = self.folder / f"{key}.pkl"
        try:
            data = path.read_bytes()
        except OSError:
            return None
        try:
            entry = pickle.loads(data)
        except Exception:  # another JAX's objects, a truncated file: traced anew
            return None
        return entry if isinstance(entry, Entry) else None

    def save(self, key: str, entry: Entry) -> None:
        """Writes the entry (atomically: a reader sees the old entry or the new one); a
        folder that cannot be written leaves the store as it was."""
        entry = dataclasses.replace(
            entry, exported=dataclasses.replace(entry.exported, _get_vjp=None)
        )
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.folder, suffix=".tmp")
            with os.fdopen(fd, "wb") as f:
                pickle.dump(entry, f)
            os.replace(tmp, self.folder / f"{key}.pkl")
        except (OSError, pickle.PicklingError, TypeError, AttributeError):
            try:
                os.unlink(tmp)
            except (OSError, UnboundLocalError):
                pass
