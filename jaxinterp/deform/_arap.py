r"""As-rigid-as-possible deformation of a planar mesh with positional handle constraints.

The paper (Sec. 7) makes its moderate-distortion targets with As-Killing-As-Possible vector fields
(Solomon et al. 2011). This package uses ARAP handle deformation instead (Igarashi et al. 2005,
Sorkine & Alexa 2007), with one rotation per triangle as in the Local/Global parameterization of
Liu et al. 2008, which is what the interpolation's own `"arap"` realization uses too. It makes
inputs: it is NumPy/SciPy with the package's JAX local step, not part of the differentiable path.

Point handles pulled hard can make the ARAP minimizer fold (the flip-free-parametrization handle
sets of `pants`, `arm` and `worm` do, for libigl's ARAP too). `arap(..., method="auto")` then falls
back to a flip-free continuation: ARAP plus a small symmetric Dirichlet barrier, minimized by
projected Newton with a flip-preventing line search while the handles move from the rest pose to
their targets (see `arap`).
"""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from jaxtyping import ArrayLike, Float, Int

from ..geometry._messages import SHOW, show

__all__ = ["arap"]

METHODS = ("auto", "local-global", "injective")

#: The weight of the symmetric Dirichlet barrier in the flip-free fallback (relative to ARAP).
BARRIER = 1e-2
#: The first fraction of the way to the targets that the continuation tries to move the handles.
FIRST_STEP = 0.1
#: Newton steps (and stopping tolerance, Newton decrement / energy) per continuation step...
PATH_ITER, PATH_RTOL = 10, 1e-3
#: ...and at the targets.
FINAL_ITER, FINAL_RTOL = 200, 1e-9
#: The continuation gives up when its step falls below this fraction of the way, or after
#: `MAX_PATH_STEPS` steps.
MIN_STEP, MAX_PATH_STEPS = 1e-7, 2000


def _check_handles(handles, targets, n: int) -> tuple[np.ndarray, np.ndarray]:
    h = np.asarray(handles)
    if h.ndim != 1:
        raise ValueError(f"`handles` must be a 1-D array of vertex indices, got shape {h.shape}")
    if h.size == 0:
        raise ValueError("`handles` is empty: at least one handle vertex is needed")
    if np.issubdtype(h.dtype, np.floating):
        if not np.all(np.isfinite(h) & (h == np.round(h))):
            raise ValueError("`handles` must hold integer vertex indices")
    elif not np.issubdtype(h.dtype, np.integer):
        raise ValueError(f"`handles` must hold integer vertex indices, got dtype {h.dtype}")
    h = h.astype(np.int64)
    out = np.flatnonzero((h < 0) | (h >= n))
    if out.size:
        raise ValueError(
            f"{out.size} handle(s) out of range [0, {n}): entries {show(out)} (e.g. handle "
            f"{int(h[out[0]])})"
        )
    uniq, counts = np.unique(h, return_counts=True)
    if np.any(counts > 1):
        raise ValueError(
            f"duplicate handles: vertices {show(uniq[counts > 1])} appear more than once"
        )
    T = np.asarray(targets, dtype=np.float64)
    if T.shape != (h.size, 2):
        raise ValueError(f"`targets` must have shape (n_handles, 2) = ({h.size}, 2), got {T.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(T), axis=1))
    if bad.size:
        raise ValueError(f"`targets` has NaN or Inf entries at rows {show(bad)}")
    return h, T


@jax.jit
def _local(X, P, F, cot):
    """The local step at `X`: the divergence `b` of the closest rotations, and the energy."""
    from ..geometry._laplacian import poisson_rhs
    from ..geometry._soup import triangle_areas
    from ..realize._local_global import local_step, soup_jacobians

    J = soup_jacobians(X, P, F)
    R = local_step(J, "arap")
    b = poisson_rhs(R, P, cot, F, X.shape[0])
    energy = jnp.sum(triangle_areas(P) * jnp.sum((J - R) ** 2, axis=(-2, -1)))
    return b, energy


def _cotan_laplacian(V: np.ndarray, F: np.ndarray) -> tuple[scipy.sparse.csr_matrix, np.ndarray]:
    """The cotan Laplacian `L` (positive semi-definite, `L = -igl.cotmatrix`) and the cotangents
    `(F, 3)` of the rest mesh (NumPy, the formula of `jaxinterp.geometry._laplacian.cotangents`)."""
    P = V[F]
    u = np.roll(P, -1, axis=1) - P
    v = np.roll(P, 1, axis=1) - P
    cot = np.sum(u * v, axis=-1) / (u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])
    n = V.shape[0]
    i = F[:, [1, 2, 0]].ravel()  # corner c's opposite edge (i, j)
    j = F[:, [2, 0, 1]].ravel()
    w = 0.5 * cot.ravel()
    W = scipy.sparse.coo_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    L = scipy.sparse.diags(np.asarray(W.sum(axis=1)).ravel()) - W
    return L.tocsr(), cot


