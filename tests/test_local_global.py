"""Local/Global ARAP and AEAP realization (Sec. 6.1.3), compared with the Baxter baseline
(Sec. 7.2; Baxter's own tests: `tests/test_baxter.py`).

Acceptance criteria checked here:

- t = 0 and t = 1 give the source and the target (1e-7 of the bounding-box diagonal) for every
  realization ("arap", "aeap"; "baxter" in `tests/test_baxter.py`) and every blend, on a small
  generated mesh under a strong smooth deformation (rotation 2 rad > pi/2) and on the coarse
  horse pair;
- the ARAP and AEAP energies (Eq. 19, 21) never rise along the plain iteration on a real pair, and
  the accelerated default ends below its LSCM start;
- with the soup of the source triangles (t = 0), N of our Local/Global steps are N iterations of
  libigl's ARAP (`ARAP_ENERGY_TYPE_ELEMENTS`, the same rest mesh, start and pinned vertex), up to
  the rigid motion our gauge fixing applies;
- gradients through the fixed point (implicit adjoint) with respect to `t`, `V0` and `V1` agree
  with central finite differences and with the unrolled iteration; AEAP refuses derivatives;
- the paper's ordering (Fig. 7, 9, Sec. 7.1) on a Tutte embedding of woody and of the horse:
  mean |D_err| of log < sqrt < linear with LG-ARAP, and LG-ARAP < Baxter (square-root blending);
- no frame has a flipped face (Baxter's flips are printed apart: they are the baseline's);
- `max_steps` / `throw` control: non-convergence is reported or raised.

Compilation dominates the run time, so the frames are computed once per configuration (cached in
`_frames`) and every configuration that can share a compiled program does: all frames of a mesh are
batches of three times, and the small mesh's realizations are the tight-tolerance ones that the
gradient checks need.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import meshes as M
import numpy as np
import optimistix as optx
import pytest
from conftest import data_path

import jaxinterp as ji
from jaxinterp.realize._local_global import local_global_energy

BLENDS = ("linear", "sqrt", "log")
MODES = ("arap", "aeap")  # Baxter's endpoints: tests/test_baxter.py
ENDPOINT_TOL = 1e-7  # relative to the bounding-box diagonal
TIMES = (0.0, 0.5, 1.0)

# The small mesh's realizations: tight enough for finite differences (and shared with the endpoint
# checks so that one compiled program serves both). AEAP's fixed point is not isolated (see
# `test_aeap_refuses_derivatives`), so it has no gradient.
SMALL_REALIZATIONS = {
    "arap": ji.LocalGlobal(mode="arap", rtol=1e-12, max_steps=2000),
    "aeap": ji.LocalGlobal(mode="aeap", rtol=1e-12, max_steps=2000),
}


# ------------------------------------------------------------------------------------------------
# Meshes and cached frames


@functools.cache
def small_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A polar disk of unit area, 96 faces."""
    return M.disk(4)


