"""Tests of the blending kernels (Sec. 3 and 5, Alg. 1-3) and of the per-face Jacobians (Sec. 4).

Tolerances: a 2x2 matrix computed in float64 carries an absolute error of a few ulps of its norm,
so matrices, eigenvalues and singular values are compared relative to the largest one
("norm-relative", 1e-12); an error relative to the smaller one would be amplified by the condition
number, which the kernel cannot avoid (its output entries are rounded) and which no reference can
measure. Where the blend itself amplifies the rounding of its input beyond that (log blending of a
metric at small t: `t eps (lambda_1/lambda_2)^(1-t)`, ~3e-12 at a Jacobian condition number of
1e3), the tolerance is 32 ulps times that conditioning (`tolerance`); the Jacobian blends stay at
1e-12 throughout. `test_anticonformal_part_relative_accuracy` checks the small anti-conformal part
of nearly conformal maps relative to itself, which the norm-relative checks cannot resolve.
"""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import data_path
from hypothesis import assume, given, settings, strategies as st

import jaxinterp as ji
from jaxinterp.blend._blend import face_jacobians_host, singular_values

BLENDS = ("log", "linear", "sqrt")

# Compiled once per (blend, shape); the scalar t is a traced argument.
blend_jacobians = jax.jit(ji.blend_jacobians, static_argnames="blend")
blend_metrics = jax.jit(ji.blend_metrics, static_argnames="blend")
blend_edge_lengths = jax.jit(ji.blend_edge_lengths, static_argnames="blend")
face_jacobians = jax.jit(ji.face_jacobians)

HYP = settings(max_examples=60, deadline=None)


# ------------------------------------------------------------------------------------------------
# References
# ------------------------------------------------------------------------------------------------


def rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def spectral_f(x: np.ndarray, t: float, blend: str, *, metric: bool) -> np.ndarray:
    """The scalar map applied to singular values (Eq. 12-14) or to eigenvalues (Alg. 1)."""
    if blend == "log":
        return x**t
    if metric:
        if blend == "linear":
            return (1 - t) + t * x
        return ((1 - t) + t * np.sqrt(x)) ** 2
    if blend == "linear":
        return np.sqrt((1 - t) + t * x**2)
    return (1 - t) + t * x


def eigen_closed_form(lam: np.ndarray, t: float, blend: str) -> np.ndarray:
    """Eq. (7), (8), (9): the eigenvalues of the blended metric from those of `g_phi`."""
    if blend == "log":
        return lam**t
    if blend == "linear":
        return 1 + t * (lam - 1)
    return (1 + t * (np.sqrt(lam) - 1)) ** 2


def svd_reference(J: np.ndarray, t: float, blend: str) -> np.ndarray:
    """`U f(Sigma) V^T` with `numpy.linalg.svd`, batched."""
    U, S, Vh = np.linalg.svd(J)
    return (U * spectral_f(S, t, blend, metric=False)[..., None, :]) @ Vh


def eigh_reference(g: np.ndarray, t: float, blend: str) -> np.ndarray:
    """`V f(Lambda) V^T` with `numpy.linalg.eigh`, batched."""
    lam, V = np.linalg.eigh(g)
    return (V * spectral_f(lam, t, blend, metric=True)[..., None, :]) @ np.swapaxes(V, -1, -2)


EPS = np.finfo(np.float64).eps


def conditioning(x: np.ndarray, t: float, blend: str, *, metric: bool) -> np.ndarray:
    """How much the output of a spectral blend moves, relative to its norm, when the input moves by
    one ulp of its norm: `max |f'| * x_max / max |f|` over the spectrum `x` (last axis).

    A perturbation `eps * x_max` of the input (its rounding, or a reference's backward error)
    changes `f(x_min)` by `f'(x_min) eps x_max`. For log blending of a metric at small t this is
    `t eps (lambda_1 / lambda_2)^(1 - t)`, up to ~3e-12 for a Jacobian condition number of 1e3;
    then no float64 reference (SVD, eigh) is closer than that, and neither is the kernel.
    """
    x = np.asarray(x, dtype=np.float64)
    h = 1e-7 * x
    df = (
        spectral_f(x + h, t, blend, metric=metric) - spectral_f(x - h, t, blend, metric=metric)
    ) / (2 * h)
    f = np.abs(spectral_f(x, t, blend, metric=metric))
    return np.max(np.abs(df), axis=-1) * np.max(x, axis=-1) / np.max(f, axis=-1)


def tolerance(J: np.ndarray, t: float, blend: str, *, metric: bool) -> float:
    """1e-12, or 32 ulps amplified by the conditioning of the blend at `J` where that is larger."""
    s = np.linalg.svd(J, compute_uv=False)
    c = conditioning(s**2 if metric else s, t, blend, metric=metric)
    return float(max(1e-12, 32 * EPS * np.max(c)))


