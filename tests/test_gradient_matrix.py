"""The derivative matrix: every realization x blend x {t, V0, V1} x {grad, jvp, hessian in t}.

Each cell is a scalar loss `L(t, V0, V1) = sum(W * frame)` (random `W`) at `t = 0.4` on a small
disk under a moderate smooth deformation, its derivatives by `jax.grad` (reverse), `jax.jvp`
(forward; along `dV0`, `dV1` random directions) and `jax.hessian` in `t`, against central
differences. One jitted program per cell computes all of them: one `jvp` vmapped over 15 points
(the three directions at `t`; the `t` direction at `t +- h, t +- 2h`, whose differences check the
Hessian; and the 8 moved inputs of the `V0` and `V1` differences, from its primal values), one
`grad` and the Hessian.

Tolerances are derived, not chosen. A central difference with step `h` errs by its truncation
`~ h^2 f'''/6`, estimated from the difference at `2h` (Richardson: `|D(2h) - D(h)| / 3`), plus
the forward's own error amplified by `1/h`: `delta |L| / h`, `delta` the relative accuracy of the
realization's frames (`FORWARD_REL`, from its solver's tolerance: direct solves ~1e-13, CETM's
Newton to angle defects of 1e-10, Local/Global to steps of 1e-12 of the frame's size with its
slow modes). A cell passes when `|AD - D(h)| <= 10 (truncation + delta |L| / h) + 1e-12 |D(h)|`.
The error table (relative errors `|AD - D(h)| / |D(h)|`) is printed (`-s`); AEAP's row says
"refused": its derivatives raise (`test_local_global.py::test_aeap_refuses_derivatives` explains
why). The default suite runs a subset (see `DEFAULT_CELLS`); `JAXINTERP_GRADIENT_MATRIX=full`
runs every cell and the real mesh's.
"""

import functools
import os

import jax
import jax.numpy as jnp
import meshes as M
import numpy as np
import pytest

import jaxinterp as ji

BLENDS = ("log", "linear", "sqrt")
REALIZATIONS = ("lscm", "arap", "aeap", "baxter", "bff", "cetm")
T = 0.4
H_T = 1e-3  # the step in t
H_V = 1e-4  # the step in V0 and V1, times the bounding-box diagonal
FORWARD_REL = {"lscm": 1e-13, "baxter": 1e-13, "bff": 1e-13, "cetm": 1e-11, "arap": 1e-10}
OPTIONS = {"arap": lambda: ji.LocalGlobal(rtol=1e-12, max_steps=2000)}
COLUMNS = ("grad t", "grad V0", "grad V1", "jvp t", "jvp V0", "jvp V1", "hess t")
TABLE: dict[tuple[str, str, str], dict[str, str]] = {}


@functools.cache
def small_pair() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    V, F = M.disk(3)
    return V, M.smooth_deformation(V, F, strength=0.5, angle=0.6, shift=(0.2, 0.1)), F


def _realize(name: str):
    return OPTIONS[name]() if name in OPTIONS else name


def _cell_program(realize, blend: str, F: np.ndarray, h_v: float):
    def loss(t, V0, V1, W):
        return jnp.sum(W * ji.Interpolator(V0, V1, F, blend, realize)(t))

    @jax.jit
    def cell(t, V0, V1, dV0, dV1, W):
        # One forward-mode program, vmapped over 15 points: at t along t, dV0 and dV1; along t
        # at t +- h, t +- 2h (differences of the t derivative check the Hessian); and at V0 and
        # V1 moved by +-h, +-2h along dV0 and dV1 (its primal values give their differences).
        k = jnp.asarray([1.0, -1.0, 2.0, -2.0])
        zeros, ones = jnp.zeros(4), jnp.ones(4)
        ts = jnp.concatenate([jnp.full(3, t), t + H_T * k, jnp.full(8, t)])
        e0 = jnp.concatenate([jnp.zeros(7), h_v * k, zeros])
        e1 = jnp.concatenate([jnp.zeros(11), h_v * k])
        a = jnp.concatenate([jnp.asarray([1.0, 0.0, 0.0]), ones, ones, ones])
        b = jnp.zeros((15,)).at[1].set(1.0)
        c = jnp.zeros((15,)).at[2].set(1.0)

        def tangent(s, e0, e1, a, b, c):
            x = (s, V0 + e0 * dV0, V1 + e1 * dV1)
            return jax.jvp(lambda *x: loss(*x, W), x, (a, b * dV0, c * dV1))

        values, jvps = jax.vmap(tangent)(ts, e0, e1, a, b, c)
        grads = jax.grad(loss, argnums=(0, 1, 2))(t, V0, V1, W)
        hess = jax.hessian(loss)(t, V0, V1, W)
        return values, grads, jvps, hess

    return cell


def _central(values: np.ndarray, i: int, h: float) -> tuple[float, float]:
    """`(D(h), truncation estimate)` from the values at `+h, -h, +2h, -2h` starting at `i`."""
    d1 = (values[i] - values[i + 1]) / (2 * h)
    d2 = (values[i + 2] - values[i + 3]) / (4 * h)
    return d1, abs(d2 - d1) / 3


