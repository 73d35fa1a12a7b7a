"""python -m streampi.experiments report: eval JSONs + train logs -> one markdown table, JSON and PNG."""
import json

import pytest

pytest.importorskip("matplotlib")

from PIL import Image  # noqa: E402  (matplotlib's own dependency)

from streampi.experiments import report, roll_lengths  # noqa: E402


def _checkpoint(tmp_path, name: str, frames: int, views: int = 1):
    ck = tmp_path / name / "final"
    ck.mkdir(parents=True)
    train = {"frames": frames, "steps": 600, "seed": 0, "train_wall_s": 12.5}
    (ck / "config.json").write_text(json.dumps({"model": {"num_views": views}, "extra": {"train": train}}))
    log = tmp_path / name / "train_log.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in [{"step": 10, "loss": 0.5}, {"step": 20, "loss": 0.2, "val_loss": 0.3}]))
    return ck, log


def _eval(tmp_path, ck, frames: int, interval: int, jitter: bool, answers_right: list[bool], tag: str, seed: int = 100000):
    n, k = len(answers_right), sum(answers_right)
    detail = [{"answer": 0, "touched": [ok, not ok, False], "success": ok} for ok in answers_right]
    r = {"config": {"checkpoint": str(ck), "frames": frames, "cache": "sliding", "interval": interval, "jitter": jitter, "seed": seed},
         "successes": k, "episodes": n, "success_rate": k / n, "wilson95": [max(0.0, k / n - 0.2), min(1.0, k / n + 0.2)],
         "by_swaps": {"0": {"rate": k / n, "episodes": n}}, "mean_policy_step_s": 0.015, "wall_s": 3.0,
         "command": f"streampi eval --checkpoint {ck} --interval {interval}", "episodes_detail": detail}
    p = tmp_path / f"eval_{tag}.json"
    p.write_text(json.dumps(r))
    return p


@pytest.mark.parametrize("cells", [2, 9, 60])  # side by side, and stacked (one bar per row) when there are many cells
def test_report_writes_table_json_and_plot(tmp_path, cells):
    ck1, log1 = _checkpoint(tmp_path, "a_t1", 1)
    ck5, log5 = _checkpoint(tmp_path, "a_t5", 5)
    evals = [_eval(tmp_path, ck1, 1, 7, False, [True, False, False, False], "t1")]
    evals += [_eval(tmp_path, ck5, 5, 5, i % 2 == 1, [True, True, True, False], f"t5_{i}") for i in range(cells - 1)]
    out = tmp_path / "results"
    report("demo", evals, [log1, log5], notes="Notes *here*.", out_dir=out)
    text = out.joinpath("demo.md").read_text()
    assert "Notes *here*." in text
    assert "| a_t1: train T=1, 600 steps → eval T=1 sliding δ=7 | 1/4 | 25.0 % |" in text
    assert "eval T=5 sliding δ=5" in text
    assert ("eval T=5 sliding δ~U{3..7}" in text) == (cells > 2)  # the jittered cells say so
    assert "touched a cup 4/4; only the right one 1/4; a wrong one first, then the right one 0" in text  # the right one in one
    assert text.count("streampi eval --checkpoint") == cells  # one command line per cell
    doc = json.loads(out.joinpath("demo.json").read_text())
    assert len(doc["cells"]) == cells and doc["cells"][0]["seeds"] == [100000, 100003]
    assert "outcomes" not in doc["cells"][0]  # these episodes do not say their seed: nothing to pair by
    assert [t["train_wall_s"] for t in doc["training"]] == [12.5, 12.5]
    assert out.joinpath("demo.png").stat().st_size > 10_000
    width, height = Image.open(out.joinpath("demo.png")).size
    assert width < 2500 and (height > width) == (cells > 30)  # many cells grow the page down, never sideways


