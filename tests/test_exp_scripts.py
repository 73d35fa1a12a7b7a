"""The experiment scripts name their runs and cells from their arguments and env settings, and the committed result
pages and the report scripts find them by those names. These tests run scripts/exp_main_table.sh and the shell game's
chain (exp_shell_game.sh, _dart.sh, _window.sh, _eval.sh) with a stand-in python (tests/fake_experiment_py.py: no
training, no simulator) and pin the names and the chain of checkpoints that the committed commands produce."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fake_experiment_py import flag, many

REPO = Path(__file__).resolve().parents[1]
FAKE = Path(__file__).with_name("fake_experiment_py.py")

# session 19-22's hidden-ball recipe (docs/results/rolling_ball_hidden.md): focused, screened stage A without the state
HIDDEN_RECIPE = {"KEYPOINTS": "1", "STATE_DROPOUT_A": "1", "STATE_DROPOUT": "1", "FOCUS_A": "0:12:4",
                 "SCREEN_STEPS": "1000 2000", "SCREEN_A": "3 4 5", "STEPS_B": "3000"}


def run_with_fake(tmp_path: Path, script: str, *args: str, **env: str) -> list[dict]:
    """Runs scripts/SCRIPT ARGS with ``env`` and the stand-in python, and returns the commands it ran, one dict each
    (appended to tmp_path/log.jsonl), with their --out relative to tmp_path/runs."""
    runs, log = tmp_path / "runs", tmp_path / "log.jsonl"
    log.touch()
    start = len(log.read_text().splitlines())
    run_under_fake(tmp_path, script, *args, **env)
    entries = [json.loads(line) for line in log.read_text().splitlines()[start:]]
    for e in entries:  # names relative to the run directory (pick-looking prints its pick: no --out)
        e["out"] = e["out"] and os.path.relpath(e["out"], runs)
    return entries


def run_under_fake(tmp_path: Path, script: str, *args: str, **env: str) -> subprocess.CompletedProcess:
    """Runs scripts/SCRIPT ARGS with ``env`` and the stand-in python logging to tmp_path/log.jsonl; its output."""
    full_env = {**os.environ, "PY": f"{sys.executable} {FAKE}", "FAKE_LOG": str(tmp_path / "log.jsonl"), **env}
    return subprocess.run(["bash", str(REPO / "scripts" / script), *args], cwd=REPO, env=full_env, check=True,
                          capture_output=True, text=True, timeout=120)


def run_script(tmp_path: Path, task: str, seed: int, ts: str, **env: str) -> list[dict]:
    """Runs exp_main_table.sh TASK RUNS SEED TS with ``env``; the stand-in's log of it."""
    return run_with_fake(tmp_path, "exp_main_table.sh", task, str(tmp_path / "runs"), str(seed), *ts.split(), **env)


def outs(entries: list[dict], command: str) -> set[str]:
    return {e["out"] for e in entries if e["command"] == command}


def last_of(args: list[str], *names: str) -> str | None:
    """Which of the flags ``names`` comes last in ``args`` (None when none does)."""
    given = [a for a in args if a in names]
    return given[-1] if given else None


def arg(entry: dict, name: str) -> str | None:
    """The last value of flag ``name`` in the logged command (None when it has none)."""
    return flag(entry["args"], name)


def report_inputs(entry: dict, runs: Path) -> tuple[set[str], set[str]]:
    """The eval JSONs and training logs a logged ``experiments report`` command was given, relative to ``runs``."""
    args = entry["args"]
    evals = {os.path.relpath(p, runs) for p in args[args.index("--eval") + 1: args.index("--train-log")]}
    logs = {os.path.relpath(p, runs) for p in args[args.index("--train-log") + 1: args.index("--notes-file")]}
    return evals, logs


def by_out(entries: list[dict], out: str) -> dict:
    (entry,) = [e for e in entries if e["out"] == out]
    return entry


def test_hidden_ball_recipe_with_a2_names_every_run_and_cell_a2(tmp_path: Path) -> None:
    """Session 22's command (STEPS_A2=3000): the names in the committed page, and stage B starts from A2."""
    log = run_script(tmp_path, "rolling_ball_hidden", 0, "1 3 5", **HIDDEN_RECIPE, STEPS_A2="3000")
    assert outs(log, "record") == {"rbh_ds"}
    assert outs(log, "train") == {
        "h_ksa1fx12a_t1_i3", "h_ksa1fx12a_t1_i4", "h_ksa1fx12a_t1_i5",  # the screen's candidates
        "h_ksa1fx12a_t1", "h_ksa1fx12s1a2_t1",  # A (the pick trained on) and A2
        "h_ksa1fx12s1a2b3000_t1", "h_ksa1fx12s1a2b3000_t3", "h_ksa1fx12s1a2b3000_t5"}
    prefix = "eval/rbh_k_sa1_f_x12_s1_a2_b3000_"
    assert outs(log, "eval") == {"eval/sel_h_ksa1fx12a", "eval/sel_h_ksa1fx12s1a2",
                                 *(prefix + c for c in ("t1", "t3", "t5", "t5x1", "t5x3", "t5t"))}
    a2 = by_out(log, "h_ksa1fx12s1a2_t1")
    assert arg(a2, "--init").endswith("runs/h_ksa1fx12a_t1/final")
    assert arg(a2, "--focus") == "0:12:4" and arg(a2, "--state-dropout") == "1"
    for t in (1, 3, 5):
        b = by_out(log, f"h_ksa1fx12s1a2b3000_t{t}")
        assert arg(b, "--init").endswith("runs/h_ksa1fx12s1a2_t1/final") and arg(b, "--frames") == str(t)
        assert arg(b, "--steps") == "3000"
    # the screen: two rounds, the better half (2 of 3) on to step 2000, A goes on with its pick's training seed
    stops = [(e["out"], arg(e, "--stop-at")) for e in log if e["command"] == "train" and "--stop-at" in e["args"]]
    assert sorted(stops) == [("h_ksa1fx12a_t1_i3", "1000"), ("h_ksa1fx12a_t1_i3", "2000"), ("h_ksa1fx12a_t1_i4", "1000"),
                             ("h_ksa1fx12a_t1_i4", "2000"), ("h_ksa1fx12a_t1_i5", "1000")]
    assert arg(by_out(log, "h_ksa1fx12a_t1"), "--seed") == "3"


