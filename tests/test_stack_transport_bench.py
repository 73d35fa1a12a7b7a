"""The transport benchmark runs end to end (tiny counts) and reports every case; the timing
targets themselves are reported by `streampi bench transport`, not asserted here."""
import pytest

from streampi.bench import transport

pytestmark = pytest.mark.stack


def test_transport_bench_smoke():
    res = {"router": transport.run(count=15, hz=100, size=64, shm=True, quality=90, topology="router")}
    for case in transport.CASES:
        for layer in ("raw", "msg"):
            assert res["router"][case][layer]["n"] > 0 and res["router"][case][layer]["p50_ms"] > 0
    table = transport.summarize(res, 64, 90, True, 15, 100)
    assert "msg/raw p50" in table and "frame_raw" in table
    assert set(res["router"]["targets"]) == {"frame_p50_le_1ms", "msg_le_2x_raw"}
