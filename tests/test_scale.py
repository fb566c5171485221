"""The working scale (`jaxinterp.geometry._scale`): frames of meshes at extreme coordinate scales.

The interpolator divides `V0` and `V1` by one power of two, solves in those working units and
scales the frame back, so every realization is scale-equivariant far beyond the range where
areas, energies and alignment sums (products of up to six coordinates) would over- or underflow
in float64; coordinates beyond `1e300` or all below `1e-300` in magnitude are refused by name.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from meshes import disk_pair, rel_to_extent as _rel

import jaxinterp as ji


@pytest.mark.parametrize("realize", ["lscm", "bff"])
@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_coordinates_of_1e_6_and_1e6_scale_the_frames(realize, scale):
    V0, V1, F = disk_pair()
    ts = jnp.asarray([0.0, 0.5, 1.0])
    X = np.asarray(ji.Interpolator(V0, V1, F, realize=realize)(ts))
    Y = np.asarray(ji.Interpolator(scale * V0, scale * V1, F, realize=realize)(ts))
    for k in range(3):
        assert _rel(Y[k] / scale, X[k]) < 1e-10


REALIZATIONS = ("lscm", "arap", "aeap", "baxter", "bff", "cetm")


@functools.cache
def _unit_frames(realize: str) -> np.ndarray:
    V0, V1, F = disk_pair()
    return np.asarray(ji.Interpolator(V0, V1, F, realize=realize)(jnp.asarray([0.0, 0.5, 1.0])))


@pytest.mark.parametrize("realize", REALIZATIONS)
@pytest.mark.parametrize("scale", [1e-150, 1e-100, 1e-75, 1e75, 1e100, 1e150])
def test_coordinates_beyond_1e75(realize, scale):
    # Every realization is scale-equivariant at any scale: the frame is solved in working units
    # (V / 2^k) and scaled back, so no area, energy or alignment sum over- or underflows.
    V0, V1, F = disk_pair()
    X = _unit_frames(realize)
    Y = np.asarray(
        ji.Interpolator(scale * V0, scale * V1, F, realize=realize)(jnp.asarray([0.0, 0.5, 1.0]))
    )
    assert np.all(np.isfinite(Y))
    for k in range(3):
        assert _rel(Y[k] / scale, X[k]) < 1e-10  # measured: <= 3e-12 (aeap), 1.2e-14 others
    np.testing.assert_allclose(Y[0], scale * V0, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(Y[2], scale * V1, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("exponent", [-900, -300, -70, 70, 300, 900])
def test_power_of_two_scales_give_the_same_frame_bit_for_bit(exponent):
    # Beyond 2^+-64 the frame is solved in working units (largest coordinate in [1, 2)): the
    # same arrays for every power of two, so the frames agree bit for bit once scaled back, out
    # to 2^+-900 (1e+-271; nearer the ends, entries close to 0 become subnormal).
    V0, V1, F = disk_pair()
    ts = jnp.asarray([0.0, 0.5, 1.0])
    frames = lambda s: np.asarray(ji.Interpolator(s * V0, s * V1, F)(ts)) / s
    np.testing.assert_array_equal(frames(2.0**exponent), frames(2.0**200))


@pytest.mark.parametrize("scale", [1e-200, 1e200])
def test_distortion_and_flips_at_extreme_scales(scale):
    V0, V1, F = disk_pair()
    Vt = _unit_frames("lscm")[1]
    K, D = ji.distortion(V0, Vt, F)
    Ks, Ds = ji.distortion(scale * V0, scale * Vt, F)
    np.testing.assert_allclose(Ks, K, rtol=1e-13)
    np.testing.assert_allclose(Ds, D, rtol=1e-13)
    errors = ji.distortion_error(scale * V0, scale * V1, scale * Vt, F)
    for a, b in zip(errors, ji.distortion_error(V0, V1, Vt, F), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-13)
    assert not np.any(np.asarray(ji.flipped_faces(scale * Vt, F)))
    assert np.all(np.asarray(ji.flipped_faces(scale * Vt[:, ::-1], F)))  # mirrored: all flip


def test_coordinates_beyond_the_supported_range_name_the_argument():
    V0, V1, F = disk_pair()
    with pytest.raises(ValueError, match=r"^V1: coordinates as large as .* beyond the supported"):
        ji.Interpolator(V0, 1e301 * V1, F)
    with pytest.raises(ValueError, match=r"^V0: every coordinate is smaller than 1e-300"):
        ji.Interpolator(1e-302 * V0, V1, F)


def test_source_and_target_of_very_different_sizes():
    # One working scale serves both poses, so the smaller pose's coordinates shrink by their
    # ratio: up to 1e+-75 every realization works (probed: all six, 1e+-20 .. 1e+-75); beyond,
    # LSCM and Baxter still do, while the others raise near the smaller end (no NaN frame).
    V0, V1, F = disk_pair()
    ts = jnp.asarray([0.0, 1.0])
    for realize in ("lscm", "arap", "bff"):
        Y = np.asarray(ji.Interpolator(V0, 1e-60 * V1, F, realize=realize)(ts))
        assert _rel(Y[0], V0) < 1e-10 and _rel(Y[1], 1e-60 * V1) < 1e-10
    Y = np.asarray(ji.Interpolator(V0, 1e-100 * V1, F)(ts))
    assert _rel(Y[0], V0) < 1e-10 and _rel(Y[1], 1e-100 * V1) < 1e-10
    with pytest.raises(eqx.EquinoxRuntimeError, match="sparse direct solve failed"):
        jax.block_until_ready(ji.Interpolator(V0, 1e-100 * V1, F, realize="arap")(ts))
    # the host factorization's own error (the backend's message: "Matrix is not positive
    # definite!" from CHOLMOD; a ValueError or a jax.errors.JaxRuntimeError, by dispatch)
    with pytest.raises((ValueError, RuntimeError)):
        jax.block_until_ready(ji.Interpolator(V0, 1e-100 * V1, F, realize="bff")(ts))


def test_extreme_coordinates_under_jit():
    # Traced V0, V1: the run-time orientation check and the frame work in working units too.
    V0, V1, F = disk_pair()
    frame = eqx.filter_jit(lambda a, b: ji.interpolate(a, b, F, 0.5))
    for scale in (1e-250, 1e250):
        Y = np.asarray(frame(jnp.asarray(scale * V0), jnp.asarray(scale * V1)))
        assert _rel(Y / scale, _unit_frames("lscm")[1]) < 1e-10


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.float16])
def test_power_of_two_scale_against_numpy_frexp(dtype):
    # `2^(e - 1)` for `max|x| = m 2^e`, m in [1/2, 1), from NumPy's frexp, on normal magnitudes
    # over the whole range of the dtype; scale 1 for zero, infinities and NaN. A subnormal gets
    # frexp's power where the platform keeps subnormals, and 1 where it flushes them to zero (as
    # XLA's CPU backend does).
    from jaxinterp.geometry._scale import power_of_two_scale

    info = np.finfo(dtype)
    rng = np.random.default_rng(5)
    exponents = rng.uniform(np.log10(info.smallest_normal), np.log10(info.max), 3000)
    x = np.concatenate([rng.choice([-1, 1], 3000) * 10.0**exponents, [1.0, 1.5, 2.0]])
    x = np.concatenate([x.astype(dtype), [info.smallest_normal, info.max]])
    x = x[np.isfinite(x) & (np.abs(x) >= info.smallest_normal)]
    scale = lambda x: np.ldexp(np.ones_like(x), np.frexp(np.abs(x))[1] - 1)
    got = np.asarray(jax.vmap(power_of_two_scale)(jnp.asarray(x)))
    assert got.dtype == dtype and np.array_equal(got, scale(x))
    specials = jnp.asarray([0.0, -0.0, np.inf, -np.inf, np.nan], dtype=dtype)
    assert np.array_equal(np.asarray(jax.vmap(power_of_two_scale)(specials)), np.ones(5, dtype))
    tiny = np.asarray([info.smallest_subnormal, info.smallest_normal / 3], dtype=dtype)
    got = np.asarray(jax.vmap(power_of_two_scale)(jnp.asarray(tiny)))
    assert np.array_equal(got, scale(tiny)) or np.array_equal(got, np.ones(2, dtype)), got
    rows = rng.standard_normal((4, 3)).astype(dtype)
    by_row = scale(np.abs(rows).max(1, keepdims=True))
    assert np.array_equal(np.asarray(power_of_two_scale(jnp.asarray(rows), axis=1)), by_row)
