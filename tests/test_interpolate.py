"""Tests of the interpolation pipeline (Alg. 4 with the LSCM realization) and its interface.

End points (t = 0 is the source, t = 1 the target), batches, gradients against finite
differences, the validation of `t` and of the input pair, and the global rigid-motion rule
(DESIGN.md, "Global rigid motion").

Compilation dominates the run time: every `(mesh, blend)` interpolator is built once per module
(`interpolator()`), and tests reuse the compiled frame function (one per mesh size and blend).
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest

from jaxinterp import Programs
from jaxinterp._interpolate import Interpolator, interpolate
from jaxinterp.realize._align import Anchors, Centroid

BLENDS = ("log", "linear", "sqrt")


def _pair(name: str):
    if name.startswith("real:"):
        return meshes.real(name.split(":")[1])
    V0, F = meshes.MESHES[name]()
    return V0, meshes.smooth_deformation(V0, F), F


@functools.cache
def pair(name: str):
    return _pair(name)


@functools.cache
def interpolator(name: str, blend: str = "log") -> Interpolator:
    V0, V1, F = pair(name)
    return Interpolator(V0, V1, F, blend=blend)


# ------------------------------------------------------------------------------------------------
# NumPy references of the alignment rule


def signed_areas(V, F):
    return meshes.signed_areas(V, F)


def lumped_areas(V, F):
    A = signed_areas(V, F) / 3
    return np.bincount(F.ravel(), weights=np.repeat(A, 3), minlength=V.shape[0])


def procrustes_angle(X, V0, F):
    """The angle of the best-fit rotation of X relative to V0, weights the source's lumped areas."""
    w = lumped_areas(V0, F)
    p = (V0 - meshes.area_centroid(V0, F)) @ np.array([1, 1j])
    q = (X - meshes.area_centroid(X, F)) @ np.array([1, 1j])
    return float(np.angle(np.sum(w * np.conj(p) * q)))


def wrap(angle):
    return float(np.angle(np.exp(1j * angle)))


# ------------------------------------------------------------------------------------------------
# End points


ENDPOINT_CASES = (
    [(name, blend) for name in meshes.MESHES for blend in BLENDS]
    + [pytest.param("real:horse", blend, marks=pytest.mark.slow) for blend in BLENDS]
    + [
        pytest.param(f"real:{name}", "log", marks=pytest.mark.slow)
        for name in ("giraffe", "elephant")
    ]
)


@pytest.mark.parametrize(("name", "blend"), ENDPOINT_CASES)
def test_endpoints(name, blend):
    """t = 0 gives the source and t = 1 the target (1e-8 of the bounding-box diagonal)."""
    V0, V1, F = pair(name)
    interp = interpolator(name, blend)
    for t, V in ((0.0, V0), (1.0, V1)):
        frame = interp.solve(t)
        assert bool(frame.stats["converged"])
        X = np.asarray(frame.vertices)
        assert X.shape == V.shape and X.dtype == np.float64
        err = np.max(np.abs(X - V)) / meshes.bbox_diagonal(V)
        assert err <= 1e-8, (t, err)


def test_deformation_is_nontrivial():
    """The generated deformation is not a similarity and turns by about 2 rad."""
    V0, V1, F = pair("disk")
    theta = procrustes_angle(V1, V0, F)
    assert 1.5 < theta < 2.5
    z0, z1 = V0 @ np.array([1, 1j]), V1 @ np.array([1, 1j])
    A = np.stack([z0, np.ones_like(z0)], axis=1)
    coef, *_ = np.linalg.lstsq(A, z1, rcond=None)
    assert np.max(np.abs(A @ coef - z1)) > 0.05 * meshes.bbox_diagonal(V1)


# ------------------------------------------------------------------------------------------------
# Batches


