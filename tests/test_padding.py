"""Size buckets (`jaxinterp.Buckets`, `Programs(padding=...)`): a padded frame, and its
derivatives with respect to `t`, `V0` and `V1`, are the unpadded ones to rounding, for the host
direct solver and for CG; and meshes of different sizes in one bucket run one compiled program
(backend compilations counted through `jax.monitoring`)."""

import jax
import jax.monitoring
import jax.numpy as jnp
import meshes
import numpy as np
import pytest

import jaxinterp as ji

#: One bucket for every named mesh (all under 256 vertices and faces): their padded frames run
#: one compiled program, so the comparisons below compile once padded, once per mesh unpadded.
PADDED, UNPADDED = ji.Programs(padding=ji.Buckets(minimum=256)), ji.Programs(padding=None)
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


class BackendCompiles:
    """Counts XLA backend compilations while in the block."""

    def __enter__(self):
        self.count = 0
        self._listener = lambda name, secs, **kw: self._add(name)
        jax.monitoring.register_event_duration_secs_listener(self._listener)
        return self

    def _add(self, name):
        self.count += name == COMPILE_EVENT

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_duration_listener(self._listener)


def pair(name):
    V, F = meshes.MESHES[name]()
    V0 = meshes.normalize(V, F)
    return V0, meshes.smooth_deformation(V0, F, strength=0.6), F


def test_buckets_ladder_and_options():
    b = ji.Buckets()
    counts = range(1, 5000)
    sizes = [b.size(n) for n in counts]
    assert sizes == sorted(sizes) and all(s >= n for n, s in zip(counts, sizes, strict=True))
    assert all(s % 8 == 0 for s in sizes) and b.size(1) == 32
    # Every count above the first rung is padded by at most a step (2^(1/3), rounded to 8).
    assert all(s <= max(32, 1.26 * n + 8) for n, s in zip(counts, sizes, strict=True))
    assert b.below(33) == 32 and b.below(32) == 0
    assert ji.Buckets(per_octave=1).size(1000) == 1024
    for bad in ({"per_octave": 0}, {"minimum": 0}, {"per_octave": 1.5}):
        with pytest.raises(ValueError, match="Buckets"):
            ji.Buckets(**bad)
    with pytest.raises(ValueError, match="padding must be a jaxinterp.Buckets or None"):
        ji.Programs(padding=3)