def test_dagger_round_on_seed_1_names_its_data_runs_and_cells(tmp_path: Path) -> None:
    """Session 21's DAgger round (no A2): the stage-B names without a2, each T fine-tuned from its own stage B."""
    log = run_script(tmp_path, "rolling_ball_hidden", 1, "1 5", **HIDDEN_RECIPE, DAGGER="1", STEPS_D="1500", CROSS="0")
    assert outs(log, "record") == {"rbh_ds_s1", "rbhksa1fx12s1b3000_dagger1_s1"}
    dg = by_out(log, "rbhksa1fx12s1b3000_dagger1_s1")
    # a copy of stage B's 240 episodes, resumed to 120 more, driven by stage B's T=5 model
    assert arg(dg, "--driver").endswith("runs/h_ksa1fx12s1b3000_t5_s1/final") and arg(dg, "--episodes") == "360"
    assert arg(dg, "--seed") == "15000"
    assert {"h_ksa1fx12s1b3000_t1_s1", "h_ksa1fx12s1b3000_t5_s1", "h_ksa1fx12s1b3000dg1_t1_s1",
            "h_ksa1fx12s1b3000dg1_t5_s1"} <= outs(log, "train")
    for t in (1, 5):
        run = by_out(log, f"h_ksa1fx12s1b3000dg1_t{t}_s1")
        assert arg(run, "--init").endswith(f"runs/h_ksa1fx12s1b3000_t{t}_s1/final")
        assert arg(run, "--dataset").endswith("runs/rbhksa1fx12s1b3000_dagger1_s1") and arg(run, "--steps") == "1500"
    prefix = "eval/rbh_s1_k_sa1_f_x12_s1_b3000_"
    assert {e for e in outs(log, "eval") if e.startswith(prefix)} == {
        prefix + c for c in ("t1", "t5", "dg1_t1", "dg1_t5", "dg1_t5x1")}


def test_dagger_rounds_of_other_steps_are_other_runs(tmp_path: Path) -> None:
    """STEPS_D other than 1500 marks the round (d<steps>): its models are not the 1500-step ones, which the script
    would otherwise take as done and skip."""
    log = run_script(tmp_path, "rolling_ball_hidden", 0, "1 5", **HIDDEN_RECIPE, DAGGER="2", CROSS="0")  # STEPS_D = STEPS_B
    assert {"rbhksa1fx12s1b3000_dagger1d3000", "rbhksa1fx12s1b3000_dagger2d3000"} <= outs(log, "record")
    round2 = by_out(log, "h_ksa1fx12s1b3000dg2d3000_t5")
    assert arg(round2, "--init").endswith("runs/h_ksa1fx12s1b3000dg1d3000_t5/final") and arg(round2, "--steps") == "3000"
    assert arg(by_out(log, "rbhksa1fx12s1b3000_dagger2d3000"), "--driver").endswith("runs/h_ksa1fx12s1b3000dg1d3000_t5/final")
    assert "eval/rbh_k_sa1_f_x12_s1_b3000_dg2d3000_t5x1" in outs(log, "eval")


@pytest.mark.parametrize("pool, run_mark, cell_mark", [("4", "b", ""), ("2", "bp2", "p2_")])
def test_plain_task_names_ablations_and_pooling(tmp_path: Path, pool: str, run_mark: str, cell_mark: str) -> None:
    """No markers (the rolling ball came first: no run prefix), with the ablation variants, and with POOL=2."""
    log = run_script(tmp_path, "rolling_ball", 0, "1 5", VARIANTS="causal d1 nm", POOL=pool)
    expected = {"a_t1", f"{run_mark}_t1", f"{run_mark}_t5", f"{run_mark}_causal", f"{run_mark}_d1", f"{run_mark}_nm"}
    assert outs(log, "train") == expected | ({"ap2_t1"} if pool == "2" else set())
    cells = ("t1", "t5", "t5x1", "t5x3", "t5t", "causal", "d1", "nm", "nmx1")
    assert {e for e in outs(log, "eval") if not e.startswith("eval/sel_")} == {f"eval/rball_{cell_mark}{c}" for c in cells}
    assert arg(by_out(log, f"{run_mark}_d1"), "--delta") == "1"
    nm = by_out(log, f"{run_mark}_nm")
    assert arg(nm, "--interval") == "fixed" and arg(nm, "--delta") == "5" and arg(nm, "--mask") == "none"
    assert arg(by_out(log, f"{run_mark}_causal"), "--intra-unit") == "causal"


def test_report_collects_every_cell_and_run_of_the_recipe(tmp_path: Path) -> None:
    """scripts/report_main_table.sh keeps its own lists of cell and run names: each name the recipes above make is on
    them (the candidates of the screen are not: one of them is copied to A)."""
    made = run_script(tmp_path, "rolling_ball_hidden", 0, "1 3 5", **HIDDEN_RECIPE, STEPS_A2="3000")
    made += run_script(tmp_path, "rolling_ball_hidden", 1, "1 5", **HIDDEN_RECIPE, DAGGER="2", STEPS_D="1500", CROSS="0")
    log, runs = tmp_path / "log.jsonl", tmp_path / "runs"
    log.write_text("")
    subprocess.run(["bash", str(REPO / "scripts/report_main_table.sh"), "rolling_ball_hidden", str(runs)], cwd=REPO,
                   env={**os.environ, "PY": f"{sys.executable} {FAKE}", "FAKE_LOG": str(log)}, check=True, timeout=60)
    (entry,) = [json.loads(line) for line in log.read_text().splitlines()]
    evals, logs = report_inputs(entry, runs)
    cells = {e["out"] + ".json" for e in made if e["command"] == "eval" and not e["out"].startswith("eval/sel_")}
    trained = {e["out"] + "/train_log.jsonl" for e in made if e["command"] == "train" and "_i" not in e["out"]}
    assert cells - evals == set() and trained - logs == set()
    assert evals <= cells and logs <= trained  # nothing else is in the run directory


def test_rerun_skips_everything_already_done(tmp_path: Path) -> None:
    """The script resumes: a second run over the same directory trains and evaluates nothing again."""
    first = run_script(tmp_path, "rolling_ball_hidden", 0, "1 5", **HIDDEN_RECIPE, STEPS_A2="3000")
    (tmp_path / "log.jsonl").write_text("")
    again = run_script(tmp_path, "rolling_ball_hidden", 0, "1 5", **HIDDEN_RECIPE, STEPS_A2="3000")
    assert first and [e["command"] for e in again] == []


def run_shell_game_chain(tmp_path: Path, seed: int) -> list[dict]:
    """scripts/exp_shell_game_chain.sh RUNS SEED 5 1 (session 24's command with seed 2): the stand-in's log of it."""
    return run_with_fake(tmp_path, "exp_shell_game_chain.sh", str(tmp_path / "runs"), str(seed), "5", "1")