def test_batch_matches_single_frames():
    interp = interpolator("disk", "log")
    ts = np.array([0.0, 0.2, 0.5, 0.9, 1.0])
    batch = interp(jnp.asarray(ts))
    assert batch.shape == (ts.size, *pair("disk")[0].shape)
    for k, t in enumerate(ts):
        np.testing.assert_allclose(np.asarray(batch[k]), np.asarray(interp(t)), rtol=0, atol=1e-10)
    frames = interp.solve(jnp.asarray(ts))
    assert frames.stats["converged"].shape == (ts.size,)
    assert np.all(np.asarray(frames.stats["converged"]))
    # A list of floats is a batch too (same length: no new compilation); a 0-d array one frame.
    np.testing.assert_allclose(np.asarray(interp(ts.tolist())), np.asarray(batch), atol=1e-10)
    assert interp(jnp.asarray(0.5)).shape == pair("disk")[0].shape
    # Integer times are times too.
    np.testing.assert_array_equal(np.asarray(interp(1)), np.asarray(interp(1.0)))


def test_concrete_calls_share_one_compiled_function():
    """A concrete call goes through the interpolator's `Programs` (a `jax.jit` kept per
    interpolator structure): the same frame as the traced path (`equinox.filter_jit`, inlined
    under `jax.jit`), and a second interpolator of the same mesh and options (other vertex
    values) reuses the compiled program instead of tracing."""
    interp = interpolator("disk", "log")
    t = np.float64(0.3)
    jitted = jax.jit(lambda t: interp(t))(jnp.asarray(t))
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(interp(t)), atol=1e-12)
    V0, V1, F = pair("disk")
    programs = interp.programs
    before = len(programs)
    other = Interpolator(V0 * 2.0, V1 * 2.0, F)
    np.testing.assert_allclose(np.asarray(other(t)), 2 * np.asarray(interp(t)), atol=1e-10)
    assert other.programs is programs and len(programs) == before


