"""Meshes at the limits of what the interpolator accepts: a target flipped under `jit` (refused
at run time), near-degenerate slivers (accepted, less accurate, then refused loudly), and meshes
with holes (supported by every realization but BFF).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest
from meshes import disk_pair, rel_to_extent as _rel

import jaxinterp as ji


def test_flipped_target_under_jit_raises_at_run_time():
    V0, V1, F = disk_pair()
    V1 = V1.copy()
    V1[0] = V1[0] + 3 * (V1[1] - V1[0])  # the centre pushed across the first ring
    assert np.any(meshes.signed_areas(V1, F) < 0)
    frame = eqx.filter_jit(lambda a, b: ji.interpolate(a, b, F, 0.5))
    with pytest.raises(eqx.EquinoxRuntimeError, match="flipped or degenerate in V1"):
        jax.block_until_ready(frame(jnp.asarray(V0), jnp.asarray(V1)))


def _sliver(ratio: float):
    """`meshes.sliver` with the thin row's height/width ratio `ratio`: 8 needle faces."""
    dx = 0.25
    h = dx * ratio
    ys = np.array([0.0, 0.25, 0.25 + h, 0.5 + h, 0.75 + h, 1.0 + h])
    V0, F = meshes._grid(np.arange(5) * dx, ys)
    return V0, meshes.smooth_deformation(V0, F, strength=0.5), F


def test_near_degenerate_slivers_lose_accuracy_then_fail_loudly():
    # h / l = 1e-8: accepted; the ends are still met, to about the sliver ratio
    V0, V1, F = _sliver(1e-8)
    ends = np.asarray(ji.Interpolator(V0, V1, F)(jnp.asarray([0.0, 1.0])))
    assert _rel(ends[0], V0) < 1e-6 and _rel(ends[1], V1) < 1e-6
    # h / l = 1e-11 (still above the degeneracy threshold 1e-12): the solve fails at run time
    V0, V1, F = _sliver(1e-11)
    with pytest.raises(eqx.EquinoxRuntimeError, match="sparse direct solve failed"):
        jax.block_until_ready(ji.Interpolator(V0, V1, F)(jnp.asarray([0.0, 1.0])))


def _annulus(n: int = 10):
    """A two-ring annulus (4n faces; the middle circle interior): two boundary loops."""
    theta = 2 * np.pi * np.arange(n) / n
    rings = [r * np.stack([np.cos(theta + k * np.pi / n), np.sin(theta + k * np.pi / n)], 1)
             for k, r in enumerate((0.5, 0.75, 1.0))]  # fmt: skip
    V = np.concatenate(rings)
    i, j = np.arange(n), (np.arange(n) + 1) % n
    F = np.concatenate(
        [np.concatenate([np.stack([k * n + i, (k + 1) * n + i, k * n + j], 1),
                         np.stack([k * n + j, (k + 1) * n + i, (k + 1) * n + j], 1)])
         for k in range(2)]
    )  # fmt: skip
    V, F = ji.validate_mesh(V, F)
    return V, meshes.smooth_deformation(V, F, strength=0.5), F


@pytest.mark.parametrize("realize", ["lscm", "arap", "baxter", "cetm"])
def test_meshes_with_holes_are_supported(realize):
    # BFF refuses them (tests/test_edge_lengths.py::test_bff_refuses_holes). AEAP is the same
    # Local/Global code as ARAP (not repeated here, one more compilation): it handles holes, but
    # converges slowly on this annulus (about 3900 iterations, past the default max_steps=1000,
    # which raises): equiareal maps are a large family, so its minimum is flat.
    V0, V1, F = _annulus()
    assert len(ji.mesh_topology(F, len(V0)).boundary_loops) == 2
    X = np.asarray(ji.Interpolator(V0, V1, F, realize=realize)(jnp.asarray([0.0, 0.5, 1.0])))
    assert np.all(np.isfinite(X))
    assert _rel(X[0], V0) < 1e-8 and _rel(X[2], V1) < 1e-8
    assert not np.any(np.asarray(ji.flipped_faces(X[1], F)))
