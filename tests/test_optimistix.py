"""optimistix's solvers through the interpolation, with the default (host Cholesky) solver.

The solvers a user would try on this layer, `LevenbergMarquardt`, `Dogleg`, `GaussNewton`
(least squares on the frame's residual) and `BFGS`, `NonlinearCG` (minimization of its squared
norm), on two problems over a small disk: recovering the time `t* = 0.7` of a frame from
`t = 0.3`, and fitting the target pose `V1` so that the middle frame matches a goal, from a
perturbed target. optimistix evaluates the layer on states it fills with zeros before its first
step (a linearization with no metric); the host factorization used to stop there at a zero pivot
("Matrix is not positive definite", LevenbergMarquardt and Dogleg at once). Each run must
converge (optimistix's `RESULTS.successful`) to the goal: `t*` to 1e-6, the pose's residual
below 1e-6 of its start. On a real 1.5k-face pair (slow): `BFGS` and `NonlinearCG` recover `t*`,
and BFGS's first trial step on an unscaled loss, far outside `Interpolator.t_range()`, is the
range check's clear error; BFGS fits the target pose from a smooth perturbation of it on the mean
squared error (the residual down 10x in 300 steps), and on the summed squared error its first
trial step flips faces of the target, the flip check's clear error.
"""

import functools

import jax.numpy as jnp
import meshes as M
import numpy as np
import optimistix as optx
import pytest

import jaxinterp as ji

LEAST_SQUARES = {
    "LevenbergMarquardt": lambda: optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10),
    "Dogleg": lambda: optx.Dogleg(rtol=1e-10, atol=1e-10),
    "GaussNewton": lambda: optx.GaussNewton(rtol=1e-10, atol=1e-10),
}
MINIMISERS = {
    "BFGS": lambda: optx.BFGS(rtol=1e-10, atol=1e-10),
    "NonlinearCG": lambda: optx.NonlinearCG(rtol=1e-10, atol=1e-10),
}


@functools.cache
def problem(realize: str):
    V, F = M.disk(3)
    V1 = M.smooth_deformation(V, F, strength=0.5, angle=0.6, shift=(0.2, 0.1))
    return V, V1, F, ji.Interpolator(V, V1, F, "log", realize)


def _solve(name, residual, y0):
    if name in LEAST_SQUARES:
        return optx.least_squares(residual, LEAST_SQUARES[name](), y0, max_steps=100, throw=False)
    loss = lambda y, args: jnp.sum(residual(y, args) ** 2)
    return optx.minimise(loss, MINIMISERS[name](), y0, max_steps=200, throw=False)


@pytest.mark.parametrize(
    ("name", "realize"),
    [(name, "lscm") for name in (*LEAST_SQUARES, *MINIMISERS)]
    + [("LevenbergMarquardt", "baxter"), ("Dogleg", "baxter")],
)
def test_recover_the_time(name, realize):
    _, _, _, interp = problem(realize)
    goal = interp(0.7)
    sol = _solve(name, lambda t, _: interp(t) - goal, jnp.asarray(0.3))
    steps = int(sol.stats["num_steps"])
    print(f"{name} ({realize}): t = {float(sol.value):.12f} in {steps} steps")
    assert sol.result == optx.RESULTS.successful
    assert abs(float(sol.value) - 0.7) < 1e-6


@pytest.mark.parametrize("name", [*LEAST_SQUARES, *MINIMISERS])
def test_fit_a_pose(name):
    V0, V1, F, _ = problem("lscm")
    rng = np.random.default_rng(3)
    goal = ji.Interpolator(V0, V1, F, "log", "lscm")(0.5)
    start = V1 + 0.02 * M.bbox_diagonal(V0) * rng.uniform(-1, 1, V1.shape)
    residual = lambda V, _: (ji.Interpolator(V0, V, F, "log", "lscm")(0.5) - goal).ravel()
    r0 = float(jnp.linalg.norm(residual(jnp.asarray(start), None)))
    sol = _solve(name, residual, jnp.asarray(start))
    r = float(jnp.linalg.norm(residual(sol.value, None)))
    print(f"{name}: residual {r0:.3e} -> {r:.3e} in {int(sol.stats['num_steps'])} steps")
    assert sol.result == optx.RESULTS.successful or r <= 1e-8 * r0
    assert r <= 1e-6 * r0


