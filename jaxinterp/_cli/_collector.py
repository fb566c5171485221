"""Python's cyclic garbage collector in the command line: off while a command runs, and skipped
at the process's exit.

A short run creates some 300000 objects (JAX's modules, the traced programs, matplotlib's
artists). Each automatic full collection that their growth triggers traverses all of them (and
runs JAX's collection callback), and so does the collection of the interpreter's finalization
at exit: together about two seconds of a ten-second run, for garbage that is a few percent of
its memory (the figures' artists, the tracing's leftovers).
"""

from __future__ import annotations

import atexit
import contextlib
import gc
from collections.abc import Iterator


@contextlib.contextmanager
def collector_off() -> Iterator[None]:
    """Automatic garbage collection off within the block, then restored.

    What the block leaves is handed to the oldest generation without being traversed
    (`gc.freeze` then `gc.unfreeze`; when the caller has frozen objects of its own, they are
    left as they are and the next collection takes the block's objects): a caller that runs
    `main` in a process of its own (the tests) collects them later, as it would have."""
    enabled, frozen = gc.isenabled(), gc.get_freeze_count()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            if not frozen:
                gc.freeze()
                gc.unfreeze()
            gc.enable()


def frozen_at_exit() -> None:
    """At the process's exit, after the other exit handlers, every object still alive is frozen
    (`gc.freeze`), so that the interpreter's finalization does not traverse them. Nothing of the
    command line waits for that collection: every file it writes is closed (and renamed into
    place) before it returns. Registered once per process."""
    atexit.unregister(gc.freeze)
    atexit.register(gc.freeze)
