"""`streampi bench executor`: a smoke run (tiny sizes) that writes every JSON field (no timing assertions)."""
import json

from streampi.bench import executor


def test_bench_executor_smoke_writes_every_field(tmp_path):
    assert executor.main(["--seconds", "0.3", "--ticks", "120", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "executor.json").read_text())
    comp = doc["compute"]
    for key in ("tick", "tick_cpu", "submit", "submit_with_collision_check", "submit_with_eager_collision_check"):
        assert {"p50_ms", "p99_ms", "max_ms"} <= set(comp[key]), key
    # the default check covers fewer knots in submit than the eager one (the rest is left to the ticks)
    assert 0 < comp["knots_in_collision_check"] < comp["knots_in_eager_collision_check"] == 50
    assert comp["collision_check"] == "on"
    assert [lp["strategy"] for lp in doc["loops"]] == ["sleep", "sleep+spin"]
    for lp in doc["loops"]:
        assert {"period_error", "lateness", "tick_work", "overruns", "mean_period_ms"} <= set(lp)
    assert "target_met" in doc and "table" in doc
