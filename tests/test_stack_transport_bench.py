"""`streampi bench transport` runs end to end (tiny counts) and writes every case; the timing
targets themselves are reported by the benchmark, not asserted here."""
import json

import pytest

from streampi.bench import transport

pytestmark = pytest.mark.stack


def test_transport_bench_smoke(tmp_path, capsys):
    assert transport.main(["--count", "15", "--hz", "100", "--size", "64", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "transport.json").read_text())
    res = doc["results"]["router"]
    for case in transport.CASES:
        for layer in ("raw", "msg"):
            assert res[case][layer]["n"] > 0 and res[case][layer]["p50_ms"] > 0
    assert "msg/raw p50" in capsys.readouterr().out and doc["command"].startswith("streampi bench transport")
