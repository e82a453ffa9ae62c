"""notebooks/04_shear_modes.ipynb: committed as its builder writes it, and it runs (slow: drives the engine)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATH = ROOT / "notebooks" / "04_shear_modes.ipynb"


def _builder():
    spec = importlib.util.spec_from_file_location("build_notebook_04", ROOT / "notebooks" / "build_notebook_04.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_notebook_04_is_its_builders_output_without_outputs():
    import nbformat

    nb = nbformat.read(PATH, as_version=4)
    nbformat.validate(nb)
    built = _builder().build()
    assert [c.source for c in nb.cells] == [c.source for c in built.cells], "run notebooks/build_notebook_04.py"
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None
    assert "GRANULAR_SWEEP" in "".join(c.source for c in nb.cells)


@pytest.mark.slow
def test_notebook_04_executes_without_a_sweep(monkeypatch, tmp_path):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("GRANULAR_SWEEP", str(tmp_path / "no-such-sweep"))
    monkeypatch.setenv("GRANULAR_NB04_COLLISIONS", "30000")
    monkeypatch.setenv("JAX_ENABLE_X64", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(PATH, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(ROOT / "notebooks")}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.get("output_type") == "error"]
    assert not errors
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "eta_eff*" in text and "no sweep" in text
