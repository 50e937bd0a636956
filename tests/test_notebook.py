"""notebooks/query.ipynb executes against a small catalog of real engine runs."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

import engine

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    runs = out / "demo" / "runs"
    runs.mkdir(parents=True)
    for alpha in (0.0, 0.001):
        spec = engine.RunSpec(N=128, alpha=alpha, seed=1,
                              phi=dict(phi_initial=0.3, phi_max=0.68, phi_min=0.56, dphi=0.04),
                              relax=dict(mode="converged", time=30.0, time_max=300.0, force_tol=1e-8))
        engine.run(spec, sweep="demo").to_netcdf(runs / f"{spec.run_id}.nc")
    return out


def test_query_notebook_executes(results, monkeypatch):
    nb = nbformat.read(ROOT / "notebooks" / "query.ipynb", as_version=4)
    monkeypatch.setenv("JAMSWEEP_RESULTS", str(results))
    NotebookClient(nb, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(ROOT)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not any(o.get("output_type") == "error" for o in outputs)
    # the selection really held the cohesive run only
    text = "".join(str(o.get("data", {}).get("text/plain", "")) for o in outputs)
    assert "0.001" in text