def test_shell_game_chain_from_scratch_starts_each_stage_from_its_own_seed(tmp_path: Path) -> None:
    """A second training seed of the whole chain: every stage of seed 2 starts from seed 2's previous stage (never
    seed 0's models), its DAgger rounds are driven by its own T=5 models, and stage 1 is shared by every T."""
    log = run_shell_game_chain(tmp_path, 2)
    chain = ["s2a_f_t{T}_s2", "s2a_f_t{T}_s22", "s2a_fx_t{T}_s2", "s2a_fd_t{T}_s2", "s2a_fm_t{T}_s2", "dt_t{T}_s2",
             "dt2_t{T}_s2", "dg_t{T}_s2", "dg2_t{T}_s2", "dg3_t{T}_s2", "dg4_t{T}_s2", "w7_t{T}_s2", "w7dg_t{T}_s2"]
    assert outs(log, "train") == {"s1_t1_s2"} | {run.format(T=t) for run in chain for t in (1, 5)}
    for t in (1, 5):
        previous = "s1_t1_s2"
        for run in (r.format(T=t) for r in chain):
            entry = by_out(log, run)
            assert arg(entry, "--init").endswith(f"runs/{previous}/final"), run
            assert arg(entry, "--seed") == "2" and arg(entry, "--frames") == str(t)
            previous = run
        assert arg(by_out(log, f"w7dg_t{t}_s2"), "--delta") == "7"
    drivers = {e["out"]: arg(e, "--driver") for e in log if e["command"] == "record" and arg(e, "--driver")}
    assert {out: os.path.relpath(d, tmp_path / "runs") for out, d in drivers.items()} == {
        "sg_dagger": "dt2_t5_s2/final", "sg_dagger2": "dg_t5_s2/final", "sg_dagger3": "dg2_t5_s2/final",
        "sg_dagger4": "dg3_t5_s2/final", "sg_w7dg_s2": "w7_t5_s2/final"}
    assert arg(by_out(log, "sg_w7dg_s2"), "--seed") == "6000"  # seed 0's round used 5000.., seed 1's 5500..
    assert outs(log, "eval") == {f"eval/w7dg_s2_none_{c}_i7" for c in ("t1", "t5s", "t5x1")}


def test_shell_game_report_collects_the_chain_from_scratch(tmp_path: Path) -> None:
    """scripts/report_shell_game_run5.sh finds every cell of seed 2's chain and every stage's training log (the wall
    time of the whole chain), and with KEEP=1 keeps the committed page's cells (their run directories are gone)."""
    made = run_shell_game_chain(tmp_path, 2)
    runs = tmp_path / "runs"
    (runs / "notes_run5.md").write_text("notes")
    (entry,) = run_with_fake(tmp_path, "report_shell_game_run5.sh", str(runs), KEEP="1")
    evals, logs = report_inputs(entry, runs)
    assert evals == {e["out"] + ".json" for e in made if e["command"] == "eval"}
    assert logs == {e["out"] + "/train_log.jsonl" for e in made if e["command"] == "train"}
    assert arg(entry, "--keep") == "docs/results/shell_game_run5.json"


def test_shell_game_chain_resumes(tmp_path: Path) -> None:
    """A second run of the chain over the same directory records, trains and evaluates nothing again."""
    first = run_shell_game_chain(tmp_path, 2)
    assert first and run_shell_game_chain(tmp_path, 2) == []


def test_shell_game_ablation_from_scratch_trains_every_stage_on_the_chains_data(tmp_path: Path) -> None:
    """DATA_FROM + EXTRA (session 25's causal ablation): the ablation's run directory records nothing, links the
    chain's recordings and its stage 1, and trains every later stage with the changed flag, each from its own previous
    stage; its cells are the chain's, in its own directory."""
    run_shell_game_chain(tmp_path, 2)
    ablation = tmp_path / "runs" / "causal"
    log = run_with_fake(tmp_path, "exp_shell_game_chain.sh", str(ablation), "2", "5",
                        DATA_FROM=str(tmp_path / "runs"), EXTRA="--intra-unit causal")
    assert outs(log, "record") == set()
    assert (ablation / "sg_dagger4").resolve() == (tmp_path / "runs" / "sg_dagger4").resolve()
    chain = ["s2a_f_t5_s2", "s2a_f_t5_s22", "s2a_fx_t5_s2", "s2a_fd_t5_s2", "s2a_fm_t5_s2", "dt_t5_s2", "dt2_t5_s2",
             "dg_t5_s2", "dg2_t5_s2", "dg3_t5_s2", "dg4_t5_s2", "w7_t5_s2", "w7dg_t5_s2"]
    assert outs(log, "train") == {f"causal/{run}" for run in chain}
    previous = "s1_t1_s2"
    for run in chain:
        entry = by_out(log, f"causal/{run}")
        assert arg(entry, "--init").endswith(f"runs/causal/{previous}/final"), run
        assert arg(entry, "--intra-unit") == "causal" and arg(entry, "--frames") == "5", run
        previous = run
    assert outs(log, "eval") == {f"causal/eval/w7dg_s2_none_{c}_i7" for c in ("t5s", "t5x1")}
    # the report takes the ablation's directory second: its cells and stage logs beside the chain's
    (tmp_path / "runs" / "notes_run5.md").write_text("notes")
    (entry,) = run_with_fake(tmp_path, "report_shell_game_run5.sh", str(tmp_path / "runs"), str(ablation), KEEP="1")
    evals, logs = report_inputs(entry, tmp_path / "runs")
    assert {f"causal/eval/w7dg_s2_none_{c}_i7.json" for c in ("t5s", "t5x1")} <= evals
    assert {"eval/w7dg_s2_none_t5s_i7.json", "eval/w7dg_s2_none_t1_i7.json"} <= evals
    assert {f"causal/{run}/train_log.jsonl" for run in chain} <= logs and "w7dg_t5_s2/train_log.jsonl" in logs


