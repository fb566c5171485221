"""Shared test set-up: float64, strict dtype promotion, and the named meshes."""

import pathlib

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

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
