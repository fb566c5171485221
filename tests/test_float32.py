"""float32 (JAX's default, without `jax_enable_x64`): every realization that supports it
(`AbstractRealization.supports_float32`: LSCM, Baxter, BFF and CETM with the host solver) gives
frames within 1e-4 of the float64 frame, relative to the bounding-box diagonal, and gradients
within 1e-3 relative, with log blending on a 300-face figure and on the coarse horse pair. The
float32 side runs in one subprocess per mesh (x64 is a process-wide switch; this process runs in
float64). Local/Global (ARAP, AEAP) and `CG` are refused in float32 at construction
(`tests/test_nothing_silent.py::test_float32_is_refused_where_it_cannot_serve`)."""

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
REALIZATIONS = ("lscm", "baxter", "bff", "cetm")
#: `realization:blend` per mesh.
CONFIGS = {name: [f"{r}:log" for r in REALIZATIONS] for name in ("figure", "horse")}

SCRIPT = textwrap.dedent(
    """
    import json, sys, numpy as np, jax, jax.numpy as jnp, jaxinterp as ji
    assert not jax.config.read("jax_enable_x64")
    V0, V1, F, W = (np.load(sys.argv[1])[k] for k in ("V0", "V1", "F", "W"))
    ts = jnp.asarray(json.loads(sys.argv[3]), dtype=jnp.float32)
    W = jnp.asarray(W, dtype=jnp.float32)
    out = {}
    for config in sys.argv[2].split(","):
        realize, blend = config.split(":")
        interp = ji.Interpolator(V0, V1, F, blend=blend, realize=realize)
        def loss(t):
            X = interp(t)
            return jnp.sum(W * X), X
        (_, X), grad = jax.value_and_grad(loss, has_aux=True)(ts)
        assert X.dtype == jnp.float32, X.dtype
        out[config] = {"frames": np.asarray(X).tolist(), "grad": np.asarray(grad).tolist()}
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
    import jax
    import jax.numpy as jnp

    V0, V1, F = _pair(name)
    W = np.random.default_rng(3).normal(size=V0.shape)
    np.savez(tmp_path / "pair.npz", V0=V0, V1=V1, F=F, W=W)
    configs = CONFIGS[name]
    env = dict(os.environ, JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu")
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "pair.npz"), ",".join(configs),
         json.dumps(TS)],
        capture_output=True, text=True, env=env, timeout=1200,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    diagonal = meshes.bbox_diagonal(V0)
    errors = {}
    for config in configs:
        realize, blend = config.split(":")
        interp = ji.Interpolator(V0, V1, F, blend=blend, realize=realize)

        def loss(t, interp=interp):
            X = interp(t)
            return jnp.sum(jnp.asarray(W) * X), X

        (_, X64), grad64 = jax.value_and_grad(loss, has_aux=True)(np.asarray(TS))
        X32 = np.asarray(result[config]["frames"])
        grad32 = np.asarray(result[config]["grad"])
        frame_error = np.abs(X32 - np.asarray(X64)).max() / diagonal
        grad_error = np.max(np.abs(grad32 - grad64) / np.abs(grad64))
        errors[config] = (frame_error, grad_error)
    print({k: f"frame {f:.1e}, gradient {g:.1e}" for k, (f, g) in errors.items()})
    assert all(f <= 1e-4 for f, _ in errors.values()), errors
    assert all(g <= 1e-3 for _, g in errors.values()), errors
