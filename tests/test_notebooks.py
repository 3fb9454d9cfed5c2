"""Every notebook runs in its short test mode, and is committed without outputs."""

import os
import sys
from pathlib import Path

import nbformat
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))
TIMEOUT = 900  # [s] per cell


def _kernel_manager():
    """A python3 kernel running this interpreter (the one with the package installed)."""
    from jupyter_client.manager import KernelManager

    km = KernelManager(kernel_name="python3")
    cmd = km.format_kernel_cmd()
    if cmd[0] != sys.executable:
        km.kernel_cmd = [sys.executable, *cmd[1:]]  # pragma: no cover
    return km


def test_there_are_notebooks():
    assert any(p.name == "00_model_and_board.ipynb" for p in NOTEBOOKS)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{path.name}: a code cell has saved outputs"
            assert cell.execution_count is None, f"{path.name}: a code cell has a count"


@pytest.mark.notebook
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes_in_test_mode(path, monkeypatch, tmp_path):
    from nbclient import NotebookClient

    monkeypatch.setenv("SLOPEBAL_TEST_MODE", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    # The notebooks write their runs into tempfile.mkdtemp() folders: under tmp_path, which
    # pytest removes, rather than left in /tmp after every suite.
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    nb = nbformat.read(path, as_version=4)
    km = _kernel_manager()
    assert km.format_kernel_cmd()[0] == sys.executable
    client = NotebookClient(
        nb,
        km=km,
        timeout=TIMEOUT,
        resources={"metadata": {"path": str(tmp_path)}},
    )
    # cleanup_kc: nbclient stops only the kernels it started itself, so a kernel manager passed
    # in would leave every notebook's kernel (0.3-0.7 GB each) running until the worker exits.
    client.execute(cleanup_kc=True)
    assert not km.is_alive()
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors
    assert os.environ["SLOPEBAL_TEST_MODE"] == "1"
    if "tempfile.mkdtemp" in "".join(c.source for c in nb.cells):
        assert any(p.is_dir() for p in tmp_path.iterdir()), "the kernel ignored TMPDIR"
