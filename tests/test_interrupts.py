"""Ctrl-C, in this process: a wait for a compiled call that is interrupted returns only once the
call has finished (its program may still call into Python from XLA's threads), and the command
line's SIGINT handler neither loses an interrupt nor raises one while frames are computed. The
same through a real signal to a command-line process: `test_cli_hostile.py`."""

import os
import signal
import threading
import time

import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest

import jaxinterp as ji
from jaxinterp._cli import _interrupts
from jaxinterp._cli._main import main
from jaxinterp._runtime_errors import finished
from jaxinterp.solve._ffi import register_cpu_target

SLOW_TARGET = "jaxinterp_test_slow_copy"
#: What the slow FFI target saw, by call: started (an event), and whether it had returned.
_SLOW = {"started": threading.Event(), "returned": [], "threads": []}


def _slow_copy(args, rets):
    _SLOW["threads"].append(threading.current_thread())
    _SLOW["started"].set()
    time.sleep(0.3)
    rets[0][...] = args[0]
    _SLOW["returned"].append(True)


register_cpu_target(SLOW_TARGET, _slow_copy)


def _raise(signum, frame):
    raise KeyboardInterrupt


def test_an_interrupted_wait_returns_once_the_program_has_finished():
    """A program that calls into Python (an FFI target, as the host solve) and a SIGINT while
    the caller waits for it: `KeyboardInterrupt` reaches the caller only after the target has
    returned, never with the program still running in XLA's threads."""
    call = jax.ffi.ffi_call(SLOW_TARGET, jax.ShapeDtypeStruct((200_000,), jnp.float64))
    program = jax.jit(lambda x: call(jnp.sin(x)) + 1)
    x = jnp.linspace(0.0, 1.0, 200_000)
    finished(program(x))  # compiled, and run once
    _SLOW["started"].clear()
    _SLOW["returned"].clear()

    waiting = threading.Event()

    def interrupt():  # once the target runs and the caller has dispatched the program
        _SLOW["started"].wait(30)
        waiting.wait(30)
        os.kill(os.getpid(), signal.SIGINT)

    sender = threading.Thread(target=interrupt)
    previous = signal.signal(signal.SIGINT, _raise)
    try:
        sender.start()
        with pytest.raises(KeyboardInterrupt):
            out = program(x)
            waiting.set()
            finished(out)
            sender.join()  # a signal handled late is raised here, inside the block
        returned = list(_SLOW["returned"])
    finally:
        sender.join()
        signal.signal(signal.SIGINT, previous)
    assert _SLOW["threads"][-1] is not threading.main_thread()  # run in XLA's threads
    assert returned == [True]  # before the interrupt reached the caller


def test_the_handler_defers_an_interrupt_to_the_end_of_the_batch_and_never_loses_one(
    monkeypatch,
):
    interrupts = _interrupts.Interrupts()
    with interrupts.installed():
        assert _interrupts.current() is interrupts
        # one that Python lost (raised in a gc callback, printed as "Exception ignored")
        with pytest.raises(KeyboardInterrupt):
            interrupts(signal.SIGINT, None)
        with pytest.raises(KeyboardInterrupt):
            _interrupts.check()
        with pytest.raises(KeyboardInterrupt):  # at the start of the next batch
            with _interrupts.deferred():
                pytest.fail("the batch started after a Ctrl-C")
        interrupts.pending = False
        # one during a batch: recorded, raised when the batch is done
        done = []
        with pytest.raises(KeyboardInterrupt):
            with _interrupts.deferred():
                interrupts(signal.SIGINT, None)
                done.append(True)
        assert done == [True]

        # a second during the same batch: the process stops at once, with 130
        def exit_now(code):
            raise SystemExit(code)

        monkeypatch.setattr(_interrupts.os, "_exit", exit_now)
        interrupts.pending = False
        with pytest.raises(SystemExit) as stopped:
            with _interrupts.deferred():
                interrupts(signal.SIGINT, None)
                interrupts(signal.SIGINT, None)
        assert stopped.value.code == 130
    assert _interrupts.current() is None


def test_a_ctrl_c_that_python_loses_still_stops_the_run_with_130(tmp_path, capsys, monkeypatch):
    """A SIGINT whose `KeyboardInterrupt` Python swallows (raised in a gc callback while a frame
    is written: "Exception ignored in: <function _xla_gc_callback>") stops the run before its
    next batch, exit 130, with complete frames only."""
    V, F = meshes.grid(4)
    ji.save_mesh(tmp_path / "src.obj", V, F)
    ji.save_mesh(tmp_path / "tgt.obj", meshes.smooth_deformation(V, F, strength=0.5), F)
    save = ji.save_mesh
    written = []

    def save_and_lose_a_ctrl_c(path, *args, **kwargs):
        save(path, *args, **kwargs)
        written.append(path)
        try:
            signal.getsignal(signal.SIGINT)(signal.SIGINT, None)  # type: ignore[operator]
        except KeyboardInterrupt:
            pass  # lost, as in a gc callback

    monkeypatch.setattr(ji, "save_mesh", save_and_lose_a_ctrl_c)
    monkeypatch.setattr("jaxinterp._cache.use_compilation_cache", lambda *a: None)
    args = ["interpolate", "src.obj", "tgt.obj", "--frames", "4", "--batch", "1", "--out", "o"]
    args += ["--realize", "lscm", "--no-figures", "--no-animation", "--no-progress"]
    here = os.getcwd()
    try:
        os.chdir(tmp_path)
        rc = main(args)
    finally:
        os.chdir(here)
    assert rc == 130 and "interrupted" in capsys.readouterr().err
    assert len(written) == 1  # the run stopped before its second frame
    names = sorted(p.name for p in (tmp_path / "o").iterdir() if p.name.startswith("frame_"))
    assert names == ["frame_000.obj"]
    assert not [p for p in (tmp_path / "o").iterdir() if p.name.startswith(".jaxinterp-tmp-")]
    np.testing.assert_array_equal(ji.load_mesh_raw(tmp_path / "o" / names[0])[1], F)
