"""Run-time failures of a compiled call, re-raised as one readable message.

The programs `jaxinterp.Programs` compiles for a concrete call return their run-time checks as
a status (`jaxinterp.solve._checks`); a failed one raises `CheckFailed` with the check's message
after the call, which `readable` passes on (with the frames of a batch). Elsewhere (a batch that
checkify cannot functionalize, `EQX_ON_ERROR` other than `raise`, `equinox.filter_jit`), a
failed check (`equinox.error_if`: a solver that did not converge, a non-finite frame, a traced
`t` outside the blend's range) is a host callback that raises; XLA's runtime wraps it
in a `jax.errors.JaxRuntimeError` (`INTERNAL: CpuCallback error calling callback: <traceback>`),
and JAX logs the callback's traceback. `equinox.filter_jit` turns that into an
`equinox.EquinoxRuntimeError` carrying the check's message; `readable` does the same for the
compiled calls of `jaxinterp._programs.Programs`, from the error itself (no second run of the
computation), and says which frames of a batch were being solved. Under a user's own `jax.jit`
none of this code runs between the callback and the user: the error arrives as JAX wraps it,
the check's message inside it.

A Ctrl-C that lands in a host callback arrives wrapped the same way; it is raised again as
`KeyboardInterrupt` (`raise_if_interrupted`), never swallowed. A Ctrl-C while a call waits for its
program is raised once the program has finished (`finished`), never with the program still
running: it may call back into Python from XLA's threads.
"""

import logging

import equinox as eqx
import jax
import numpy as np

from .solve._checks import CheckFailed

try:
    from equinox._config import EQX_ON_ERROR as _EQX_ON_ERROR
except ImportError:  # not a public name of equinox: assume its default
    _EQX_ON_ERROR = "raise"

#: How `equinox.error_if` reports a failed check (`EQX_ON_ERROR`, which equinox reads once when
#: it is imported): a check made on the host after a call raises only in
#: equinox's default mode, `"raise"`; in the others (`"nan"`, `"off"`, `"breakpoint"`) the check
#: stays inside the program, as equinox handles it there.
ON_ERROR: str = _EQX_ON_ERROR

#: What a failed run-time check raises out of a compiled call: `CheckFailed` (a returned
#: status), `jax.errors.JaxRuntimeError` (a host callback's, or the host solve's FFI error) and
#: `equinox.EquinoxRuntimeError` are `RuntimeError`s or `ValueError`s. Nothing else is caught (never
#: `KeyboardInterrupt`, a `BaseException`).
RUNTIME_ERRORS = (RuntimeError, ValueError)

#: The exception an `equinox.error_if` callback raises, as it appears in the wrapped message,
#: and the banner that follows its message there.
_MARK = "_EquinoxRuntimeError: "
_BANNER = "\n\n\n--------------------"

CALLBACK_LOG = logging.getLogger("jax._src.callback")


class QuietCallbackFailure(logging.Filter):
    """Drops JAX's log record of a failed callback (the error is raised anyway, readably)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.getMessage() != "jax.pure_callback failed"


def raise_if_interrupted(err: BaseException) -> None:
    """Raises `KeyboardInterrupt` when `err` wraps one (a Ctrl-C that landed in a host callback
    arrives as a `JaxRuntimeError` whose message names it)."""
    if "KeyboardInterrupt" in str(err):
        raise KeyboardInterrupt from err


def finished(out):
    """`jax.block_until_ready(out)`: waits for the results `out` of a compiled call. A Ctrl-C
    during the wait (which JAX's wait lets through at once) is raised only when the call's
    program has finished (or failed).

    The program may still have Python to run from XLA's threads: the host solve's FFI handler
    (`jaxinterp.solve._ffi`), a host callback. Left running behind the interrupt, it may reach
    Python after the interpreter has begun to shut down, when CPython ends any thread that asks
    for the GIL (`pthread_exit`); unwound through XLA's C++ frames, that aborts the process
    ("terminate called without an active exception"), or hangs it in the destructor of XLA's
    thread pool. More Ctrl-Cs during this wait are the same interrupt."""
    try:
        return jax.block_until_ready(out)
    except KeyboardInterrupt:
        while True:
            try:
                jax.block_until_ready(out)
            except KeyboardInterrupt:
                continue
            except Exception:  # noqa: BLE001 -- the program failed: it has finished
                pass
            break
        raise


def check_message(err: BaseException) -> str | None:
    """The message of the `equinox.error_if` check that `err` wraps, or `None`."""
    text = str(err)
    if isinstance(err, CheckFailed):  # a status returned by a `Programs` program
        return text
    if isinstance(err, eqx.EquinoxRuntimeError):
        marker = "equinox.EquinoxRuntimeError: "
        if marker in text:
            return text.split(marker, 1)[1].split("\n\n---", 1)[0].strip()
        return text
    if _MARK not in text:
        return None
    return text.split(_MARK, 1)[1].split(_BANNER, 1)[0].strip()


def readable(
    err: BaseException, t: np.ndarray | None = None, first: int = 0, chunk: bool = False
) -> BaseException:
    """`err` as an `equinox.EquinoxRuntimeError` with the check's message alone, or `err` itself
    when it wraps no check. For a batch (`t` 1-D, the times of the failed call, `first` the
    index of its first frame in the whole batch), the message says which frames were solved: a
    `vmap`-ed check reports one message for the whole call. A chunk of a batch (`chunk`:
    `jaxinterp._batching.in_chunks`) of a single frame names that frame."""
    raise_if_interrupted(err)
    msg = check_message(err)
    if msg is None:
        return err
    if t is not None and np.ndim(t) == 1 and len(t) > 1:
        last = first + len(t) - 1
        msg += (
            f" (in the batched call solving frames {first} to {last},"
            f" t = {float(t[0]):.6g} to {float(t[-1]):.6g})"
        )
    elif chunk and t is not None and np.ndim(t) == 1 and len(t) == 1:
        msg += f" (in the batched call solving frame {first}, t = {float(t[0]):.6g})"
    return eqx.EquinoxRuntimeError(msg)
