"""The notebook runs top to bottom (small repeat count), so it never rots."""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).parents[1] / "notebooks" / "paper_reproduction.ipynb"


def test_notebook_runs_top_to_bottom(tmp_path, monkeypatch):
    monkeypatch.setenv("SWARM_NB_REPEATS", "2")
    monkeypatch.setenv("SWARM_NB_STEPS", "40")
    monkeypatch.setenv("SWARM_NB_WORKERS", "1")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "U_j = 10 m/s, A+_j = 4 m/s², A-_j = -8 m/s²" in text
    assert "rho=2.0  omega=0.1 c_hat=1.7183 c1=c2=0.2864 c3=1.1455" in text
    assert (tmp_path / "notebook_figures" / "fitness.png").exists()
    # the evaluation ran with the repeats and steps set above (its own Markdown table says so)
    shown = "".join(o.get("data", {}).get("text/markdown", "") for o in outputs
                    if o.output_type == "display_data")
    assert "2 repeats per case, seeds 0…1, 6 robots, 40 steps;" in shown
