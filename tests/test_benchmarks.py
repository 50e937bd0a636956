"""Smoke test of the end-to-end benchmark script's whole path, window measurement to the written
estimate, on a tiny system: a crash after the windows (as once in the --G estimate) would lose a
real run's tens of minutes of measurement."""

import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture
def bench_modules(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))
    import _common
    monkeypatch.setattr(_common, "OUT", tmp_path / "bench")  # never the repository's results/
    import protocol_end_to_end
    yield protocol_end_to_end
    sys.modules.pop("protocol_end_to_end", None)


def test_protocol_end_to_end_writes_its_estimate_with_G(bench_modules, tmp_path):
    out = tmp_path / "out.json"
    rc = bench_modules.main(["--N", "128", "--alpha", "0.001", "--states", "1", "--burn", "0",
                             "--G", "1", "--modes", "converged", "--kernel-rate", "1e6",
                             "--json", str(out)])
    assert rc in (0, None)
    d = json.loads(out.read_text())
    est = d["estimate"]["converged"]
    assert est["cpu_s"] > 0 and est["G_cpu_s"] > 0
    assert est["with_G_cpu_s"] == pytest.approx(est["cpu_s"] + est["G_cpu_s"])
    assert d["windows"]["converged"], "no window was measured"