@pytest.mark.parametrize(
    ("T", "n_faces", "threads"),
    [(64, 10_000, 2), (64, 1_000, 2), (5, 96, 2), (3, 50, 4), (7, 200_000, 3)],
)
def test_chunking_of_eager_batches(T, n_faces, threads):
    from jaxinterp._batching import CHUNK_FACES, chunks

    k, c = chunks(T, n_faces, threads)
    assert k * c >= T and (k - 1) * c < T  # no chunk only of padding
    assert c <= max(1, CHUNK_FACES // n_faces) and k >= min(T, threads)


def test_eager_batches_run_in_chunks(monkeypatch):
    """An eager batch runs the compiled `vmap`-ed computation on chunks of its frames in threads
    (`jaxinterp._batching.in_chunks`): the frames and statistics are those of one `vmap`-ed
    call, also when the last chunk is padded, and a run-time error in a chunk is Equinox's
    readable one, naming the chunk's frames."""
    from jaxinterp import _batching, _programs
    from jaxinterp.realize._local_global import LocalGlobal

    V0, V1, F = pair("disk")
    whole_interp = Interpolator(V0, V1, F, programs=Programs(threads=1))
    n_faces = whole_interp.padded.conn.F.shape[0]  # the chunks are of the padded frames
    ts = np.linspace(0.0, 1.0, 7)
    whole = whole_interp.solve(ts)  # one chunk
    assert _batching.chunks(7, n_faces, 2, 2 * n_faces) == (4, 2)  # the last one padded
    programs = Programs(threads=2, chunk_faces=2 * n_faces)  # 2 frames a chunk
    calls = []
    real = _programs.in_chunks
    monkeypatch.setattr(_programs, "in_chunks", lambda *a: calls.append(a) or real(*a))
    chunked = Interpolator(V0, V1, F, programs=programs).solve(ts)
    assert len(calls) == 1
    np.testing.assert_allclose(np.asarray(chunked.vertices), np.asarray(whole.vertices), atol=1e-12)
    for key, value in whole.stats.items():
        np.testing.assert_allclose(np.asarray(chunked.stats[key]), np.asarray(value), atol=1e-12)
    failing = Interpolator(V0, V1, F, realize=LocalGlobal(max_steps=2), programs=programs)
    with pytest.raises(eqx.EquinoxRuntimeError, match=r"did not converge.*frames 0 to 1"):
        failing(ts[:4])
    one_frame_chunks = Programs(threads=2, chunk_faces=n_faces)
    failing = Interpolator(V0, V1, F, realize=LocalGlobal(max_steps=2), programs=one_frame_chunks)
    with pytest.raises(eqx.EquinoxRuntimeError, match=r"did not converge.*solving frame \d, t"):
        failing(ts[:4])


# ------------------------------------------------------------------------------------------------
# Gradients


GRAD_T = 0.4


@functools.cache
def grad_setup():
    V, F = meshes.grid(4)
    V0 = meshes.normalize(V, F)
    V1 = meshes.smooth_deformation(V0, F)
    rng = np.random.default_rng(7)
    W = rng.normal(size=V0.shape)
    dV0, dV1 = rng.normal(size=V0.shape), rng.normal(size=V0.shape)
    return V0, V1, F, W, dV0, dV1


@functools.cache
def value_and_grad(blend: str):
    """`jit(value_and_grad)` of `loss(V0, V1, t) = W . interpolate(V0, V1, F, t)`."""
    _, _, F, W, _, _ = grad_setup()

    def loss(V0, V1, t):
        return jnp.sum(jnp.asarray(W) * interpolate(V0, V1, F, t, blend=blend))

    return jax.jit(jax.value_and_grad(loss, argnums=(0, 1, 2)))


@pytest.mark.parametrize("blend", BLENDS)
def test_gradients_match_finite_differences(blend):
    V0, V1, _, _, dV0, dV1 = grad_setup()
    fn = value_and_grad(blend)
    _, (g0, g1, gt) = fn(jnp.asarray(V0), jnp.asarray(V1), jnp.asarray(GRAD_T))

    def f(a, b, t):
        return float(fn(jnp.asarray(a), jnp.asarray(b), jnp.asarray(t))[0])

    h = 1e-4  # the mesh has unit size; truncation ~h^2, CG noise ~1e-12 / h
    fd_t = (f(V0, V1, GRAD_T + h) - f(V0, V1, GRAD_T - h)) / (2 * h)
    fd_0 = (f(V0 + h * dV0, V1, GRAD_T) - f(V0 - h * dV0, V1, GRAD_T)) / (2 * h)
    fd_1 = (f(V0, V1 + h * dV1, GRAD_T) - f(V0, V1 - h * dV1, GRAD_T)) / (2 * h)
    assert np.all(np.isfinite(np.asarray(g0))) and np.all(np.isfinite(np.asarray(g1)))
    assert float(gt) == pytest.approx(fd_t, rel=1e-5)
    assert float(jnp.sum(g0 * dV0)) == pytest.approx(fd_0, rel=1e-5)
    assert float(jnp.sum(g1 * dV1)) == pytest.approx(fd_1, rel=1e-5)


def test_jit_vmap_grad_over_t():
    """`jit(vmap(grad))` of a loss of an `Interpolator` over several t matches the per-t
    gradients (here those of the one-off `interpolate` form, compiled above)."""
    V0, V1, F, W, _, _ = grad_setup()
    interp = Interpolator(V0, V1, F, blend="log")
    loss = lambda t: jnp.sum(jnp.asarray(W) * interp(t))
    batched = eqx.filter_jit(jax.vmap(jax.grad(loss)))
    ts = np.array([0.0, 0.3, GRAD_T, 0.75, 1.0])
    g = np.asarray(batched(jnp.asarray(ts)))
    fn = value_and_grad("log")
    for k, t in enumerate(ts):
        _, (_, _, gt) = fn(jnp.asarray(V0), jnp.asarray(V1), jnp.asarray(t))
        assert g[k] == pytest.approx(float(gt), rel=1e-8, abs=1e-12)
    # A NaN among traced times is a run-time error, not a silent NaN.
    with pytest.raises(eqx.EquinoxRuntimeError, match="finite"):
        jax.block_until_ready(batched(jnp.asarray([0.2, np.nan])))


def test_jax_transformations_of_the_interpolator_itself():
    """An interpolator is a valid `jax.jit` callable and a valid argument of a jitted function,
    and `vmap` of a gradient runs over a batch of target poses; all equal the eager frames."""
    V0, V1, F, W, _, dV1 = grad_setup()
    interp = Interpolator(V0, V1, F, blend="log")
    eager = np.asarray(interp(0.3))
    np.testing.assert_allclose(np.asarray(jax.jit(interp)(0.3)), eager, rtol=0, atol=1e-12)
    as_argument = jax.jit(lambda interp_, t: interp_(t))(interp, 0.3)
    np.testing.assert_allclose(np.asarray(as_argument), eager, rtol=0, atol=1e-12)

    fn = value_and_grad("log")  # W . interpolate(V0, V1, F, t), compiled above
    poses = np.stack([V1, V1 + 1e-2 * dV1, V1 - 1e-2 * dV1])
    grad_V1 = lambda P: fn(jnp.asarray(V0), P, jnp.asarray(GRAD_T))[1][1]
    batched = np.asarray(jax.jit(jax.vmap(grad_V1))(jnp.asarray(poses)))
    for k, P in enumerate(poses):
        np.testing.assert_allclose(batched[k], np.asarray(grad_V1(jnp.asarray(P))), atol=1e-10)


def test_meshes_are_accepted_for_vertices_and_faces():
    """`Interpolator(mesh0, mesh1)` and `interpolate(mesh0, mesh1, t=...)` take the faces from
    the meshes; faces given twice must agree, and without a mesh `F` is required."""
    import jaxinterp as ji

    V0, V1, F = pair("grid")
    m0, m1 = ji.Mesh(V0, F), ji.Mesh(V1, F)
    reference = np.asarray(interpolator("grid")(0.4))
    np.testing.assert_array_equal(np.asarray(Interpolator(m0, m1)(0.4)), reference)
    np.testing.assert_array_equal(np.asarray(Interpolator(m0, V1, F)(0.4)), reference)
    np.testing.assert_array_equal(np.asarray(interpolate(m0, m1, t=0.4)), reference)
    F_other = np.asarray(F).copy()
    F_other[[0, 1]] = F_other[[1, 0]]
    with pytest.raises(ValueError, match="the faces of F and V1 do not share connectivity"):
        Interpolator(V0, m1, F_other)
    with pytest.raises(ValueError, match="F is required"):
        Interpolator(V0, V1)
    with pytest.raises(ValueError, match="t is required"):
        interpolate(m0, m1)


# ------------------------------------------------------------------------------------------------
# Times: validation and extrapolation


@pytest.mark.parametrize(
    "t", [np.nan, np.inf, -np.inf, np.zeros((2, 2)), "half", [0.5, np.nan], None]
)
def test_bad_t_raises(t):
    interp = interpolator("disk", "log")
    with pytest.raises(ValueError, match=r"\bt\b"):
        interp(t)
    with pytest.raises(ValueError, match=r"\bt\b"):
        interp.solve(t)


def test_bad_t_one_off():
    V0, V1, F = pair("disk")
    with pytest.raises(ValueError, match=r"\bt\b"):
        interpolate(V0, V1, F, np.nan)


@pytest.mark.parametrize("t", [1.3, -0.2])
def test_log_extrapolation_is_finite(t):
    interp = interpolator("disk", "log")
    frame = interp.solve(t)
    X = np.asarray(frame.vertices)
    assert np.all(np.isfinite(X))
    assert bool(frame.stats["converged"])
    # The alignment rule extends beyond [0, 1] too.
    V0, V1, F = pair("disk")
    c = (1 - t) * meshes.area_centroid(V0, F) + t * meshes.area_centroid(V1, F)
    np.testing.assert_allclose(meshes.area_centroid(X, F), c, atol=1e-10)


# ------------------------------------------------------------------------------------------------
# Global rigid motion


@pytest.mark.parametrize("t", [0.3, 0.7, 1.0])
def test_centroid_alignment(t):
    V0, V1, F = pair("disk")
    X = np.asarray(interpolator("disk", "log")(t))
    c = (1 - t) * meshes.area_centroid(V0, F) + t * meshes.area_centroid(V1, F)
    np.testing.assert_allclose(meshes.area_centroid(X, F), c, rtol=0, atol=1e-10)
    theta = procrustes_angle(V1, V0, F)
    assert procrustes_angle(X, V0, F) == pytest.approx(t * theta, abs=1e-10)


def test_centroid_is_default():
    V0, V1, F = pair("disk")
    assert isinstance(Interpolator(V0, V1, F).align, Centroid)


@functools.cache
def anchored():
    V0, V1, F = pair("disk")
    n = V0.shape[0]
    vertex, edge = n // 3, (0, n - 1)
    return Interpolator(V0, V1, F, align=Anchors(vertex=vertex, edge=edge)), vertex, edge


@pytest.mark.parametrize("t", [0.0, 0.4, 1.0])
def test_anchor_alignment(t):
    V0, V1, F = pair("disk")
    interp, i, (j, k) = anchored()
    X = np.asarray(interp(t))
    np.testing.assert_allclose(X[i], (1 - t) * V0[i] + t * V1[i], rtol=0, atol=1e-10)
    direction = lambda Y: np.arctan2(*(Y[k] - Y[j])[::-1])
    total = wrap(direction(V1) - direction(V0))
    assert abs(total) > 0.5  # the edge really turns
    assert wrap(direction(X) - direction(V0) - t * total) == pytest.approx(0, abs=1e-10)
    if t in (0.0, 1.0):
        np.testing.assert_allclose(X, V0 if t == 0 else V1, atol=1e-8 * meshes.bbox_diagonal(V0))


@pytest.mark.parametrize(
    "anchors",
    [
        dict(vertex=-1, edge=(0, 1)),
        dict(vertex=10_000, edge=(0, 1)),
        dict(vertex=0, edge=(3, 3)),
        dict(vertex=0, edge=(0, 10_000)),
        dict(vertex=0, edge=(-2, 1)),
    ],
)
def test_bad_anchor_indices(anchors):
    V0, V1, F = pair("disk")
    with pytest.raises(ValueError):
        Interpolator(V0, V1, F, align=Anchors(**anchors))


# ------------------------------------------------------------------------------------------------
# Validation of the pair


def test_flipped_target_face_is_refused():
    V0, V1, F = pair("grid")
    V1 = V1.copy()
    interior = 7  # an interior vertex of the 6 x 6 grid: move it across its neighbours
    V1[interior] = V1[interior] + 3 * (V1[interior + 6] - V1[interior])
    assert np.any(signed_areas(V1, F) < 0)
    with pytest.raises(ValueError, match="flipped"):
        Interpolator(V0, V1, F)
    with pytest.raises(ValueError, match="flipped"):
        interpolate(V0, V1, F, 0.5)
    # Mirrored: every face flipped.
    with pytest.raises(ValueError, match="flipped"):
        Interpolator(V0, V0 * np.array([-1.0, 1.0]), F)


def test_mismatched_shapes_are_refused():
    V0, V1, F = pair("grid")
    with pytest.raises(ValueError):
        Interpolator(V0, V1[:-1], F)
    with pytest.raises(ValueError):
        Interpolator(V0, np.column_stack([V1, V1[:, :1]]), F)
    with pytest.raises(ValueError):
        Interpolator(V0, V1, F[:, :2])
    with pytest.raises(ValueError):
        Interpolator(V0, V1, np.where(F == 0, V0.shape[0], F))


def test_bad_blend_and_realization_are_refused():
    V0, V1, F = pair("grid")
    with pytest.raises(ValueError, match="blend"):
        Interpolator(V0, V1, F, blend="cubic")
    with pytest.raises(ValueError, match="realize"):
        Interpolator(V0, V1, F, realize="nope")
