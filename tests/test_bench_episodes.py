"""``streampi bench episodes``: make run's stack (less the dashboard) counts the episodes of the seeds asked for, from a
reset after the policy is up, held and free."""
import json

import pytest

from streampi.bench import episodes


def test_summary_counts_the_seeds_asked_for_in_order():
    results = {s: {"success": s % 3 != 0, "reason": "success" if s % 3 else "timeout", "duration": 1.0 + s % 2,
                   "steps": 30} for s in range(10, 20)}
    res = episodes.summarize(results, 12, 4)  # seeds 12..15
    assert res["outcomes"] == "0110" and res["successes"] == 2 and res["seeds"] == [12, 15]
    assert res["reasons"] == {"success": 2, "timeout": 2} and res["median_duration_s"] == 2.0
    lo, hi = res["wilson95"]
    assert lo < 0.5 < hi
    assert "touched_any" not in res  # no cups in these results


def test_summary_splits_the_shell_games_endings_by_the_cups_touched():
    touched = {0: [False, False, False], 1: [True, False, False], 2: [False, True, True], 3: [False, True, False]}
    results = {s: {"success": s == 3, "reason": "x", "duration": 1.0, "steps": 30, "touched": t, "answer": 1}
               for s, t in touched.items()}
    res = episodes.summarize(results, 0, 4)
    assert (res["touched_any"], res["touched_only_right"], res["touched_wrong_then_right"]) == (3, 1, 1)
    assert res["cups"] == "touched a cup 3/4; only the right one 1/3; a wrong one first, then the right one 1"


@pytest.mark.stack
@pytest.mark.parametrize("free", [False, True])
def test_the_running_stack_plays_the_seeds_asked_for(tmp_path, free):
    name = "episodes_free" if free else "episodes"
    argv = ["--episodes", "2", "--seed", "100000", "--out", str(tmp_path), "--name", name, "--robot", f"ep{int(free)}"]
    assert episodes.main(argv + (["--free"] if free else [])) == 0
    doc = json.loads((tmp_path / f"{name}.json").read_text())
    assert doc["seeds"] == [100000, 100001] and set(doc["per_seed"]) == {"100000", "100001"}
    assert doc["episodes"] == 2 and len(doc["outcomes"]) == 2 and sum(doc["reasons"].values()) == 2
    assert all(len(e["touched"]) == 3 and e["answer"] in (0, 1, 2) for e in doc["per_seed"].values())  # the cups
    assert 0 <= doc["touched_only_right"] <= doc["touched_any"] <= 2
    assert doc["held"] is not free and doc["policy"]  # the checkpoint's label, or the expert's where none is shipped
    held = doc["executor_counters"].get("held_chunks", 0)
    assert (held > 0 and doc["holds_sent"] >= 2) if not free else (held == 0 and doc["holds_sent"] == 0)
