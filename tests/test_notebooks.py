"""The notebooks execute headless from a fresh install (nbclient, small settings) and are committed without outputs."""

import json
import os
import re
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_the_three_notebooks_exist():
    assert [p.name for p in NOTEBOOKS] == ["matching_comparison.ipynb", "sfm_eth.ipynb", "training_walkthrough.ipynb"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_committed_without_outputs(path):
    nb = json.loads(path.read_text())
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell.get("outputs") == [] and cell.get("execution_count") is None, f"{path.name}: strip outputs"


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path, monkeypatch):
    nbformat = pytest.importorskip("nbformat", reason="the [notebooks] extra is not installed")
    nbclient = pytest.importorskip("nbclient", reason="the [notebooks] extra is not installed")
    if path.stem == "sfm_eth":
        pytest.importorskip("pycolmap", reason="the [sfm] extra is not installed")
    if path.stem == "training_walkthrough":
        pytest.importorskip("pytorch_lightning", reason="the [train] extra is not installed")
    monkeypatch.setenv("KORNIA_SOBELNET_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    client.execute()  # raises CellExecutionError (with the cell and its traceback) when a cell fails
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "Traceback" not in text
    if path.stem == "matching_comparison":
        assert "| sobelnet | mutual NN |" in text and "no LightGlue weights exist for DesNet" in text
        if os.environ.get("LOFTR_WEIGHTS") and Path(os.environ["LOFTR_WEIGHTS"]).is_file():
            assert re.search(r"LoFTR: \d+ matches, MMA@3 \d\.\d{3}", text)
        else:  # the offline cell says in one sentence why LoFTR did not run
            assert "LoFTR skipped: its weights cannot be fetched offline" in text
    if path.stem == "sfm_eth" and (path.parents[1].parent / "shared" / "data" / "multiview").is_dir():
        assert "| Herz-Jesus-P8 | sobelnet |" in text
