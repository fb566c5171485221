"""Execute every notebook in `notebooks/` with nbclient; any cell error fails the test.

The kernel runs this interpreter (`sys.executable`, i.e. the project's venv): a kernelspec
pointing at it is written to a temporary folder, whatever `python3` kernelspec is installed.
"""

import json
import pathlib
import sys

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = sorted((pathlib.Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
KERNEL = "jaxinterp-test-python3"
TIMEOUT = 300  # seconds per cell


def test_notebooks_exist():
    names = [p.name for p in NOTEBOOKS]
    assert names[:6] == [
        "01_quickstart.ipynb",
        "02_continuous_blending.ipynb",
        "03_conformal.ipynb",
        "04_high_distortion.ipynb",
        "05_edge_lengths.ipynb",
        "06_differentiable.ipynb",
    ]


@pytest.fixture(scope="module")
def kernel_spec_manager(tmp_path_factory):
    from jupyter_client.kernelspec import KernelSpecManager

    root = tmp_path_factory.mktemp("kernels")
    spec = root / KERNEL
    spec.mkdir()
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    (spec / "kernel.json").write_text(
        json.dumps({"argv": argv, "display_name": "jaxinterp tests", "language": "python"})
    )
    return KernelSpecManager(kernel_dirs=[str(root)])


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, kernel_spec_manager, tmp_path, monkeypatch):
    from jupyter_client.manager import KernelManager

    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{path.name}: outputs"
    monkeypatch.setenv("MPLBACKEND", "Agg")
    km = KernelManager(kernel_name=KERNEL, kernel_spec_manager=kernel_spec_manager)
    client = nbclient.NotebookClient(
        nb,
        km=km,
        timeout=TIMEOUT,
        allow_errors=False,
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()  # raises CellExecutionError, naming the cell, on any error
    errors = [
        out
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.outputs
        if out.output_type == "error"
    ]
    assert not errors
