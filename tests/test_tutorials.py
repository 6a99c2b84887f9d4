"""The classroom notebooks in tutorials/, executed top to bottom in a fresh kernel (nbclient):
each must run without an error, and their own cells assert the physics they teach (flight COM
acceleration = g, constant angular momentum, the crouch the sketch lacked). The figures and
widgets they show must be in the outputs."""
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

TUTORIALS = sorted((Path(__file__).resolve().parents[1] / "tutorials").glob("*.ipynb"))
WIDGET = "application/vnd.jupyter.widget-view+json"


def outputs(nb, mime):
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", ())
            if mime in o.get("data", {})]


@pytest.mark.slow
@pytest.mark.parametrize("path", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_tutorial_runs_and_shows_its_figures(path):
    nb = nbformat.read(path, as_version=4)
    assert not outputs(nb, "image/png"), f"{path.name} is committed with outputs: clear them"
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    if path.stem.endswith("interactive"):
        # the sketcher (its result inside it, shown once) and the pose editor; the solve's report
        # and IK's, printed
        assert len(outputs(nb, WIDGET)) == 2
        printed = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
        assert "converged" in printed and ("IK meets them to" in printed or "IK gets within" in printed)
    else:
        assert len(outputs(nb, "image/png")) >= 2     # stick figures and the momentum plot


def test_there_are_tutorials():
    assert len(TUTORIALS) >= 3
