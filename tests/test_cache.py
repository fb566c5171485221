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


# A fresh process's frames on a small disk: counts the compilations that JAX's persistent cache
# did not serve (requests less hits) while the frames are solved, and prints a digest of them.
FRAMES = """
import hashlib, sys
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import jaxinterp as ji
sys.path.insert(0, {tests!r})
import meshes
ji.use_compilation_cache({folder!r})
REQUESTS = "/jax/compilation_cache/compile_requests_use_cache"
HITS = "/jax/compilation_cache/cache_hits"
counts = {{REQUESTS: 0, HITS: 0}}
def count(event, **kwargs):
    if event in counts:
        counts[event] += 1
jax.monitoring.register_event_listener(count)
V0, V1, F = meshes.disk_pair()
for realize, times in (("lscm", [0.3, np.array([0.2, 0.5, 0.7])]), ("arap", [0.3])):
    interp = ji.Interpolator(V0, V1, F, realize=realize)
    before = dict(counts)
    X = np.concatenate([np.asarray(interp(t)).ravel() for t in times])
    missed = (counts[REQUESTS] - before[REQUESTS]) - (counts[HITS] - before[HITS])
    print(realize, missed, hashlib.sha256(X.tobytes()).hexdigest())
"""


def test_a_second_process_compiles_no_frame_program(tmp_path):
    # The frame programs hold no host callback (the host solve is an FFI custom call, the
    # run-time checks a returned status), so the cache keeps them: a second process loads
    # every program of its LSCM frame and batch and its ARAP frame, and its frames are bit for
    # bit the first one's.
    code = FRAMES.format(tests=str(pathlib.Path(__file__).parent), folder=str(tmp_path / "xla"))
    runs = []
    for _ in range(2):
        proc = _run(code, {CACHE_ENV: "off"})
        assert proc.returncode == 0, proc.stderr
        runs.append(
            {r: (int(n), digest) for r, n, digest in map(str.split, proc.stdout.split("\n")[:2])}
        )
    (cold, warm) = runs
    assert cold["lscm"][0] > 0 and cold["arap"][0] > 0  # the first process compiled them
    assert warm["lscm"][0] == 0 and warm["arap"][0] == 0, warm
    assert warm["lscm"][1] == cold["lscm"][1] and warm["arap"][1] == cold["arap"][1]


# A fresh process's LSCM frame, and a CG solve that fails its run-time check, with the traced
# programs stored beside the compilation cache (`jaxinterp._program_store`): prints how many
# frame programs it traced, a digest of the frame and the failure's message.
STORED = """
import hashlib, json, sys
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import jaxinterp as ji
sys.path.insert(0, {tests!r})
import meshes
ji.use_compilation_cache({folder!r})
traced = []
def count(event, seconds, **kwargs):
    if event.endswith("jaxpr_trace_duration") and kwargs.get("fun_name") == "flat":
        traced.append(1)
jax.monitoring.register_event_duration_secs_listener(count)
V0, V1, F = meshes.disk_pair()
X = np.asarray(ji.Interpolator(V0, V1, F, realize="lscm")(0.3))
failing = ji.Interpolator(V0, V1, F, realize=ji.LSCM(solver=ji.CG(max_steps=1)))
try:
    failing(0.3)
    message = "no error"
except Exception as err:
    message = type(err).__name__ + ": " + str(err)
print(json.dumps([len(traced), hashlib.sha256(X.tobytes()).hexdigest(), message]))
"""


def test_a_second_process_traces_no_stored_program(tmp_path):
    # The first process traces its two frame programs and stores them; the second loads both
    # (it traces none), its frame is bit for bit the first one's, and the check that fails
    # there names the same cause. A corrupt entry is traced again and written anew.
    import json

    folder = tmp_path / "xla"
    code = STORED.format(tests=str(pathlib.Path(__file__).parent), folder=str(folder))
    runs = []
    for step in range(3):
        if step == 2:
            for entry in (folder / "jaxinterp-programs").iterdir():
                entry.write_bytes(b"not a program")
        proc = _run(code, {CACHE_ENV: "off"})
        assert proc.returncode == 0, proc.stderr
        runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    (cold, warm, corrupt) = runs
    assert len(list((folder / "jaxinterp-programs").iterdir())) == 2
    assert cold[0] == 2 and warm[0] == 0 and corrupt[0] == 2, runs
    assert warm[1] == cold[1] == corrupt[1]
    assert "EquinoxRuntimeError" in cold[2] and "conjugate gradients did not" in cold[2], cold[2]
    assert warm[2] == cold[2] == corrupt[2]
