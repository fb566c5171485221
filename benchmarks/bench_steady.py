"""Steady frame times: single frames and batches of 8, CPU-time medians (ms), after warm-up.

    python benchmarks/bench_steady.py lscm,arap 1000

Run it with `PYTHONPATH=<package root>` for each revision to compare, interleaved, in the same
session: the machine is shared and noisy, so only same-run ratios mean much.
"""

import json
import sys
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
import jaxinterp as ji  # noqa: E402

mesh = ji.demo_mesh("figure", int(sys.argv[2]))
V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
V1 = np.asarray(ji.deform.tutte(V0, F))
out = {"faces": len(F)}
for realize in sys.argv[1].split(","):
    interp = ji.Interpolator(V0, V1, F, realize=realize)
    interp(0.5)
    interp(np.linspace(0, 1, 8))
    ts = np.random.default_rng(0).uniform(0.1, 0.9, 41)
    one, batch = [], []
    for t in ts:
        s = time.process_time()
        np.asarray(interp(float(t)))
        one.append(time.process_time() - s)
    for t in ts[:15]:
        s = time.process_time()
        np.asarray(interp(np.linspace(0, t, 8)))
        batch.append(time.process_time() - s)
    out[realize] = (float(np.median(one)) * 1e3, float(np.median(batch)) * 1e3)
print(json.dumps(out))
