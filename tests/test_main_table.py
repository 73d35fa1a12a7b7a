"""The cross-task main table: which cell of a task's results it takes, and how it reads a missing task."""
import json

from streampi.main_table import Row, build, find_cell, markdown, total_training_minutes


def _cell(label, k, n=100, seed=100000):
    return {"label": label, "successes": k, "episodes": n, "wilson95": [0.0, 1.0], "seeds": [seed, seed + n - 1]}


CELLS = [_cell("b_t1: train T=1, 1500 steps → eval T=1 sliding δ=5, lift 2 cm", 99),  # lifted: not the plain cell
         _cell("b_t1: train T=1, 1500 steps → eval T=1 sliding δ=5", 95, n=200, seed=100100),  # more episodes, later seeds
         _cell("b_t1: train T=1, 1500 steps → eval T=1 sliding δ=5", 30),
         _cell("b_t5: train T=5, 1500 steps → eval T=1 tumbling δ=5", 98),  # cross-stream: not T=5's cell
         _cell("b_t5: train T=5, 1500 steps → eval T=5 tumbling δ=5", 97),  # tumbling: T=5's cell is the sliding one
         _cell("b_t5: train T=5, 1500 steps → eval T=5 sliding δ~U{3..7}", 96),  # test-time jitter
         _cell("b_t5: train T=5, 1500 steps → eval T=5 sliding δ=7", 95),  # another policy spacing than the table's
         _cell("b_t5: train T=5, 1500 steps → eval T=5 sliding δ=5, noise 0", 94),  # sampling checks
         _cell("b_t5: train T=5, 1500 steps → eval T=5 sliding δ=5, fixed noise, seeded noise", 93),
         _cell("b_t5: train T=5, 1500 steps → eval T=5 sliding δ=5, causal inside a unit", 92),  # an ablation
         _cell("b_t5: train T=5, 1500 steps → eval T=5 sliding δ=5", 50),
         _cell("b_t1_s1: train T=1, 1500 steps → eval T=1 tumbling δ=5", 20),
         _cell("b_t5_s1: train T=5, 1500 steps → eval T=5 sliding δ=7", 45),
         _cell("b_t5_s1: train T=5, 1500 steps → eval T=5 sliding δ=5", 40)]


def test_find_cell_takes_the_plain_cell_at_the_trained_T():
    assert find_cell(CELLS, "b_t1", 1)["successes"] == 30
    assert find_cell(CELLS, "b_t5", 5)["successes"] == 50
    assert find_cell(CELLS, "b_t1_s1", 1)["successes"] == 20  # at T=1 either cache is the same model
    assert find_cell(CELLS, "b_t3", 3) is None
    assert find_cell(CELLS, "b_t5", 5, delta=7)["successes"] == 95
    assert find_cell(CELLS, "b_t5", 5, noise=0.0)["successes"] == 94  # a row whose cells ran at another noise scale
    assert find_cell(CELLS, "b_t5", 5, noise=0.5) is None and find_cell(CELLS, "b_t1", 1, noise=0.0) is None


def test_find_cell_tells_cells_with_the_arms_held_from_the_others():
    cells = [_cell("bdg_t1: train T=1, 600 steps → eval T=1 tumbling δ=7, arms held until the robot's turn, seeded noise", 31),
             _cell("bdg_t1: train T=1, 600 steps → eval T=1 tumbling δ=7, seeded noise", 47)]
    assert find_cell(cells, "bdg_t1", 1, delta=7)["successes"] == 47
    assert find_cell(cells, "bdg_t1", 1, delta=7, held=True)["successes"] == 31
    assert find_cell(cells[1:], "bdg_t1", 1, delta=7, held=True) is None


def test_find_cell_leaves_out_cells_trained_with_another_sampling_than_the_rows():
    """A row's models trained with the paper's sampling (the default) or with the cell's fixed spacing (the shell
    game's row: trained=""): a cell whose label names another training sampling is an ablation."""
    cells = [_cell("w7dg_t5: train T=5, 600 steps → eval T=5 sliding δ=7, trained δ=1", 70),
             _cell("w7dg_t5: train T=5, 600 steps → eval T=5 sliding δ=7, trained δ~U{3..7} + masking", 80),
             _cell("w7dg_t5: train T=5, 600 steps → eval T=5 sliding δ=7", 100)]
    assert find_cell(cells, "w7dg_t5", 5, delta=7, trained="")["successes"] == 100
    assert find_cell(cells, "w7dg_t5", 5, delta=7)["successes"] == 80  # the paper's sampling
    assert find_cell(cells[:1], "w7dg_t5", 5, delta=7) is None
    assert find_cell(cells[2:], "w7dg_t5", 5, delta=7)["successes"] == 100  # labels from before the report named it


