"""Extrapolation past [0, 1] (`jaxinterp.blend._extrapolation`, `Interpolator.t_range()`):
linear and sqrt blending are valid only while `(1 - t) + t x > 0` for every face (`x = s^2` or
`s` of its Jacobian's singular values; `(l1/l0)^2` or `l1/l0` of its edges for `bff`, `cetm`),
and a `t` outside that range is refused naming `t`, the range and the first failing face: a
`ValueError` for a concrete `t`, an `EquinoxRuntimeError` for a traced one. Log blending's own
range (representability of its soup) is tested in `tests/test_nothing_silent.py`.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from meshes import disk_pair

import jaxinterp as ji


def _valid_range(x: np.ndarray) -> tuple[float, float]:
    """`(t_min, t_max)` where `(1 - t) + t x > 0` for every ratio `x`, directly: the roots
    `t = 1 / (1 - x)` of the ratios below and above 1."""
    x = x.ravel()
    return float(np.max(1 / (1 - x[x > 1]))), float(np.min(1 / (1 - x[x < 1])))


def _singular_values(V0, V1, F) -> np.ndarray:
    E = lambda V: np.stack([V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]], axis=-1)
    J = E(V1) @ np.linalg.inv(E(V0))
    return np.linalg.svd(J, compute_uv=False)  # (F, 2), s1 >= s2


@pytest.mark.parametrize("blend", ["linear", "sqrt"])
def test_extrapolating_linear_and_sqrt_past_their_validity_names_t(blend):
    # The strong pair's singular values run from 0.21 to 3.6: linear blending's (1 - t) + t s^2
    # and sqrt blending's (1 - t) + t s reach 0 at t = 1 / (1 - s^2) (or 1 / (1 - s)), past 1 for
    # the squeezed faces and below 0 for the stretched ones.
    V0, V1, F = disk_pair(strong=True)
    interp = ji.Interpolator(V0, V1, F, blend=blend)
    s = _singular_values(V0, V1, np.asarray(interp.F))
    x = s**2 if blend == "linear" else s
    t_min, t_max = _valid_range(x)
    assert t_min < 0 and 1 < t_max < 1.5
    np.testing.assert_allclose(interp.t_range(), (t_min, t_max), rtol=1e-12)
    quantity = {
        "linear": r"the blended squared singular value \(1 - t\) \+ t s\^2",
        "sqrt": r"the blended singular value \(1 - t\) \+ t s",
    }[blend]
    for t in (t_max + 0.01, 1.5, t_min - 0.01):  # t_max + 0.01: 6 (linear) or 2 faces fail
        faces = np.flatnonzero(np.any((1 - t) + t * x <= 0, axis=1))
        message = (
            rf"t = {t:.6g} is outside \({t_min:.6g}, {t_max:.6g}\), the range of t where"
            rf" {blend} blending is valid for this mesh: at this t {quantity} is <= 0 on"
            rf" {faces.size} of its {len(F)} faces, the first being face {faces[0]}\..*"
            r"blend='log' extrapolates further"
        )
        # a concrete t: at call time, a ValueError with the value of t and the valid range
        with pytest.raises(ValueError, match=message):
            interp(t)
        with pytest.raises(ValueError, match=r"t\[1\] = " + message[len("t = ") :]):
            interp(np.array([0.5, t]))
        # a traced t: at run time, through equinox, naming t, the blend and the first face
        runtime = (
            rf"t is outside the range of t where {blend} blending is valid for this mesh: at this"
            rf" t {quantity} is <= 0 on {faces.size} faces, the first being face {faces[0]}\."
        )
        with pytest.raises(eqx.EquinoxRuntimeError, match=runtime):
            jax.block_until_ready(eqx.filter_jit(lambda t: interp(t))(jnp.asarray(t)))
    # inside the range: finite frames, also past t = 1 and below 0
    inside = jnp.asarray([t_min + 0.01, (1 + t_max) / 2])
    assert np.all(np.isfinite(np.asarray(interp(inside))))
    # log blending extrapolates further, while float64 represents its soup
    # (tests/test_nothing_silent.py::test_log_extrapolation_past_its_range_is_refused)
    lo, hi = ji.Interpolator(V0, V1, F, blend="log").t_range()
    assert lo < t_min and hi > t_max


@pytest.mark.parametrize("realize", ["bff", "cetm"])
def test_extrapolating_edge_length_blends_names_t(realize):
    # Edge-length blending: (1 - t) l0^2 + t l1^2 (linear) must stay positive per edge.
    V0, V1, F = disk_pair(strong=True)
    interp = ji.Interpolator(V0, V1, F, blend="linear", realize=realize)
    conn = interp.conn
    edges, face_edges = np.asarray(conn.edges), np.asarray(conn.face_edges)
    length = lambda V: np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    x = ((length(V1) / length(V0)) ** 2)[face_edges]
    t_min, t_max = _valid_range(x)
    np.testing.assert_allclose(interp.t_range(), (t_min, t_max), rtol=1e-12)
    t = t_max + 0.1
    faces = np.flatnonzero(np.any((1 - t) + t * x <= 0, axis=1))
    quantity = r"the blended squared edge length \(1 - t\) l0\^2 \+ t l1\^2 is <= 0"
    with pytest.raises(
        ValueError, match=rf"t = {t:.6g} is outside .*{quantity} on {faces.size} of its"
    ):
        interp(t)
    with pytest.raises(
        eqx.EquinoxRuntimeError,
        match=rf"{quantity} on {faces.size} faces, the first being face {faces[0]}\.",
    ):
        jax.block_until_ready(eqx.filter_jit(lambda t: interp(t))(jnp.asarray(t)))
