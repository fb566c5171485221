"""Run-time checks: `equinox.error_if`, or a status that the compiled program returns.

`equinox.error_if` lowers to a host callback, and JAX's persistent compilation cache refuses to
store a program with one. So while `jaxinterp.Programs` traces a program of its own (a concrete
call, `recording(checks)`), every check goes through `jax.experimental.checkify` instead: the
predicate is functionalized (through `vmap`, loops and conditionals) into an error value that
the program returns, and `checks.raise_if_failed(error)` raises the check's message, in Python,
after the call. Under a user's own transformation nothing records, and `error_if` is
`equinox.error_if` as before. Every run-time check of the package goes through `error_if` or
`branched_error_if` here.

The recording belongs to the trace that set it (a context variable, reset when the trace ends),
and the messages to the `Checks` of the program.
"""

from __future__ import annotations

import contextlib
import contextvars
import threading
from collections.abc import Iterator, Sequence
from typing import Any, TypeVar, cast

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import checkify
from jaxtyping import Array, Bool, Int, PyTree

_X = TypeVar("_X", bound=PyTree)
_PREFIX = "jaxinterp check "


class CheckFailed(RuntimeError):
    """A run-time check of a `Programs` program failed; its message is the check's."""


class Checks:
    """The messages of the checks recorded while tracing one program (by number: a message, or
    the sequence of a branched check's messages, indexed at run time), and the reading of the
    error it returns. The messages are data (strings, or a sequence that builds them), so that
    a stored program keeps them (`jaxinterp._program_store`)."""

    def __init__(self, messages: Sequence[str | Sequence[str]] = ()) -> None:
        self._messages: list[str | Sequence[str]] = list(messages)
        self._lock = threading.Lock()

    def add(self, message: str | Sequence[str]) -> int:
        with self._lock:
            self._messages.append(message)  # a sequence may build its messages lazily
            return len(self._messages) - 1

    def messages(self) -> list[str | Sequence[str]]:
        """The messages recorded so far, by number."""
        with self._lock:
            return list(self._messages)

    def text(self, fmt: str, args: Sequence) -> str:
        """The message of a failed check from its format string and payload."""
        if not fmt.startswith(_PREFIX):
            return fmt.format(*args) + " (`check` failed)"
        k = int(fmt[len(_PREFIX) :].split(":", 1)[0])
        message = self._messages[k]
        return message if isinstance(message, str) else message[int(args[0]) if args else 0]

    def message(self, error: checkify.Error) -> str | None:
        """The message of the first failed check in `error` (a program's returned error), or
        None when every check passed."""
        exc = error.get_exception()
        if exc is None:
            return None
        mapping = getattr(exc, "error_mapping", None)  # a batched error: its first element's
        if mapping:
            exc = mapping[min(mapping)]
        fmt = getattr(exc, "fmt_string", None)
        if fmt is None:
            return str(exc)
        return self.text(fmt, exc.args)

    def raise_if_failed(self, error: checkify.Error) -> None:
        """Raises `CheckFailed` with the first failed check's message."""
        msg = self.message(error)
        if msg is not None:
            raise CheckFailed(msg)

    def raise_if_failed_flat(self, layout: "ErrorLayout", leaves: Sequence[Array]) -> None:
        """`raise_if_failed` of an error given as its arrays (`flatten_error`)."""
        found = layout.first_failure(leaves)
        if found is not None:
            raise CheckFailed(self.text(*found))


class ErrorLayout:
    """How to read a `checkify` error from its arrays without its tree structure (which holds
    tracebacks, and so cannot be stored): the number of error kinds, the payload arrays of
    each, and the format string of every check's code. The first failure is checkify's: the
    first failing frame of a batch (in index order), and in it the check of the lowest code."""

    def __init__(self, kinds: int, payloads: Sequence[int], fmts: dict[int, str]):
        self.kinds, self.payloads, self.fmts = kinds, tuple(payloads), dict(fmts)

    def first_failure(self, leaves: Sequence[Array]) -> tuple[str, tuple] | None:
        n = self.kinds
        if n == 0:
            return None
        preds = [np.asarray(p) for p in leaves[:n]]
        if not any(p.any() for p in preds):
            return None
        shape = np.broadcast_shapes(*(p.shape for p in preds))
        preds = [np.broadcast_to(p, shape) for p in preds]
        codes = [np.broadcast_to(np.asarray(c), shape) for c in leaves[n : 2 * n]]
        ends = np.cumsum([2 * n, *self.payloads])
        payloads = [leaves[ends[k] : ends[k + 1]] for k in range(n)]

        def at(x, idx):  # a payload array of one frame of a batch (or the only one)
            x = np.asarray(x)
            return x[idx] if x.shape[: len(shape)] == shape else x

        for idx in np.ndindex(*shape):
            failing = [(int(codes[e][idx]), e) for e in range(n) if preds[e][idx]]
            if failing:
                code, e = min(failing)
                return self.fmts[code], tuple(at(x, idx) for x in payloads[e])
        return None


def flatten_error(error: checkify.Error) -> tuple[list[Array], ErrorLayout]:
    """The arrays of a traced `checkify` error and their `ErrorLayout`."""
    leaves, treedef = jax.tree.flatten(error)
    treedef = cast(Any, treedef)
    _, metadata = treedef.node_data()
    pred, _, payload = treedef.children()
    fmts = {}
    for code, exc_tree in metadata.items():
        exc = jax.tree.unflatten(exc_tree, [None] * exc_tree.num_leaves)
        fmts[int(code)] = getattr(exc, "fmt_string", str(type(exc).__name__))
    counts = [child.num_leaves for child in payload.children()]
    return leaves, ErrorLayout(pred.num_leaves, counts, fmts)


_RECORDING: contextvars.ContextVar[Checks | None] = contextvars.ContextVar(
    "jaxinterp_checks", default=None
)


@contextlib.contextmanager
def recording(checks: Checks) -> Iterator[None]:
    """Within this block (a trace under `checkify.checkify`), checks are recorded in `checks`
    and functionalized, not `equinox.error_if`."""
    token = _RECORDING.set(checks)
    try:
        yield
    finally:
        _RECORDING.reset(token)


def error_if(x: _X, pred: Bool[Array, "..."], msg: str) -> _X:
    """`x`, with a run-time error of message `msg` when any of `pred` is true
    (`equinox.error_if`, or a recorded check; see the module docstring)."""
    checks = _RECORDING.get()
    if checks is None:
        return eqx.error_if(x, pred, msg)
    k = checks.add(msg)
    checkify.check(~jnp.any(pred), f"{_PREFIX}{k}")
    return x


def branched_error_if(
    x: _X, pred: Bool[Array, "..."], index: Int[Array, ""], msgs: Sequence[str]
) -> _X:
    """`x`, with a run-time error of message `msgs[index]` when `pred` is true
    (`equinox.branched_error_if`, or a recorded check)."""
    checks = _RECORDING.get()
    if checks is None:
        return eqx.branched_error_if(x, pred, index, msgs)
    k = checks.add(msgs)
    checkify.check(~jnp.any(pred), f"{_PREFIX}{k}: {{}}", index)
    return x
