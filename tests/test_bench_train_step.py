"""``streampi bench train`` runs and writes its JSON (no timing assertions: numbers go to docs/results)."""
import json

from streampi.bench import train_step


def test_bench_train_writes_results_for_every_T(tmp_path):
    assert train_step.main(["--frames", "1,2", "--batch-size", "2", "--steps", "1", "--threads", "1",
                            "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "train_step.json").read_text())
    assert [r["frames"] for r in doc["results"]] == [1, 2]
    for r in doc["results"]:
        assert r["step_ms"] > 0 and r["vision_fwd_bwd_ms"] > 0
        assert r["frozen_vision_step_ms"] > 0 and r["cached_vision_step_ms"] > 0
        assert r["images_to_model_ms"] > 0 and r["color_jitter_ms"] > 0
        assert abs(r["rest_ms"] - (r["step_ms"] - r["vision_fwd_bwd_ms"])) < 1e-9
    assert doc["overrides"] == train_step.recipe_overrides() and "vision__patch_size=8" in doc["overrides"]
    assert doc["command"].startswith("streampi bench train") and "| T |" in doc["table"]
