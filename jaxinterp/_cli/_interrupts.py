"""Ctrl-C in the command line: never lost, and never raised while frames are being computed.

Python's own SIGINT handler raises `KeyboardInterrupt` in whatever Python code the main thread
runs next. Two places make that wrong for this tool:

- code whose exceptions Python cannot pass on: a garbage-collector callback (JAX's
  `_xla_gc_callback` runs at every collection, and writing a frame's text collects often), a
  `__del__`, a weakref callback. The interrupt is printed as "Exception ignored" and lost: the
  run goes on to the end and exits 0.
- a frame computation in flight. Its program runs in XLA's threads and calls back into Python
  (the host solve's FFI handler, `jaxinterp.solve._ffi`); an interrupt raised between its
  dispatch and its end abandons it, and the process, shutting down with the program still
  running, aborts when the callback asks a finalizing interpreter for the GIL
  ("terminate called without an active exception", SIGABRT), or crashes or hangs in XLA's
  thread-pool destructor.

`Interrupts` is the SIGINT handler that `main` installs. A Ctrl-C is recorded (`pending`) and
raised at once, except within `deferred()` (a batch of frames being computed: `_batches`), where
it is raised when the block ends, the batch computed and not written. A recorded interrupt that
was lost is raised at the next `deferred()` or `check()`, and `main` exits 130 when one is still
pending after the command. A second Ctrl-C within `deferred()` stops the process at once, as a
kill would (`os._exit`, which leaves XLA's threads no interpreter to call into): the frames
written are complete, the run's temporary folder stays, and `--resume` finishes the run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

from ._args import PROG

#: The exit status of a run stopped by Ctrl-C (128 + SIGINT).
INTERRUPTED = 130


class Interrupts:
    """The command line's SIGINT handler (see the module docstring); `installed()` puts it in
    place for a block (in the main thread only: elsewhere Python's handler stays)."""

    def __init__(self) -> None:
        self.pending = False
        self._deferring = 0

    def __call__(self, signum: int, frame: object) -> None:
        if self._deferring:
            if self.pending:  # the second Ctrl-C while frames are computed: stop now
                sys.stderr.write(f"{PROG}: interrupted again: stopped at once\n")
                sys.stderr.flush()
                sys.stdout.flush()
                os._exit(INTERRUPTED)
            self.pending = True
            return
        self.pending = True
        raise KeyboardInterrupt

    def check(self) -> None:
        """Raises `KeyboardInterrupt` for a recorded Ctrl-C (one that Python lost, or one
        deferred)."""
        if self.pending:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """A block during which a Ctrl-C is only recorded; it is raised when the block ends
        (and at its start, for one recorded before)."""
        self.check()
        self._deferring += 1
        try:
            yield
        finally:
            self._deferring -= 1
        self.check()

    @contextlib.contextmanager
    def installed(self) -> Iterator[Interrupts]:
        """This handler for SIGINT within the block (the previous one restored after)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = signal.signal(signal.SIGINT, self)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, previous)


def current() -> Interrupts | None:
    """The `Interrupts` installed for SIGINT, if any."""
    handler = signal.getsignal(signal.SIGINT)
    return handler if isinstance(handler, Interrupts) else None


def deferred() -> contextlib.AbstractContextManager[None]:
    """`Interrupts.deferred()` of the installed handler; nothing where none is installed."""
    handler = current()
    return contextlib.nullcontext() if handler is None else handler.deferred()


def check() -> None:
    """`Interrupts.check()` of the installed handler, if any."""
    handler = current()
    if handler is not None:
        handler.check()
