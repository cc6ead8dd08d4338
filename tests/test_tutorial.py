"""examples/tutorial.ipynb runs from top to bottom (nbclient) and its outputs hold the figures it promises."""
from __future__ import annotations

import base64
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
pytest.importorskip("xarray")

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "tutorial.ipynb"


@pytest.mark.heavy
def test_the_tutorial_notebook_runs_and_shows_the_oscillon_the_branch_and_the_map(tmp_path):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "the notebook is stored without outputs"
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    for tag in ("oscillon", "branch", "map"):
        (cell,) = [c for c in nb.cells if tag in c.get("metadata", {}).get("tags", [])]
        pngs = [o["data"]["image/png"] for o in cell.outputs if "image/png" in o.get("data", {})]
        assert len(pngs) == 1 and len(base64.b64decode(pngs[0])) > 10_000, tag
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "verdicts: invalid 0, flat 1, oscillon 1" in text and "Shot(converged" in text and "Branch(3 points" in text
    last = nb.cells[-1].outputs
    assert (tmp_path / "region.h5").exists() and "oscillon" in last[0]["text"]   # the map's verdict counts
    assert "metric_amp_mean" in last[-1]["data"]["text/plain"]                  # its oscillon members as a table
