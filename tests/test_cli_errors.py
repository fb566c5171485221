"""Run-time failures of the command line: one line on stderr, exit status 1, no traceback, and
no frame written, whether the failure raises (`EQX_ON_ERROR=raise`, the default) or comes back
as a NaN frame (`EQX_ON_ERROR=nan`), which the CLI catches before writing it. The mode this
process runs in is checked here (`conftest.run_cli`), the other in a subprocess.
"""

import os
import subprocess
import sys

import pytest
from conftest import run_cli
from meshes import thin_triangle_pair

import jaxinterp as ji

CLI = [sys.executable, "-m", "jaxinterp._cli"]


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_cli_run_time_failure_is_one_line_and_writes_no_frame(tmp_path, mode):
    V0, V1, F = thin_triangle_pair()
    ji.save_mesh(tmp_path / "a.obj", V0, F)
    ji.save_mesh(tmp_path / "b.obj", V1, F)
    args = ["interpolate", "a.obj", "b.obj", "--t", "0.5", "--realize", "bff", "--out", "o"]
    if mode == os.environ.get("EQX_ON_ERROR", "raise"):  # this process's mode: run it here
        proc = run_cli(*args, cwd=tmp_path)
    else:  # EQX_ON_ERROR is read when equinox is imported: a process of its own
        proc = subprocess.run(
            [*CLI, *args],
            cwd=tmp_path,
            env=dict(os.environ, EQX_ON_ERROR=mode),
            capture_output=True,
            text=True,
        )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    if mode == "raise":
        assert line.startswith("jaxinterp: error: the interpolation failed: the blended edge")
        assert "triangle inequality on 1 face(s)" in line
    else:  # the NaN frame is caught before it is written
        assert (
            line == "jaxinterp: error: the interpolation produced non-finite vertices in frames [0]"
        )
    assert not list((tmp_path / "o").glob("frame_*"))
