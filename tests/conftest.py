"""Shared test set-up: float64, strict dtype promotion, the named meshes, one persistent
compilation cache for every process of the session (in a temporary folder, never the user's), the
session-wide interpolators that more than one test file needs (compiled once, not per file),
`run_cli` (a command-line run in this process), and the order in which the files are run."""

import contextlib
import functools
import io
import os
import pathlib
import shutil
import subprocess
import tempfile
from unittest import mock

# The tests compile far more than they compute (small meshes): XLA's CPU backend at optimization
# level 0 compiles the same programs into less optimized machine code about 1.5 times faster, and
# its element-wise emitters (instead of the MLIR fusion emitters) take about 40 % less compile time
# again (docs/performance.md). Set before JAX starts; the command-line subprocesses inherit them.
os.environ["XLA_FLAGS"] = " ".join(
    [
        os.environ.get("XLA_FLAGS", ""),
        "--xla_backend_optimization_level=0",
        "--xla_cpu_use_fusion_emitters=false",
    ]
).strip()

import jax  # noqa: E402
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")


def pytest_configure(config):
    # One persistent compilation cache for the session (`jaxinterp._cache`), in a temporary
    # folder, never the user's. The controller (or the only process, without xdist) makes it;
    # the xdist workers and every subprocess (the command line, the notebooks' kernels) inherit
    # it through the environment (JAX reads `JAX_COMPILATION_CACHE_DIR` at import), so a
    # program compiled in one process is loaded by the others: the frames of a mesh that test
    # files on both workers use, or the notebooks' (docs/performance.md, "The test suite").
    if "PYTEST_XDIST_WORKER" not in os.environ:
        config._jaxinterp_cache = folder = tempfile.mkdtemp(prefix="jaxinterp-xla-")
        os.environ["JAXINTERP_CACHE_DIR"] = folder
        os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
        os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
        os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"
    from jaxinterp import use_compilation_cache

    use_compilation_cache(os.environ["JAXINTERP_CACHE_DIR"])


def pytest_unconfigure(config):
    shutil.rmtree(getattr(config, "_jaxinterp_cache", ""), ignore_errors=True)


DATA = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "data"


def data_path(*parts: str) -> pathlib.Path:
    """Path into `../shared/data`; skips the test with a reason when it is absent."""
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real test data not found at {path} (the shared/ folder is absent)")
    return path


def run_cli(*args, cwd) -> subprocess.CompletedProcess:
    """`jaxinterp ARGS` run in the folder `cwd` through `jaxinterp._cli._main.main`, in this
    process: its exit status, stdout and stderr, as `subprocess.run` returns them for a process
    of its own. The run shares this process's compiled programs (no JAX start-up, no compilation
    of a program compiled before); it runs with JAX's standard dtype promotion, as a process of
    its own would, and keeps the session's compilation cache (`tests/test_cache.py` checks that
    the command line switches the user's on)."""
    import jax

    from jaxinterp._cli._main import main

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        os.chdir(cwd)
        with (
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
            jax.numpy_dtype_promotion("standard"),
            mock.patch("jaxinterp._cache.use_compilation_cache"),
        ):
            code = main(argv)
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


HORSE_TS = (0.0, 0.25, 0.5, 0.75, 1.0)


@pytest.fixture(scope="session")
def horse_log():
    """`horse_log(realize) -> (interp, frames)`: the coarse horse pair's log-blend interpolator
    with the realization `realize` and its frames at `HORSE_TS` (one batched call), built on
    first use and shared by every test file of the session (`test_edge_lengths.py`,
    `test_cetm.py`)."""
    import jax.numpy as jnp
    import meshes

    from jaxinterp import Interpolator

    V0, V1, F = meshes.real("horse")

    @functools.cache
    def build(realize: str):
        interp = Interpolator(V0, V1, F, blend="log", realize=realize)
        return interp, interp.solve(jnp.asarray(HORSE_TS))

    return build


# The test files in decreasing order of their run time (measured on the 2-core machine:
# docs/performance.md, "The test suite"). `run.sh` runs them with `--dist loadfile
# --no-loadscope-reorder`: each file on one worker, handed out in this order, so that the longest
# start first and the two workers finish together (xdist's own order, by number of tests, left
# the few-test files with subprocesses for the end). Files not listed follow, in collection order.
LONGEST_FIRST = (
    "test_local_global.py",
    "test_notebooks.py",
    "test_gradient_matrix.py",
    "test_interpolate.py",
    "test_float32.py",
    "test_padding.py",
    "test_optimistix.py",
    "test_edge_lengths.py",
    "test_nothing_silent.py",
    "test_pose_blend.py",
    "test_pose_ik.py",
    "test_deform_arap.py",
    "test_cli_resume.py",
    "test_sharding.py",
    "test_cache.py",
    "test_memory.py",
    "test_baxter.py",
    "test_scale.py",
    "test_programs.py",
    "test_properties.py",
    "test_flatten.py",
    "test_mesh_limits.py",
    "test_lscm.py",
    "test_host_solve.py",
    "test_cli_hostile.py",
    "test_extrapolation.py",
    "test_cli.py",
    "test_blend.py",
    "test_keyframes.py",
    "test_demo.py",
    "test_cli_animate.py",
    "test_laplacian.py",
    "test_cli_errors.py",
    "test_cetm.py",
    "test_implicit.py",
    "test_distortion.py",
    "test_interrupts.py",
)


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(session, config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: a file's own order