def test_table_rows_gap_and_missing_task(tmp_path):
    (tmp_path / "task_a.json").write_text(json.dumps({"cells": CELLS}))
    rows = (Row("task a", "task_a", {1: ("b_t1", "b_t1_s1"), 3: ("b_t3", "b_t3_s1"), 5: ("b_t5", "b_t5_s1")}, "front camera"),
            Row("task a at δ=7", "task_a", {1: ("b_t1_s1",), 5: ("b_t5", "b_t5_s1")}, delta=7),  # no T=1 cell at δ=7
            Row("task b", "task_b", {1: ("x",)}, not_run="not run: too hard"))
    table = build(tmp_path, rows)
    a, a7, b = table["rows"]
    assert [c["successes"] for c in a["by_T"]["1"]] == [30, 20] and a["by_T"]["3"] == [None, None]
    assert [c["successes"] for c in a7["by_T"]["5"]] == [95, 45] and a7["by_T"]["1"] == [None]
    assert b["not_run"] == "not run: too hard"
    md = markdown(table)
    assert "| [task a](task_a.md) | 30 / 20 % | – | 50 / 40 % | +20 pp | 100 | – / – | front camera |" in md
    assert "| task b | not run: too hard |" in md


def test_training_minutes_follow_each_cells_checkpoint_back_through_init_across_pages(tmp_path):
    """A row's training per seed: the stages behind its cells' checkpoints, each once (the single-frame stage both
    T start from), followed through --init onto another page; ≥ where a chain reaches a stage no page logged."""
    def stage(run, minutes, init=None):
        return {"log": f"/work/runs9/{run}/train_log.jsonl", "config": {"init": init and f"/work/runs9/{init}/final"},
                "train_wall_s": 60.0 * minutes}

    def cell(run, t, k):
        label = f"{run}: train T={t}, 600 steps → eval T={t} {'tumbling' if t == 1 else 'sliding'} δ=5"
        return {**_cell(label, k), "command": f"streampi eval --checkpoint /work/runs9/{run}/final --frames {t}"}

    (tmp_path / "early.json").write_text(json.dumps({"cells": [], "training": [stage("a_t1", 10)]}))
    (tmp_path / "task.json").write_text(json.dumps({
        "cells": [cell("b_t1", 1, 30), cell("b_t5", 5, 60), cell("c_t5", 5, 50)],
        "training": [stage("b_t1", 5, "a_t1"), stage("b_t5", 20, "a_t1"), stage("c_t5", 7, "lost_t5")]}))
    table = build(tmp_path, (Row("whole", "task", {1: ("b_t1",), 5: ("b_t5",)}), Row("broken", "task", {5: ("c_t5",)})))
    whole, broken = table["rows"]
    assert whole["stages"] == [[["runs9/a_t1", 600.0], ["runs9/b_t1", 300.0], ["runs9/b_t5", 1200.0]]]
    assert whole["stages_whole"] == [True] and broken["stages_whole"] == [False]
    md = markdown(table)
    assert "| 100 | 35 |" in md and "| 100 | ≥7 |" in md
    assert total_training_minutes(table) == 42


def test_paired_counts_the_discordant_episodes_of_cells_on_the_same_seeds(tmp_path):
    from streampi.main_table import paired

    t5 = {**_cell("b_t5: train T=5, 1500 steps → eval T=5 sliding δ=5", 3, n=5), "outcomes": "11010"}
    t1 = {**_cell("b_t1: train T=1, 1500 steps → eval T=1 sliding δ=5", 2, n=5), "outcomes": "01011"}
    assert paired(t5, t1) == (1, 1) and paired(t1, t5) == (1, 1)
    assert paired(t5, {**t1, "outcomes": "00000"}) == (3, 0)
    assert paired(t5, {**t1, "seeds": [200000, 200004]}) is None  # other episodes: nothing to pair
    assert paired(t5, _cell("b_t1: ...", 2, n=5)) is None  # a cell without per-episode outcomes
    (tmp_path / "task_a.json").write_text(json.dumps({"cells": [t5, t1]}))
    md = markdown(build(tmp_path, (Row("task a", "task_a", {1: ("b_t1",), 5: ("b_t5",)}),)))
    assert "| [task a](task_a.md) | 40 % | – | 60 % | +20 pp; paired 1:1 (p=1.00) | 5 |" in md


def test_sign_test_p_is_the_two_sided_binomial_tail_of_the_discordant_pairs():
    from streampi.main_table import sign_test_p
    assert sign_test_p(0, 0) == 1.0 and sign_test_p(5, 5) == 1.0
    assert sign_test_p(10, 0) == sign_test_p(0, 10) == 2 / 2 ** 10
    assert abs(sign_test_p(8, 2) - 2 * (1 + 10 + 45) / 1024) < 1e-12  # P(X <= 2) + P(X >= 8), n = 10
