"""The host sparse direct solver (`jaxinterp.Cholesky` and its `jaxinterp.solve.HostSolver`):
its backends against SciPy's direct solve, the reuse of a sparsity pattern's symbolic analysis,
the detection of a changed pattern, implicit gradients through `jax.lax.custom_linear_solve`,
the batched path (frames factored in parallel threads) against one frame at a time, and the
ownership of the state (one solver per `Cholesky`; `clear`, `close`; compiled programs shared).

The counters read here are the solver's public `stats()`."""

import gc
import importlib.util
import logging
import threading

import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest
import scipy.sparse.linalg

import jaxinterp as ji
from jaxinterp.geometry._laplacian import corner_laplacian, solve_pinned
from jaxinterp.realize._lscm import lscm
from jaxinterp.solve import HostSolver
from jaxinterp.solve._host_backends import BACKENDS as FACTORS
from jaxinterp.solve._host_pattern import Pattern
from jaxinterp.solve._host_solve import assemble, host_spd_solve
from jaxinterp.solve._interface import PinnedMatrix

BACKENDS = ["qdldl", "cholespy", "scipy"] + (
    ["cholmod"] if importlib.util.find_spec("cvxopt") else []
)


@pytest.fixture
def host():
    """A fresh host solver, closed after the test."""
    with HostSolver() as solver:
        yield solver


@pytest.fixture(scope="module")
def blob():
    """A ~600-face mesh, its interpolator and the corner Laplacians of two frames."""
    m = ji.demo_mesh("blob", n_faces=600)
    V0, F = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int32)
    interp = ji.Interpolator(V0, ji.deform.tutte(V0, F), F, "log", ji.LSCM(solver=ji.CG()))
    laplacians = [corner_laplacian(interp.soup(t), interp.conn) for t in (0.5, 0.45)]
    return interp, laplacians


def _args(L, conn, lscm: bool):
    """The host callback's arguments for the pinned system of `L`."""
    return dict(
        edges=np.asarray(L.edges),
        boundary=np.asarray(conn.boundary) if lscm else np.zeros(0, np.int32),
        nxt=np.asarray(conn.boundary_next) if lscm else np.zeros(0, np.int32),
        prv=np.asarray(conn.boundary_prev) if lscm else np.zeros(0, np.int32),
        n=conn.n_vertices,
        lscm=lscm,
    )


def _host(solver, L, conn, lscm, b, backend="qdldl", weights=None):
    """`solver.solve` of the pinned system of `L` (what one host callback does)."""
    a = _args(L, conn, lscm)
    w = np.asarray(L.weights) if weights is None else weights
    pins = np.asarray(conn.pins)
    return solver.solve(
        a["edges"], w, pins, a["boundary"], a["nxt"], a["prv"], b, n=a["n"], lscm=lscm,
        backend=backend,
    )  # fmt: skip


def _counts(solver) -> tuple[int, int]:
    stats = solver.stats()
    return stats.analyses, stats.refactors


def _reference(L, conn, lscm, b, weights=None):
    a = _args(L, conn, lscm)
    w = np.asarray(L.weights) if weights is None else weights
    A = assemble(
        a["edges"], w, a["n"], a["boundary"], a["nxt"], a["prv"], np.asarray(conn.pins), lscm
    )
    x = scipy.sparse.linalg.spsolve(A, b.reshape(A.shape[0], -1))
    return np.asarray(x).reshape(b.shape), A


