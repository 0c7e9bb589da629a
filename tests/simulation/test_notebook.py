"""examples/tour.ipynb runs headless from start to end (its cells assert what they show)."""

import nbformat
import pytest
from nbclient import NotebookClient


@pytest.mark.slow
def test_the_tour_notebook_runs(repo_root):
    nb = nbformat.read(repo_root / "examples" / "tour.ipynb", as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(repo_root)}}).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "paired differences against evolved" in text
    assert any("image/png" in o.get("data", {}) for o in outputs if o.output_type in ("display_data", "execute_result"))
    assert not list(repo_root.glob("*.png"))  # it writes into a temporary folder, never the tree
