"""The memory model (`solve._memory`): estimates, the check against the available memory, and
(opt-in, `JAXINTERP_SCALE_TEST=1`) a 100k-face interpolation whose peak RSS is measured."""

import json
import math
import os
import pathlib
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import meshes
import pytest

import jaxinterp as ji
from jaxinterp.realize import realization
from jaxinterp.solve._memory import (
    CALIBRATION,
    ENV_LIMIT,
    MODELS,
    InsufficientMemoryError,
    available_memory,
    check_interpolation_memory,
    check_memory,
    estimate_memory,
    memory_limit,
)

REALIZATIONS = tuple(MODELS)  # the calibrated models: one per built-in realization (and mode)


@pytest.mark.parametrize("case", CALIBRATION, ids=lambda c: f"{c[0]}-{c[2]}-{c[3]}x{c[4]}")
def test_reproduces_its_calibration(case):
    # never more than 10% under a measured peak (a refusal must not let through a run that does
    # not fit), and at most 20% over it
    realize, n_vertices, n_faces, n_frames, batch, measured = case
    estimate = estimate_memory(n_vertices, n_faces, realize, n_frames, batch=batch)
    assert 0.9 * measured <= estimate <= 1.2 * measured


def test_the_calibration_spans_the_sizes_and_the_realizations():
    # single frames from 10k to 1M faces for LSCM, batches of 8 and frames one call after
    # another; every model has single frames at 10k, 100k and 300k faces and a batch of 8
    lscm = {(c[2] // 10_000, c[3], c[4]) for c in CALIBRATION if c[0] == "lscm"}
    assert {(1, 1, 1), (10, 1, 1), (30, 1, 1), (100, 1, 1), (10, 8, 8), (30, 8, 8)} <= lscm
    assert {(10, 8, 1), (30, 8, 1)} <= lscm
    for name in ("lscm", "arap", "baxter", "bff", "cetm"):
        sizes = {c[2] // 10_000 for c in CALIBRATION if c[0] == name and c[3] == 1}
        assert {1, 10, 30} <= sizes, name
        assert any(c[0] == name and c[4] == 8 for c in CALIBRATION), name


def test_the_factors_fill_in_grows_faster_than_the_mesh():
    # per face, a frame costs more on a larger mesh (the O(n log n) fill-in of the factors), so
    # a model fitted at 100k faces does not under-estimate 1M faces (the 4.3 GB peak of a 1M-face
    # LSCM frame that the linear model put at 2.6 GB)
    est = {n: estimate_memory(n // 2, n, "lscm") for n in (10**4, 10**5, 10**6, 10**7)}
    marginal = [(est[10 * n] - est[n]) / (9 * n) for n in (10**4, 10**5, 10**6)]  # per face
    assert marginal[0] < marginal[1] < marginal[2]
    one_m = next(c for c in CALIBRATION if c[0] == "lscm" and c[2] > 900_000 and c[3] == 1)
    assert estimate_memory(one_m[1], one_m[2], "lscm") >= one_m[5] > 3.5e9


@pytest.mark.parametrize("realize", REALIZATIONS)
def test_grows_with_the_mesh_and_the_frames(realize):
    small = estimate_memory(5_000, 10_000, realize)
    big = estimate_memory(50_000, 100_000, realize)
    assert 100e6 < small < big < 2e9
    assert estimate_memory(50_000, 100_000, realize, 8) > big  # batched frames cost more
    # frames solved one call after another keep their factorizations in the host cache
    assert estimate_memory(50_000, 100_000, realize, 8, batch=1) >= big
    assert estimate_memory(50_000, 100_000, realize, 8, batch=1) <= estimate_memory(
        50_000, 100_000, realize, 8
    )


def test_the_factor_cache_is_bounded_in_long_runs():
    # 256 frames of LSCM at 100k faces, one at a time: the host keeps the factors of the last 8
    # (solve._host_solve.RETAIN per sparsity pattern), refactoring the oldest for a new frame.
    long_run = estimate_memory(51_117, 100_890, "lscm", 256, batch=1)
    assert long_run == estimate_memory(51_117, 100_890, "lscm", 8, batch=1)
    assert estimate_memory(51_117, 100_890, "lscm", 4, batch=1) < long_run < 1.5e9
    one_factor = ji.LSCM(solver=ji.Cholesky(cache_size=1))  # keeps one frame's factors
    assert estimate_memory(51_117, 100_890, one_factor, 256, batch=1) == estimate_memory(
        51_117, 100_890, "lscm", 1
    )
    # CG keeps no factorizations
    cg = ji.LSCM(solver=ji.CG())
    assert estimate_memory(51_117, 100_890, cg, 256, batch=1) == estimate_memory(
        51_117, 100_890, cg, 1
    )
    # a realization object is modelled like its name
    assert estimate_memory(100, 150, ji.LocalGlobal(mode="aeap")) == estimate_memory(
        100, 150, "aeap"
    )


@pytest.mark.parametrize("name", REALIZATIONS)
def test_each_built_in_realization_declares_its_model(name):
    # the realization of that name (default options: the host solver on the CPU) declares the
    # model fitted to its measurements, and its solvers' factor cache is the default one
    realize = realization(name)
    assert realize.memory_model() is MODELS[name]
    assert estimate_memory(51_117, 100_890, realize, 12, batch=1) == estimate_memory(
        51_117, 100_890, name, 12, batch=1
    )


def test_the_factor_cache_is_read_from_the_solvers():
    # CETM: about 10 factorizations a frame; with cache_size=20 the factors of 2 frames stay
    cholesky = ji.Cholesky(cache_size=20)  # (each Cholesky owns its host solver)
    cetm = ji.CETM(newton_solver=ji.CG(), solver=cholesky)
    assert cetm.solvers() == (ji.CG(), cholesky)
    m, n = MODELS["cetm"], max(100_890, 2 * 51_117)  # n = max(F, 2 V)
    one_frame = n * (m.per_face + m.per_face_log * math.log2(n))
    expected = int(m.fixed + one_frame + n * m.factors * (2 - 1))
    assert estimate_memory(51_117, 100_890, cetm, 256, batch=1) == expected
    assert ji.LSCM(solver=ji.CG()).solvers() == (ji.CG(),)
    local_global = ji.LocalGlobal()
    assert local_global.solvers() == (local_global.solver,)


def test_check_memory_refuses_what_does_not_fit():
    needed = estimate_memory(51_117, 100_890, "lscm", 16)
    check_memory(needed, available=needed + 1)  # fits: no error
    with pytest.raises(InsufficientMemoryError) as info:
        check_memory(needed, available=10**8, what="LSCM of 100890 faces, 16 frames")
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, MemoryError)
    assert err.needed == needed and err.available == 10**8
    message = str(err)
    assert "(LSCM of 100890 faces, 16 frames)" in message
    assert f"needs about {needed / 1e9:.3g} GB of memory, more than the 0.1 GB available" in (
        message
    )
    assert "cache_size=1" in message  # says what to do about it


def test_available_memory_is_the_free_physical_memory():
    free = available_memory()
    assert isinstance(free, int) and free > 0
    assert free <= os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    check_memory(1, available=None)  # one byte always fits
    meminfo = pathlib.Path("/proc/meminfo")
    if meminfo.exists():  # Linux: MemAvailable (free + reclaimable), not only the free pages
        kb = next(
            int(line.split()[1])
            for line in meminfo.read_text().splitlines()
            if line.startswith("MemAvailable:")
        )
        assert abs(free - kb * 1024) < 0.05 * kb * 1024  # read a moment apart


# ------------------------------------------------------------------------------------------------
# The check wired into the library and the command line


@pytest.mark.parametrize(
    "value, expected",
    [
        ("", None),
        ("2G", 2 * 1024**3),
        ("512M", 512 * 1024**2),
        ("64KiB", 64 * 1024),
        ("10mb", 10 * 1024**2),
        ("1.5e9", 1_500_000_000),
        ("1500000000", 1_500_000_000),
        ("off", -1),
        ("OFF", -1),
    ],
)
def test_memory_limit_from_the_environment(monkeypatch, value, expected):
    monkeypatch.setenv(ENV_LIMIT, value)
    assert memory_limit() == expected


def test_malformed_memory_limit_is_refused(monkeypatch):
    monkeypatch.setenv(ENV_LIMIT, "lots")
    with pytest.raises(ValueError, match=r"JAXINTERP_MEMORY_LIMIT='lots' is not a memory size"):
        memory_limit()


def _pair():
    V, F = meshes.disk(3)
    return V, meshes.smooth_deformation(V, F), F


def test_interpolator_refuses_a_mesh_too_large_for_the_memory(monkeypatch):
    V0, V1, F = _pair()
    needed = estimate_memory(len(V0), len(F), ji.LSCM())
    monkeypatch.setenv(ENV_LIMIT, "10M")
    with pytest.raises(InsufficientMemoryError) as info:
        ji.Interpolator(V0, V1, F)
    err = info.value
    assert err.needed == needed and err.available == 10 * 1024**2
    assert str(err).startswith(
        f"the interpolation (lscm of {len(F)} faces and {len(V0)} vertices, 1 frame) needs about"
        f" {needed / 1e9:.3g} GB of memory, more than the 0.0105 GB available"
        " (JAXINTERP_MEMORY_LIMIT=10M)"
    )
    assert "check_memory=False" in str(err) and "JAXINTERP_MEMORY_LIMIT=off" in str(err)
    with pytest.raises(InsufficientMemoryError):  # the one-off form too
        ji.interpolate(V0, V1, F, 0.5)
    # the two ways to skip the check
    ji.Interpolator(V0, V1, F, check_memory=False)
    monkeypatch.setenv(ENV_LIMIT, "off")
    ji.Interpolator(V0, V1, F)


def test_a_batch_too_large_for_the_memory_is_refused_before_solving(monkeypatch):
    V0, V1, F = _pair()
    one = estimate_memory(len(V0), len(F), ji.LSCM())
    many = estimate_memory(len(V0), len(F), ji.LSCM(), 64)
    assert many > one + 10**6
    monkeypatch.setenv(ENV_LIMIT, str(one + 10**6))  # room for one frame, not for 64 at once
    interp = ji.Interpolator(V0, V1, F)
    ts = jnp.linspace(0.0, 1.0, 64)
    with pytest.raises(
        InsufficientMemoryError,
        match=rf"\(lscm of {len(F)} faces and {len(V0)} vertices, 64 frames\) needs about"
        rf" {many / 1e9:.3g} GB",
    ):
        interp(ts)
    assert interp(jnp.asarray([0.25, 0.75])).shape == (2, *V0.shape)  # small batches still run
    monkeypatch.delenv(ENV_LIMIT)
    assert interp(ts).shape == (64, *V0.shape)  # normal runs are unaffected


def test_check_interpolation_memory_skips_what_it_cannot_model():
    class Custom(ji.AbstractRealization):
        pass

    assert check_interpolation_memory(100, 150, Custom(), available=1) is None
    assert check_interpolation_memory(100, 150, "lscm", available=10**12) == estimate_memory(
        100, 150, "lscm"
    )
    with pytest.raises(InsufficientMemoryError, match=r"\(bff of 150 faces and 100 vertices, 8"
                       r" frames, 2 per call\)"):  # fmt: skip
        check_interpolation_memory(100, 150, "bff", 8, batch=2, available=1)


def test_cli_refuses_a_mesh_too_large_for_the_memory(tmp_path):
    V0, V1, F = _pair()
    ji.save_mesh(tmp_path / "a.obj", V0, F)
    ji.save_mesh(tmp_path / "b.obj", V1, F)
    cli = [sys.executable, "-m", "jaxinterp._cli", "interpolate", "a.obj", "b.obj", "--out", "o"]
    env = dict(os.environ, JAXINTERP_MEMORY_LIMIT="10M")
    proc = subprocess.run(
        [*cli, "--frames", "16", "--realize", "arap"], cwd=tmp_path, env=env,
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    # the whole run: 16 frames, 8 per call (the default --batch), ARAP's default options here,
    # and the command line's own per-frame records
    from jaxinterp._cli._run import CLI_FRAME_BYTES

    extra = 16 * (CLI_FRAME_BYTES + 4 * 16 * len(V0) + 17 * len(F))
    needed = estimate_memory(len(V0), len(F), "arap", 16, batch=8) + extra
    assert lines[0].startswith(
        f"jaxinterp: error: the interpolation (arap of {len(F)} faces and {len(V0)} vertices, 16"
        f" frames, 8 per call) needs about {needed / 1e9:.3g} GB of memory, more than the 0.0105"
        " GB available (JAXINTERP_MEMORY_LIMIT=10M)"
    )
    # what to do about it, in options of the command line (which cannot set a solver's cache)
    assert "cache_size" not in lines[0] and "check_memory" not in lines[0]
    assert "fewer frames per call (--batch 4, or --batch 1), fewer frames" in lines[0]
    cheapest = min(MODELS, key=lambda m: estimate_memory(len(V0), len(F), m, 16, batch=8))
    assert f"(--realize {cheapest}: about" in lines[0] and "JAXINTERP_MEMORY_LIMIT=off" in lines[0]
    assert not (tmp_path / "o").exists()  # refused before anything was written
    # the check can be turned off; then the run completes as usual
    env[ENV_LIMIT] = "off"
    proc = subprocess.run(
        [*cli, "--frames", "3", "--realize", "lscm", "--no-figures", "--no-animation"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (tmp_path / "o").glob("frame_*")) == [
        "frame_000.obj", "frame_001.obj", "frame_002.obj"
    ]  # fmt: skip


@pytest.mark.parametrize(
    "args, match",
    [
        ((2, 1, "lscm"), "at least 3 vertices"),
        ((100, 150, "nope"), "realize must be one of"),
        ((100, 150, "lscm", 0), "n_frames must be at least 1"),
    ],
)
def test_bad_arguments(args, match):
    with pytest.raises(ValueError, match=match):
        estimate_memory(*args)
    with pytest.raises(ValueError, match="batch must be at least 1"):
        estimate_memory(100, 150, "lscm", 2, batch=0)


SCALE_SCRIPT = textwrap.dedent(
    """
    import json, pathlib, resource, sys, time
    import jax, numpy as np
    jax.config.update("jax_enable_x64", True)
    import jaxinterp as ji

    def peak_rss():
        # Linux: a process started by fork + exec inherits its parent's ru_maxrss (a big pytest
        # process hides the child's own peak); VmHWM is the peak of this process's own memory.
        status = pathlib.Path("/proc/self/status")
        if status.exists():
            for line in status.read_text().splitlines():
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    data = np.load(sys.argv[1])
    V0, V1, F = data["V0"], data["V1"], data["F"]
    base = peak_rss()
    start = time.perf_counter()
    X = np.asarray(ji.Interpolator(V0, V1, F, realize="lscm")(0.5))
    seconds = time.perf_counter() - start
    peak = peak_rss()
    print(json.dumps({"V": len(V0), "F": len(F), "base": base, "peak": peak,
                      "seconds": seconds, "finite": bool(np.isfinite(X).all())}))
    """
)


@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("JAXINTERP_SCALE_TEST") != "1",
    reason="a 100k-face interpolation (~30 s): set JAXINTERP_SCALE_TEST=1",
)
def test_100k_faces_lscm_peak_rss(tmp_path):
    """LSCM with the default solver on ~100k faces completes; its peak RSS (measured in a fresh
    process: VmHWM, or `resource.getrusage` off Linux) is within the model's reach and well under
    2 GB."""
    import numpy as np

    mesh = ji.demo_mesh("figure", 100_000)
    V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    np.savez(tmp_path / "mesh.npz", V0=V0, V1=ji.deform.tutte(V0, F), F=F)
    proc = subprocess.run(
        [sys.executable, "-c", SCALE_SCRIPT, str(tmp_path / "mesh.npz")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    print(result)
    assert result["finite"] and result["F"] > 95_000
    growth = result["peak"] - result["base"]
    estimate = estimate_memory(result["V"], result["F"], "lscm")
    assert 0.7 * growth <= estimate <= 1.4 * growth
    assert result["peak"] < 2e9