@functools.cache
def horse():
    """The coarse horse pair (1.5k faces; skipped without the shared data) and its LSCM
    interpolator."""
    V0, V1, F = M.real("horse")
    return V0, V1, F, ji.Interpolator(V0, V1, F, "log", "lscm")


@pytest.mark.slow
def test_bfgs_first_trial_step_out_of_range_is_a_clear_error():
    """On the 1.5k-face pair the summed squared error's gradient in `t` is of order 1e4, so
    BFGS's first trial step (the identity's, `-grad`) lands far outside `t_range()`: the
    run-time range check names the cause (formerly "the sparse direct solve failed")."""
    import equinox as eqx

    _, _, _, interp = horse()
    goal = interp(0.7)
    loss = lambda t, _: jnp.sum((interp(t) - goal) ** 2)
    with pytest.raises(eqx.EquinoxRuntimeError, match="t_range"):
        optx.minimise(loss, MINIMISERS["BFGS"](), jnp.asarray(0.3), max_steps=200, throw=False)


@pytest.mark.slow
@pytest.mark.parametrize("name", [*MINIMISERS])
def test_recover_the_time_on_a_real_pair(name):
    """BFGS and NonlinearCG recover `t* = 0.7` on the 1.5k-face pair from `t = 0.3`, on the mean
    squared error (a loss whose gradient scale makes the first trial step stay in range)."""
    _, _, _, interp = horse()
    goal = interp(0.7)
    loss = lambda t, _: jnp.mean((interp(t) - goal) ** 2) / jnp.mean(goal**2)
    sol = optx.minimise(loss, MINIMISERS[name](), jnp.asarray(0.3), max_steps=200, throw=False)
    print(f"{name}: t = {float(sol.value):.12f} in {int(sol.stats['num_steps'])} steps")
    assert sol.result == optx.RESULTS.successful
    assert abs(float(sol.value) - 0.7) < 1e-6


@functools.cache
def horse_pose():
    """The pose fit on the horse pair: the goal is the middle frame of the true target `V1`, the
    start a smooth perturbation of `V1` (1.7% of the bounding-box diagonal, no face flipped).
    The loss is `weight * sum(r**2)` with `weight` an argument, so that both tests below run one
    compiled program."""
    V0, V1, F, interp = horse()
    goal = interp(0.5)
    start = M.smooth_deformation(V1, F, strength=0.05, angle=0.02, shift=(0.01, 0.0))
    residual = lambda V: (ji.Interpolator(V0, V, F, "log", "lscm")(0.5) - goal).ravel()
    loss = lambda V, weight: weight * jnp.sum(residual(V) ** 2)
    return F, jnp.asarray(start), residual, loss


@pytest.mark.slow
def test_bfgs_pose_fit_first_trial_step_flip_is_a_clear_error():
    """On the summed squared error the gradient in `V` reaches 24 at a vertex (the mesh's
    shortest edge is 0.13 long), so BFGS's first trial step (`-grad`) flips faces of the
    target: the run-time flip check names the cause."""
    import equinox as eqx

    _, start, _, loss = horse_pose()
    with pytest.raises(eqx.EquinoxRuntimeError, match="flipped or degenerate in V1"):
        optx.minimise(
            loss, MINIMISERS["BFGS"](), start, args=jnp.asarray(1.0), max_steps=300, throw=False
        )


@pytest.mark.slow
def test_bfgs_fits_a_pose_on_a_real_pair():
    """BFGS on the mean squared error (a step scale under the inverse of the largest eigenvalue
    of `J^T J`, so the identity's first step stays valid) reduces the residual 10x in 300
    steps, every iterate a valid target. Not to `RESULTS.successful`: the Jacobian's singular
    values at the start span 34 to 0.006, and BFGS, from the identity, converges linearly."""
    F, start, residual, loss = horse_pose()
    weight = jnp.asarray(1.0 / residual(start).size)
    r0 = float(jnp.linalg.norm(residual(start)))
    sol = optx.minimise(loss, MINIMISERS["BFGS"](), start, args=weight, max_steps=300, throw=False)
    r = float(jnp.linalg.norm(residual(sol.value)))
    print(f"BFGS: residual {r0:.3e} -> {r:.3e} in {int(sol.stats['num_steps'])} steps")
    assert r <= r0 / 10
    assert np.all(M.signed_areas(np.asarray(sol.value), F) > 0)