@pytest.mark.parametrize("lscm", [True, False], ids=["lscm-2v", "laplacian"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_equals_scipy_direct_solve(blob, backend, lscm, rng, host):
    interp, (L, _) = blob
    conn = interp.conn
    b = rng.standard_normal((conn.n_vertices, 2))
    x = _host(host, L, conn, lscm, b, backend)
    ref, A = _reference(L, conn, lscm, b)
    assert np.max(np.abs(x - ref)) <= 1e-10 * np.max(np.abs(ref))
    # the assembled matrix is the one the JAX side applies (symmetric, pinned rows identity)
    assert abs(A - A.T).max() == 0


def test_assembly_matches_the_matrix_free_operator(blob, rng):
    interp, (L, _) = blob
    conn = interp.conn
    a = _args(L, conn, True)
    A = assemble(
        a["edges"], np.asarray(L.weights), a["n"], a["boundary"], a["nxt"], a["prv"],
        np.asarray(conn.pins), True,
    )  # fmt: skip
    u = rng.standard_normal((conn.n_vertices, 2))
    free = np.ones((conn.n_vertices, 1))
    free[np.asarray(conn.pins)] = 0
    from jaxinterp.realize._lscm import _hessian_mv

    expected = free * np.asarray(_hessian_mv(jnp.asarray(free * u), L, conn)) + (1 - free) * u
    np.testing.assert_allclose((A @ u.reshape(-1)).reshape(-1, 2), expected, atol=1e-12)


@pytest.mark.parametrize("lscm", [True, False], ids=["lscm-2v", "laplacian"])
def test_pattern_reuse_equals_a_fresh_factorization(blob, lscm, rng, host):
    interp, (L1, L2) = blob
    conn = interp.conn
    b = rng.standard_normal((conn.n_vertices, 2))
    _host(host, L1, conn, lscm, b)
    assert _counts(host) == (1, 0)
    host.clear()  # forget the numeric factorization, keep the symbolic analysis
    x = _host(host, L2, conn, lscm, b)
    assert _counts(host) == (0, 1)
    # a fresh factorization of the same matrix, from scratch
    pattern = Pattern(**_args(L2, conn, lscm))
    data = pattern.values(np.asarray(L2.weights, np.float64), np.asarray(conn.pins))
    fresh = FACTORS["qdldl"](pattern, data)
    rhs = b.reshape(-1) if lscm else b
    y = fresh.solve(np.ascontiguousarray(rhs)).reshape(b.shape)
    assert np.max(np.abs(x - y)) <= 1e-12 * np.max(np.abs(y))
    ref, _ = _reference(L2, conn, lscm, b)
    assert np.max(np.abs(x - ref)) <= 1e-10 * np.max(np.abs(ref))


def test_sequential_frames_recycle_old_factorizations(blob, rng):
    interp, (L, _) = blob
    conn = interp.conn
    b = rng.standard_normal((conn.n_vertices, 2))
    w0 = np.asarray(L.weights)
    retain = 8
    host = HostSolver(retain=retain)
    for k in range(retain + 4):
        w = w0 * (1 + 0.01 * k)
        x = _host(host, L, conn, False, b, weights=w)
        ref, _ = _reference(L, conn, False, b, weights=w)
        assert np.max(np.abs(x - ref)) <= 1e-10 * np.max(np.abs(ref))
    # `retain` factorizations made from scratch, the later frames refactored into the oldest
    assert _counts(host) == (retain, 4)
    assert host.stats().factors == retain
    # the most recent frames are still cached: solving one again is a hit
    hits = host.stats().hits
    _host(host, L, conn, False, b, weights=w0 * (1 + 0.01 * (retain + 3)))
    assert host.stats().hits == hits + 1


def test_changed_pattern_is_detected(rng, host):
    # Two grids with the same numbers of vertices, edges and faces: one diagonal flipped.
    V, F = meshes.grid(5)
    F2 = F.copy()
    a, b = F2[0], F2[1]  # the two triangles of the first square
    quad = list(dict.fromkeys(np.concatenate([a, b]).tolist()))
    assert len(quad) == 4
    shared = np.intersect1d(a, b)
    others = np.setdiff1d(quad, shared)
    # re-triangulate the square along the other diagonal, keeping the orientation
    t1, t2 = (
        np.array([others[0], others[1], shared[0]]),
        np.array([others[1], others[0], shared[1]]),
    )
    for t in (t1, t2):
        (x1, y1), (x2, y2) = V[t[1]] - V[t[0]], V[t[2]] - V[t[0]]
        if x1 * y2 - x2 * y1 < 0:
            t[[1, 2]] = t[[2, 1]]
    F2[0], F2[1] = t1, t2
    frames = []
    for faces in (F, F2):
        interp = ji.Interpolator(V, meshes.smooth_deformation(V, faces), faces, "log", "lscm")
        L = corner_laplacian(interp.soup(0.5), interp.conn)
        frames.append((interp.conn, L))
    (c1, L1), (c2, L2) = frames
    assert L1.edges.shape == L2.edges.shape and not np.array_equal(L1.edges, L2.edges)
    b = rng.standard_normal((c1.n_vertices, 2))
    # the same weights on both structures: only the pattern tells the two matrices apart
    w = np.asarray(L1.weights)
    for conn, L in ((c1, L1), (c2, L2), (c1, L1)):
        x = _host(host, L, conn, False, b, weights=w)
        ref, _ = _reference(L, conn, False, b, weights=w)
        assert np.max(np.abs(x - ref)) <= 1e-10 * np.max(np.abs(ref))
    stats = host.stats()
    assert stats.patterns == 2
    assert stats.analyses == 2 and stats.hits == 1  # the third solve reuses the first


@pytest.mark.parametrize("backend", ["qdldl", "scipy"])
def test_gradients_match_finite_differences(blob, backend, rng):
    interp, (L, _) = blob
    conn = interp.conn
    chol = ji.Cholesky(backend=backend)
    rhs = jnp.asarray(rng.standard_normal((conn.n_vertices, 2)))
    W = jnp.asarray(rng.standard_normal((conn.n_vertices, 2)))
    pins = conn.pins
    positions = jnp.asarray(interp.V0)[pins] + 0.1

    def loss_laplacian(w, r):
        x, _ = solve_pinned(type(L)(L.edges, w, L.n_vertices), pins, r, solver=chol)
        return jnp.sum(W * x)

    def loss_lscm(w, p):
        x, _ = lscm(type(L)(L.edges, w, L.n_vertices), conn, pins, p, solver=chol)
        return jnp.sum(W * x)

    w0 = L.weights
    dw = jnp.asarray(rng.standard_normal(w0.shape)) * w0 * 1e-1
    for loss, other, d_other in (
        (loss_laplacian, rhs, jnp.asarray(rng.standard_normal(rhs.shape))),
        (loss_lscm, positions, jnp.asarray(rng.standard_normal(positions.shape))),
    ):
        f = jax.jit(loss)
        g_w, g_o = jax.jit(jax.grad(loss, argnums=(0, 1)))(w0, other)
        eps = 1e-6
        fd = f(w0 + eps * dw, other + eps * d_other) - f(w0 - eps * dw, other - eps * d_other)
        fd = float(fd) / (2 * eps)
        analytic = float(jnp.sum(g_w * dw) + jnp.sum(g_o * d_other))
        assert abs(analytic - fd) <= 1e-6 * max(1.0, abs(fd))


def test_batched_parallel_path_equals_the_sequential_one(blob, rng):
    interp, (L, _) = blob
    conn = interp.conn
    T = 6
    scales = jnp.asarray(1 + 0.05 * np.arange(T))
    rhs = jnp.asarray(rng.standard_normal((T, conn.n_vertices, 2)))

    def functions(chol):
        def one(s, r):
            Ls = type(L)(L.edges, s * L.weights, L.n_vertices)
            return solve_pinned(Ls, conn.pins, r, solver=chol)[0]

        def one_lscm(s, r):
            Ls = type(L)(L.edges, s * L.weights, L.n_vertices)
            return lscm(Ls, conn, conn.pins, r[conn.pins], solver=chol)[0]

        return one, one_lscm

    # the thread pool, whatever the matrix's size, with two threads: one chunk of the frames
    # each, for the factorizations and for the solves; against one thread (no pool)
    with HostSolver(threads=2, parallel_nnz=0) as two, HostSolver(threads=1) as one_thread:
        pairs = zip(
            functions(ji.Cholesky(host=two)), functions(ji.Cholesky(host=one_thread)), strict=True
        )
        for parallel, serial in pairs:
            two.clear(symbolic=True)
            batched = np.asarray(jax.jit(jax.vmap(parallel))(scales, rhs))
            assert two.stats().tasks == 2 * 2
            assert sum(_counts(two)) == T
            looped = np.stack([np.asarray(jax.jit(serial)(scales[k], rhs[k])) for k in range(T)])
            assert one_thread.stats().tasks == 0
            np.testing.assert_array_equal(batched, looped)
        # unbatched matrix, batched right-hand sides: one factorization for all of them
        one, _ = functions(ji.Cholesky(host=two))
        two.clear(symbolic=True)
        shared = np.asarray(jax.jit(jax.vmap(lambda r: one(1.0, r)))(rhs))
        assert sum(_counts(two)) == 1
        np.testing.assert_allclose(shared[2], np.asarray(one(1.0, rhs[2])), rtol=0, atol=1e-12)
        # no factorization is left in use: `clear` frees them all
        two.clear(symbolic=True)
        assert two.stats().factors == 0 and two.stats().patterns == 0


def test_local_global_reuses_one_factorization_per_frame(blob):
    interp, _ = blob
    arap = ji.Interpolator(interp.V0, interp.V1, interp.F, "log", ji.LocalGlobal())
    host = arap.realization.solver.host
    X = np.asarray(arap(0.5))
    assert np.all(np.isfinite(X))
    # the LSCM start and the Laplacian: two factorizations, every iteration a hit
    stats = host.stats()
    assert stats.analyses + stats.refactors == 2
    assert stats.calls > 4 and stats.hits == stats.calls - 2
    # a frame at another t after `clear`: refactored into the kept symbolic analyses
    host.clear()
    arap(0.4)
    assert _counts(host) == (0, 2)


def test_tiny_caches_still_solve_correctly(blob, rng):
    interp, (L1, L2) = blob
    conn = interp.conn
    b = rng.standard_normal((conn.n_vertices, 2))
    host = HostSolver(max_factors=1, max_bytes=1.0)
    for L in (L1, L2, L1):
        x = _host(host, L, conn, True, b)
        ref, _ = _reference(L, conn, True, b)
        assert np.max(np.abs(x - ref)) <= 1e-10 * np.max(np.abs(ref))
    assert host.stats().factors == 1


def _singular_weights(L, conn):
    """`L`'s weights with every edge at one unpinned vertex set to zero: an empty row, so a
    zero pivot when factored."""
    edges = np.asarray(L.edges)
    v = next(i for i in range(conn.n_vertices) if i not in np.asarray(conn.pins))
    return np.where(np.any(edges == v, axis=1), 0.0, np.asarray(L.weights))


def test_a_singular_matrix_is_refused(blob, rng, host):
    interp, (L, _) = blob
    conn = interp.conn
    b = rng.standard_normal((conn.n_vertices, 2))
    with pytest.raises(ValueError, match="Matrix is not positive definite"):
        _host(host, L, conn, False, b, weights=_singular_weights(L, conn))


def test_a_refused_factorization_is_a_reported_failure_of_its_frame(blob, rng, host):
    # Through the compiled solve (the FFI target), the zero pivot of a singular matrix is no
    # error of the backend: that frame is solved as NaN, the others as usual, and `Cholesky`'s
    # residual check reports it with its readable error.
    interp, (L, _) = blob
    conn = interp.conn
    rhs = rng.standard_normal((conn.n_vertices, 2))
    singular = _singular_weights(L, conn)
    chol = ji.Cholesky()  # a new solver: the singular matrix is factored from scratch
    handle = chol.host_ref.handle

    def frame(w):
        M = PinnedMatrix(L.edges, w, conn.pins, n=L.n_vertices)
        return host_spd_solve(M, jnp.asarray(rhs), handle=handle, backend="qdldl")

    x = np.asarray(jax.jit(jax.vmap(frame))(jnp.stack([L.weights, jnp.asarray(singular)])))
    ref = _host(host, L, conn, False, rhs)
    np.testing.assert_allclose(x[0], ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))
    assert np.all(np.isnan(x[1]))

    def solve(w):
        return solve_pinned(type(L)(L.edges, w, L.n_vertices), conn.pins, rhs, solver=chol)[0]

    with pytest.raises(jax.errors.JaxRuntimeError, match=r"the sparse direct solve failed \(the"):
        jax.block_until_ready(jax.jit(solve)(jnp.asarray(singular)))


@pytest.mark.parametrize("lscm", [True, False], ids=["lscm-2v", "laplacian"])
def test_structure_only_and_non_finite_inputs_do_not_factor(blob, lscm, rng, host):
    # All weights zero (no metric: what optimistix's zero-filled states hold) solve to zero, not
    # a factorization error; non-finite weights to NaN; the other frames of a batch as usual.
    interp, (L, _) = blob
    conn = interp.conn
    b = rng.standard_normal((3, conn.n_vertices, 2))
    w = np.asarray(L.weights)
    weights = np.stack([np.zeros_like(w), w, np.where(np.arange(w.size) == 3, np.nan, w)])
    x = _host(host, L, conn, lscm, b, weights=weights)
    ref, _ = _reference(L, conn, lscm, b[1])
    assert np.all(x[0] == 0)
    assert np.max(np.abs(x[1] - ref)) <= 1e-10 * np.max(np.abs(ref))
    assert np.all(np.isnan(x[2]))
    assert np.all(_host(host, L, conn, lscm, b[0], weights=np.zeros_like(w)) == 0)
    assert host.stats().factors == 1  # only the finite frame was factored


# --------------------------------------------------------------------------------------------------
# ownership


def _compiles(caplog) -> int:
    return sum("Finished XLA compilation" in r.getMessage() for r in caplog.records)


def test_interpolators_own_their_factorizations_and_share_one_program(blob, caplog):
    interp, _ = blob
    V0, V1, F = interp.V0, interp.V1, interp.F
    a = ji.Interpolator(V0, V1, F, "log", ji.LSCM(solver=ji.Cholesky()))
    a(0.5), a(0.45)
    host_a = a.realization.solver.host
    assert host_a.stats().factors == 2
    # another interpolator of the mesh, keeping one factorization: its own solver, and the
    # first one's compiled program
    b = ji.Interpolator(V0, V1, F, "log", ji.LSCM(solver=ji.Cholesky(cache_size=1)))
    host_b = b.realization.solver.host
    assert host_b is not host_a and host_b.max_factors == 1
    caplog.set_level(logging.WARNING)
    with jax.log_compiles(True):
        for t in (0.3, 0.2, 0.1):
            np.testing.assert_allclose(np.asarray(b(t)), np.asarray(a(t)), rtol=0, atol=1e-9)
    assert _compiles(caplog) == 0
    assert host_b.stats().factors == 1
    # the first keeps its own two frames (and the three it has solved since)
    before = host_a.stats()
    assert before.factors == 5
    a(0.5)
    assert host_a.stats().hits == before.hits + 1 and host_a.stats().factors == 5
    host_a.clear(symbolic=True)
    assert host_a.stats().factors == 0 and host_a.stats().patterns == 0
    assert host_b.stats().factors == 1


def test_a_shared_host_solver_and_its_limits(blob):
    interp, _ = blob
    shared = HostSolver(max_factors=3)
    chol = ji.Cholesky(host=shared)
    assert chol.host is shared and chol.cache_size == 3
    with pytest.raises(ValueError, match="give cache_size and cache_bytes to the HostSolver"):
        ji.Cholesky(cache_size=4, host=shared)
    with pytest.raises(ValueError, match="HostSolver max_factors must be an integer >= 1"):
        HostSolver(max_factors=0)
    a = ji.Interpolator(interp.V0, interp.V1, interp.F, "log", ji.LSCM(solver=chol))
    b = ji.Interpolator(interp.V0, interp.V1, interp.F, "log", ji.LSCM(solver=chol))
    a(0.5)
    b(0.5)  # the same matrix: a hit in the shared cache
    assert (shared.stats().misses, shared.stats().hits) == (1, 1)


def test_close_shuts_the_pool_down_and_refuses(blob, rng):
    interp, (L, _) = blob
    conn = interp.conn
    b = rng.standard_normal((4, conn.n_vertices, 2))
    w = np.asarray(L.weights) * (1 + 0.1 * np.arange(4))[:, None]
    solver = HostSolver(threads=2, parallel_nnz=0)
    name = f"jaxinterp-host{solver.handle}"
    _host(solver, L, conn, False, b, weights=w)
    assert solver.stats().tasks > 0
    assert any(t.name.startswith(name) for t in threading.enumerate())
    solver.close()
    assert not any(t.name.startswith(name) for t in threading.enumerate())
    assert solver.stats().factors == 0
    with pytest.raises(ValueError, match="the HostSolver is closed"):
        _host(solver, L, conn, False, b, weights=w)
    solver.close()  # twice: nothing


def test_a_program_that_outlives_its_solver_still_solves(blob, rng):
    # `Cholesky()` made inside the traced function: collected after tracing, while the compiled
    # program lives on; its calls are solved by a solver adopted for its handle.
    interp, (L, _) = blob
    conn = interp.conn
    rhs = rng.standard_normal((conn.n_vertices, 2))

    @jax.jit
    def f(w):
        Ls = type(L)(L.edges, w, L.n_vertices)
        return solve_pinned(Ls, conn.pins, rhs, solver=ji.Cholesky())[0]

    f(L.weights)
    gc.collect()
    x = np.asarray(f(L.weights * 1.1))
    ref, _ = _reference(L, conn, False, rhs, weights=np.asarray(L.weights) * 1.1)
    pinned = np.asarray(conn.pins)
    ref[pinned] = 0.0
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-10 * np.max(np.abs(ref)))


