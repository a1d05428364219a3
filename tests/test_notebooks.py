"""The three notebooks run top to bottom (small budget) and are committed without outputs.

Each notebook asserts its own key result in its last cell; a failing cell fails here.
The kernel is the Python running the tests (a temporary kernel spec points at it), the
working directory is ``notebooks/`` and ``HYBRID_HAC_NB_BUDGET=small`` shortens the
simulations.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
pytest.importorskip("matplotlib")

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = ("compare_estimators", "tune_impedance", "deploy_fallback")
CELL_TIMEOUT_S = 300
KERNEL = "hybrid-hac-tests"


@pytest.fixture(scope="module")
def kernel_env(tmp_path_factory):
    """A kernel spec for this interpreter, and the environment the kernel inherits."""
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "kernels" / KERNEL
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(
        json.dumps(
            {
                "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                "display_name": "hybrid_hac tests",
                "language": "python",
            }
        )
    )
    saved = {k: os.environ.get(k) for k in ("JUPYTER_PATH", "HYBRID_HAC_NB_BUDGET", "MPLBACKEND")}
    os.environ["JUPYTER_PATH"] = os.pathsep.join(p for p in (str(root), saved["JUPYTER_PATH"]) if p)
    os.environ["HYBRID_HAC_NB_BUDGET"] = "small"
    os.environ["MPLBACKEND"] = "agg"
    yield
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_is_committed_without_outputs(name):
    nb = nbformat.read(NOTEBOOK_DIR / f"{name}.ipynb", as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "a notebook without code"
    for i, cell in enumerate(code):
        assert cell.get("outputs") == [], f"{name}: code cell {i} has outputs (strip them)"
        assert cell.get("execution_count") is None, f"{name}: code cell {i} has a count"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs_with_small_budget(name, kernel_env):
    nb = nbformat.read(NOTEBOOK_DIR / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        kernel_name=KERNEL,
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}},
        allow_errors=False,
    )
    client.execute()  # raises CellExecutionError on the first failing cell (or assert)
    last = [c for c in nb.cells if c.cell_type == "code"][-1]
    assert "assert" in last.source, f"{name}: the last cell must assert the key result"
