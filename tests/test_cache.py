"""The persistent compilation cache (`jaxinterp._cache`): where it lives, how it is moved or
turned off, and that a command-line run fills it (each check in a subprocess: the cache is a
process-wide JAX option)."""

import pathlib
import subprocess
import sys

import pytest

from jaxinterp._cache import CACHE_ENV, default_cache_dir


def test_default_folder_and_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == tmp_path / "jaxinterp" / "xla"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir() == pathlib.Path.home() / ".cache" / "jaxinterp" / "xla"
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "elsewhere"))
    assert default_cache_dir() == tmp_path / "elsewhere"
    for off in ("off", "OFF", "0", "", "none"):
        monkeypatch.setenv(CACHE_ENV, off)
        assert default_cache_dir() is None


def _run(code: str, env: dict) -> subprocess.CompletedProcess:
    import os

    return subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=300,
    )


PROGRAM = (
    "import jax, jax.numpy as jnp, jaxinterp as ji\n"
    "print(ji.use_compilation_cache())\n"
    "jax.jit(lambda x: jnp.sin(x) @ jnp.cos(x).T)(jnp.ones((300, 300))).block_until_ready()\n"
)


def test_programs_are_stored_and_off_means_off(tmp_path):
    folder = tmp_path / "xla"
    proc = _run(PROGRAM, {CACHE_ENV: str(folder)})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-1] == str(folder)
    assert any(folder.iterdir()), "no program was stored"
    proc = _run(PROGRAM, {CACHE_ENV: "off", "XDG_CACHE_HOME": str(tmp_path / "home")})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-1] == "None"
    assert not (tmp_path / "home").exists()


def test_an_explicit_folder_that_cannot_be_made_raises(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OSError):
        from jaxinterp._cache import use_compilation_cache

        use_compilation_cache(blocker / "xla")