def test_shell_game_ablation_from_scratch_refuses_a_directory_without_the_data(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {**os.environ, "PY": f"{sys.executable} {FAKE}", "FAKE_LOG": str(tmp_path / "log"), "DATA_FROM": str(empty)}
    done = subprocess.run(["bash", str(REPO / "scripts/exp_shell_game_chain.sh"), str(tmp_path / "runs"), "2", "5"],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode != 0 and f"DATA_FROM={empty} has no sg_ds" in done.stderr
    assert not (tmp_path / "log").exists()  # nothing ran


@pytest.mark.parametrize("extra, expect", [
    ("--interval fixed --delta 1 --mask none", {"--interval": "fixed", "--delta": "1", "--mask": "none"}),
    ("--interval random --mask sample", {"--interval": "random", "--mask": "sample"}),
])
def test_shell_game_ablation_sampling_overrides_every_stages_own(tmp_path: Path, extra: str, expect: dict) -> None:
    """The δ=1 and random-interval ablations from scratch: EXTRA comes last on every stage's line, so it wins over
    the stage's own sampling (stages 2a-2a2 random intervals with masking, 2ax-dg4 fixed δ=5, w7-w7dg fixed δ=7)."""
    run_shell_game_chain(tmp_path, 2)
    log = run_with_fake(tmp_path, "exp_shell_game_chain.sh", str(tmp_path / "runs" / "ab"), "2", "5",
                        DATA_FROM=str(tmp_path / "runs"), EXTRA=extra)
    trained = [e for e in log if e["command"] == "train"]
    assert len(trained) == 13
    for entry in trained:
        assert {name: arg(entry, name) for name in expect} == expect, entry["out"]


def test_shell_game_report_collects_several_ablations_from_scratch(tmp_path: Path) -> None:
    """report_shell_game_run5.sh RUNS ABLATION... (session 26: causal, δ=1, random intervals): every ablation
    directory's cells (T=3 and T=5, and δ=1's at its own spacing) and stage logs beside the chain's."""
    run_shell_game_chain(tmp_path, 2)
    runs = tmp_path / "runs"
    for name, extra in (("d1", "--interval fixed --delta 1 --mask none"), ("rand", "--interval random --mask sample")):
        run_with_fake(tmp_path, "exp_shell_game_chain.sh", str(runs / name), "2", "5", "3", DATA_FROM=str(runs), EXTRA=extra)
    # the δ=1 models at their own spacing (session 26: T=5, session 27: T=3)
    run_with_fake(tmp_path, "exp_shell_game_eval.sh", str(runs / "d1"), "100", "1", "t3", "t5s",
                  STAGE="w7dg", SWAPS="none", INTERVAL="1", SEED_SFX="_s2", SUFFIX="_i1")
    (runs / "notes_run5.md").write_text("notes")
    (entry,) = run_with_fake(tmp_path, "report_shell_game_run5.sh", str(runs), str(runs / "d1"), str(runs / "rand"))
    evals, logs = report_inputs(entry, runs)
    for name in ("d1", "rand"):
        assert {f"{name}/eval/w7dg_s2_none_{c}_i7.json" for c in ("t3", "t5s", "t5x1")} <= evals
        assert {f"{name}/{run}_t{t}_s2/train_log.jsonl" for run in ("s2a_f", "w7dg") for t in (3, 5)} <= logs
    assert {f"d1/eval/w7dg_s2_none_{c}_i1.json" for c in ("t3", "t5s")} <= evals
    assert "eval/w7dg_s2_none_t1_i7.json" in evals and arg(entry, "--keep") is None


def test_shell_game_swap_round_starts_from_run_5_and_adds_driven_swap_episodes(tmp_path: Path) -> None:
    """scripts/exp_shell_game_swaps.sh RUN5 RUN6 2 1 5 (session 27): the 0-1 swap episodes are driven by seed 2's run-5
    T=5 model and appended to its run-5 data, every T starts from its own run-5 model, and a rerun does nothing."""
    run_shell_game_chain(tmp_path, 2)
    runs = tmp_path / "runs"
    log = run_with_fake(tmp_path, "exp_shell_game_swaps.sh", str(runs), str(runs / "r6"), "2", "1", "5")
    (rec,) = [e for e in log if e["command"] == "record"]
    assert rec["out"] == "r6/sg_sw1_s2" and "swaps=easy" in rec["args"] and "--resume" in rec["args"]
    assert os.path.relpath(arg(rec, "--driver"), runs) == "w7dg_t5_s2/final"
    assert arg(rec, "--episodes") == str(840 + 240) and arg(rec, "--seed") == "9000"
    assert outs(log, "train") == {"r6/sw1_t1_s2", "r6/sw1_t5_s2"}
    for t in (1, 5):
        entry = by_out(log, f"r6/sw1_t{t}_s2")
        assert os.path.relpath(arg(entry, "--init"), runs) == f"w7dg_t{t}_s2/final"
        assert arg(entry, "--dataset") == str(runs / "r6" / "sg_sw1_s2")
        assert (arg(entry, "--focus"), arg(entry, "--delta"), arg(entry, "--frames")) == ("9:26:3", "7", str(t))
    assert run_with_fake(tmp_path, "exp_shell_game_swaps.sh", str(runs), str(runs / "r6"), "2", "1", "5") == []
    # DECIDE=1: run 3's decision stage on the one-swap episodes, then the motor recovery, each from the stage before
    log = run_with_fake(tmp_path, "exp_shell_game_swaps.sh", str(runs), str(runs / "r6"), "2", "1", "5", DECIDE="1")
    assert outs(log, "train") == {f"r6/sw1{s}_t{t}_s2" for s in ("d", "m") for t in (1, 5)} and outs(log, "record") == set()
    for t in (1, 5):
        decide, motor = by_out(log, f"r6/sw1d_t{t}_s2"), by_out(log, f"r6/sw1m_t{t}_s2")
        assert os.path.relpath(arg(decide, "--init"), runs) == f"r6/sw1_t{t}_s2/final"
        assert (arg(decide, "--where"), arg(decide, "--focus"), arg(decide, "--batch-size")) == ("swaps==1", "20:26:100000", "64")
        assert os.path.relpath(arg(motor, "--init"), runs) == f"r6/sw1d_t{t}_s2/final" and arg(motor, "--where") is None


def test_shell_game_swap_round_can_start_from_a_budget_runs_first_dagger_round(tmp_path: Path) -> None:
    """FROM=bdg scripts/exp_shell_game_swaps.sh BUDGET_RUNS RUNS 3 1 5 (session 37): the swap episodes are driven by
    the budget run's bdg T=5 model and appended to its 360 episodes, each T starts from its own bdg model, and the
    report (FROM=bdg NAME=...) takes the bdg cells as the "before" and sw2's cells and logs after ROUND2=1."""
    runs = tmp_path / "runs"
    run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(runs), "3", "1", "5")
    log = run_with_fake(tmp_path, "exp_shell_game_swaps.sh", str(runs), str(runs / "sw"), "3", "1", "5",
                        FROM="bdg", DECIDE="1", ROUND2="1")
    first, second = [e for e in log if e["command"] == "record"]
    assert first["out"] == "sw/sg_sw1_s3" and os.path.relpath(arg(first, "--driver"), runs) == "bdg_t5_s3/final"
    assert (arg(first, "--episodes"), arg(first, "--seed")) == (str(360 + 240), "9500")
    assert os.path.relpath(arg(second, "--driver"), runs) == "sw/sw1m_t5_s3/final"
    for t in (1, 5):
        assert os.path.relpath(arg(by_out(log, f"sw/sw1_t{t}_s3"), "--init"), runs) == f"bdg_t{t}_s3/final"
        assert os.path.relpath(arg(by_out(log, f"sw/sw2_t{t}_s3"), "--init"), runs) == f"sw/sw1m_t{t}_s3/final"
    for stage, where in (("bdg", runs), ("sw1m", runs / "sw"), ("sw2", runs / "sw")):
        run_with_fake(tmp_path, "exp_shell_game_eval.sh", str(where), "100", "2", "t1", "t5s",
                      STAGE=stage, SWAPS="easy", INTERVAL="7", SEED_SFX="_s3", SUFFIX="_i7")
    (runs / "sw" / "notes_run6.md").write_text("notes")
    (runs / "sw" / "eval" / "sw2_s3_easy_t5s_i7_hold.json").write_text("{}")  # a cell with the arms held (HOLD=1)
    (entry,) = run_with_fake(tmp_path, "report_shell_game_run6.sh", str(runs), str(runs / "sw"), "3",
                             FROM="bdg", NAME="shell_game_budget_swaps")
    evals, logs = report_inputs(entry, runs)
    assert evals == {f"{d}eval/{s}_s3_easy_{c}_i7.json" for d, s in (("", "bdg"), ("sw/", "sw1m"), ("sw/", "sw2"))
                     for c in ("t1", "t5s")} | {"sw/eval/sw2_s3_easy_t5s_i7_hold.json"}
    assert logs == {f"sw/{s}_t{t}_s3/train_log.jsonl" for s in ("sw1", "sw1d", "sw1m", "sw2") for t in (1, 5)}
    assert arg(entry, "--name") == "shell_game_budget_swaps"


def test_shell_game_eval_keeps_a_finished_cell_unless_told_to_rerun_it(tmp_path: Path) -> None:
    """exp_shell_game_eval.sh: a cell whose result JSON exists is not evaluated again (the committed results of a
    run must not be overwritten by a rerun of the script); SKIP_DONE=0 evaluates it anew."""
    runs = tmp_path / "runs"
    cells = ("100", "2", "t1", "t5s")
    env = dict(STAGE="bdg", SWAPS="none", INTERVAL="7", SUFFIX="_i7")
    first = run_with_fake(tmp_path, "exp_shell_game_eval.sh", str(runs), *cells, **env)
    assert outs(first, "eval") == {"eval/bdg_none_t1_i7", "eval/bdg_none_t5s_i7"}
    (runs / "eval" / "bdg_none_t1_i7.json").unlink()  # one cell lost: only it runs again
    assert outs(run_with_fake(tmp_path, "exp_shell_game_eval.sh", str(runs), *cells, **env), "eval") == \
        {"eval/bdg_none_t1_i7"}
    assert run_with_fake(tmp_path, "exp_shell_game_eval.sh", str(runs), *cells, **env) == []
    again = run_with_fake(tmp_path, "exp_shell_game_eval.sh", str(runs), *cells, SKIP_DONE="0", **env)
    assert outs(again, "eval") == {"eval/bdg_none_t1_i7", "eval/bdg_none_t5s_i7"}
    held = run_with_fake(tmp_path, "exp_shell_game_eval.sh", str(runs), *cells, HOLD="1", **env)  # session 37
    assert outs(held, "eval") == {"eval/bdg_none_t1_i7_hold", "eval/bdg_none_t5s_i7_hold"}
    assert all("--hold-until-turn" in e["args"] for e in held)


def test_shell_game_run6_report_collects_before_and_after_the_swap_round(tmp_path: Path) -> None:
    """report_shell_game_run6.sh RUN5 RUN6 2: the run-5 models' 0-1 swap cells (before), sw1's and sw1m's (after), and
    the swap stages' training logs."""
    run_shell_game_chain(tmp_path, 2)
    runs, r6 = tmp_path / "runs", tmp_path / "runs" / "r6"
    run_with_fake(tmp_path, "exp_shell_game_swaps.sh", str(runs), str(r6), "2", "1", "5", DECIDE="1")
    for stage, where in (("w7dg", runs), ("sw1", r6), ("sw1m", r6)):
        run_with_fake(tmp_path, "exp_shell_game_eval.sh", str(where), "100", "2", "t1", "t5s",
                      STAGE=stage, SWAPS="easy", INTERVAL="7", SEED_SFX="_s2", SUFFIX="_i7")
    (r6 / "notes_run6.md").write_text("notes")
    (entry,) = run_with_fake(tmp_path, "report_shell_game_run6.sh", str(runs), str(r6), "2")
    evals, logs = report_inputs(entry, runs)
    assert evals == {f"{d}eval/{s}_s2_easy_{c}_i7.json" for d, s in (("", "w7dg"), ("r6/", "sw1"), ("r6/", "sw1m"))
                     for c in ("t1", "t5s")}
    assert logs == {f"r6/{s}_t{t}_s2/train_log.jsonl" for s in ("sw1", "sw1d", "sw1m") for t in (1, 5)}
    assert arg(entry, "--name") == "shell_game_run6"
    # ROUND2=1: one more DAgger round driven by sw1m's T=5 model on sw1's data, every T from its sw1m model
    log = run_with_fake(tmp_path, "exp_shell_game_swaps.sh", str(runs), str(runs / "r6"), "2", "1", "5", DECIDE="1", ROUND2="1")
    (rec,) = [e for e in log if e["command"] == "record"]
    assert rec["out"] == "r6/sg_sw2_s2" and os.path.relpath(arg(rec, "--driver"), runs) == "r6/sw1m_t5_s2/final"
    assert arg(rec, "--episodes") == str(840 + 2 * 240) and arg(rec, "--seed") == "9250"
    assert outs(log, "train") == {"r6/sw2_t1_s2", "r6/sw2_t5_s2"}
    assert os.path.relpath(arg(by_out(log, "r6/sw2_t5_s2"), "--init"), runs) == "r6/sw1m_t5_s2/final"
    assert (runs / "r6" / "sg_sw2_s2" / ".done").exists()


def test_shell_game_budget_recipe_chains_its_stages_from_its_own_recordings(tmp_path: Path) -> None:
    """scripts/exp_shell_game_budget.sh RUNS 0 1 5 (session 28): its own 240 noisy demonstrations, the single-frame
    stage shared by every T, five stages per T each from the one before, a DAgger round driven by
    bw's T=5 model on a copy of the demonstrations, the cells of bdg and bw; a rerun does nothing. The smaller T train
    on one torch thread; T=5 on one, or on two for the stages it starts after the other lane has finished."""
    runs = tmp_path / "runs"
    log = run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(runs), "0", "1", "5")
    demos, dagger = [e for e in log if e["command"] == "record"]
    assert demos["out"] == "sg_b240" and arg(demos, "--perturb-std") == "0.03" and arg(demos, "--driver") is None
    assert arg(demos, "--instruction") == "find the ball" and "swaps=none" in demos["args"]
    assert dagger["out"] == "sg_bdg" and os.path.relpath(arg(dagger, "--driver"), runs) == "bw_t5/final"
    assert (arg(dagger, "--episodes"), arg(dagger, "--seed"), arg(dagger, "--interval")) == ("360", "7000", "7")
    chain = ["b2a", "b2ax", "b2ad", "b2am", "bw", "bdg"]
    assert outs(log, "train") == {"b1_t1"} | {f"{s}_t{t}" for s in chain for t in (1, 5)}
    assert arg(by_out(log, "b1_t1"), "--dataset") == str(runs / "sg_b240") and arg(by_out(log, "b1_t1"), "--init") is None
    for t in (1, 5):
        previous = "b1_t1"
        for stage in chain:
            entry = by_out(log, f"{stage}_t{t}")
            assert os.path.relpath(arg(entry, "--init"), runs) == f"{previous}/final", stage
            assert arg(entry, "--frames") == str(t) and arg(entry, "--threads") in ({"1"} if t == 1 else {"1", "2"})
            assert arg(entry, "--dataset") == str(runs / ("sg_bdg" if stage == "bdg" else "sg_b240"))
            previous = f"{stage}_t{t}"
        assert (arg(by_out(log, f"b2a_t{t}"), "--interval"), arg(by_out(log, f"b2a_t{t}"), "--mask")) == ("random", "sample")
        assert arg(by_out(log, f"b2ad_t{t}"), "--batch-size") == "64"
        assert {arg(by_out(log, f"{s}_t{t}"), "--delta") for s in ("bw", "bdg")} == {"7"}
    assert outs(log, "eval") == {f"eval/{s}_none_{c}_i7" for s in ("bdg", "bw") for c in ("t1", "t5s", "t5x1")}
    assert "evaluated" in (runs / "budget_times.txt").read_text()
    assert run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(runs), "0", "1", "5") == []