def _pinned_solver(A: scipy.sparse.csr_matrix, free: np.ndarray, fixed: np.ndarray):
    """`solve(b, x_fixed)` for `A x = b` on the free vertices with the fixed ones given."""
    A_ff = A[free][:, free].tocsc()
    A_fh = A[free][:, fixed]
    lu = scipy.sparse.linalg.splu(A_ff)

    def solve(b: np.ndarray, x_fixed: np.ndarray) -> np.ndarray:
        x = np.empty((A.shape[0], 2))
        x[fixed] = x_fixed
        x[free] = lu.solve(np.ascontiguousarray(b[free] - A_fh @ x_fixed))
        return x

    return solve


def _biharmonic(V, F, L, handles, targets):
    """`V` plus the biharmonic displacement `L M^{-1} L d = 0` that moves the handles."""
    from ..geometry._mesh import signed_areas

    n = V.shape[0]
    mass = np.bincount(F.ravel(), weights=np.repeat(signed_areas(V, F) / 3, 3), minlength=n)
    Q = (L @ scipy.sparse.diags(1 / mass) @ L).tocsr()
    free = np.setdiff1d(np.arange(n), handles)
    if free.size == 0:
        return targets.copy()
    d = _pinned_solver(Q, free, handles)(np.zeros((n, 2)), targets - V[handles])
    return V + d


def _flip_free(
    V: np.ndarray, F: np.ndarray, h: np.ndarray, T: np.ndarray, barrier: float
) -> np.ndarray:
    """The flip-free continuation from the rest pose `V` to the handle targets (see `arap`)."""
    from ..geometry._mesh import signed_areas
    from ..inputs._descent import STEP_FRACTION, DistortionEnergy, descend, max_step

    n = V.shape[0]
    energy = DistortionEnergy(V[F], F, n, arap=1.0, sd=barrier)
    fixed = (2 * h[:, None] + np.arange(2)).ravel()  # handle h[k]'s (x, y)
    free = np.setdiff1d(np.arange(2 * n), fixed)
    T0 = V[h]
    X = V.copy()
    state = descend(energy, X, free, fixed, max_iter=0, rtol=PATH_RTOL)  # the factor at rest
    s, ds, steps, last_face = 0.0, FIRST_STEP, 0, -1
    while s < 1.0:
        if ds < MIN_STEP or steps >= MAX_PATH_STEPS:
            _stuck(X, V, F, h, T, s, steps, last_face, signed_areas)
        step = min(ds, 1.0 - s)
        # predictor: the handles a step further, the free vertices by the linearized equilibrium
        d = np.zeros(2 * n)
        d[fixed] = (T0 + (s + step) * (T - T0) - X[h]).ravel()
        d[free] = -state.lu.solve(state.H_fh @ d[fixed])
        D = d.reshape(n, 2)
        t, face = max_step(X, D, F)
        alpha = min(1.0, STEP_FRACTION * t)
        if alpha == 1.0:
            s = 1.0 if step == 1.0 - s else s + step
            ds = 2.0 * step
        else:  # the handles only move as far as no face collapses
            s, ds, last_face = s + alpha * step, alpha * step, face
        X = X + alpha * D
        X[h] = T if s == 1.0 else T0 + s * (T - T0)
        # corrector: Newton on ARAP + barrier with the handles held
        final = s == 1.0
        state = descend(
            energy,
            X,
            free,
            fixed,
            max_iter=FINAL_ITER if final else PATH_ITER,
            rtol=FINAL_RTOL if final else PATH_RTOL,
        )
        X = state.X
        steps += 1
    return X


