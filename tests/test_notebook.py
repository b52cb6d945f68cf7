"""notebooks/tour.ipynb: stored without outputs, parameterised by environment variables, and
executed end to end (nbclient, the venv's python3 kernel) at tiny settings."""

import os
import re
import sys
from pathlib import Path

import nbformat
import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "tour.ipynb"
TINY = dict(PHYSIM_NB_HYPOTHESES="small:4x4", PHYSIM_NB_FRAMES="10", PHYSIM_NB_EPISODES="4",
            PHYSIM_NB_CHUNK="2")


def _read():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    return nb


def test_stored_clean_and_parameterised():
    nb = _read()
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code)
    params = code[0]
    assert "parameters" in params.metadata.get("tags", [])
    for name in ("PHYSIM_NB_HYPOTHESES", "PHYSIM_NB_FRAMES", "PHYSIM_NB_EPISODES",
                 "PHYSIM_NB_OUT"):
        assert name in params.source
    for c in code:  # every cell is valid Python
        compile(c.source, f"{NOTEBOOK.name} cell {c.id}", "exec")
    assert NOTEBOOK.stat().st_size < 40_000


def _stdout(cell) -> str:
    return "".join(o.get("text", "") for o in cell.outputs if o.output_type == "stream"
                   and o.name == "stdout")


@pytest.mark.slow
def test_runs_at_tiny_settings(tmp_path, monkeypatch):
    """Kernel start, the env's two programs, a training chunk and two evaluations (~2-3 min)."""
    from nbclient import NotebookClient

    for k, v in TINY.items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("PHYSIM_NB_OUT", str(tmp_path))
    nb = _read()
    client = NotebookClient(nb, kernel_name="python3", timeout=900,
                            resources={"metadata": {"path": str(NOTEBOOK.parents[1])}})
    client.execute()  # raises CellExecutionError if a cell fails
    text = "\n".join(_stdout(c) for c in nb.cells if c.cell_type == "code")
    assert "output in " + str(tmp_path) in text
    # the posterior cell: the mass entropy went down from the uniform prior (2 bits on 4 x 4)
    mass_h = [float(x) for x in re.findall(r"mass H = ([0-9.]+) bits", text)]
    assert len(mass_h) == 1 + 6 and abs(mass_h[0] - 2.0) < 1e-4
    assert mass_h[-1] < mass_h[0] - 0.1
    # training wrote one metrics line per episode; both evaluations played the 20 test games
    from experiments.runs import read_jsonl

    rows = read_jsonl(tmp_path / "rqn_mass" / "metrics.jsonl")
    assert [r["episode"] for r in rows] == list(range(int(TINY["PHYSIM_NB_EPISODES"])))
    assert len(read_jsonl(tmp_path / "rqn_mass" / "eval.jsonl")) == 20
    assert len(read_jsonl(tmp_path / "random_mass" / "eval.jsonl")) == 20
    assert "20 test games" in text
    # the belief agent trained and played the test games too
    n_episodes = int(TINY["PHYSIM_NB_EPISODES"])
    assert len(read_jsonl(tmp_path / "belief_mass" / "metrics.jsonl")) == n_episodes
    assert len(read_jsonl(tmp_path / "belief_mass" / "eval.jsonl")) == 20
    assert re.search(r"belief: [0-9.]+ actions to 95%", text)
    # the plots were drawn (inline PNGs)
    pngs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
            if "image/png" in o.get("data", {})]
    assert len(pngs) == 3
