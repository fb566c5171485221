"""The compiled programs of interpolators (`jaxinterp.Programs`) and the run-time errors of a
concrete call: shared by interpolators of the same size, owned by an object that can be passed
and cleared, and a failing frame reported once, by frame, without computing the batch again."""

import logging

import equinox as eqx
import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest

import jaxinterp as ji
from jaxinterp.realize._align import AbstractAlignment, Centroid


@pytest.fixture(scope="module")
def pair():
    V, F = meshes.grid(5)
    return V, meshes.smooth_deformation(V, F, strength=0.5), F


class Counting(AbstractAlignment):
    """The default alignment, counting the frames it places on the host, and NaN past `bad`."""

    bad: float = eqx.field(static=True, default=np.inf)
    calls: list = eqx.field(static=True, default_factory=list)

    def __call__(self, X, V0, V1, F, t):
        jax.debug.callback(lambda t: self.calls.append(np.size(t)), t)
        X = Centroid()(X, V0, V1, F, t)
        return jnp.where(t > self.bad, jnp.nan, X)


def _compiles(caplog, fn) -> int:
    caplog.clear()
    with caplog.at_level(logging.WARNING), jax.log_compiles():
        fn()
    return sum(r.getMessage().startswith("Compiling ") for r in caplog.records)


def test_interpolators_of_one_size_share_their_programs(pair, caplog):
    V0, V1, F = pair
    programs = ji.Programs()
    a = ji.Interpolator(V0, V1, F, programs=programs)
    a(0.3)
    a(np.array([0.2, 0.4, 0.6]))  # chunks of two frames: a batch program
    assert len(programs) == 1 and a.programs is programs
    b = ji.Interpolator(2 * V0, V1 + 1, F, programs=programs)  # other vertices, same size
    assert _compiles(caplog, lambda: (b(0.3), b(np.array([0.2, 0.4, 0.6])))) == 0
    assert len(programs) == 1
    np.testing.assert_allclose(np.asarray(b(0.0)), 2 * V0, atol=1e-9)
    # By default every interpolator shares `Programs.shared()`.
    assert ji.Interpolator(V0, V1, F).programs is ji.Programs.shared()


def test_clear_drops_the_programs_and_they_come_back(pair):
    V0, V1, F = pair
    programs = ji.Programs(max_size=1)
    interp = ji.Interpolator(V0, V1, F, programs=programs)
    X = np.asarray(interp(np.array([0.1, 0.7])))
    ji.Interpolator(V0, V1, F, realize="baxter", programs=programs)(0.5)
    assert len(programs) == 1  # max_size: the oldest dropped
    programs.clear()
    assert len(programs) == 0
    np.testing.assert_array_equal(np.asarray(interp(np.array([0.1, 0.7]))), X)
    with pytest.raises(ValueError, match="max_size must be at least 1"):
        ji.Programs(max_size=0)


def test_a_failing_frame_is_named_and_computed_once(pair):
    V0, V1, F = pair
    align = Counting(bad=0.6)
    interp = ji.Interpolator(V0, V1, F, align=align, programs=ji.Programs(threads=1))
    ts = np.array([0.1, 0.5, 0.9])
    with pytest.raises(eqx.EquinoxRuntimeError, match=r"NaN or Inf vertices.*frame \[2\].*t = 0.9"):
        interp(ts)
    assert sum(align.calls) == len(ts)  # each frame placed once: the batch was not run again
    align.calls.clear()
    with pytest.raises(eqx.EquinoxRuntimeError, match="NaN or Inf vertices") as err:
        interp(0.8)
    assert sum(align.calls) == 1
    assert "CpuCallback" not in str(err.value)
    # Quiet realizations report it in the statistics instead.
    quiet = ji.Interpolator(V0, V1, F, realize=ji.LSCM(solver=ji.CG(throw=False)), align=align)
    frames = quiet.solve(ts)
    np.testing.assert_array_equal(np.asarray(frames.stats["converged"]), [True, True, False])


def test_a_solver_failure_is_one_readable_message(pair):
    V0, V1, F = pair
    realize = ji.LocalGlobal(max_steps=2)
    interp = ji.Interpolator(V0, V1, F, realize=realize, programs=ji.Programs(threads=1))
    with pytest.raises(eqx.EquinoxRuntimeError) as err:
        interp(np.array([0.3, 0.6]))
    msg = str(err.value)
    assert msg.startswith("Local/Global ARAP did not converge within max_steps=2")
    assert "frames 0 to 1" in msg and "CpuCallback" not in msg and "Traceback" not in msg
    # A single frame: the same message (read from the status the program returns).
    with pytest.raises(eqx.EquinoxRuntimeError) as err:
        interp(0.3)
    assert str(err.value).startswith("Local/Global ARAP did not converge within max_steps=2")
    assert "frames" not in str(err.value) and "CpuCallback" not in str(err.value)
    # Under the user's own `jax.jit` the error comes out of XLA as JAX wraps it: the cause is
    # in it, after JAX's "CpuCallback error" prefix (no code of ours runs in between).
    with pytest.raises(jax.errors.JaxRuntimeError, match="did not converge within max_steps=2"):
        jax.jit(interp)(0.3)


