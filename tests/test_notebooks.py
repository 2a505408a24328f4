"""The notebooks execute (tiny sampling settings), so they never rot."""

import runpy
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("[0-9][0-9]_*.py"))


def test_notebooks_exist():
    assert [p.name for p in NOTEBOOKS] == ["01_quick_start.py", "02_paper_figures.py",
                                          "03_confinement.py", "04_virtual_experiments.py"]


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(notebook, tmp_path, monkeypatch):
    monkeypatch.setenv("NOTEBOOK_FAST", "1")
    monkeypatch.setenv("NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.delenv("DATA_DIR", raising=False)
    monkeypatch.chdir(tmp_path)
    runpy.run_path(str(notebook), run_name="__main__")
    written = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert written, "a notebook writes its figures"
    assert all(p.stat().st_size > 0 for p in written)
