"""``streampi bench sim`` runs and writes its JSON (no timing assertions: numbers go to docs/results)."""
import json

from streampi.bench import sim as bench_sim


def test_bench_sim_writes_results(tmp_path):
    assert bench_sim.main(["--steps", "5", "--sizes", "32", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "sim.json").read_text())
    r = doc["results"][0]
    assert r["size"] == 32 and r["steps"] == 5 and r["step_ms_median"] > 0
    assert doc["command"].startswith("streampi bench sim")