def test_clear_while_a_batch_runs_in_another_thread(pair):
    # `clear()` from the main thread while an eager batch, in another thread, has taken the
    # frame threads but not yet submitted its chunks (held there by the hook below: the one
    # moment this can be reached deterministically): the batch finishes, on the threads it
    # took, which then stop; the next batch gets new threads. (A cheap frame function: the
    # programs compile and run any `fn(interp, t)`.)
    import threading
    import time

    V0, V1, F = pair
    taken, cleared = threading.Event(), threading.Event()

    class Held(ji.Programs):
        def _thread_pool(self):
            pool = super()._thread_pool()
            if not cleared.is_set():
                taken.set()
                cleared.wait(60)
            return pool

    def scaled(interp, t):
        return interp.V0[None] * t[:, None, None]

    programs = Held(threads=2, chunk_faces=1)  # 4 frames of 32 faces: 4 chunks, 2 threads
    interp = ji.Interpolator(V0, V1, F, programs=programs)
    ts = np.linspace(0.2, 0.8, 4)
    expected = V0[None] * ts[:, None, None]
    before = set(threading.enumerate())
    result: dict = {}

    def batch():
        try:
            result["X"] = np.asarray(programs(scaled, interp, ts))
        except Exception as err:  # noqa: BLE001 -- reported below
            result["error"] = err

    worker = threading.Thread(target=batch)
    worker.start()
    assert taken.wait(60)
    programs.clear()
    cleared.set()
    worker.join(60)
    assert "error" not in result, result.get("error")
    np.testing.assert_allclose(result["X"], expected, rtol=1e-15)

    def frame_threads():
        return [
            t for t in threading.enumerate() if t not in before and "jaxinterp-frames" in t.name
        ]

    deadline = time.monotonic() + 10
    while frame_threads() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not frame_threads()  # the retired threads stopped once the batch was done
    assert len(programs) == 0
    np.testing.assert_allclose(np.asarray(programs(scaled, interp, ts)), expected, rtol=1e-15)
    assert frame_threads()  # new threads for the next batch
    programs.clear()
    worker.join()


def test_compiler_options_reach_xla(pair):
    # The frames compiled with XLA's element-wise emitters are the default ones (to rounding);
    # an option XLA does not know fails the frame with XLA's own message, so the options reach
    # its compiler; a mapping is required.
    V0, V1, F = pair
    ts = np.array([0.2, 0.7])
    lean = ji.Programs(compiler_options={"xla_cpu_use_fusion_emitters": False})
    X = np.asarray(ji.Interpolator(V0, V1, F, programs=lean)(ts))
    np.testing.assert_allclose(X, np.asarray(ji.Interpolator(V0, V1, F)(ts)), atol=1e-12)
    unknown = ji.Programs(compiler_options={"xla_no_such_option": 1})
    with pytest.raises(Exception, match="No such compile option: 'xla_no_such_option'"):
        ji.Interpolator(V0, V1, F, programs=unknown)(0.5)
    with pytest.raises(ValueError, match="compiler_options must be a mapping"):
        ji.Programs(compiler_options=["xla_cpu_use_fusion_emitters"])


@pytest.mark.parametrize("realize", ["lscm", "cetm"])  # a checked batch; the error_if one
def test_the_chunks_of_a_new_batch_trace_its_program_once(pair, realize):
    """An eager batch's chunks call a new program from several threads at once: it is traced
    and lowered once (by the first of them; the others wait), not once per chunk."""
    V0, V1, F = pair
    n_faces = ji.Interpolator(V0, V1, F).padded.conn.F.shape[0]
    programs = ji.Programs(threads=2, chunk_faces=2 * max(n_faces, F.shape[0]), store=False)
    interp = ji.Interpolator(V0, V1, F, realize=realize, programs=programs)
    traced = []

    def listen(event, duration, **kwargs):
        if event.startswith("/jax/core/compile/"):
            traced.append((event.rsplit("/", 1)[1], kwargs.get("fun_name")))

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        frames = interp(np.linspace(0.1, 0.9, 4))  # two chunks of two frames, in two threads
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert frames.shape == (4, *V0.shape)
    name = "flat" if realize == "lscm" else "run"
    for step in ("jaxpr_trace_duration", "jaxpr_to_mlir_module_duration"):
        fun = name if step == "jaxpr_trace_duration" else f"jit({name})"
        assert traced.count((step, fun)) == 1, traced


def test_one_frame_chunks_run_the_single_frame_program(pair):
    """An eager batch cut into chunks of one frame (a mesh of more than half `chunk_faces`
    faces; a batch of two frames of a small one) runs the single frame's program on each: no
    batch program is traced, and the frames are the single frames, and those of the `vmap`-ed
    batch."""
    V0, V1, F = pair
    n_faces = ji.Interpolator(V0, V1, F).padded.conn.F.shape[0]
    programs = ji.Programs(threads=2, chunk_faces=n_faces, store=False)  # one frame a chunk
    interp = ji.Interpolator(V0, V1, F, programs=programs)
    ts = np.asarray([0.1, 0.5, 0.9])
    singles = [np.asarray(interp(t)) for t in ts]
    traced = []

    def listen(event, duration, **kwargs):
        if event.endswith("jaxpr_trace_duration"):
            traced.append(kwargs.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        frames = interp.solve(ts)
        one = interp.solve(ts[:1])  # a batch of one frame, too
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert "flat" not in traced and "run" not in traced, traced
    np.testing.assert_array_equal(np.asarray(frames.vertices), np.stack(singles))
    np.testing.assert_array_equal(np.asarray(one.vertices), singles[:1])
    assert all(np.shape(v) == (3,) for v in frames.stats.values()), frames.stats
    whole = ji.Interpolator(V0, V1, F, programs=ji.Programs(threads=1, store=False)).solve(ts)
    np.testing.assert_allclose(np.asarray(frames.vertices), np.asarray(whole.vertices), atol=1e-12)
    for key, value in whole.stats.items():
        np.testing.assert_allclose(np.asarray(frames.stats[key]), np.asarray(value), atol=1e-12)