def _stuck(X, V, F, h, T, s, steps, face, signed_areas) -> None:
    ratio = signed_areas(X, F) / signed_areas(V, F)
    worst = np.argsort(ratio)[:SHOW]
    if face >= 0:
        held = [int(v) for v in F[face] if v in set(h.tolist())]
        where = (
            f"the face that collapses first along the last step is {face} (vertices "
            f"{F[face].tolist()}, handles among them: {held or 'none'}; area "
            f"{ratio[face]:.3g} of its rest area)"
        )
    else:
        where = "no face limits the last step"
    raise ValueError(
        f"arap: the handle targets fold the mesh, and no flip-free deformation was found: the "
        f"flip-free continuation got stuck {100 * s:.4g}% of the way from the rest pose to the "
        f"targets after {steps} steps (the handles cannot move further without collapsing a "
        f"face): {where}; the most compressed faces are {show(worst)} (area ratios "
        f"{', '.join(f'{r:.3g}' for r in ratio[worst])}). The targets may admit no flip-free "
        "deformation (e.g. a handle pulled out of a region whose boundary is held), or the "
        "straight handle paths pass through a fold"
    )


def arap(
    V: Float[ArrayLike, "V 2"],
    F: Int[ArrayLike, "F 3"],
    handles: Int[ArrayLike, " H"],
    targets: Float[ArrayLike, "H 2"],
    *,
    method: str = "auto",
    max_steps: int = 5000,
    rtol: float = 1e-9,
    memory: int = 5,
    initial: Float[ArrayLike, "V 2"] | None = None,
    barrier: float = BARRIER,
) -> Float[np.ndarray, "V 2"]:
    r"""As-rigid-as-possible deformation of a planar mesh that moves `handles` onto `targets`.

    **Local/Global ARAP** (`method="local-global"`, and the first try of `"auto"`) minimizes the
    ARAP energy of the rest mesh `(V, F)` (Eq. 19 of the paper with the rest triangles as the
    soup; Liu et al. 2008, one rotation per triangle)

        E(X) = sum_f sum_{c} (cot_fc / 2) |x_i - x_j - R_f (v_i - v_j)|^2,   R_f in SO(2),

    over the positions `X` with `X[handles] = targets` exactly (Dirichlet constraints; Igarashi
    et al. 2005 and Sorkine & Alexa 2007 with positional handles), by Local/Global iteration:

    - local step: `R_f` the closest rotation to the Jacobian of `V -> X` on face `f`
      (`jaxinterp.realize._local_global.local_step(J, "arap")`, the complex form `a / |a|`);
    - global step: the cotan Laplacian of `V` with the handle vertices held,
      `L_ff X_f = b_f - L_fh targets`, `b` the divergence of the rotations
      (`poisson_rhs`), by a sparse LU factorization (`scipy.sparse.linalg.splu`) made once.

    The iteration starts from the biharmonic deformation (`V` plus the displacement `d` with
    `L M^{-1} L d = 0` on the free vertices, `M` the lumped areas) and is accelerated by Anderson
    acceleration (type II, `memory` past steps) safeguarded by the energy as in Peng et al. 2018:
    an extrapolated step is kept only when its energy is not above the plain step's, so the
    energy never rises. It stops when a plain step moves no vertex by more than `rtol` times the
    rest mesh's bounding-box diagonal; the result is the last plain step, so the handles are
    exactly on their targets.

    The ARAP minimizer can fold: nothing in the energy stops a handle pulled hard from dragging
    its vertex across its neighbours. With `method="auto"` (default) the Local/Global result is
    returned when no face is flipped; otherwise a `UserWarning` names its flip count and the
    **flip-free continuation** (`method="injective"`) is returned instead:

    - the energy is ARAP plus `barrier` times the symmetric Dirichlet energy (both of the
      singular values `s` of each face's Jacobian, `(s - 1)^2 + barrier (s^2 + s^-2 - 2)`,
      area-weighted): near-identical to ARAP for moderate distortion, infinite where a face
      collapses, so its minimizers stay flip-free;
    - the handles move from their rest positions towards the targets along straight lines, in
      steps: a predictor moves them a fraction of the way (first `FIRST_STEP`, doubled after
      each full step) and the free vertices by the linearized equilibrium (the Hessian's
      response to the handle motion); the step is cut to 0.8 times the largest one before any
      face collapses (the flip-preventing line search of Smith & Schaefer 2015: a quadratic in
      the step per face), so the handles move only as far as that allows;
    - a corrector relaxes the free vertices with the handles held: projected Newton (per-face
      analytic eigensystem, negative eigenvalues clamped) with the same flip-preventing bound
      and Armijo backtracking, `PATH_ITER` steps per continuation step, then at the targets
      until the Newton decrement is `FINAL_RTOL` times the energy (at most `FINAL_ITER` steps).

    Every iterate is flip-free, and the last has the handles exactly on the targets. It is not
    the ARAP minimizer (that one folds) but a nearby flip-free deformation. `initial`,
    `max_steps`, `rtol` and `memory` are the Local/Global iteration's and do not apply to it.
    If the handles cannot get to the targets without collapsing a face (the continuation's step
    falls below `MIN_STEP`, or it takes over `MAX_PATH_STEPS` steps) it raises, saying how far
    it got and which faces block it.

    The paper builds its targets with As-Killing-As-Possible vector fields (Solomon et al. 2011);
    ARAP is this package's choice (a close relative: both prefer locally rigid motion).

    **Arguments:**

    - `V`, `F`: the rest mesh, `(V, 2)` and `(F, 3)` (validated; faces oriented by `V`).
    - `handles`: `(H,)` distinct vertex indices, `H >= 1`.
    - `targets`: `(H, 2)` their target positions.
    - `method`: `"auto"` (default), `"local-global"` (plain ARAP; refuses a folded result) or
      `"injective"` (always the flip-free continuation).
    - `max_steps`: the iteration cap.
    - `rtol`: the stopping tolerance (relative to the mesh size).
    - `memory`: Anderson's history length (0 for plain Local/Global iteration).
    - `initial`: a start `(V, 2)` instead of the biharmonic one (its handle rows are replaced by
      the targets).
    - `barrier`: the symmetric Dirichlet weight of the flip-free continuation, `> 0` (smaller:
      closer to ARAP, with more compressed faces and more Newton steps).

    **Returns:** the deformed vertices `(V, 2)`, float64, faces as in the validated `F`
    (counter-clockwise in `V`), with no flipped or collapsed face unless every vertex is a handle.

    **Raises:** `ValueError` for an invalid mesh, bad handles (not 1-D integers, empty, out of
    range, duplicated) or targets (shape other than `(H, 2)`, NaN or Inf), an unknown `method`,
    and when the result has flipped or collapsed faces ("the handle targets fold the mesh", with
    their count; with `"auto"` and `"injective"`, only when the flip-free continuation gets
    stuck too); `RuntimeError` when the Local/Global iteration does not converge within
    `max_steps`.
    """
    from ..geometry._mesh import signed_areas, validate_mesh
    from ..inputs._flatten import float64_cpu

    if method not in METHODS:
        raise ValueError(f"arap: unknown method {method!r}; expected one of {METHODS}")
    if not (np.isfinite(barrier) and barrier > 0):
        raise ValueError(f"`barrier` must be a positive number, got {barrier}")
    V, F = validate_mesh(np.asarray(V), np.asarray(F), name="arap")
    n = V.shape[0]
    h, T = _check_handles(handles, targets, n)
    max_steps = int(max_steps)
    if max_steps < 1:
        raise ValueError(f"`max_steps` must be at least 1, got {max_steps}")
    if not (np.isfinite(rtol) and rtol > 0):
        raise ValueError(f"`rtol` must be a positive number, got {rtol}")
    memory = int(memory)
    if memory < 0:
        raise ValueError(f"`memory` must be non-negative, got {memory}")

    L, cot = _cotan_laplacian(V, F)
    free = np.setdiff1d(np.arange(n), h)
    if free.size == 0:
        X = np.empty((n, 2))
        X[h] = T
        return _check_flips(X, F, signed_areas)
    if initial is not None:
        initial = np.array(initial, dtype=np.float64)
        if initial.shape != (n, 2) or not np.all(np.isfinite(initial)):
            raise ValueError(
                f"`initial` must be a finite ({n}, 2) array, got shape {initial.shape}"
            )
    if method == "injective":
        return _check_flips(_flip_free(V, F, h, T, float(barrier)), F, signed_areas)

    if initial is None:
        X = _biharmonic(V, F, L, h, T)
    else:
        X = initial.copy()
    X[h] = T
    solve = _pinned_solver(L, free, h)

    scale = rtol * float(np.linalg.norm(np.ptp(V, axis=0)))
    with float64_cpu():
        P, Fj, cot_j = jnp.asarray(V[F]), jnp.asarray(F), jnp.asarray(cot)

        def local(X: np.ndarray) -> tuple[np.ndarray, float]:
            b, e = _local(jnp.asarray(X), P, Fj, cot_j)
            return np.asarray(b), float(e)

        # Each iterate carries the divergence `b` of its local rotations and its energy `e`.
        b, _ = local(X)
        dR: list[np.ndarray] = []  # differences of residuals G(x) - x
        dG: list[np.ndarray] = []  # differences of images G(x)
        prev = None
        converged = False
        for _ in range(max_steps):
            GX = solve(b, T)
            r = GX - X
            if np.max(np.abs(r)) <= scale:
                converged = True
                X = GX
                break
            X = GX
            b, e = local(GX)
            if memory == 0:
                continue
            if prev is not None:
                dR.append((r - prev[1]).ravel())
                dG.append((GX - prev[0]).ravel())
                if len(dR) > memory:
                    dR.pop(0)
                    dG.pop(0)
            prev = (GX, r)
            if dR:
                gamma, *_ = np.linalg.lstsq(np.stack(dR, axis=1), r.ravel(), rcond=None)
                cand = (GX.ravel() - np.stack(dG, axis=1) @ gamma).reshape(n, 2)
                if np.all(np.isfinite(cand)):
                    b_c, e_c = local(cand)
                    if e_c <= e:  # the safeguard: the energy never rises
                        X, b = cand, b_c
    if not converged:
        raise RuntimeError(
            f"arap: the Local/Global iteration did not converge within max_steps={max_steps} "
            f"(rtol={rtol}); raise max_steps or loosen rtol"
        )
    X[h] = T  # already exact; kept explicit
    flipped = np.flatnonzero(signed_areas(X, F) <= 0)
    if not flipped.size or method == "local-global":
        return _check_flips(X, F, signed_areas)
    warnings.warn(
        f"arap: the ARAP minimizer flips {flipped.size} face(s) (faces {show(flipped)}); "
        f"falling back to the flip-free continuation (ARAP + {barrier:g} x symmetric Dirichlet, "
        "handles moved from the rest pose to the targets with a flip-preventing line search)",
        UserWarning,
        stacklevel=2,
    )
    return _check_flips(_flip_free(V, F, h, T, float(barrier)), F, signed_areas)


def _check_flips(X: np.ndarray, F: np.ndarray, signed_areas) -> np.ndarray:
    areas = signed_areas(X, F)
    bad = np.flatnonzero(areas <= 0)
    if bad.size:
        raise ValueError(
            f"arap: the handle targets fold the mesh: {bad.size} face(s) flipped or collapsed in "
            f"the deformation (signed area <= 0): faces {show(bad)}"
        )
    return X