def metric_of(J: np.ndarray) -> np.ndarray:
    return np.swapaxes(J, -1, -2) @ J


def assert_matrices_close(got, expected, rtol) -> None:
    """Every matrix of a batch within `rtol` (scalar or per matrix) of its reference, relative to
    the reference's norm."""
    got, expected = np.asarray(got), np.asarray(expected)
    assert got.shape == expected.shape
    err = np.max(np.abs(got - expected), axis=(-2, -1))
    scale = np.max(np.abs(expected), axis=(-2, -1))
    ratio = err / (scale * rtol)
    k = np.unravel_index(np.argmax(ratio), ratio.shape) if ratio.ndim else ()
    assert np.all(ratio <= 1), (
        f"norm-relative error {(err / scale)[k]:.3e} > {np.broadcast_to(rtol, ratio.shape)[k]:.1e}"
        f" at {k}"
    )


def batch_tolerance(J: np.ndarray, t: float, blend: str, *, metric: bool) -> np.ndarray:
    """`tolerance` for every Jacobian of a batch."""
    s = np.linalg.svd(J, compute_uv=False)
    c = conditioning(s**2 if metric else s, t, blend, metric=metric)
    return np.maximum(1e-12, 32 * EPS * c)


def random_jacobians(
    rng: np.random.Generator, n: int, max_log_cond: float = np.log(1e3), log_scale: float = 2.0
):
    """`n` Jacobians `R(theta) diag(s1, s2) R(phi)^T`, det > 0, condition number up to
    `e^max_log_cond`, `s1` in `[e^-log_scale, e^log_scale]`."""
    th, ph = rng.uniform(-np.pi, np.pi, (2, n))
    log_s1 = rng.uniform(-log_scale, log_scale, n)
    log_s2 = log_s1 - rng.uniform(0, max_log_cond, n)
    S = np.zeros((n, 2, 2))
    S[:, 0, 0], S[:, 1, 1] = np.exp(log_s1), np.exp(log_s2)
    return np.stack([rot(a) for a in th]) @ S @ np.stack([rot(b).T for b in ph])