def test_report_outcome_column_for_the_rolling_bottle(tmp_path):
    ck, log = _checkpoint(tmp_path, "bw_t5", 5, views=3)
    detail = [{"seed": 100000 + i, "success": i == 0, "touched_bottle": t, "closest_cm": c, "max_rise_cm": r, "roll_cm": roll}
              for i, (t, c, r, roll) in enumerate([(True, 2.0, 6.0, 5.0), (True, 4.0, 0.5, 12.0), (False, 9.0, 0.0, 20.0), (True, 3.0, 2.0, 8.0)])]
    r = {"config": {"checkpoint": str(ck), "frames": 5, "cache": "sliding", "interval": 5, "jitter": False, "seed": 100000,
                    "table_lift": 0.02},
         "successes": 1, "episodes": 4, "success_rate": 0.25, "wilson95": [0.05, 0.7], "by_swaps": {},
         "mean_policy_step_s": 0.02, "wall_s": 3.0, "command": "streampi eval --task rolling_bottle", "episodes_detail": detail}
    p = tmp_path / "eval_rb.json"
    p.write_text(json.dumps(r))
    out = tmp_path / "results"
    report("rb", [p], [log], out_dir=out)
    assert "| bw_t5: train T=5, 600 steps → eval T=5 sliding δ=5, 3 views, lift 2 cm |" in out.joinpath("rb.md").read_text()
    assert "touched 3/4; raised >1 cm 2; closest 4.0 cm (median); success on rolls < 10 cm 1/2, longer 0/2" in out.joinpath("rb.md").read_text()
    cell = json.loads(out.joinpath("rb.json").read_text())["cells"][0]
    assert (cell["touched"], cell["raised_1cm"], cell["median_closest_cm"]) == (3, 2, 4.0)
    assert cell["short_roll"] == [1, 2] and cell["long_roll"] == [0, 2]
    assert cell["outcomes"] == "1000"  # per seed, in seed order: main_table pairs cells by it


def test_roll_lengths_match_what_the_episode_stores():
    import sim

    env = sim.make("rolling_bottle", seed=7, image_size=16)
    env.reset()
    assert roll_lengths([7]) == [env.outcome()["roll_cm"]] and 3 < env.outcome()["roll_cm"] < 35
    env.close()


def test_report_keeps_committed_cells_whose_run_directory_is_gone(tmp_path):
    ck0, log0 = _checkpoint(tmp_path, "b_t5", 5)
    out = tmp_path / "results"
    # the cell, then more episodes of it on later seeds: two cells of one label
    report("page", [_eval(tmp_path, ck0, 5, 5, False, [True, True, False, False], "s0"),
                    _eval(tmp_path, ck0, 5, 5, False, [False] * 7 + [True], "s0_more", seed=100004)], [log0], out_dir=out)
    committed = tmp_path / "committed.json"
    committed.write_text(out.joinpath("page.json").read_text())
    (tmp_path / "b_t5").rename(tmp_path / "gone")  # seed 0's run directory is lost; seed 1 is evaluated now

    ck1, log1 = _checkpoint(tmp_path, "b_t5_s1", 5)
    report("page", [_eval(tmp_path, ck1, 5, 5, False, [True, False, False, False], "s1")], [log1], out_dir=out, keep=committed)
    doc = json.loads(out.joinpath("page.json").read_text())
    assert [c["label"].split(":")[0] for c in doc["cells"]] == ["b_t5", "b_t5", "b_t5_s1"]
    assert [c["successes"] for c in doc["cells"]] == [2, 1, 1]  # the kept cells' numbers are the committed ones
    assert [t["log"] for t in doc["training"]] == [str(log0), str(log1)]
    text = out.joinpath("page.md").read_text()
    assert "| b_t5: train T=5, 600 steps → eval T=5 sliding δ=5 | 2/4 | 50.0 % |" in text
    assert "| b_t5: train T=5, 600 steps → eval T=5 sliding δ=5 | 1/8 | 12.5 % |" in text  # each kept cell keeps its own row
    assert "| b_t5_s1: train T=5, 600 steps → eval T=5 sliding δ=5 | 1/4 | 25.0 % |" in text

    # a cell evaluated again on the same seeds replaces the committed one instead of appearing twice
    report("page", [_eval(tmp_path, ck1, 5, 5, False, [True, True, True, False], "s1b")], [log1], out_dir=out, keep=committed)
    assert [c["successes"] for c in json.loads(out.joinpath("page.json").read_text())["cells"]] == [2, 1, 3]


