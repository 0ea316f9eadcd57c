"""The analysis notebooks: run end to end through the public API (their cells assert their
findings), show the figures they promise when executed, are stored with those outputs (small),
hold no draft text and write no file into the repository."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: notebook: (figures it promises, text its outputs must hold)
NOTEBOOKS = {
    "orbit_geometry.ipynb": (3, ("max |zero-dynamics map - closed form|", "Floquet -")),
    "stability_margins.ipynb": (3, ("peak |v| from the box", "settling thesis")),
}
#: Largest stored notebook (outputs included) [bytes].
MAX_BYTES = 400_000


def _images(nb) -> int:
    return sum(1 for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs
               if o.output_type in ("display_data", "execute_result") and "image/png" in o.get("data", {}))


@pytest.mark.parametrize("name", sorted(NOTEBOOKS))
def test_stored_notebook_shows_its_figures_and_no_draft(name):
    nbformat = pytest.importorskip("nbformat")
    path = ROOT / "analysis" / name
    nb = nbformat.read(path, as_version=4)
    assert _images(nb) >= NOTEBOOKS[name][0], "stored without the figures it promises: execute and save it"
    assert path.stat().st_size < MAX_BYTES
    source = "\n".join(cell.source for cell in nb.cells)
    for draft in ('matplotlib.use("Agg")', "savefig(", "For now", "TODO"):
        assert draft not in source, f"{name} still has {draft!r}"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(NOTEBOOKS))
def test_notebook_executes_with_its_figures_and_writes_nothing(name, tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    before = sorted(p.name for p in (ROOT / "analysis").iterdir())
    nb = nbformat.read(ROOT / "analysis" / name, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = []
    nbclient.NotebookClient(nb, kernel_name="python3", timeout=600,
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    figures, phrases = NOTEBOOKS[name]
    assert _images(nb) >= figures
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    for phrase in phrases:
        assert phrase in text
    if name == "orbit_geometry.ipynb":
        # the closed form, the zero-dynamics map and the Floquet analysis agree (asserted in the cells)
        assert text.count("Floquet -") == 2
    assert sorted(p.name for p in (ROOT / "analysis").iterdir()) == before, "the notebook wrote into the repository"
    assert not list(tmp_path.iterdir()), "the notebook wrote files"