def test_shell_game_budget_lanes_run_the_smaller_T_in_turn_and_give_the_largest_both_cores_after(tmp_path: Path) -> None:
    """Two lanes, one per core: T=3 then T=1 on one thread each, beside T=5; T=5 alone (nothing left for the second
    lane) trains every stage on two threads."""
    log = run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(tmp_path / "runs"), "0", "1", "3", "5")
    rest = [e["out"] for e in log if e["command"] == "train" and e["out"].endswith(("_t1", "_t3")) and e["out"] != "b1_t1"]
    assert rest == [f"{s}_t{t}" for t in (3, 1) for s in ("b2a", "b2ax", "b2ad", "b2am", "bw")] + ["bdg_t3", "bdg_t1"]
    assert {arg(e, "--threads") for e in log if e["out"] in rest} == {"1"}
    times = (tmp_path / "runs" / "budget_times.txt").read_text()
    assert all(f"{phase}_t{t} " in times for phase in ("bw", "bdg") for t in (1, 3, 5))
    top = [e for e in log if e["command"] == "train" and e["out"].endswith("_t5")]
    marker = str(tmp_path / "runs" / ".rest_lane_done")
    # a T=5 stage that starts while the other lane runs widens when it ends; one that starts after has both cores.
    # With the fake's instant stages the other lane may well end first: only a phase's first stage is sure to be the former
    flags = [(arg(e, "--threads"), arg(e, "--widen-when"), arg(e, "--widen-threads")) for e in top]
    assert set(flags) <= {("1", marker, "2"), ("2", None, None)} and flags[0] == ("1", marker, "2"), flags
    assert all(arg(e, "--widen-when") is None for e in log if e["out"] in rest)
    alone = run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(tmp_path / "alone"), "1", "5")
    stages = [e for e in alone if e["command"] == "train" and e["out"].endswith("_t5_s1")]
    assert len(stages) == 6 and {(arg(e, "--threads"), arg(e, "--widen-when")) for e in stages} == {("2", None)}
    assert not list((tmp_path / "alone").glob(".rest_lane_done*"))