def test_report_draws_a_cell_whose_wilson_bound_rounds_inside_its_rate(tmp_path):
    """A 100 % cell's upper Wilson bound comes out as 0.9999999999999999 (session 24's seed-2 T=5 cell): the page is
    still drawn (matplotlib refuses negative error bars)."""
    ck, log = _checkpoint(tmp_path, "a_t5", 5)
    path = _eval(tmp_path, ck, 5, 7, False, [True] * 4, "all")
    r = json.loads(path.read_text())
    path.write_text(json.dumps({**r, "wilson95": [0.51, 0.9999999999999999]}))
    out = tmp_path / "results"
    report("demo", [path], [log], out_dir=out)
    assert "| 4/4 | 100.0 % | 51–100 % |" in out.joinpath("demo.md").read_text()
    assert out.joinpath("demo.png").stat().st_size > 10_000


def test_report_label_says_a_model_is_causal_inside_a_unit(tmp_path):
    """An ablation trained causal inside each unit shares its run names with the bidirectional chain (its own run
    directory): the label is what tells its cells apart."""
    ck_bi, log_bi = _checkpoint(tmp_path, "bi/w7dg_t5", 5)
    ck_causal, log_causal = _checkpoint(tmp_path, "causal/w7dg_t5", 5)
    config = json.loads((ck_causal / "config.json").read_text())
    (ck_causal / "config.json").write_text(json.dumps({**config, "model": {"num_views": 1, "intra_unit": "causal"}}))
    evals = [_eval(tmp_path, ck, 5, 7, False, [True, False], tag) for ck, tag in ((ck_bi, "bi"), (ck_causal, "causal"))]
    report("labels", evals, [log_bi, log_causal], out_dir=tmp_path / "results")
    labels = [c["label"] for c in json.loads((tmp_path / "results/labels.json").read_text())["cells"]]
    assert labels == ["w7dg_t5: train T=5, 600 steps → eval T=5 sliding δ=7",
                      "w7dg_t5: train T=5, 600 steps → eval T=5 sliding δ=7, causal inside a unit"]


def test_report_label_names_a_training_sampling_other_than_the_cells(tmp_path):
    """The δ=1 and random-interval ablations share the chain's run names too: the label names the last stage's
    history sampling when it is not the fixed spacing the cell evaluates at (nothing for a jittered cell)."""
    def trained(name, **sampling):
        ck, log = _checkpoint(tmp_path, name, 5)
        config = json.loads((ck / "config.json").read_text())
        config["extra"]["train"].update(sampling)
        (ck / "config.json").write_text(json.dumps(config))
        return ck, log

    models = [trained("fixed/w7dg_t5", interval="fixed", delta=7, mask="none"),
              trained("d1/w7dg_t5", interval="fixed", delta=1, mask="none"),
              trained("rand/w7dg_t5", interval="random", delta_min=3, delta_max=7, delta=5, mask="sample"),
              trained("randnm/w7dg_t5", interval="random", delta_min=3, delta_max=7, delta=5, mask="none")]
    evals = [_eval(tmp_path, ck, 5, 7, False, [True, False], f"e{i}") for i, (ck, _) in enumerate(models)]
    evals.append(_eval(tmp_path, models[0][0], 5, 7, True, [True, False], "jitter"))
    report("sampling", evals, [log for _, log in models], out_dir=tmp_path / "results")
    labels = [c["label"] for c in json.loads((tmp_path / "results/sampling.json").read_text())["cells"]]
    assert labels == ["w7dg_t5: train T=5, 600 steps → eval T=5 sliding δ=7",
                      "w7dg_t5: train T=5, 600 steps → eval T=5 sliding δ=7, trained δ=1",
                      "w7dg_t5: train T=5, 600 steps → eval T=5 sliding δ=7, trained δ~U{3..7} + masking",
                      "w7dg_t5: train T=5, 600 steps → eval T=5 sliding δ=7, trained δ~U{3..7}",
                      "w7dg_t5: train T=5, 600 steps → eval T=5 sliding δ~U{3..7}"]
    training = (tmp_path / "results/sampling.md").read_text().split("## Training")[1]
    assert '"interval": "fixed", "delta": 1, "mask": "none"' in training  # the stage's own line says it too


