"""Shared test set-up: float64, strict dtype promotion, the named meshes, and one compilation
cache for the command-line runs of the session (in a temporary folder, never the user's)."""

import os
import pathlib
import shutil
import tempfile

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")


def pytest_configure(config):
    # The CLI subprocesses share compiled programs through it (`jaxinterp._cache`).
    config._jaxinterp_cache = tempfile.mkdtemp(prefix="jaxinterp-xla-")
    os.environ["JAXINTERP_CACHE_DIR"] = config._jaxinterp_cache


def pytest_unconfigure(config):
    shutil.rmtree(getattr(config, "_jaxinterp_cache", ""), ignore_errors=True)


DATA = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "data"


def data_path(*parts: str) -> pathlib.Path:
    """Path into `../shared/data`; skips the test with a reason when it is absent."""
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real test data not found at {path} (the shared/ folder is absent)")
    return path


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