def test_model_extra_appends_to_every_stages_model_overrides(tmp_path: Path) -> None:
    extra = "tokenizer=bytes_compact,vocab_size=518,max_prompt_len=32"
    log = run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(tmp_path / "runs"), "0", "1", "5", MODEL_EXTRA=extra)
    trains = [e for e in log if e["command"] == "train"]
    assert trains and all(arg(e, "--overrides").endswith("," + extra) for e in trains)
    assert all("max_prompt_len=56" in arg(e, "--overrides") for e in trains)  # still there, overridden by the later key


@pytest.mark.parametrize("cache", [False, True])
def test_freeze_from_keeps_the_tower_from_that_stage_on_and_cache_vision_drops_the_augmentation(tmp_path: Path,
                                                                                              cache: bool) -> None:
    env = {"FREEZE_FROM": "b2am", "ROUNDS": "2", **({"CACHE_VISION": "1"} if cache else {})}
    trains = [e for e in run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(tmp_path / "runs"), "0", "1", "5", **env)
              if e["command"] == "train"]
    frozen = {e["out"] for e in trains if "--freeze-vision" in e["args"]}
    assert frozen == {f"{s}_t{t}" for s in ("b2am", "bw", "bdg", "bdg2") for t in (1, 5)}
    for e in trains:
        on = e["out"] in frozen
        assert ("--cache-vision" in e["args"]) == (cache and on)
        # argparse keeps the last of --augment / --no-augment: the cached stages train without it
        assert last_of(e["args"], "--augment", "--no-augment") == (None if e["out"] == "b1_t1" else
                                                                  "--no-augment" if cache and on else "--augment")
    with pytest.raises(subprocess.CalledProcessError) as err:
        run_under_fake(tmp_path, "exp_shell_game_budget.sh", str(tmp_path / "runs2"), "0", "1", FREEZE_FROM="b3")
    assert "FREEZE_FROM takes one of b2a b2ax b2ad b2am bw bdg" in err.value.stderr


@pytest.mark.parametrize("rounds,success,second", [("auto", "64.2", True), ("auto", "80.0", False), ("1", "10.0", False),
                                                   ("2", "100.0", True)])
def test_shell_game_budget_second_dagger_round_when_the_first_driver_was_weak(tmp_path: Path, rounds: str, success: str,
                                                                             second: bool) -> None:
    """ROUNDS=auto: a second DAgger round (bdg2) when the first round's driver completed fewer than 80 % of its
    episodes; 120 more driven by bdg's T=5 model on a copy of the first round's data, every T from its bdg, and
    the cells of bdg2 besides bdg's and bw's. ROUNDS=1 never runs it, ROUNDS=2 always (and no third)."""
    runs = tmp_path / "runs"
    success = success if rounds != "auto" or not second else f"bw={success}"  # auto: bdg's own driver is fine
    log = run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(runs), "1", "1", "5", ROUNDS=rounds,
                        FAKE_DRIVER_SUCCESS=success)
    times = (runs / "budget_times.txt").read_text()
    first = success.removeprefix("bw=")
    assert f"round 1's driver completed {first} % of its episodes; ROUNDS={rounds}, threshold 80 %, at most 2: " \
           f"round 2 {int(second)}" in times
    cells = {f"eval/{s}_s1_none_{c}_i7" for s in ("bdg", "bw") for c in ("t1", "t5s", "t5x1")}
    if not second:
        assert not (runs / "sg_bdg2_s1").exists() and not {e for e in outs(log, "train") if e.startswith("bdg2")}
        assert outs(log, "eval") == cells
        return
    dagger2 = [e for e in log if e["command"] == "record"][-1]
    assert dagger2["out"] == "sg_bdg2_s1" and os.path.relpath(arg(dagger2, "--driver"), runs) == "bdg_t5_s1/final"
    assert (arg(dagger2, "--episodes"), arg(dagger2, "--seed"), arg(dagger2, "--interval")) == ("480", "7620", "7")
    for t in (1, 5):
        entry = by_out(log, f"bdg2_t{t}_s1")
        assert os.path.relpath(arg(entry, "--init"), runs) == f"bdg_t{t}_s1/final"
        assert (arg(entry, "--dataset"), arg(entry, "--steps"), arg(entry, "--delta")) == (str(runs / "sg_bdg2_s1"), "600", "7")
    assert outs(log, "eval") == cells | {f"eval/bdg2_s1_none_{c}_i7" for c in ("t1", "t5s", "t5x1")}
    assert "trained2" in times and "round 3 0" in times and not (runs / "sg_bdg3_s1").exists()
    assert run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(runs), "1", "1", "5", ROUNDS=rounds,
                         FAKE_DRIVER_SUCCESS=success) == []


