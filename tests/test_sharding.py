"""Frames sharded over several devices (`interp(ts, devices="all")`) equal the one-device frames.

Run in one fresh process with `XLA_FLAGS=--xla_force_host_platform_device_count=2` (the device
count is fixed when JAX starts), every case in it. The host solver's callbacks on several CPU
devices deadlock (seen for LSCM at 10k faces, and for Local/Global at 2k even with
`jax_cpu_enable_async_dispatch` off), so the library refuses that combination; the pure-JAX `CG`
path is sharded.
"""

import json
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    import jaxinterp as ji

    assert len(jax.devices()) == 2, jax.devices()
    for case in sys.argv[1:]:
        name, n_faces = case.split(":")
        mesh = ji.demo_mesh("blob", n_faces=int(n_faces))
        V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        V1 = ji.deform.tutte(V0, F)
        realize = {
            "lscm": ji.LSCM(),
            "arap": ji.LocalGlobal(),
            "lscm-cg": ji.LSCM(solver=ji.CG(rtol=1e-12)),
            "arap-cg": ji.LocalGlobal(solver=ji.CG(rtol=1e-13)),
        }[name]
        interp = ji.Interpolator(V0, V1, F, "log", realize)
        ts = jnp.linspace(0.1, 0.9, 5)  # odd: padded to a multiple of the device count
        try:
            two = interp(ts, devices="all")
        except ValueError as err:
            print("RESULT " + json.dumps({"case": case, "error": str(err)}))
            continue
        one = interp(ts)
        scale = float(jnp.max(jnp.abs(one)))
        diff = float(jnp.max(jnp.abs(one - two))) / scale
        print("RESULT " + json.dumps({"case": case, "diff": diff, "shape": list(two.shape)}))
    """
)

CASES = {"lscm-cg": 1_000, "arap-cg": 300, "lscm": 200}


@pytest.fixture(scope="module")
def results() -> dict:
    """`{realize: result}` for every case of `CASES`, from one process with two CPU devices."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    cases = [f"{name}:{n}" for name, n in CASES.items()]
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, *cases],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    out = [json.loads(line[len("RESULT ") :]) for line in lines]
    assert [r["case"] for r in out] == cases, proc.stdout
    return {case.split(":")[0]: r for case, r in zip(cases, out, strict=True)}


@pytest.mark.parametrize("realize", ["lscm-cg", "arap-cg"])
def test_sharded_frames_equal_one_device(results, realize):
    out = results[realize]
    assert "error" not in out, out
    assert out["shape"][0] == 5
    assert out["diff"] <= 1e-9, out


def test_host_solver_on_several_cpu_devices_is_refused(results):
    out = results["lscm"]
    assert "deadlocks" in out["error"] and "solver=jaxinterp.CG()" in out["error"]
