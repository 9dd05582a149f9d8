"""The notebooks in notebooks/ execute with small parameters and show their figures inline.

Each notebook runs in a fresh kernel (nbclient, kernel ``python3`` of the running
interpreter's jupyter paths, i.e. this virtual environment's ipykernel) in a temporary
directory, with the cell tagged ``parameters`` followed by one that shrinks the run.
"""
import os
import pathlib
import sys

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
SMALL = {
    "network_analysis.ipynb": dict(N=6, T_END=20.0),
    "avalanches.ipynb": dict(N=6, RATE=1e-2, STRAIN=2.0),
    "melting.ipynb": dict(DATA=str(ROOT / "data" / "results"), N=5, T_END=200.0),
}


def _with_parameters(nb, values):
    tagged = [k for k, c in enumerate(nb.cells) if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1, "a notebook has exactly one cell tagged 'parameters'"
    lines = [f"{k} = {v!r}" for k, v in values.items()]
    lines.append(f"import sys; assert sys.executable == {sys.executable!r}, sys.executable")
    nb.cells.insert(tagged[0] + 1, nbformat.v4.new_code_cell("\n".join(lines)))
    return nb


def _images(nb):
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
            if o.get("output_type") in ("display_data", "execute_result") and "image/png" in o.get("data", {})]


def test_every_notebook_is_tested():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(SMALL)


@pytest.mark.parametrize("name", sorted(SMALL))
def test_notebook_executes_and_shows_figures(name, tmp_path, monkeypatch):
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend draws the figures
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nb = _with_parameters(nb, SMALL[name])
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=300,
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    assert len(_images(nb)) >= 2, "the notebook's figures are shown inline"
    assert list(tmp_path.glob("*.h5")), "the notebook made its run file in its own directory"


@pytest.mark.parametrize("name", sorted(SMALL))
def test_notebook_and_its_percent_script_agree(name):
    jupytext = pytest.importorskip("jupytext")
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    script = jupytext.read(NOTEBOOKS / name.replace(".ipynb", ".py"))
    cells = [[(c.cell_type, c.source) for c in n.cells] for n in (nb, script)]
    assert cells[0] == cells[1], f"run `jupytext --sync notebooks/{name}`"
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit notebooks without outputs"