def _check_cell(V0, V1, F, realization: str, blend: str, mesh: str) -> dict[str, float]:
    rng = np.random.default_rng(7)
    W = rng.standard_normal(V0.shape)
    dV0 = rng.uniform(-1, 1, V0.shape)
    dV1 = rng.uniform(-1, 1, V0.shape)
    h_v = H_V * M.bbox_diagonal(V0)
    cell = _cell_program(_realize(realization), blend, F, h_v)
    values, (g_t, g_0, g_1), jvps, hess = cell(T, V0, V1, dV0, dV1, W)
    values, jvps = np.asarray(values), np.asarray(jvps)
    delta = FORWARD_REL[realization]
    scale = np.max(np.abs(values))
    fd = {"t": _central(values, 3, H_T), "V0": _central(values, 7, h_v)}
    fd["V1"] = _central(values, 11, h_v)
    steps = {"t": H_T, "V0": h_v, "V1": h_v}
    ad = {
        "grad t": (float(g_t), "t"),
        "grad V0": (float(np.sum(np.asarray(g_0) * dV0)), "V0"),
        "grad V1": (float(np.sum(np.asarray(g_1) * dV1)), "V1"),
        "jvp t": (float(jvps[0]), "t"),
        "jvp V0": (float(jvps[1]), "V0"),
        "jvp V1": (float(jvps[2]), "V1"),
    }
    errors, problems = {}, []
    for name, (value, var) in ad.items():
        d, trunc = fd[var]
        tol = 10 * (trunc + delta * scale / steps[var]) + 1e-12 * abs(d)
        errors[name] = abs(value - d) / abs(d)
        if not abs(value - d) <= tol:
            problems.append(f"{name}: {value:+.10e} vs FD {d:+.10e} (tolerance {tol:.1e})")
    # the Hessian against central differences of the t derivative (forward mode)
    d_h, trunc_h = _central(jvps, 3, H_T)
    g_scale = np.max(np.abs(jvps[3:7]))
    tol = 10 * (trunc_h + delta * max(scale, g_scale) / H_T) + 1e-12 * abs(d_h)
    errors["hess t"] = abs(float(hess) - d_h) / abs(d_h)
    if not abs(float(hess) - d_h) <= tol:
        problems.append(f"hess t: {float(hess):+.10e} vs FD {d_h:+.10e} (tolerance {tol:.1e})")
    TABLE[mesh, realization, blend] = {k: f"{v:.1e}" for k, v in errors.items()}
    print(f"{mesh} {realization:6s} {blend:6s} " + " ".join(f"{errors[c]:.1e}" for c in COLUMNS))
    assert not problems, f"{mesh} {realization} {blend}: " + "; ".join(problems)
    return errors


def _check_refused(V0, V1, F, blend: str, mesh: str) -> None:
    loss = lambda t, V0, V1: jnp.sum(ji.Interpolator(V0, V1, F, blend, "aeap")(t))
    args = (jnp.asarray(T), jnp.asarray(V0), jnp.asarray(V1))
    match = r"realize='aeap' \(Local/Global AEAP\) has no derivative"
    for argnum in range(3):
        with pytest.raises(ValueError, match=match):
            jax.grad(loss, argnums=argnum)(*args)
        with pytest.raises(ValueError, match=match):
            tangents = [jnp.zeros_like(a) for a in args]
            tangents[argnum] = jnp.ones_like(args[argnum])
            jax.jvp(loss, args, tuple(tangents))
    with pytest.raises(ValueError, match=match):
        jax.hessian(loss)(*args)
    TABLE[mesh, "aeap", blend] = dict.fromkeys(COLUMNS, "refused")
    print(f"{mesh} aeap   {blend:6s} refused (ValueError naming AEAP) in every column")


# Each cell compiles a program with a reverse pass, a forward pass and a Hessian of its
# realization (about a CPU minute apiece), so the default suite runs the three derivative rules
# (direct solves: LSCM; the implicit CG rule: LG-ARAP; CETM's implicit function) with log
# blending, and AEAP's refusals; JAXINTERP_GRADIENT_MATRIX=full runs every cell and the real mesh.
FULL = os.environ.get("JAXINTERP_GRADIENT_MATRIX") == "full"
DEFAULT_CELLS = {("lscm", "log"), ("arap", "log"), ("cetm", "log")}


def _cells():
    for realization in REALIZATIONS:
        for blend in BLENDS:
            marks = ()
            if not (FULL or realization == "aeap" or (realization, blend) in DEFAULT_CELLS):
                reason = "a full-matrix cell: set JAXINTERP_GRADIENT_MATRIX=full to run it"
                marks = (pytest.mark.skip(reason=reason),)
            yield pytest.param(realization, blend, marks=marks, id=f"{realization}-{blend}")


@pytest.mark.parametrize(("realization", "blend"), list(_cells()))
def test_small_mesh_cell(realization, blend):
    V0, V1, F = small_pair()
    if realization == "aeap":
        _check_refused(V0, V1, F, blend, "disk")
    else:
        _check_cell(V0, V1, F, realization, blend, "disk")


REAL_CELLS = [("lscm", "log"), ("arap", "log"), ("cetm", "linear"), ("bff", "sqrt")]


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="the real mesh's cells: set JAXINTERP_GRADIENT_MATRIX=full")
@pytest.mark.parametrize(("realization", "blend"), REAL_CELLS + [("aeap", "log")])
def test_real_mesh_cell(realization, blend):
    V0, V1, F = M.real("horse")
    if realization == "aeap":
        _check_refused(V0, V1, F, blend, "horse")
    else:
        _check_cell(V0, V1, F, realization, blend, "horse")


def test_print_the_table():
    """The error table of the cells run before this one (relative errors against central
    differences; run with `-s` to see it)."""
    if not TABLE:
        pytest.skip("no cell ran before this test")
    lines = ["mesh   realization blend  | " + " | ".join(f"{c:8s}" for c in COLUMNS)]
    for (mesh, realization, blend), row in TABLE.items():
        cells = " | ".join(f"{row[c]:8s}" for c in COLUMNS)
        lines.append(f"{mesh:6s} {realization:11s} {blend:6s} | {cells}")
    print("\n" + "\n".join(lines))
    assert all(len(row) == len(COLUMNS) for row in TABLE.values())