@pytest.mark.parametrize("name", list(meshes.MESHES))
def test_padded_frames_are_the_unpadded_frames(name):
    V0, V1, F = pair(name)
    a = ji.Interpolator(V0, V1, F, programs=PADDED)
    b = ji.Interpolator(V0, V1, F, programs=UNPADDED)
    assert a.padded is not None and b.padded is None
    assert (a.padded.conn.n_vertices, a.padded.conn.n_faces) == (256, 256)
    for t in (0.0, 0.35, 1.0, 1.4):
        X = np.asarray(a(t))
        assert X.shape == V0.shape
        np.testing.assert_allclose(X, np.asarray(b(t)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(a(0.0)), V0, atol=1e-9)


#: Local/Global, accelerated and plain (one `LocalGlobal` object each, so that the padded
#: interpolators of both meshes share one compiled program per realization).
ARAP, ARAP_PLAIN, AEAP = ji.LocalGlobal(), ji.LocalGlobal(accelerate=False), ji.LocalGlobal("aeap")


@pytest.mark.parametrize(
    ("name", "realize"),
    [("sliver", ARAP), ("sliver", ARAP_PLAIN), ("disk", AEAP)],
    ids=["sliver-arap", "sliver-arap-plain", "disk-aeap"],
)
def test_padded_local_global_frames_are_the_unpadded_frames(name, realize):
    # The padded entries of the iterate and of its residuals are exact zeros, so the iteration
    # is the unpadded one up to the rounding of longer reductions: the same frame, convergence,
    # and iteration count within a step or two.
    V0, V1, F = pair(name)
    a = ji.Interpolator(V0, V1, F, realize=realize, programs=PADDED)
    b = ji.Interpolator(V0, V1, F, realize=realize, programs=UNPADDED)
    assert a.padded is not None and b.padded is None
    scale = meshes.bbox_diagonal(V0)
    for t in (0.35, 1.4):
        fa, fb = a.solve(t), b.solve(t)
        assert bool(fa.stats["converged"]) and bool(fb.stats["converged"])
        steps = int(fb.stats["iterations"])
        assert abs(int(fa.stats["iterations"]) - steps) <= 2 + 0.05 * steps
        np.testing.assert_allclose(
            float(fa.stats["energy"]),
            float(fb.stats["energy"]),
            rtol=1e-6,
            atol=1e-9 * float(fb.stats["initial_energy"]),  # AEAP's energy ends at about 0
        )
        # AEAP's fixed points are not isolated, so rounding can move its frame along them (on
        # the sliver by 1e-5 of the diagonal for a 1e-15 change of V1, unpadded): its bar is
        # the float32 one of `LocalGlobal.float32_limit`, ARAP's the rounding of the solve.
        atol = (1e-4 if realize.mode == "aeap" else 1e-10) * scale
        np.testing.assert_allclose(np.asarray(fa.vertices), np.asarray(fb.vertices), atol=atol)


@pytest.mark.parametrize(
    ("name", "realize"),
    [("sliver", "lscm"), ("sliver", "baxter"), ("sliver", ARAP)],
    ids=["sliver-lscm", "sliver-baxter", "sliver-arap"],
)
def test_padded_gradients_are_the_unpadded_gradients(name, realize):
    V0, V1, F = pair(name)
    w = np.random.default_rng(0).normal(size=V0.shape)

    def loss(V0, V1, t, programs):
        interp = ji.Interpolator(V0, V1, F, realize=realize, programs=programs)
        return jnp.sum(w * interp(t))

    grad = jax.grad(loss, argnums=(0, 1, 2))
    padded, unpadded = grad(V0, V1, 0.4, PADDED), grad(V0, V1, 0.4, UNPADDED)
    for g, h in zip(padded, unpadded, strict=True):
        np.testing.assert_allclose(np.asarray(g), np.asarray(h), rtol=1e-11, atol=1e-12)
    # ... and they are the derivatives: central differences of padded frames, in t and along a
    # direction of V1 (concrete calls of the padded frame program).
    eps, D = 1e-6, np.random.default_rng(1).normal(size=V0.shape)
    fd_t = (loss(V0, V1, 0.4 + eps, PADDED) - loss(V0, V1, 0.4 - eps, PADDED)) / (2 * eps)
    fd_v = (loss(V0, V1 + eps * D, 0.4, PADDED) - loss(V0, V1 - eps * D, 0.4, PADDED)) / (2 * eps)
    np.testing.assert_allclose(float(padded[2]), float(fd_t), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(float(np.sum(padded[1] * D)), float(fd_v), rtol=1e-6, atol=1e-7)


def test_a_real_pair_padded_with_the_host_solver():
    V0, V1, F = meshes.real("horse")
    a = ji.Interpolator(V0, V1, F, programs=PADDED)  # the CPU default: ji.Cholesky()
    b = ji.Interpolator(V0, V1, F, programs=UNPADDED)
    scale = meshes.bbox_diagonal(V0)
    for t in (0.25, 0.75):
        np.testing.assert_allclose(np.asarray(a(t)), np.asarray(b(t)), atol=1e-12 * scale)


def test_cg_on_a_padded_mesh():
    V0, V1, F = pair("disk")
    realize = ji.LSCM(solver=ji.CG(rtol=1e-12))
    fa = ji.Interpolator(V0, V1, F, realize=realize, programs=PADDED).solve(0.6)
    fb = ji.Interpolator(V0, V1, F, realize=realize, programs=UNPADDED).solve(0.6)
    np.testing.assert_allclose(np.asarray(fa.vertices), np.asarray(fb.vertices), atol=1e-11)
    # The padded rows have zero residual from the start, so CG runs the same iteration; only
    # the rounding of its longer reductions differs.
    assert bool(fa.stats["converged"]) and bool(fb.stats["converged"])
    assert abs(int(fa.stats["cg_steps"]) - int(fb.stats["cg_steps"])) <= 0.05 * int(
        fb.stats["cg_steps"]
    )


def test_meshes_of_one_bucket_share_one_compiled_program():
    programs = ji.Programs()
    V, F = meshes.grid(6)  # 36 vertices, 50 faces
    U, G = meshes.disk(3)  # 37 vertices, 54 faces: another size, the same bucket
    first = ji.Interpolator(V, meshes.smooth_deformation(V, F), F, programs=programs)
    second = ji.Interpolator(U, meshes.smooth_deformation(U, G), G, programs=programs)
    assert first.padded.conn.n_vertices == second.padded.conn.n_vertices
    with BackendCompiles() as compiled:
        first(0.5)
    assert compiled.count >= 1  # the frame program (the counter sees it)
    with BackendCompiles() as compiled:
        X = second(0.5)
    assert compiled.count == 0 and len(programs) == 1
    assert X.shape == U.shape


def test_meshes_of_one_bucket_share_one_local_global_program():
    # The sliver and the disk (30 and 91 vertices) are in PADDED's one bucket: once the
    # sliver's padded ARAP frame is compiled (by the tests above, or here), the disk's first
    # frame compiles nothing, construction included.
    V0, V1, F = pair("sliver")
    U0, U1, G = pair("disk")
    ji.Interpolator(V0, V1, F, realize=ARAP, programs=PADDED)(0.5)
    with BackendCompiles() as compiled:
        X = ji.Interpolator(U0, U1, G, realize=ARAP, programs=PADDED)(0.5)
    assert compiled.count == 0 and X.shape == U0.shape


def test_realizations_that_do_not_pad_run_at_their_own_size():
    V0, V1, F = pair("grid")
    for realize in ("bff", "cetm"):
        assert ji.Interpolator(V0, V1, F, realize=realize, programs=PADDED).padded is None
    custom = ji.Anchors(vertex=0, edge=(0, 1))
    assert ji.Interpolator(V0, V1, F, align=custom, programs=PADDED).padded is not None
