"""float32 (JAX's default, without `jax_enable_x64`): the realizations that support it
(`AbstractRealization.supports_float32`) give frames within 1e-4 of the float64 frame, relative to
the bounding-box diagonal, and gradients within 1e-3 relative. The float32 side runs in a
subprocess (x64 is a process-wide switch; this process runs in float64)."""

import json
import os
import subprocess
import sys
import textwrap

import meshes
import numpy as np
import pytest
from conftest import data_path

import jaxinterp as ji

TS = [0.0, 0.3, 0.7, 1.0]
REALIZATIONS = ("lscm", "baxter")

SCRIPT = textwrap.dedent(
    """
    import json, sys, numpy as np, jax, jax.numpy as jnp, jaxinterp as ji
    assert not jax.config.read("jax_enable_x64")
    V0, V1, F, W = (np.load(sys.argv[1])[k] for k in ("V0", "V1", "F", "W"))
    out = {}
    for realize in sys.argv[2].split(","):
        interp = ji.Interpolator(V0, V1, F, realize=realize)
        X = interp(jnp.asarray(json.loads(sys.argv[3]), dtype=jnp.float32))
        assert X.dtype == jnp.float32, X.dtype
        loss = lambda t: jnp.sum(jnp.asarray(W, dtype=jnp.float32) * interp(t))
        out[realize] = {"frames": np.asarray(X).tolist(), "grad": float(jax.grad(loss)(0.4))}
    print(json.dumps(out))
    """
)


def _pair(name):
    if name == "horse":
        V0 = ji.load_mesh(data_path("pairs", "coarse", "horse_rest.obj"))
        V1 = ji.load_mesh(data_path("pairs", "coarse", "horse_deformed.obj"))
        return V0.vertices, V1.vertices, V0.faces
    mesh = ji.demo_mesh("figure", 300)
    V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    return V0, np.asarray(ji.deform.tutte(V0, F)), F


@pytest.mark.parametrize("name", ["figure", "horse"])
def test_float32_frames_and_gradients_match_float64(name, tmp_path):
    V0, V1, F = _pair(name)
    W = np.random.default_rng(3).normal(size=V0.shape)
    np.savez(tmp_path / "pair.npz", V0=V0, V1=V1, F=F, W=W)
    env = dict(os.environ, JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu")
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "pair.npz"), ",".join(REALIZATIONS),
         json.dumps(TS)],
        capture_output=True, text=True, env=env, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    diagonal = meshes.bbox_diagonal(V0)
    import jax
    import jax.numpy as jnp

    for realize in REALIZATIONS:
        interp = ji.Interpolator(V0, V1, F, realize=realize)
        X64 = np.asarray(interp(np.asarray(TS)))
        X32 = np.asarray(result[realize]["frames"])
        assert np.abs(X32 - X64).max() <= 1e-4 * diagonal, realize
        grad64 = float(jax.grad(lambda t, i=interp: jnp.sum(jnp.asarray(W) * i(t)))(0.4))
        assert result[realize]["grad"] == pytest.approx(grad64, rel=1e-3), realize