@pytest.mark.parametrize("success,most,rounds", [("bw=64.2,bdg=71.7", "3", 3), ("bw=64.2,bdg=71.7,bdg2=10", "3", 3),
                                                 ("bw=64.2,bdg=90", "3", 2), ("bw=64.2,bdg=71.7", "", 2)])
def test_shell_game_budget_auto_runs_another_round_while_the_last_driver_was_weak(tmp_path: Path, success: str,
                                                                                 most: str, rounds: int) -> None:
    """ROUNDS=auto: round k + 1 while round k's driver completed under 80 %, at most MAX_ROUNDS (default 2). With
    MAX_ROUNDS=3 (session 32: training seed 1's second driver completed 71.7 %) a third round, driven by bdg2's T=5
    model on a copy of bdg2's data, seeds 7240 + 500 * seed; the cells of every round and bw."""
    runs = tmp_path / "runs"
    env = {"MAX_ROUNDS": most} if most else {}
    log = run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(runs), "1", "1", "5", FAKE_DRIVER_SUCCESS=success,
                        **env)
    stages = ["bdg", "bdg2", "bdg3"][:rounds]
    daggers = [e for e in log if e["command"] == "record"][1:]
    assert [e["out"] for e in daggers] == [f"sg_{s}_s1" for s in stages]
    assert [os.path.relpath(arg(e, "--driver"), runs) for e in daggers] == [f"{s}_t5_s1/final" for s in ["bw"] + stages[:-1]]
    assert [(arg(e, "--episodes"), arg(e, "--seed")) for e in daggers] == [(str(240 + 120 * k), str(7500 + 120 * (k - 1)))
                                                                        for k in range(1, rounds + 1)]
    for t in (1, 5):
        for before, stage in zip(["bw"] + stages, stages):
            entry = by_out(log, f"{stage}_t{t}_s1")
            assert os.path.relpath(arg(entry, "--init"), runs) == f"{before}_t{t}_s1/final"
            assert arg(entry, "--dataset") == str(runs / f"sg_{stage}_s1")
    assert outs(log, "eval") == {f"eval/{s}_s1_none_{c}_i7" for s in stages + ["bw"] for c in ("t1", "t5s", "t5x1")}
    times = (runs / "budget_times.txt").read_text()
    assert f"round {rounds + 1} 0" in times and f"trained{rounds}" in times
    assert not (runs / f"sg_bdg{rounds + 1}_s1").exists()


def test_shell_game_budget_with_hold_stops_at_two_rounds_unless_asked_for_three(tmp_path: Path) -> None:
    """HOLD=1 keeps MAX_ROUNDS=2 (session 41: a third round helped seed 0 and hurt seed 4); MAX_ROUNDS=3 with seed 0's
    drivers (33.3 and 76.7 %) runs a third round."""
    for most, rounds in (("", 2), ("3", 3)):
        runs = tmp_path / f"runs{most}"
        env = {"MAX_ROUNDS": most} if most else {}
        log = run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(runs), "0", "1", "5", HOLD="1",
                            FAKE_DRIVER_SUCCESS="bw=33.3,bdg=76.7,bdg2=67.5", **env)
        recorded = [os.path.basename(e["out"]) for e in log if e["command"] == "record"][1:]
        assert recorded == ["sg_bdg", "sg_bdg2", "sg_bdg3"][:rounds]
        assert f"at most {most or 2}: round {rounds + 1} 0" in (runs / "budget_times.txt").read_text()


def test_shell_game_budget_recipe_with_hold_holds_the_dagger_drivers_and_the_cells(tmp_path: Path) -> None:
    """HOLD=1 exp_shell_game_budget.sh (session 37): every DAgger recording passes record --hold-until-turn, the
    noisy demonstrations do not need it (the expert holds anyway), and every cell is evaluated held (<cell>_i7_hold)."""
    log = run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(tmp_path / "runs"), "0", "1", "5", HOLD="1")
    demos, dagger = [e for e in log if e["command"] == "record"]
    assert "--hold-until-turn" in dagger["args"] and "--hold-until-turn" not in demos["args"]
    evals = [e for e in log if e["command"] == "eval"]
    assert evals and all("--hold-until-turn" in e["args"] and e["out"].endswith("_i7_hold") for e in evals)


def test_a_dagger_round_from_a_symlinked_dataset_copies_it_and_leaves_the_original_alone(tmp_path: Path) -> None:
    """A budget run that shares its demonstrations with another run (sg_b240 a symlink, as session 36's runs30 did)
    must record its DAgger round into a copy: copying the link appended the round to the other run's dataset."""
    other = tmp_path / "other"
    run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(other), "3", "1", "5")
    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / "sg_b240").symlink_to(other / "sg_b240")
    log = run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(runs), "3", "1", "5")
    (dagger,) = [e for e in log if e["command"] == "record"]
    assert dagger["out"] == "sg_bdg_s3" and not (runs / "sg_bdg_s3").is_symlink()
    assert json.loads((other / "sg_b240" / "meta" / "info.json").read_text())["total_episodes"] == 240