def test_chain_offsets_start_each_stage_where_its_init_ended():
    """The loss plot of a many-stage recipe: a stage starts at the steps of the stages before it, through --init."""
    from pathlib import Path

    from streampi.experiments import chain_offsets

    logs = {Path(f"runs/{n}/train_log.jsonl"): cfg for n, cfg in {
        "b1_t1": {"steps": 600, "init": None},
        "b2a_t5": {"steps": 300, "init": "runs/b1_t1/final"},
        "bw_t5": {"steps": 600, "init": "runs/b2a_t5/final"},
        "bdg_t5": {"steps": 600, "init": "runs/bw_t5/final"},
        "other_t5": {"steps": 100, "init": "/elsewhere/final"},  # its init is no run given: it starts at 0
    }.items()}
    assert {p.parent.name: o for p, o in chain_offsets(logs).items()} == \
        {"b1_t1": 0, "b2a_t5": 600, "bw_t5": 900, "bdg_t5": 1500, "other_t5": 0}


def _seeded_eval(tmp_path, name: str, successes: str, seed: int = 100000):
    """An eval JSON whose episodes say their seed and success (``successes``: "1" per success), shuffled."""
    detail = [{"seed": seed + i, "success": c == "1"} for i, c in enumerate(successes)][::-1]  # any order
    r = {"config": {"checkpoint": str(tmp_path / name / "final"), "frames": 5, "seed": seed},
         "successes": successes.count("1"), "episodes": len(successes), "episodes_detail": detail}
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps(r))
    return p


def test_paired_compares_eval_files_and_committed_cells_episode_by_episode(tmp_path, capsys):
    from streampi.experiments import main

    a = _seeded_eval(tmp_path, "a_t5", "1111111100")  # its checkpoint is gone: the label falls back to the run's name
    b = _seeded_eval(tmp_path, "b_t5", "0000001111")
    page = tmp_path / "page.json"
    page.write_text(json.dumps({"cells": [
        {"label": "b_t5: train T=5", "successes": 4, "episodes": 10, "seeds": [100000, 100009], "outcomes": "0000001111"},
        {"label": "b_t1: train T=1", "successes": 0, "episodes": 10, "seeds": [100000, 100009], "outcomes": "0" * 10},
        {"label": "b_t1: train T=1, again", "successes": 0, "episodes": 10, "seeds": [100000, 100009]}]}))
    assert main(["paired", str(a), str(b), f"{page}#b_t5"]) == 0
    out = capsys.readouterr().out
    rows = json.loads(out[: out.index("\n]") + 2])
    # a won seeds 0-5 (6 episodes), b won seeds 8-9 (2); they agree on 6-7
    for r in rows:
        assert (r["a_won"], r["b_won"], r["a_successes"], r["b_successes"]) == (6, 2, 8, 4)
        assert r["sign_test_p"] == pytest.approx(2 * (1 + 8 + 28) / 2 ** 8, rel=1e-3)  # two-sided, n = 8, k = 2
    assert rows[0]["a"] == "a_t5: eval T=5" and rows[1]["b"] == "b_t5: train T=5"
    assert "| 6 : 2 |" in out
    with pytest.raises(SystemExit, match="2 cells .* starting with 'b_t1'"):  # a prefix must pick one cell
        main(["paired", str(a), f"{page}#b_t1"])
    with pytest.raises(SystemExit, match="no per-episode outcomes"):
        main(["paired", str(a), f"{page}#b_t1: train T=1, again"])
    with pytest.raises(SystemExit, match="different seeds"):  # other episodes: nothing to pair
        main(["paired", str(a), str(_seeded_eval(tmp_path, "c_t5", "1" * 10, seed=300000))])