def read_obj(path: pathlib.Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (x, y) and 0-based triangles of an OBJ file; only `v` and `f` lines are read."""
    verts, faces = [], []
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(parts[1]), float(parts[2])])
        elif parts[0] == "f":
            faces.append([int(p.split("/")[0]) - 1 for p in parts[1:4]])
    return np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int32)


# ------------------------------------------------------------------------------------------------
# Hypothesis strategies: Jacobians with det > 0 and condition number up to ~1e3
# ------------------------------------------------------------------------------------------------

angles = st.floats(-np.pi, np.pi)


@st.composite
def svd_jacobians(draw) -> np.ndarray:
    """`R(theta) diag(s1, s2) R(phi)^T`; sometimes exactly conformal (s1 == s2)."""
    log_s1 = draw(st.floats(-2.0, 2.0))
    log_ratio = draw(st.one_of(st.just(0.0), st.floats(0.0, float(np.log(1e3)))))
    s = np.diag([np.exp(log_s1), np.exp(log_s1 - log_ratio)])
    return rot(draw(angles)) @ s @ rot(draw(angles)).T


@st.composite
def entry_jacobians(draw) -> np.ndarray:
    """Independent entries in [-10, 10], kept when det > 0 and the condition number <= 1e3."""
    entries = draw(st.lists(st.floats(-10.0, 10.0), min_size=4, max_size=4))
    J = np.asarray(entries).reshape(2, 2)
    s = np.linalg.svd(J, compute_uv=False)
    assume(np.linalg.det(J) > 0 and s[1] > 1e-3 * s[0] and s[0] > 1e-2)
    return J


jacobians = st.one_of(svd_jacobians(), entry_jacobians())
unit_times = st.floats(0.0, 1.0)
log_times = st.floats(-1.0, 2.0)


# ------------------------------------------------------------------------------------------------
# Fig. 2: a unit square stretched 4x and squeezed 4x
# ------------------------------------------------------------------------------------------------


def fig2_area(t: float, blend: str) -> float:
    """Closed-form area sqrt(lambda_1 lambda_2) of Eq. (7)-(9) for lambda = 16, 1/16."""
    lam = np.array([16.0, 1.0 / 16.0])
    return float(np.sqrt(np.prod(eigen_closed_form(lam, t, blend))))


@pytest.mark.parametrize("blend", BLENDS)
@pytest.mark.parametrize("t", [0.25, 0.5, 0.75])
def test_fig2_equiareal_square(blend, t):
    J = np.diag([4.0, 0.25])
    g_t = np.asarray(blend_metrics(metric_of(J), t, blend))
    J_t = np.asarray(blend_jacobians(J, t, blend))
    area_metric = np.sqrt(np.linalg.det(g_t))
    area_jacobian = abs(np.linalg.det(J_t))  # the image of the unit square
    expected = fig2_area(t, blend)
    if blend == "log":
        assert expected == pytest.approx(1.0, rel=1e-15)
    np.testing.assert_allclose(area_metric, expected, rtol=1e-13)
    np.testing.assert_allclose(area_jacobian, expected, rtol=1e-13)
    # the metric of the blended Jacobian is the blended metric
    np.testing.assert_allclose(J_t.T @ J_t, g_t, rtol=1e-13, atol=1e-14)


def test_fig2_literal_values_at_half():
    J = np.diag([4.0, 0.25])
    expected = {"log": 1.0, "linear": 2.125, "sqrt": 1.5625}
    for blend, area in expected.items():
        assert fig2_area(0.5, blend) == pytest.approx(area, rel=1e-15)
        g_t = np.asarray(blend_metrics(metric_of(J), 0.5, blend))
        J_t = np.asarray(blend_jacobians(J, 0.5, blend))
        assert np.sqrt(np.linalg.det(g_t)) == pytest.approx(area, rel=1e-13)
        assert abs(np.linalg.det(J_t)) == pytest.approx(area, rel=1e-13)
    # only log blending preserves the unit area
    assert expected["linear"] > 1.0 and expected["sqrt"] > 1.0


# ------------------------------------------------------------------------------------------------
# Prop. 3.1, Eq. (7)-(9) and Cor. 3.2
# ------------------------------------------------------------------------------------------------


def _check_eigenvalues(J: np.ndarray, t: float, blend: str) -> None:
    lam_phi = np.linalg.svd(J, compute_uv=False) ** 2  # descending
    expected = eigen_closed_form(lam_phi, t, blend)
    expected = np.sort(expected)[::-1]
    scale = expected.max()
    lam_metric = np.sort(np.linalg.eigvalsh(np.asarray(blend_metrics(metric_of(J), t, blend))))
    lam_jac = np.linalg.svd(np.asarray(blend_jacobians(J, t, blend)), compute_uv=False) ** 2
    tol_g = tolerance(J, t, blend, metric=True)
    tol_j = 2 * tolerance(J, t, blend, metric=False)  # squared singular values
    np.testing.assert_array_less(np.abs(lam_metric[::-1] - expected), tol_g * scale)
    np.testing.assert_array_less(np.abs(np.sort(lam_jac)[::-1] - expected), tol_j * scale)


@HYP
@given(J=jacobians, t=unit_times, blend=st.sampled_from(BLENDS))
def test_blended_eigenvalues_closed_form(J, t, blend):
    _check_eigenvalues(J, t, blend)


@HYP
@given(J=jacobians, t=log_times)
def test_log_blended_eigenvalues_extrapolated(J, t):
    _check_eigenvalues(J, t, "log")


def _k_d(J: np.ndarray) -> tuple[float, float]:
    s = np.linalg.svd(J, compute_uv=False)
    return s[0] / s[1], s[0] * s[1]


@HYP
@given(J=jacobians, t=unit_times)
def test_log_distortions_are_geometric_cor_3_2(J, t):
    K, D = _k_d(J)
    K_t, D_t = _k_d(np.asarray(blend_jacobians(J, t, "log")))
    # ln K_t = t ln K and ln D_t = t ln D; the smaller singular value of a rounded matrix is only
    # known to eps * s1, so K and D carry a relative error of about eps * K.
    tol = 1e-12
    np.testing.assert_allclose(K_t, K**t, rtol=tol)
    np.testing.assert_allclose(D_t, D**t, rtol=tol)
    # the same from the blended metric: eigenvalues lambda_i^t
    lam_t = np.sort(np.linalg.eigvalsh(np.asarray(blend_metrics(metric_of(J), t, "log"))))
    # eigvalsh knows lambda_2(t) to eps * lambda_1(t), i.e. relative eps * K^(2t)
    tol_g = tolerance(J, t, "log", metric=True) * K ** (2 * t)
    np.testing.assert_allclose(np.sqrt(lam_t[1] * lam_t[0]), D**t, rtol=tol_g)
    np.testing.assert_allclose(np.sqrt(lam_t[1] / lam_t[0]), K**t, rtol=tol_g)


# ------------------------------------------------------------------------------------------------
# Lagrange property and the metric of the blended Jacobian
# ------------------------------------------------------------------------------------------------


@HYP
@given(J=jacobians, blend=st.sampled_from(BLENDS))
def test_lagrange_property(J, blend):
    g = metric_of(J)
    # t = 0: the identity metric; the Jacobian keeps the rotation U V^T of J (`U Sigma^0 V^T`)
    np.testing.assert_allclose(np.asarray(blend_metrics(g, 0.0, blend)), np.eye(2), atol=1e-13)
    J0 = np.asarray(blend_jacobians(J, 0.0, blend))
    np.testing.assert_allclose(J0.T @ J0, np.eye(2), atol=1e-13)
    assert np.linalg.det(J0) == pytest.approx(1.0, abs=1e-13)
    U, _, Vh = np.linalg.svd(J)
    np.testing.assert_allclose(J0, U @ Vh, atol=1e-13)
    # t = 1: g and J themselves
    assert_matrices_close(blend_metrics(g, 1.0, blend), g, rtol=1e-13)
    assert_matrices_close(blend_jacobians(J, 1.0, blend), J, rtol=1e-13)


@HYP
@given(J=jacobians, t=unit_times, blend=st.sampled_from(BLENDS))
def test_metric_of_blended_jacobian_is_blended_metric(J, t, blend):
    J_t = np.asarray(blend_jacobians(J, t, blend))
    tol = tolerance(J, t, blend, metric=True)
    assert_matrices_close(blend_metrics(metric_of(J), t, blend), J_t.T @ J_t, rtol=tol)


@pytest.mark.parametrize("blend", BLENDS)
def test_metric_of_blended_jacobian_batched(rng, blend):
    J = random_jacobians(rng, 500)
    for t in (0.0, 0.2, 0.5, 0.9, 1.0):
        J_t = np.asarray(blend_jacobians(J, t, blend))
        tol = batch_tolerance(J, t, blend, metric=True)
        assert_matrices_close(blend_metrics(metric_of(J), t, blend), metric_of(J_t), rtol=tol)


def test_unknown_blend_is_rejected():
    with pytest.raises(ValueError, match="blend"):
        ji.blend_jacobians(np.eye(2), 0.5, "cubic")
    with pytest.raises(ValueError, match="blend"):
        ji.blend_metrics(np.eye(2), 0.5, "cubic")
    with pytest.raises(ValueError, match="blend"):
        ji.blend_edge_lengths(1.0, 2.0, 0.5, "cubic")


# ------------------------------------------------------------------------------------------------
# Edge lengths, Eq. (15)-(17)
# ------------------------------------------------------------------------------------------------


def edge_closed_form(l0, l1, t, blend):
    if blend == "log":  # Eq. (16)
        return l0 ** (1 - t) * l1**t
    if blend == "linear":  # Eq. (15)
        return np.sqrt((1 - t) * l0**2 + t * l1**2)
    return (1 - t) * l0 + t * l1  # Eq. (17)


lengths = st.floats(1e-3, 1e3)


@HYP
@given(l0=lengths, l1=lengths, t=unit_times, blend=st.sampled_from(BLENDS))
def test_edge_lengths_closed_form_and_symmetry(l0, l1, t, blend):
    # A time whose complement is exact as well (Sterbenz), so that swapping the ends is exactly
    # a swap: otherwise the rounding of 1 - t alone moves the swapped lengths (by 1e-11 at
    # t = 1e-8, l0 = 0.25, l1 = 100, linear blending).
    t = 1.0 - (1.0 - t)
    got = float(blend_edge_lengths(l0, l1, t, blend))
    assert got == pytest.approx(edge_closed_form(l0, l1, t, blend), rel=1e-13)
    swapped = float(blend_edge_lengths(l1, l0, 1.0 - t, blend))
    assert got == pytest.approx(swapped, rel=1e-13)
    lo, hi = min(l0, l1), max(l0, l1)
    assert lo * (1 - 1e-13) <= got <= hi * (1 + 1e-13)


@pytest.mark.parametrize("blend", BLENDS)
def test_edge_lengths_batched_lagrange(rng, blend):
    l0, l1 = rng.uniform(0.01, 10.0, (2, 1000))
    np.testing.assert_allclose(np.asarray(blend_edge_lengths(l0, l1, 0.0, blend)), l0, rtol=1e-13)
    np.testing.assert_allclose(np.asarray(blend_edge_lengths(l0, l1, 1.0, blend)), l1, rtol=1e-13)
    for t in (0.1, 0.5, 0.8):
        got = np.asarray(blend_edge_lengths(l0, l1, t, blend))
        np.testing.assert_allclose(got, edge_closed_form(l0, l1, t, blend), rtol=1e-13)
        swapped = np.asarray(blend_edge_lengths(l1, l0, 1.0 - t, blend))
        np.testing.assert_allclose(got, swapped, rtol=1e-13)


def test_edge_lengths_hand_worked():
    # l0 = 1, l1 = 4, t = 1/2: geometric mean 2, quadratic mean sqrt(8.5), arithmetic mean 2.5
    assert float(blend_edge_lengths(1.0, 4.0, 0.5, "log")) == pytest.approx(2.0, rel=1e-15)
    assert float(blend_edge_lengths(1.0, 4.0, 0.5, "linear")) == pytest.approx(8.5**0.5, rel=1e-15)
    assert float(blend_edge_lengths(1.0, 4.0, 0.5, "sqrt")) == pytest.approx(2.5, rel=1e-15)


# ------------------------------------------------------------------------------------------------
# Agreement with an SVD / eigh reference
# ------------------------------------------------------------------------------------------------

TIMES = {"log": (0.0, 0.1, 0.5, 0.9, 1.0, -0.7, 1.8), "linear": (0.0, 0.1, 0.5, 0.9, 1.0)}
TIMES["sqrt"] = TIMES["linear"]


@HYP
@given(J=jacobians, t=unit_times, blend=st.sampled_from(BLENDS))
def test_kernel_matches_svd_reference(J, t, blend):
    tol_j = tolerance(J, t, blend, metric=False)
    assert tol_j == 1e-12  # the Jacobian blends are well conditioned for condition numbers <= 1e3
    assert_matrices_close(blend_jacobians(J, t, blend), svd_reference(J, t, blend), rtol=tol_j)
    g = metric_of(J)
    tol_g = tolerance(J, t, blend, metric=True)
    assert_matrices_close(blend_metrics(g, t, blend), eigh_reference(g, t, blend), rtol=tol_g)


@pytest.mark.parametrize("blend", BLENDS)
def test_kernel_matches_svd_reference_batched(rng, blend):
    J = random_jacobians(rng, 2000)
    # include exact and near-exact conformal maps (|b| = 0 and |b| around the series threshold)
    s = rng.uniform(0.5, 2.0, (200, 1, 1))
    J[:200] = s * np.stack([rot(a) for a in rng.uniform(-3, 3, 200)])
    for k, gap in enumerate(np.logspace(-12, -1, 200)):
        J[200 + k] = rot(0.1 * k) @ np.diag([1.0 + gap, 1.0]) @ rot(-0.3 * k).T
    g = metric_of(J)
    for t in TIMES[blend]:
        tol_j = batch_tolerance(J, t, blend, metric=False)
        assert_matrices_close(blend_jacobians(J, t, blend), svd_reference(J, t, blend), rtol=tol_j)
        tol_g = batch_tolerance(J, t, blend, metric=True)
        assert_matrices_close(blend_metrics(g, t, blend), eigh_reference(g, t, blend), rtol=tol_g)


@pytest.mark.parametrize("name", ["horse", "giraffe", "elephant"])
def test_kernel_matches_svd_on_real_pairs(name):
    V0, F = read_obj(data_path("pairs", "coarse", f"{name}_rest.obj"))
    V1, F1 = read_obj(data_path("pairs", "coarse", f"{name}_deformed.obj"))
    np.testing.assert_array_equal(F, F1)
    J = np.asarray(face_jacobians(V0, V1, F))
    assert J.shape == (len(F), 2, 2)
    assert np.all(np.linalg.det(J) > 0), "the coarse pairs have no flipped faces"
    g = metric_of(J)
    for blend in BLENDS:
        for t in TIMES[blend]:
            ref = svd_reference(J, t, blend)
            tol_j = batch_tolerance(J, t, blend, metric=False)
            assert np.all(tol_j == 1e-12)
            assert_matrices_close(blend_jacobians(J, t, blend), ref, rtol=tol_j)
            tol_g = batch_tolerance(J, t, blend, metric=True)
            assert_matrices_close(blend_metrics(g, t, blend), eigh_reference(g, t, blend), tol_g)


# The anti-conformal part b(t) = b (f(s1) - f(s2)) / (s1 - s2) of a nearly conformal map is tiny
# next to the conformal part, so the norm-relative checks above cannot see an error in the divided
# difference, e.g. in its series branch (|b|/|a| < 1e-3). Here it is checked relative to itself,
# against the divided difference of the exact singular values of the rounded input, in long double.
LD = np.longdouble
HAVE_LONG_DOUBLE = np.finfo(LD).eps < 1e-18
RATIOS = np.unique(np.concatenate([np.logspace(-5, -0.5, 28), np.linspace(0.9e-3, 1.1e-3, 9)]))


def _divided_difference_ld(x1, x2, t, blend, *, metric):
    f1 = spectral_f(x1, LD(t), blend, metric=metric)
    f2 = spectral_f(x2, LD(t), blend, metric=metric)
    return (f1 + f2) / 2, (f1 - f2) / (x1 - x2)


@pytest.mark.skipif(not HAVE_LONG_DOUBLE, reason="needs an extended-precision long double")
@pytest.mark.parametrize("blend", BLENDS)
@pytest.mark.parametrize("kernel", ["jacobians", "metrics"])
def test_anticonformal_part_relative_accuracy(kernel, blend):
    rng = np.random.default_rng(7)
    n = len(RATIOS)
    alpha, beta = rng.uniform(-np.pi, np.pi, (2, n))
    scale = np.exp(rng.uniform(-1.0, 1.0, n))
    if kernel == "jacobians":  # J z = a z + b conj(z), |b| / |a| = ratio
        a = scale * np.exp(1j * alpha)
        b = RATIOS * scale * np.exp(1j * beta)
        M = np.stack(
            [
                np.stack([a.real + b.real, b.imag - a.imag], -1),
                np.stack([a.imag + b.imag, a.real - b.real], -1),
            ],
            -2,
        )
    else:  # g = mu I + [[c_re, c_im], [c_im, -c_re]], |c| / mu = ratio
        c = RATIOS * scale * np.exp(1j * beta)
        M = np.stack(
            [np.stack([scale + c.real, c.imag], -1), np.stack([c.imag, scale - c.real], -1)], -2
        )
    ML = M.astype(LD)
    if kernel == "jacobians":
        a_re, a_im = (ML[:, 0, 0] + ML[:, 1, 1]) / 2, (ML[:, 1, 0] - ML[:, 0, 1]) / 2
        b_re, b_im = (ML[:, 0, 0] - ML[:, 1, 1]) / 2, (ML[:, 1, 0] + ML[:, 0, 1]) / 2
        centre, radius = np.hypot(a_re, a_im), np.hypot(b_re, b_im)
    else:
        b_re, b_im = (ML[:, 0, 0] - ML[:, 1, 1]) / 2, (ML[:, 0, 1] + ML[:, 1, 0]) / 2
        centre, radius = (ML[:, 0, 0] + ML[:, 1, 1]) / 2, np.hypot(b_re, b_im)
    for t in TIMES[blend][1:4] + ((-0.8, 1.9) if blend == "log" else ()):
        _, dd = _divided_difference_ld(
            centre + radius, centre - radius, t, blend, metric=kernel == "metrics"
        )
        fn = blend_jacobians if kernel == "jacobians" else blend_metrics
        out = np.asarray(fn(M, t, blend)).astype(LD)
        if kernel == "jacobians":
            got_re, got_im = (out[:, 0, 0] - out[:, 1, 1]) / 2, (out[:, 1, 0] + out[:, 0, 1]) / 2
        else:
            got_re, got_im = (out[:, 0, 0] - out[:, 1, 1]) / 2, (out[:, 0, 1] + out[:, 1, 0]) / 2
        want = np.abs(dd) * radius
        err = np.hypot(got_re - dd * b_re, got_im - dd * b_im) / want
        # the output entries are rounded to eps * |out|, which bounds what can be resolved
        resolvable = 8 * EPS * np.max(np.abs(out), axis=(-2, -1)) / want
        tol = np.maximum(1e-12, resolvable.astype(np.float64))
        bad = np.flatnonzero(err.astype(np.float64) > tol)
        assert bad.size == 0, (
            f"t={t}: relative error of the anti-conformal part {float(err[bad[0]]):.2e} > "
            f"{tol[bad[0]]:.1e} at |b|/|a| = {RATIOS[bad[0]]:.3e}"
        )


# ------------------------------------------------------------------------------------------------
# Gradients
# ------------------------------------------------------------------------------------------------

GRAD_CASES = {
    "identity": np.eye(2),
    "rotation": rot(0.7),
    "similarity": 2.5 * rot(-1.1),
    "near_degenerate": rot(0.4) @ np.diag([1.0 + 1e-9, 1.0]) @ rot(-0.9).T,
    # a z with |a| = 2.5 and b = 0 exactly in floating point: exactly equal singular values
    "equal": np.array([[1.5, -2.0], [2.0, 1.5]]),
    "equal_diagonal": np.diag([1.5, 1.5]),
    "stretched": rot(0.3) @ np.diag([5.0, 0.2]) @ rot(1.2).T,
    # |b|^2 / |a|^2 right at the switch (1e-6) between the series and the closed form: for the
    # Jacobian kernel (s1 / s2 = 1.002) and for the metric kernel (s1 / s2 = 1.001)
    "series_switch_jacobian": rot(-0.6) @ np.diag([1.002, 1.0]) @ rot(0.2).T,
    "series_switch_metric": rot(2.1) @ np.diag([1.001, 1.0]) @ rot(-1.0).T,
}
_W = np.random.default_rng(1).normal(size=(2, 2))
KERNELS = {"jacobians": ji.blend_jacobians, "metrics": ji.blend_metrics}


def _loss(kernel: str, blend: str):
    fn = KERNELS[kernel]
    return lambda M, t: jnp.sum(_W * fn(M, t, blend))


_LOSSES = {(k, b): jax.jit(_loss(k, b)) for k in KERNELS for b in BLENDS}
_GRADS = {kb: jax.jit(jax.grad(_loss(*kb), argnums=(0, 1))) for kb in _LOSSES}


def _fd(loss, M: np.ndarray, t: float, h: float = 1e-6) -> tuple[np.ndarray, float]:
    dM = np.zeros((2, 2))
    for i in range(2):
        for j in range(2):
            E = np.zeros((2, 2))
            E[i, j] = h
            dM[i, j] = (float(loss(M + E, t)) - float(loss(M - E, t))) / (2 * h)
    dt = (float(loss(M, t + h)) - float(loss(M, t - h))) / (2 * h)
    return dM, dt


@pytest.mark.parametrize("case", list(GRAD_CASES))
@pytest.mark.parametrize("blend", BLENDS)
@pytest.mark.parametrize("kernel", list(KERNELS))
def test_grad_matches_finite_differences(kernel, blend, case):
    J = GRAD_CASES[case]
    M = J if kernel == "jacobians" else metric_of(J)
    loss, grad = _LOSSES[kernel, blend], _GRADS[kernel, blend]
    for t in (0.0, 0.37, 1.0, 1.6) if blend == "log" else (0.0, 0.37, 1.0):
        gM, gt = grad(M, t)
        gM, gt = np.asarray(gM), float(gt)
        assert np.all(np.isfinite(gM)) and np.isfinite(gt), f"non-finite gradient at t={t}"
        fdM, fdt = _fd(loss, M, t)
        scale = np.max(np.abs(fdM))
        if kernel == "metrics" and t == 0.0:  # g(0) = I whatever g is
            np.testing.assert_allclose(gM, 0.0, atol=1e-8, err_msg="d/dg at t=0")
            assert scale <= 1e-8
        else:
            assert scale > 1e-3  # the loss does depend on the entries
            np.testing.assert_allclose(gM, fdM, rtol=1e-6, atol=1e-6 * scale, err_msg=f"t={t}")
        if abs(fdt) < 1e-8:  # identity or rotation: J(t) does not depend on t
            assert abs(gt) <= 1e-8, f"d/dt at t={t}: {gt} (finite differences {fdt})"
        else:
            assert gt == pytest.approx(fdt, rel=1e-6), f"d/dt at t={t}"


@pytest.mark.parametrize("blend", BLENDS)
def test_grad_never_nan_on_a_batch(rng, blend):
    J = random_jacobians(rng, 300)
    J[:50] = rng.uniform(0.5, 2, (50, 1, 1)) * np.stack([rot(a) for a in rng.uniform(-3, 3, 50)])
    J[50] = np.eye(2)
    J[51] = np.diag([2.0, 2.0])
    W = rng.normal(size=J.shape)
    for kernel, fn in KERNELS.items():
        M = J if kernel == "jacobians" else metric_of(J)
        grad = jax.jit(jax.grad(lambda M, t, fn=fn: jnp.sum(W * fn(M, t, blend)), argnums=(0, 1)))
        for t in (0.0, 1.0, 0.5):
            gM, gt = grad(M, t)
            assert np.all(np.isfinite(np.asarray(gM))), (kernel, t)
            assert np.isfinite(float(gt)), (kernel, t)


@pytest.mark.parametrize("blend", BLENDS)
def test_jit_vmap_grad_over_t(rng, blend):
    # s >= 0.3: finite differences in t with h = 1e-6 need sqrt((1-t) + t s^2) well away from 0
    J = random_jacobians(rng, 64, max_log_cond=0.7, log_scale=0.5)
    J[0] = np.eye(2)
    J[1] = 1.5 * rot(0.2)
    W = rng.normal(size=J.shape)

    def loss(t, J):
        return jnp.sum(W * ji.blend_jacobians(J, t, blend))

    ts = jnp.linspace(0.0, 1.0, 7)
    dl_dt = jax.jit(jax.vmap(jax.grad(loss, argnums=0), in_axes=(0, None)))(ts, J)
    assert dl_dt.shape == (7,)
    assert np.all(np.isfinite(np.asarray(dl_dt)))
    loss = jax.jit(loss)
    h = 1e-6
    for k, t in enumerate(np.asarray(ts)):
        if t < 1:
            fd = (float(loss(t + h, J)) - float(loss(t - h, J))) / (2 * h)
        else:  # one-sided: "linear" has no real extrapolation past t = 1 for small s
            fd = 3 * float(loss(t, J)) - 4 * float(loss(t - h, J)) + float(loss(t - 2 * h, J))
            fd /= 2 * h
        assert float(dl_dt[k]) == pytest.approx(fd, rel=1e-6)
    # and the gradient with respect to J, vmapped over t
    dl_dJ = jax.jit(jax.vmap(jax.grad(loss, argnums=1), in_axes=(0, None)))(ts, J)
    assert dl_dJ.shape == (7, *J.shape)
    assert np.all(np.isfinite(np.asarray(dl_dJ)))


# ------------------------------------------------------------------------------------------------
# Per-face Jacobians and the closed-form singular values
# ------------------------------------------------------------------------------------------------


def test_face_jacobians_hand_worked_triangles():
    # source edges (2, 0) and (0, 1); target edges (2, 2), (-1, 1) and (4, 0), (3, 1)
    V0 = np.array([[1.0, 1.0], [3.0, 1.0], [1.0, 2.0]])
    V1 = np.array([[0.0, 0.0], [2.0, 2.0], [-1.0, 1.0]])
    V2 = np.array([[0.0, 0.0], [4.0, 0.0], [3.0, 1.0]])
    F = np.array([[0, 1, 2]], dtype=np.int32)
    # J (2,0) = (2,2), J (0,1) = (-1,1): sqrt(2) times a rotation by 45 degrees
    np.testing.assert_allclose(
        np.asarray(face_jacobians(V0, V1, F)), [[[1.0, -1.0], [1.0, 1.0]]], atol=1e-15
    )
    # J (2,0) = (4,0), J (0,1) = (3,1): a shear
    np.testing.assert_allclose(
        np.asarray(face_jacobians(V0, V2, F)), [[[2.0, 3.0], [0.0, 1.0]]], atol=1e-15
    )
    # the same triangle with its vertices listed from another corner gives the same map
    F_rot = np.array([[1, 2, 0]], dtype=np.int32)
    np.testing.assert_allclose(
        np.asarray(face_jacobians(V0, V2, F_rot)), [[[2.0, 3.0], [0.0, 1.0]]], atol=1e-14
    )


def test_face_jacobians_of_affine_map(rng):
    n = 8
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    V0 = np.stack([x.ravel(), y.ravel()], axis=1) + rng.uniform(-0.02, 0.02, (n * n, 2))
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            F += [[a, b, d], [a, d, c]]
    F = np.asarray(F, dtype=np.int32)
    A = np.array([[1.3, -0.4], [0.7, 0.9]])
    c = np.array([2.0, -5.0])
    J = np.asarray(face_jacobians(V0, V0 @ A.T + c, F))
    assert J.shape == (len(F), 2, 2)
    np.testing.assert_allclose(J, np.broadcast_to(A, J.shape), atol=1e-12)


@HYP
@given(J=jacobians)
def test_singular_values_closed_form(J):
    s1, s2 = (float(s) for s in singular_values(J))
    ref = np.linalg.svd(J, compute_uv=False)
    assert s1 >= s2 > 0
    np.testing.assert_allclose([s1, s2], ref, rtol=0, atol=1e-13 * ref[0])
    # orientation reversing: s2 carries the sign of det
    s1m, s2m = (float(s) for s in singular_values(np.diag([1.0, -1.0]) @ J))
    np.testing.assert_allclose([s1m, -s2m], ref, rtol=0, atol=1e-13 * ref[0])


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_host_face_jacobians_are_the_traced_ones(dtype):
    """The set-up's NumPy Jacobians (a concrete interpolator's, no compiled program) equal the
    `jax.numpy` ones that a traced interpolator computes, with the same power-of-two scales,
    on a mesh whose faces span twelve orders of magnitude in size, two of them degenerate."""
    import meshes

    V, F = meshes.disk(3)
    V1 = meshes.smooth_deformation(V, F, strength=0.5, angle=0.6)
    scale = 10.0 ** np.linspace(-6, 6, V.shape[0])[:, None]
    V0, V1 = (V * scale).astype(dtype), (V1 * scale[::-1]).astype(dtype)
    V0[F[0, 2]] = V0[F[0, 1]]  # the faces of that edge degenerate: no finite Jacobian
    host = face_jacobians_host(V0, V1, F)
    with jax.numpy_dtype_promotion("standard"):
        traced = np.asarray(face_jacobians(V0, V1, F))
    assert host.dtype == traced.dtype == dtype
    finite = np.isfinite(traced).all(axis=(1, 2))
    assert not finite[0] and finite.sum() >= F.shape[0] - 2
    np.testing.assert_array_equal(np.isfinite(host), np.isfinite(traced))
    rtol = 1e-13 if dtype == np.float64 else 1e-5
    np.testing.assert_allclose(host[finite], traced[finite], rtol=rtol, atol=0)
