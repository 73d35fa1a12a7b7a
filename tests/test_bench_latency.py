"""Smoke runs of `streampi bench latency` and `streampi bench page`: tiny sizes, 2 trials, tmp dirs.

They check that the JSON has every field and the page/plot get written -- never timings.
"""
import json

import pytest
import torch

from streampi.bench import latency, page, report
from streampi.model import StreamPI, preset

STAT_KEYS = {"n", "mean", "std", "min", "median", "p90", "p99", "max"}
RESULT_KEYS = {"preset", "frames", "cache", "mode", "trials", "step_ms", "step_cpu_ms", "preprocess_ms", "encode_ms",
               "denoise_ms",
               "cycle_ms", "by_fill_ms", "tokens_per_frame", "kv_bytes_per_frame", "cache_bytes_per_frame",
               "cache_bytes_allocated", "memory"}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("latency")
    threads = torch.get_num_threads()
    try:
        rc = latency.main(["--presets", "tiny", "--trials", "2", "--frames", "1,3", "--warmup", "0",
                           "--profile-steps", "1", "--out", str(out)])
    finally:
        torch.set_num_threads(threads)
    assert rc == 0
    return out, json.loads((out / "latency_tiny.json").read_text())


def test_latency_json_has_every_field(smoke):
    _, doc = smoke
    for key in ("benchmark", "command", "machine", "table", "presets", "frames", "trials", "threads", "device",
                "loadavg_start", "loadavg_end", "wall_s", "paper_ms", "results", "targets", "targets_metric",
                "targets_by_metric", "profiles"):
        assert key in doc, key
    assert doc["threads"] == 1 and doc["frames"] == [1, 3]
    assert len(doc["results"]) == 2 * 2 * 2  # caches x modes x T
    for r in doc["results"]:
        assert RESULT_KEYS <= set(r), RESULT_KEYS - set(r)
        assert r["trials"] == 2
        for k in ("step_ms", "step_cpu_ms", "preprocess_ms", "encode_ms", "denoise_ms", "cycle_ms"):
            assert set(r[k]) == STAT_KEYS, k
        assert r["step_ms"]["n"] == 2  # one full-window step per trial
        assert r["cycle_ms"]["n"] == 2 * (r["frames"] if r["cache"] == "tumbling" else 1)
        # tumbling samples walk the whole window 1..T; sliding ones always see T units
        want = [str(k) for k in range(1, r["frames"] + 1)] if r["cache"] == "tumbling" else [str(r["frames"])]
        assert sorted(r["by_fill_ms"]) == want
        assert {"rss_peak_bytes", "step_rss_growth_bytes"} <= set(r["memory"])
    assert {(t["preset"], t["cache"]) for t in doc["targets"]} == {("tiny", "tumbling"), ("tiny", "sliding")}
    for t in doc["targets"]:
        assert {"stream_ratio", "stream_met", "recompute_ratio", "recompute_met"} <= set(t)
    assert doc["targets_metric"] == "step_cpu_ms median"  # 1 thread on CPU: the load-robust metric
    assert doc["targets"] == doc["targets_by_metric"][doc["targets_metric"]]
    assert set(doc["targets_by_metric"]) == {"step_ms mean", "step_ms median", "step_cpu_ms median"}
    assert len(doc["profiles"]) == 3 and all("Self CPU" in p for p in doc["profiles"].values())


def test_cache_bytes_match_the_allocated_cache():
    model = StreamPI(preset("tiny"))
    b = latency.cache_bytes(model, 4)
    cache = model.new_cache(1, 4)
    prefix = cache.k_raw.numel() * 4 + 2 * cache.k[:, :, : cache.prefix_len].numel() * 4
    assert b["cache_bytes_per_frame"] * 4 == prefix
    assert b["kv_bytes_per_frame"] * 3 == b["cache_bytes_per_frame"] * 2
    assert b["cache_bytes_allocated"] > prefix


def test_page_gathers_results_and_plots(smoke, tmp_path):
    out, _ = smoke
    (tmp_path / "latency_tiny.json").write_text((out / "latency_tiny.json").read_text())
    report.write("transport", {"results": []}, "| a | b |\n|---|---|\n| 1 | 2 |", "streampi bench transport", tmp_path)
    report.write("sim_check_x", {}, "| c |\n|---|\n| 3 |", "streampi sim --check 1", tmp_path)
    (tmp_path / "transport.notes.md").write_text("**Analysis** of the transport run.")
    (tmp_path / "broken.json").write_text("{not json")
    assert page.main(["--results", str(tmp_path)]) == 0
    md = (tmp_path / "benchmarks.md").read_text()
    assert md.index("## latency_tiny") < md.index("## transport") < md.index("# Other results") < md.index("## sim_check_x")
    assert "streampi bench latency --presets tiny" in md and "![step latency vs T](latency_vs_T.png)" in md
    assert "## Machines" in md and "torch.profiler" in md
    assert md.index("## transport") < md.index("**Analysis** of the transport run.") < md.index("# Other results")
    png = tmp_path / "latency_vs_T.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_page_without_results_fails_cleanly(tmp_path):
    assert page.main(["--results", str(tmp_path)]) == 1
