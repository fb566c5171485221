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
from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

import equinox as eqx
import jax.numpy as jnp
from jax.experimental import checkify
from jaxtyping import Array, Bool, Int, PyTree

_X = TypeVar("_X", bound=PyTree)
_PREFIX = "jaxinterp check "


class CheckFailed(RuntimeError):
    """A run-time check of a `Programs` program failed; its message is the check's."""


class Checks:
    """The messages of the checks recorded while tracing one program (by number, for every
    trace of it: one per batch shape), and the reading of the error it returns."""

    def __init__(self) -> None:
        self._messages: list[Callable[[int], str]] = []
        self._lock = threading.Lock()

    def add(self, message: Callable[[int], str]) -> int:
        with self._lock:
            self._messages.append(message)
            return len(self._messages) - 1

    def message(self, error: checkify.Error) -> str | None:
        """The message of the first failed check in `error` (a program's returned error), or
        None when every check passed."""
        exc = error.get_exception()
        if exc is None:
            return None
        mapping = getattr(exc, "error_mapping", None)  # a batched error: its first element's
        if mapping:
            exc = mapping[min(mapping)]
        fmt = getattr(exc, "fmt_string", "")
        if not fmt.startswith(_PREFIX):
            return str(exc)
        k = int(fmt[len(_PREFIX) :].split(":", 1)[0])
        index = int(exc.args[0]) if exc.args else 0
        return self._messages[k](index)

    def raise_if_failed(self, error: checkify.Error) -> None:
        """Raises `CheckFailed` with the first failed check's message."""
        msg = self.message(error)
        if msg is not None:
            raise CheckFailed(msg)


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
    k = checks.add(lambda _: msg)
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
    k = checks.add(lambda i: msgs[i])
    checkify.check(~jnp.any(pred), f"{_PREFIX}{k}: {{}}", index)
    return x
