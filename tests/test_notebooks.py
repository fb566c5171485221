"""Execute every notebook in `notebooks/` with nbclient; any cell error fails the test.

The kernel runs this interpreter (`sys.executable`, i.e. the project's venv): a kernelspec
pointing at it is written to a temporary folder, whatever `python3` kernelspec is installed.
The notebooks run one after another in one kernel, each from an empty namespace (`%reset -f`,
its figures closed, the working folder its own): a notebook sees nothing another defined, but
the kernel starts JAX once and keeps the programs it compiled, as a user's kernel does.
"""

import json
import os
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
def kernel(tmp_path_factory):
    """One started kernel (its manager) for every notebook of the module."""
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager

    root = tmp_path_factory.mktemp("kernels")
    spec = root / KERNEL
    spec.mkdir()
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    (spec / "kernel.json").write_text(
        json.dumps({"argv": argv, "display_name": "jaxinterp tests", "language": "python"})
    )
    km = KernelManager(
        kernel_name=KERNEL, kernel_spec_manager=KernelSpecManager(kernel_dirs=[str(root)])
    )
    km.start_kernel(env={**os.environ, "MPLBACKEND": "Agg"}, cwd=str(root))
    try:
        yield km
    finally:
        km.shutdown_kernel(now=True)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, kernel, tmp_path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{path.name}: outputs"
    # First, a cell of the test's own: an empty namespace, no figure left open, this
    # notebook's own folder.
    reset = (
        "%reset -f\nimport matplotlib.pyplot as _plt, os as _os\n_plt.close('all')\n"
        f"_os.chdir({str(tmp_path)!r})\ndel _plt, _os"
    )
    nb.cells.insert(0, nbformat.v4.new_code_cell(reset))
    client = nbclient.NotebookClient(nb, km=kernel, timeout=TIMEOUT, allow_errors=False)
    client.execute()  # raises CellExecutionError, naming the cell, on any error
    errors = [
        out
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.outputs
        if out.output_type == "error"
    ]
    assert not errors