def test_shell_game_budget_report_collects_every_cell_and_stage(tmp_path: Path) -> None:
    """report_shell_game_budget.sh RUNS 0: every cell the budget run evaluated and every stage's training log."""
    runs = tmp_path / "runs"
    made = run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(runs), "0", "1", "3", "5")
    made += run_with_fake(tmp_path, "exp_shell_game_eval.sh", str(runs), "100", "1", "t5x3", "t5t", "t5j",
                          STAGE="bdg", SWAPS="none", INTERVAL="7", SUFFIX="_i7")  # session 28's extra cells
    (runs / "notes_budget.md").write_text("notes")
    (entry,) = run_with_fake(tmp_path, "report_shell_game_budget.sh", str(runs), "0")
    evals, logs = report_inputs(entry, runs)
    assert evals == {e["out"] + ".json" for e in made if e["command"] == "eval"} and len(evals) == 8 + 3
    assert logs == {e["out"] + "/train_log.jsonl" for e in made if e["command"] == "train"} and len(logs) == 1 + 6 * 3
    assert arg(entry, "--name") == "shell_game_budget"
    # a second training seed in its own run directory (session 29: /work/runs20 0 /work/runs21 1)
    other = tmp_path / "other"
    made += run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(other), "1", "1", "3", "5")
    (entry,) = run_with_fake(tmp_path, "report_shell_game_budget.sh", str(runs), "0", str(other), "1")
    evals, logs = report_inputs(entry, runs)
    assert evals == {e["out"] + ".json" for e in made if e["command"] == "eval"} and len(evals) == 2 * 8 + 3
    assert logs == {e["out"] + "/train_log.jsonl" for e in made if e["command"] == "train"} and len(logs) == 2 * 19
    assert {p for p in evals | logs if p.startswith("../other/")} and arg(entry, "--notes-file") == str(runs / "notes_budget.md")
    # and its second DAgger round (session 30)
    made += run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(other), "1", "1", "3", "5", ROUNDS="2")
    (entry,) = run_with_fake(tmp_path, "report_shell_game_budget.sh", str(runs), "0", str(other), "1")
    evals, logs = report_inputs(entry, runs)
    assert evals == {e["out"] + ".json" for e in made if e["command"] == "eval"} and len(evals) == 3 * 8 - 4 + 3
    assert logs == {e["out"] + "/train_log.jsonl" for e in made if e["command"] == "train"} and len(logs) == 2 * 19 + 3
    assert {p for p in evals if "bdg2_s1" in p} and {p for p in logs if "bdg2_t5_s1" in p}
    # a cell evaluated with the arms held until the release (session 37: eval --hold-until-turn, <cell>_i7_hold)
    (other / "eval" / "bdg2_s1_none_t1_i7_hold.json").write_text("{}")
    (entry,) = run_with_fake(tmp_path, "report_shell_game_budget.sh", str(runs), "0", str(other), "1")
    assert "../other/eval/bdg2_s1_none_t1_i7_hold.json" in report_inputs(entry, runs)[0]
    assert arg(entry, "--keep") is None
    # the committed page keeps the cells of run directories that are gone (session 40)
    (entry,) = run_with_fake(tmp_path, "report_shell_game_budget.sh", str(other), "1", NAME="shell_game_budget_held",
                             KEEP="1")
    assert arg(entry, "--keep") == "docs/results/shell_game_budget_held.json"


def test_shell_game_budget_recipe_stops_when_a_stage_of_some_T_failed(tmp_path: Path) -> None:
    """A T lane whose stage fails (here: its init is missing) stops the script before the DAgger round, naming it."""
    runs = tmp_path / "runs"
    (runs / "b2ax_t1").mkdir(parents=True)
    (runs / "b2ax_t1" / "final").write_text("not a checkpoint directory")  # the stand-in cannot write into it
    with pytest.raises(subprocess.CalledProcessError) as failed:
        run_with_fake(tmp_path, "exp_shell_game_budget.sh", str(runs), "0", "1", "5")
    assert "stage bw did not finish for T=1" in failed.value.stderr
    assert not (runs / "sg_bdg").exists()


@pytest.mark.parametrize("script, args, env, fails", [
    ("exp_shell_game_budget.sh", ("0", "1", "5"), {}, "sg_b240"),
    ("exp_main_table.sh", ("rolling_ball_hidden", "0", "1 5"), {"DAGGER": "1", "CROSS": "0"}, "_dagger1")])
def test_a_failed_recording_stops_the_script_before_anything_trains_on_it(tmp_path: Path, script: str, args: tuple,
                                                                           env: dict, fails: str) -> None:
    """A recorder that fails leaves no finished-marker, and nothing trains on its half-written data (session 40:
    without its venv the budget recipe's recording failed and the script went on to train b1)."""
    runs = tmp_path / "runs"
    args = (args[0], str(runs), args[1], *args[2].split()) if script == "exp_main_table.sh" else (str(runs), *args)
    with pytest.raises(subprocess.CalledProcessError) as failed:
        run_with_fake(tmp_path, script, *args, FAKE_RECORD_FAILS=fails, **env)
    assert "recording failed" in failed.value.stderr or "recording the demonstrations failed" in failed.value.stderr
    logged = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    trained = [e["args"] for e in logged if e["command"] == "train"]
    assert not [a for a in trained if fails in flag(a, "--dataset")]
    assert not [d for d in runs.rglob(".done") if fails in str(d)]


def test_budget_step_cost_bench_times_every_T_and_thread_count(tmp_path: Path) -> None:
    """scripts/bench_budget_step_cost.sh RUNS 1: the bw stage for T = 5, 3, 1 on one and two threads from seed 1's b1,
    a JSON line each and the table (the stand-in's steps cost T / threads seconds)."""
    lines = run_under_fake(tmp_path, "bench_budget_step_cost.sh", str(tmp_path / "runs"), "1").stdout.splitlines()
    rows = [json.loads(line) for line in lines if line.startswith("{")]
    assert [(r["frames"], r["threads"]) for r in rows] == [(t, n) for t in (5, 3, 1) for n in (1, 2)]
    assert all(r["s_per_step"] == r["frames"] / r["threads"] for r in rows)
    assert "| 2 | 0.50 | 1.50 | 2.50 |" in lines
    logged = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert {arg(e, "--init") for e in logged} == {str(tmp_path / "runs" / "b1_t1_s1" / "final")}
    assert {(arg(e, "--delta"), arg(e, "--mask"), arg(e, "--batch-size")) for e in logged} == {("7", "none", "32")}
    assert {(arg(e, "--seed"), arg(e, "--focus"), arg(e, "--time-alpha"), arg(e, "--steps")) for e in logged} == {
        ("0", "9:15:5", "2", "70")}


def test_pick_checkpoint_runs_every_candidate_on_the_selection_seeds_once(tmp_path: Path) -> None:
    """exp_shell_game_pick_checkpoint.sh OUT 100 CK...: each candidate on seeds 300000.. at T=5, named by its run
    directory, then one report of them all; a rerun evaluates nothing again."""
    out = tmp_path / "runs" / "sel"
    candidates = [str(tmp_path / d / "final") for d in ("w7dg_t5", "bdg_t5", "bdg_t5_s1")]
    log = run_with_fake(tmp_path, "exp_shell_game_pick_checkpoint.sh", str(out), "100", *candidates)
    evals = [e for e in log if e["command"] == "eval"]
    assert [e["out"] for e in evals] == ["sel/w7dg_t5", "sel/bdg_t5", "sel/bdg_t5_s1"]
    assert [arg(e, "--checkpoint") for e in evals] == candidates
    assert {(arg(e, "--seed"), arg(e, "--frames"), arg(e, "--interval"), arg(e, "--episodes")) for e in evals} == \
        {("300000", "5", "7", "100")}
    (report,) = [e for e in log if e["command"] == "report"]
    assert many(report["args"], "--eval") == [str(out / n) + ".json" for n in ("w7dg_t5", "bdg_t5", "bdg_t5_s1")]
    again = run_with_fake(tmp_path, "exp_shell_game_pick_checkpoint.sh", str(out), "100", *candidates)
    assert [e["command"] for e in again] == ["report"]