@functools.cache
def pair(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`(V0, V1, F)` of the named test pair."""
    if name == "small-strong":  # strong, smooth, rotated by 2 rad
        V, F = small_mesh()
        return V, M.smooth_deformation(V, F, strength=1.0, angle=2.0), F
    if name == "small-moderate":
        V, F = small_mesh()
        return V, M.smooth_deformation(V, F, strength=0.5, angle=0.6, shift=(0.2, 0.1)), F
    if name == "horse":
        return M.real("horse")
    if name in ("woody-tutte", "horse-tutte"):
        if name == "woody-tutte":
            mesh = ji.load_mesh(data_path("planar", "woody.obj"))
            V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int32)
        else:
            V, _, F = M.real("horse")
        V0 = M.normalize(V, F)  # area centroid at 0, total area pi
        return V0, ji.deform.tutte(V0, F), F
    raise KeyError(name)


def realization(name: str, mode: str):
    """The realization used on the pair `name`: the tight ones on the small mesh, the strings
    (default options) on the real meshes."""
    return SMALL_REALIZATIONS[mode] if name.startswith("small") else mode


@functools.cache
def _frames(name: str, mode: str, blend: str, times: tuple[float, ...] = TIMES):
    """The frames at `times` (one batched call) as NumPy, with their statistics."""
    V0, V1, F = pair(name)
    interp = ji.Interpolator(V0, V1, F, blend=blend, realize=realization(name, mode))
    frame = interp.solve(jnp.asarray(times))
    stats = {k: np.asarray(v) for k, v in frame.stats.items()}
    return np.asarray(frame.vertices), stats


# Jitted once and shared: eager `initial` would dispatch its CG loop op by op.
_initial = eqx.filter_jit(lambda lg, interp, t: lg.initial(interp, t))
_step = eqx.filter_jit(lambda lg, X, args: lg.step(X, args))
_energy = eqx.filter_jit(lambda X, args, mode: local_global_energy(X, args.P, args.conn.F, mode))


def flip_count(X: np.ndarray, F: np.ndarray) -> int:
    return int(np.sum(np.asarray(ji.flipped_faces(X, F))))


def rel_err(a, b) -> float:
    """Max-norm of `a - b` relative to the max-norm of `b` (with a floor of 1e-300)."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


# ------------------------------------------------------------------------------------------------
# Endpoints


@pytest.mark.parametrize("blend", BLENDS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", ["small-strong", "horse"])
def test_endpoints(name, mode, blend):
    V0, V1, F = pair(name)
    X, stats = _frames(name, mode, blend)
    e0 = np.max(np.linalg.norm(X[0] - V0, axis=1)) / M.bbox_diagonal(V0)
    e1 = np.max(np.linalg.norm(X[2] - V1, axis=1)) / M.bbox_diagonal(V1)
    flips = [flip_count(x, F) for x in X]
    print(
        f"{name} {mode} {blend}: |X(0)-V0| {e0:.2e}, |X(1)-V1| {e1:.2e}, flips {flips}, "
        f"iterations {stats.get('iterations')}"
    )
    assert e0 <= ENDPOINT_TOL
    assert e1 <= ENDPOINT_TOL
    assert flips == [0, 0, 0]
    assert np.all(stats["converged"])


# ------------------------------------------------------------------------------------------------
# Monotone energy


@pytest.mark.parametrize("mode", ["arap", "aeap"])
def test_energy_never_increases(mode):
    V0, V1, F = pair("horse")
    plain = ji.LocalGlobal(mode=mode, accelerate=False)
    interp = ji.Interpolator(V0, V1, F, blend="log", realize="arap")
    # The LSCM start (it does not depend on the mode).
    X, args, _ = _initial(ji.LocalGlobal(), interp, jnp.asarray(0.5))
    E = [float(_energy(X, args, mode))]
    for _ in range(30):
        X = _step(plain, X, args)
        E.append(float(_energy(X, args, mode)))
    E = np.asarray(E)
    rises = np.diff(E) / E[:-1]
    print(
        f"{mode}: E_0 {E[0]:.6e} E_1 {E[1]:.6e} E_30 {E[-1]:.6e}; largest relative change "
        f"{rises.max():+.2e}; flips after 30 steps {flip_count(np.asarray(X), F)}"
    )
    assert np.all(np.isfinite(E))
    assert np.all(rises <= 1e-12), f"energy rose at steps {np.flatnonzero(rises > 1e-12)}"
    assert E[-1] < E[0]
    assert flip_count(np.asarray(X), F) == 0

    # The default (safeguarded Anderson) frame of the same problem.
    _, stats = _frames("horse", mode, "log")
    print(
        f"{mode} Anderson at t=0.5: energy {stats['energy'][1]:.6e} <= initial "
        f"{stats['initial_energy'][1]:.6e}, {stats['iterations'][1]} iterations; "
        f"plain after 30: {E[-1]:.6e}"
    )
    assert stats["converged"][1]
    assert stats["energy"][1] <= stats["initial_energy"][1]
    assert stats["energy"][1] <= E[-1] * (1 + 1e-9)


# ------------------------------------------------------------------------------------------------
# Against libigl's ARAP


def _rigid_fit(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """`A` moved by the rotation and translation that best fit it to `B` (least squares)."""
    a, b = A - A.mean(axis=0), B - B.mean(axis=0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
    return a @ (U @ D @ Vt) + B.mean(axis=0)


def test_matches_libigl_arap():
    """With the soup of the source triangles (t = 0), our step is libigl's ARAP iteration.

    libigl's 2-D triangle ARAP (`ARAP_ENERGY_TYPE_ELEMENTS`, which is also what
    `ARAP_ENERGY_TYPE_DEFAULT` picks for triangles in 2-D) fits one rotation per triangle to the
    cotan-weighted edge covariance and solves the cotan Laplacian with one pinned vertex: the
    same local and global steps. Our step pins `conn.pins[0]` at 0 and then removes the mean and
    the rotation relative to the LSCM start; both are rigid motions, under which the iteration is
    equivariant, so the two sequences agree up to a rigid motion (fitted and removed here). The
    spokes energies use other rotations (per vertex) and do not match.
    """
    igl = pytest.importorskip("igl")
    V0, V1, F = pair("horse")
    lg = ji.LocalGlobal(mode="arap", accelerate=False)
    interp = ji.Interpolator(V0, V1, F, blend="log", realize="arap")
    # At t = 0 the soup is the source triangles (each rotated, which changes nothing).
    _, args, _ = _initial(ji.LocalGlobal(), interp, jnp.asarray(0.0))

    rng = np.random.default_rng(3)
    diag = M.bbox_diagonal(V0)
    U0 = M.smooth_deformation(V0, F, strength=0.6, angle=0.3)
    U0 = U0 + 0.01 * diag * rng.standard_normal(U0.shape)
    pin = np.array([int(args.conn.pins[0])], dtype=np.int32)

    energy = igl.ARAP_ENERGY_TYPE_ELEMENTS
    X = jnp.asarray(U0)
    done = 0
    results = {}
    for N in (1, 3, 10, 30):
        data = igl.ARAPData()
        data.energy = energy
        data.max_iter = N
        igl.arap_precomputation(V0, F.astype(np.int64), 2, pin, data)
        U = igl.arap_solve(U0[pin], data, U0)
        while done < N:
            X = _step(lg, X, args)
            done += 1
        Xn = np.asarray(X)
        err = np.max(np.linalg.norm(_rigid_fit(Xn, U) - U, axis=1)) / diag
        to_rest = np.max(np.linalg.norm(_rigid_fit(U, V0) - V0, axis=1)) / diag
        results[N] = (err, to_rest)
        print(
            f"libigl energy={data.energy}, max_iter={N}: |ours - igl| / diag = {err:.2e} "
            f"(igl's distance to the rest shape {to_rest:.2e})"
        )
    for N, (err, to_rest) in results.items():
        assert err <= 1e-8, N
        assert to_rest > 1e-4, "the comparison is only meaningful before convergence"


# ------------------------------------------------------------------------------------------------
# Gradients


def _loss_fn(realize, W):
    """`(t, V0, V1) -> (sum(W * frame), stats)`, for `jax.grad(..., has_aux=True)`."""

    def loss(t, V0, V1):
        frame = ji.Interpolator(V0, V1, F_SMALL, blend="log", realize=realize).solve(t)
        return jnp.sum(W * frame.vertices), frame.stats

    return loss


F_SMALL = small_mesh()[1]


def _batched_loss(realize, W, ts, V0, V1) -> np.ndarray:
    """The loss at three times from one batched call (the endpoint tests' compiled program)."""
    X = ji.Interpolator(V0, V1, F_SMALL, blend="log", realize=realize)(jnp.asarray(ts))
    return np.asarray(jnp.sum(W * X, axis=(1, 2)))


def _grad(realize, W, t, V0, V1):
    """`(dL/dt, dL/dV0, dL/dV1), stats` as NumPy."""
    grad = jax.jit(jax.grad(_loss_fn(realize, W), argnums=(0, 1, 2), has_aux=True))
    g, stats = grad(jnp.asarray(t), jnp.asarray(V0), jnp.asarray(V1))
    return [np.asarray(x) for x in g], {k: np.asarray(v) for k, v in stats.items()}


# Central differences against the derivative (relative).
FD_TOL = {"arap": 1e-4}


def test_aeap_refuses_derivatives():
    """AEAP's energy (Eq. 21) vanishes on every area-preserving map, and a disk mesh has
    `2V - 3 = F + B - 1` shape degrees of freedom against `F` area constraints, so its fixed
    points form a family of dimension `B - 1`. On this mesh (B = 24) `I - dG/dX` at the converged
    AEAP frame has exactly 23 singular values below 1e-12 (ARAP: none below 0.2): the frame has no
    implicit derivative, and the unrolled one (formerly the default) disagreed with finite
    differences by up to 31x (a Hessian) and 1e46 (a real pair). Every derivative is refused, at
    trace time, with a message naming AEAP; the forward frame still works."""
    V0, V1, F = pair("small-moderate")
    realize = SMALL_REALIZATIONS["aeap"]
    loss = lambda t, V0, V1: jnp.sum(ji.Interpolator(V0, V1, F, "log", realize)(t) ** 2)
    args = (jnp.asarray(0.4), jnp.asarray(V0), jnp.asarray(V1))
    X = jax.jacrev(lambda V: ji.Interpolator(V0, V, F, "log", realize)(0.4))
    for name, derivative in (
        ("grad t", lambda: jax.grad(loss)(*args)),
        ("grad V0", lambda: jax.grad(loss, argnums=1)(*args)),
        ("jvp V1", lambda: jax.jvp(lambda V: loss(args[0], args[1], V), (args[2],), (args[2],))),
        ("jacfwd", lambda: jax.jacfwd(loss)(*args)),
        ("hessian", lambda: jax.hessian(loss)(*args)),
        ("jacrev of the frame", lambda: X(args[2])),
    ):
        with pytest.raises(ValueError, match=r"realize='aeap' \(Local/Global AEAP\) has no deriv"):
            derivative()
        print(f"{name}: refused")
    with pytest.raises(ValueError, match="takes no adjoint"):
        ji.LocalGlobal(mode="aeap", adjoint=optx.RecursiveCheckpointAdjoint())
    # Without a derivative flowing into it, the frame is an ordinary input to the loss.
    g = jax.grad(lambda t: loss(jax.lax.stop_gradient(t), args[1], args[2]) * t)(args[0])
    assert np.isclose(float(g), float(loss(*args)), rtol=1e-12)


@pytest.mark.parametrize("mode", ["arap"])  # Baxter's: tests/test_baxter.py::test_gradients
def test_gradients(mode):
    """Implicit-adjoint `jax.grad` against central differences and the unrolled iteration.

    A scalar loss `sum(W * frame)` (random `W`) at t = 0.4 on a 96-face disk under a moderate
    deformation; directional derivatives along random directions for `V0` and `V1`, the whole
    gradient against the unrolled one (`RecursiveCheckpointAdjoint`, plain iteration run to a
    tighter tolerance than the implicit one's forward solve). (AEAP has none:
    `test_aeap_refuses_derivatives`.)
    """
    V0, V1, F = pair("small-moderate")
    rng = np.random.default_rng(11)
    W = jnp.asarray(rng.standard_normal(V0.shape))
    dV0 = rng.uniform(-1, 1, V0.shape)
    dV1 = rng.uniform(-1, 1, V0.shape)
    t = 0.4
    realize = SMALL_REALIZATIONS[mode]
    problems = []

    try:
        (g_t, g_0, g_1), stats = _grad(realize, W, t, V0, V1)
    except Exception as err:  # noqa: BLE001 -- reported as the test's failure below
        g_t = g_0 = g_1 = None
        stats = {}
        lines = [m.strip() for m in str(err).splitlines() if "Error:" in m]
        reason = (lines[-1] if lines else str(err))[:200]
        problems.append(f"implicit-adjoint grad raised {type(err).__name__} ({reason})")
    else:
        print(f"{mode} implicit: forward stats {stats}")
        if not all(np.all(np.isfinite(g)) for g in (g_t, g_0, g_1)):
            problems.append("NaN or Inf in the implicit gradient")
        if "iterations" in stats and not bool(stats["converged"]):
            problems.append(f"the forward solve did not converge ({stats['iterations']} steps)")

    # Central differences.
    h = 1e-4
    hv = 1e-4 * M.bbox_diagonal(V0)
    Lt = _batched_loss(realize, W, (t - h, t + h, t), V0, V1)
    L0p = _batched_loss(realize, W, (t, t, t), V0 + hv * dV0, V1)[0]
    L0m = _batched_loss(realize, W, (t, t, t), V0 - hv * dV0, V1)[0]
    L1p = _batched_loss(realize, W, (t, t, t), V0, V1 + hv * dV1)[0]
    L1m = _batched_loss(realize, W, (t, t, t), V0, V1 - hv * dV1)[0]
    fd = {
        "t": (Lt[1] - Lt[0]) / (2 * h),
        "V0": (L0p - L0m) / (2 * hv),
        "V1": (L1p - L1m) / (2 * hv),
    }
    if g_t is not None:
        ad = {"t": float(g_t), "V0": float(np.sum(g_0 * dV0)), "V1": float(np.sum(g_1 * dV1))}
        for k in fd:
            err = abs(ad[k] - fd[k]) / abs(fd[k])
            print(f"{mode} d/d{k}: implicit {ad[k]:+.10e}  FD {fd[k]:+.10e}  rel {err:.1e}")
            if not err <= FD_TOL[mode]:
                problems.append(f"d/d{k}: implicit {ad[k]:+.8e} vs FD {fd[k]:+.8e} (rel {err:.1e})")
    else:
        print(f"{mode} FD only: {fd}")

    if mode == "arap" and g_t is not None:
        unrolled = ji.LocalGlobal(
            mode=mode,
            rtol=1e-13,
            max_steps=1000,
            accelerate=False,
            throw=False,
            adjoint=optx.RecursiveCheckpointAdjoint(),
        )
        gu, stats_u = _grad(unrolled, W, t, V0, V1)
        print(
            f"{mode} unrolled: {stats_u['iterations']} iterations, converged {stats_u['converged']}"
        )
        if not bool(stats_u["converged"]):
            problems.append("the unrolled reference did not converge")
        if not all(np.all(np.isfinite(g)) for g in gu):
            problems.append("NaN or Inf in the unrolled gradient")
        for k, a, b in zip(("t", "V0", "V1"), (g_t, g_0, g_1), gu, strict=True):
            err = rel_err(a, b)
            print(f"{mode} d/d{k}: implicit vs unrolled, max-norm relative {err:.1e}")
            if not err <= 1e-4:
                problems.append(f"d/d{k}: implicit vs unrolled differ by {err:.1e} (relative)")
    assert not problems, f"{mode}: " + "; ".join(problems)


def test_gradient_on_the_horse():
    """The implicit rule on a real pair whose Local/Global iteration is slow (~150 Anderson
    steps; `I - dG/dx` has an eigenvalue ~1.4e-3, where a restarted GMRES adjoint stalled): the
    gradient with the default adjoint options is finite and agrees with central differences of
    the frames, and forward mode (`jax.jvp`, the same rule) agrees with reverse mode.

    The forward solve is tightened (rtol 1e-12): at the default 1e-9 the frames themselves are
    only ~1e-6 accurate on this slow iteration (step size / (1 - 0.9986)), which is the
    size of the finite differences' error at h = 1e-4, not the gradient's."""
    V0, V1, F = pair("horse")
    rng = np.random.default_rng(5)
    W = jnp.asarray(rng.standard_normal(V0.shape))
    dV1 = jnp.asarray(rng.uniform(-1, 1, V0.shape))
    t = 0.5

    realize = ji.LocalGlobal(rtol=1e-12, max_steps=5000)

    def loss(t, V1):
        return jnp.sum(W * ji.Interpolator(V0, V1, F, "log", realize)(t))

    g_t, g_1 = jax.jit(jax.grad(loss, argnums=(0, 1)))(t, V1)
    assert np.all(np.isfinite(g_1))
    batched = jax.jit(jax.vmap(loss, in_axes=(0, 0)))
    h, hv = 1e-3, 1e-4 * M.bbox_diagonal(V0)
    L = batched(
        jnp.asarray([t - h, t + h, t, t]),
        jnp.stack([V1, V1, V1 + hv * dV1, V1 - hv * dV1]),
    )
    fd_t = (L[1] - L[0]) / (2 * h)
    fd_v = (L[2] - L[3]) / (2 * hv)
    ad_v = jnp.sum(g_1 * dV1)
    print(f"d/dt {float(g_t):+.8e} FD {float(fd_t):+.8e}")
    print(f"d/dV1 {float(ad_v):+.8e} FD {float(fd_v):+.8e}")
    assert abs(g_t - fd_t) <= 1e-4 * abs(fd_t)
    assert abs(ad_v - fd_v) <= 1e-4 * abs(fd_v)
    _, jv = jax.jit(lambda V1, dV1: jax.jvp(lambda V: loss(t, V), (V1,), (dV1,)))(V1, dV1)
    assert abs(jv - ad_v) <= 1e-6 * abs(ad_v)


# ------------------------------------------------------------------------------------------------
# The paper's ordering on a high-distortion deformation


# Reference figures of an independent SciPy implementation (100 plain iterations from
# LSCM; Baxter without angle unwrapping): mean |D_err| at t = 0.5, a check of size, not of value.
REFERENCE_MEAN_D = {
    "woody-tutte": {
        ("arap", "linear"): 0.01290,
        ("arap", "sqrt"): 0.00362,
        ("arap", "log"): 0.00072,
        ("baxter", "sqrt"): 0.00506,
    },
    "horse-tutte": {
        ("arap", "linear"): 0.14281,
        ("arap", "sqrt"): 0.04890,
        ("arap", "log"): 0.00302,
        ("baxter", "sqrt"): 0.07398,
    },
}


@pytest.mark.parametrize("name", ["woody-tutte", "horse-tutte"])
def test_log_blending_has_least_area_error(name):
    """Fig. 7, 9 and Sec. 7.1 on a Tutte embedding onto a circle of the mesh's area (t = 0.5).

    Baxter's flipped faces are printed, not asserted: flipping under high distortion is the
    baseline's known behaviour (the independent reference shows 26 on this horse without angle
    unwrapping).
    """
    V0, V1, F = pair(name)
    mean_D = {}
    flips = {}
    for mode, blend in [("arap", "linear"), ("arap", "sqrt"), ("arap", "log"), ("baxter", "sqrt")]:
        X, stats = _frames(name, mode, blend)
        _, D_err = ji.distortion_error(V0, V1, X[1], F)
        mean_D[mode, blend] = float(np.mean(np.abs(np.asarray(D_err))))
        flips[mode, blend] = flip_count(X[1], F)
        if mode == "arap":
            assert bool(stats["converged"][1])
    table = ", ".join(f"{m}-{b} {v:.6f} ({flips[m, b]} flips)" for (m, b), v in mean_D.items())
    print(f"{name} t=0.5 mean |D_err|: {table}")
    assert mean_D["arap", "log"] < mean_D["arap", "sqrt"] < mean_D["arap", "linear"]
    assert mean_D["arap", "sqrt"] < mean_D["baxter", "sqrt"]
    for blend in BLENDS:
        assert flips["arap", blend] == 0
    for key, ref in REFERENCE_MEAN_D[name].items():
        assert ref / 1.5 <= mean_D[key] <= ref * 1.5, (key, mean_D[key], ref)


# ------------------------------------------------------------------------------------------------
# Convergence control


def test_max_steps_reported_or_raised():
    V0, V1, F = pair("small-strong")
    lg = ji.LocalGlobal(max_steps=2, throw=False)
    frame = ji.Interpolator(V0, V1, F, blend="log", realize=lg).solve(0.5)
    print(
        f"max_steps=2: iterations {int(frame.stats['iterations'])}, converged "
        f"{bool(frame.stats['converged'])}"
    )
    assert not bool(frame.stats["converged"])
    assert int(frame.stats["iterations"]) == 2
    assert np.all(np.isfinite(np.asarray(frame.vertices)))

    interp = ji.Interpolator(V0, V1, F, blend="log", realize=ji.LocalGlobal(max_steps=2))
    with pytest.raises(eqx.EquinoxRuntimeError, match="did not converge"):
        jax.block_until_ready(interp(0.5))