@pytest.mark.parametrize("lscm", [True, False], ids=["lscm-2v", "laplacian"])
def test_a_system_without_pins(blob, lscm, rng, host):
    # No pins (P = 0, batched or not): a structure-only frame still solves to zero; one with a
    # metric is refused by name, since its matrix is singular (the Laplacian's constants, LSCM's
    # similarities), rather than factored into garbage.
    interp, (L, _) = blob
    conn = interp.conn
    a = _args(L, conn, lscm)
    w = np.asarray(L.weights)
    for pins, b in [
        (np.zeros(0, np.int32), rng.standard_normal((conn.n_vertices, 2))),
        (np.zeros((2, 0), np.int32), rng.standard_normal((2, conn.n_vertices, 2))),
    ]:
        args = (a["edges"], np.zeros_like(w), pins, a["boundary"], a["nxt"], a["prv"], b)
        x = host.solve(*args, n=a["n"], lscm=lscm, backend="qdldl")
        assert x.shape == b.shape and np.all(x == 0)
        args = (a["edges"], w, pins, a["boundary"], a["nxt"], a["prv"], b)
        with pytest.raises(ValueError, match=r"a pinned system needs at least one pin.*\(got pins"):
            host.solve(*args, n=a["n"], lscm=lscm, backend="qdldl")
    assert host.stats().factors == 0
