"""The main table across tasks (single-frame T=1 vs StreamPI T=3, T=5), read from the per-task results that
``python -m streampi.experiments report`` committed under ``docs/results/``; nothing is re-run.

    python -m streampi.main_table          # writes docs/results/main_table.{md,json}

Each row names, per T, the run of each training seed whose cell it takes (train T = eval T, policy spacing as
the task's table has it, no test-time jitter, no table lift). A task whose results file is missing is listed
as not run.
"""
from __future__ import annotations

import argparse
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

from streampi.bench.report import RESULTS_DIR, format_table
from streampi.evaluate import EVAL_SEED0, HELD


PAPER_SAMPLING = "δ~U{3..7} + masking"  # the last stage's history sampling of the exp_main_table.sh recipe (stage B)


@dataclass(frozen=True)
class Row:
    task: str
    results: str  # docs/results/<results>.json
    runs: dict[int, tuple[str, ...]]  # T -> the run of training seed 0, 1, ...
    setup: str = ""
    delta: int = 5  # the policy spacing (history gap) of the table's cells; a page may hold cells at others
    noise: float = 1.0  # the scale of the flow's starting noise in the table's cells (eval --noise-scale)
    # the history sampling its models' last stage trained with, as the experiments report names it when it is not
    # the cell's own fixed spacing ("" : that spacing): a cell trained otherwise is an ablation of the row
    trained: str = PAPER_SAMPLING
    not_run: str = "not run"  # what the table says while the results file is missing
    held: bool = False  # its cells held the arms until the robot's turn (eval --hold-until-turn); others' did not


# the hidden ball's runs from the longer stage A (STEPS_A2), two rows: the flow's own noise, and noise scale 0
A2_RUNS = {t: (f"h_ksa1fx12s1a2b3000_t{t}", f"h_ksa1fx12s1a2b3000_t{t}_s1") for t in (1, 3, 5)}

ROWS = (
    Row("shell game", "shell_game_run5", {t: (f"w7dg_t{t}", f"w7dg_t{t}_s1", f"w7dg_t{t}_s2") for t in (1, 3, 5)},
        "level touch, no shuffle, δ=7 (the policy every 7 frames), five DAgger rounds (four at δ=5, one at δ=7); "
        "training seeds 0 / 1 / 2: seeds 0 and 2 each ran the whole chain from scratch (scripts/exp_shell_game_chain.sh), "
        "seed 1 only its last two stages, from seed 0's run-4 models", delta=7, trained=""),
    Row("shell game, the budget recipe", "shell_game_budget",
        {t: (f"bdg_t{t}", f"bdg2_t{t}_s1", f"bdg_t{t}_s2", f"bdg_t{t}_s3", f"bdg_t{t}_s4") for t in (1, 3, 5)},
        "scripts/exp_shell_game_budget.sh (ROUNDS=auto): from nothing in one command, its own 240 noisy demonstrations, "
        "run 3's stages cut short, one DAgger round and a second where the first one's driver completed under 80 % of "
        "its episodes (seed 1: 64 %; seeds 0 / 2 / 3 / 4: 87 / 82 / 82 / 91 %), 3 200 steps per T (seed 1 3 800); δ=7; "
        "training seeds 0-4. Seeds 3 and 4 (sessions 30-31, the final script): 48.4 and 62.9 min from nothing to their "
        "models, 43.1 and 55.1 of them training (seed 4 on a slower host); seeds 0-2 (sessions 28-29) 62-72 min, the "
        "second round 11 more",
        delta=7, trained=""),
    Row("shell game, the budget recipe, two DAgger rounds", "shell_game_budget",
        {t: (f"bdg2_t{t}", f"bdg2_t{t}_s1", f"bdg2_t{t}_s2") for t in (1, 3, 5)},
        "the row above with the second DAgger round on seeds 0-2 (ROUNDS=2): T=5 against one round 7:0 / 14:7 / 7:3 "
        "(pooled p=0.005), but on the selection seeds 300000-300099 99 / 78 / 94 % against 98 / 78 / 92 % (pooled "
        "20:17); 72-74 min end to end",
        delta=7, trained=""),
    Row("shell game, the budget recipe, compact prompt", "shell_game_budget_compact",
        {t: (f"bdg_t{t}", f"bdg_t{t}_s3") for t in (1, 3, 5)},
        "the budget recipe's first row with MODEL_EXTRA=tokenizer=bytes_compact,vocab_size=518,max_prompt_len=32: "
        "the same prompt text in 31 tokens instead of 53 (41 per unit instead of 65); training seeds 0 / 3, 31.4 / 28.3 "
        "min from nothing to their models (session 33). T=5 against the standard prompt's same seed on these "
        "episodes 1:14 / 1:0: two seeds cannot tell the shorter prompt from a weak draw",
        delta=7, trained=""),
    Row("shell game, the budget recipe, compact prompt, vision tower frozen from b2am", "shell_game_budget_frozen",
        {t: (f"bdg2_t{t}", f"bdg_t{t}_s3", f"bdg2_t{t}_s1") for t in (1, 3, 5)},
        "the compact-prompt row with FREEZE_FROM=b2am: b2am, bw and the DAgger rounds keep b2ad's vision tower "
        "(train --freeze-vision); training seeds 0 / 3 / 1, 47.7 / 36.5 / 53.7 min from nothing to their models on "
        "hosts 1.3-1.5x slower than session 33's (seed 1's beside my profiling; seeds 0 and 1's first drivers "
        "completed 69 / 62.5 %, so ROUNDS=auto ran a second round). The frozen stages took 0.78 / 0.66x the time of "
        "the same stages unfrozen; T=5 against the unfrozen twins 20:5 / 0:3; before DAgger, bw T=5 63 / 73 % "
        "against 75 / 97 % (sessions 36-37). Seed 1's one-round bdg T=5 scores 97 %, its T=1 47 % (above the 40 % "
        "bound; see the page)",
        delta=7, trained=""),
    Row("shell game, the budget recipe, compact prompt, vision tower frozen from b2am, arms held until the release",
        "shell_game_budget_frozen", {t: (f"bdg2_t{t}", f"bdg_t{t}_s3", f"bdg2_t{t}_s1") for t in (1, 3, 5)},
        "the row above's models evaluated with the arms held at their start pose until the game master's release "
        "(eval --hold-until-turn; the policy still sees and caches those frames): free, a policy that sees the ball "
        "shifts the arms a little per cup and can read the answer off its own pose later (in the T=5-driven DAgger "
        "episodes the arms' state at frames 6-14 tells the cup in 54-61 %, chance 33 %). Held, T=1 is at chance on "
        "every seed; T=5 against free 4:3 / 0:34 / 1:11 (session 37)",
        delta=7, trained="", held=True),
    Row("shell game, the budget recipe, compact prompt, vision tower frozen from b2am, DAgger drivers and cells held "
        "until the release", "shell_game_budget_held",
        {t: (f"bdg2_t{t}", f"bdg2_t{t}_s3", f"bdg2_t{t}_s1", f"bdg2_t{t}_s2", f"bdg2_t{t}_s4") for t in (1, 3, 5)},
        "the row above with HOLD=1: the DAgger drivers hold the arms until the release too (record --hold-until-turn), "
        "so no driven episode shows an answer-dependent pose. Training seeds 0 / 3 / 1 / 2 / 4: all but seed 3 from "
        "nothing, in 44.9 / 37.0 / 38.4 / 41.9 min to their models (sessions 40-41; tests ran beside seeds 0 and 4 for part of it), "
        "seed 3 on runs29's stages (session 37). The first held drivers completed 33 / 42 / 45 / 28 / 36 % of their "
        "episodes, so each ran a second round. Most of the final T=5 models' failures touch a wrong cup first, then "
        "the right one (22 of 32 / – / 3 of 7 / 18 of 23 / 17 of 18); noise scale 0 or one noise draw per episode, tried on the "
        "selection seeds, remove most of those but score lower (64-82 % against 68-90 %). T=5 against the row above's "
        "same seeds 3:31 / 35:4 / 15:1; session 38's seed 0 on shared stages scored 88 % (its run directory was lost "
        "before its page was made)",
        delta=7, trained="", held=True),
    Row("shell game, the budget recipe, compact prompt, vision tower frozen from b2am, DAgger drivers and cells held "
        "until the release, up to three DAgger rounds", "shell_game_budget_held",
        {t: (f"bdg3_t{t}", f"bdg2_t{t}_s3", f"bdg2_t{t}_s1", f"bdg2_t{t}_s2", f"bdg3_t{t}_s4") for t in (1, 3, 5)},
        "the row above with MAX_ROUNDS=3 (session 41; not the default): a third round where the second round's driver "
        "completed under 80 %: seeds 0 and 4 (76.7 / 68.3 %; seeds 3 / 1 / 2: 88 / 83 / 83 %, so their models are the "
        "row above's). Tried on seed 0 after seeing its two-round result (T=5 81 % against 68 %, paired 16:3), then "
        "tested on seed 4 from nothing: 74 % against 82 % (0:8). The third round takes 6.7-7.0 min",
        delta=7, trained="", held=True),
    Row("shell game, the budget recipe, compact prompt, vision tower frozen from b2am and cached", "shell_game_budget_cached",
        {t: (f"bdg2_t{t}_s3",) for t in (1, 3, 5)},
        "the row above with CACHE_VISION=1 (each frame's tower output computed once, no colour augmentation in the "
        "frozen stages), training seed 3 only, its stages up to b2ad shared with the row above; its first driver "
        "completed 77.5 %, so a second DAgger round ran; about 43 min from nothing; the cached stages took 0.85x the "
        "frozen ones' time; T=5 against the frozen run 1:4 (session 36)",
        delta=7, trained=""),
    Row("shell game, 0-1 swaps, from the frozen budget run's seed-3 model, arms held until the release",
        "shell_game_budget_swaps", {1: ("sw2_t1_s3",), 5: ("sw2_t5_s3",)},
        "run 6's swap round (scripts/exp_shell_game_swaps.sh FROM=bdg DECIDE=1 ROUND2=1) from the frozen-tower row's "
        "seed-3 bdg models and 360 episodes: two DAgger rounds of 240 0-1 swap episodes, the decision stages between "
        "them; 32 of the 100 episodes have no swap, 68 one (T=5 36/68, T=1 17/68). Free arms: T=5 57 %, T=1 40 % "
        "(25:8); after the first round alone already 57 / 37 %. Training seed 3 only; T=3 not run (session 37)",
        delta=7, trained="", held=True),
    Row("rolling bottle", "rolling_bottle", {1: ("b_t1", "b_t1_s1"), 3: ("b_t3", "b_t3_s1"), 5: ("b_t5", "b_t5_s1")},
        "front camera, δ=5"),
    Row("rolling ball", "rolling_ball", {1: ("b_t1", "b_t1_s1"), 3: ("b_t3", "b_t3_s1"), 5: ("b_t5", "b_t5_s1")},
        "front camera, δ=5"),
    Row("rolling ball, then one DAgger round", "rolling_ball", {1: ("dg1_t1", "dg1_t1_s1"), 5: ("dg1_t5", "dg1_t5_s1")},
        "the row above, then 120 episodes driven by its T=5 model and labelled by the expert, 1500 steps per T; T=3 not run"),
    Row("rolling ball, then two DAgger rounds", "rolling_ball", {1: ("dg2_t1", "dg2_t1_s1"), 5: ("dg2_t5", "dg2_t5_s1")},
        "the row above, then 120 more episodes driven by its T=5 model, 1500 steps per T; T=3 not run"),
    Row("rolling ball, then three DAgger rounds", "rolling_ball", {1: ("dg3_t1", "dg3_t1_s1"), 5: ("dg3_t5", "dg3_t5_s1")},
        "the row above, one more round; seed 1's T=5 run with one frame scores 60 %: not a memory effect (see its page)"),
    Row("rolling ball, then the decision-frame stage", "rolling_ball", {1: ("dec_t1",), 5: ("dec_t5",)},
        "the row above, then the shell game's decision-frame stage (frames 6-24 oversampled, flow time near pure noise), "
        "1500 steps per T; seed 0 only; T=5 run with one frame: 34 %"),
    Row("rolling ball, hidden from 0.4 s on", "rolling_ball_hidden", {1: ("h_b_t1", "h_b_t1_s1"), 3: ("h_b_t3", "h_b_t3_s1"), 5: ("h_b_t5", "h_b_t5_s1")},
        "the rolling ball's episodes and stages, no camera draws the ball after 0.4 s; ran on an AMD CPU"),
    Row("rolling ball, hidden, keypoint readout, no state", "rolling_ball_hidden", {1: ("h_ks1b_t1",), 5: ("h_ks1b_t5",)},
        "the row above with the vision tower's keypoint readout, then 1500 steps and stage B with the state hidden "
        "(the policies read their images about 25 times more, still far less than the shell game's); seed 0 only; "
        "T=3 not run"),
    Row("rolling ball, hidden, keypoint readout, never the state", "rolling_ball_hidden",
        {1: ("h_ksa1s1b_t1", "h_ksa1s1b_t1_s1"), 3: ("h_ksa1s1b_t3", "h_ksa1s1b_t3_s1"),
         5: ("h_ksa1s1b_t5", "h_ksa1s1b_t5_s1")},
        "the hidden ball's episodes with the keypoint readout and the state hidden from stage A's first step; of five "
        "stage A runs only seed 0's learned to read the ball: its T=5 model keeps aiming after the ball is hidden (open "
        "loop) and scores 30 % run with one frame; seed 1's reads it little and aims nowhere"),
    Row("rolling ball, hidden, never the state, stage A focused on the ball's frames", "rolling_ball_hidden",
        {1: ("h_ksa1fs1b_t1", "h_ksa1fs1b_t1_s1"), 3: ("h_ksa1fs1b_t3", "h_ksa1fs1b_t3_s1"),
         5: ("h_ksa1fs1b_t5", "h_ksa1fs1b_t5_s1")},
        "the row above with stage A's targets at frames 0-11 (the ball in sight) drawn 4 times as often "
        "(FOCUS_A=0:12:4); seed 1's stage A then reads the ball (its unfocused one did not) and its T=5 model aims "
        "from memory; seed 0's does not (its unfocused one did) and no T aims"),
    Row("rolling ball, hidden, never the state, stage A screened for reading the ball", "rolling_ball_hidden",
        {1: ("h_ksa1xs1b_t1", "h_ksa1xs1b_t1_s1"), 5: ("h_ksa1xs1b_t5", "h_ksa1xs1b_t5_s1")},
        "SCREEN_A: four (seed 0) and eight (seed 1) stage-A initializations 1000 steps each, the one whose chunks "
        "change most with the images trained on; seed 0's pick is the initialization of the 'keypoint readout, never "
        "the state' row (a rerun, within the noise of it); seed 1's never learned to aim and no T aims; T=3 not run"),
    Row("rolling ball, hidden, never the state, focused stage A screened in two rounds", "rolling_ball_hidden",
        {1: ("h_ksa1fx12s1b_t1", "h_ksa1fx12s1b_t1_s1"), 3: ("h_ksa1fx12s1b_t3", "h_ksa1fx12s1b_t3_s1"),
         5: ("h_ksa1fx12s1b_t5", "h_ksa1fx12s1b_t5_s1")},
        "FOCUS_A=0:12:4 and SCREEN_STEPS=\"1000 2000\": four focused stage-A initializations 1000 steps, the two that "
        "read their images most on to 2000, the best of those trained on; both seeds' picks read the ball. Seed 1's "
        "pick is the focused row's seed-1 stage A to within 1e-5 per weight, so its stage B is a rerun of that row's"),
    Row("rolling ball, hidden, never the state, focused stage A screened in two rounds, stage B 3000 steps",
        "rolling_ball_hidden", {1: ("h_ksa1fx12s1b3000_t1", "h_ksa1fx12s1b3000_t1_s1"),
                                5: ("h_ksa1fx12s1b3000_t5", "h_ksa1fx12s1b3000_t5_s1")},
        "the row above with stage B twice as long (STEPS_B=3000) for every T, from the same screened stage A retrained "
        "(its picks given: SCREEN_A=3 / 1; session 20's reruns of it probe within 0.05 of session 19's). Paired with "
        "the row above on the same episodes no model differs beyond the noise (T=5 15:18 / 18:20); T=3 not run"),
    Row("rolling ball, hidden, the row above, then one DAgger round", "rolling_ball_hidden",
        {1: ("h_ksa1fx12s1b3000dg1_t1", "h_ksa1fx12s1b3000dg1_t1_s1"), 5: ("h_ksa1fx12s1b3000dg1_t5", "h_ksa1fx12s1b3000dg1_t5_s1")},
        "the row above, then 120 episodes driven by its T=5 model and labelled by the expert, T=1 and T=5 each "
        "fine-tuned 1500 steps on the same data (DAGGER=1 STEPS_D=1500). T=1 fine-tuned instead on 120 episodes "
        "driven by itself: 33 / 37 %, T=5 beats it 25:11 / 25:12. Against the row above T=5 13:16 / 14:10: DAgger "
        "leaves the gap where it was; T=3 not run"),
    Row("rolling ball, hidden, the row above, then a second DAgger round", "rolling_ball_hidden",
        {1: ("h_ksa1fx12s1b3000dg2_t1", "h_ksa1fx12s1b3000dg2_t1_s1"), 5: ("h_ksa1fx12s1b3000dg2_t5", "h_ksa1fx12s1b3000dg2_t5_s1")},
        "the row above, then 120 more episodes driven by its T=5 model (DAGGER=2). Against the row above no model "
        "moves beyond the noise (T=1 15:15 / 12:12, T=5 21:15 / 13:11); the T=5 models run with one frame score "
        "34 / 31 %; T=3 not run"),
    Row("rolling ball, hidden, stage B 3000 steps from a stage A trained 3000 steps longer", "rolling_ball_hidden",
        A2_RUNS,
        "the stage-B-3000 row's screened stage A trained 3000 steps more, focused and without the state (STEPS_A2=3000), "
        "before stage B: it aims at the ball in sight up to twice as steeply (seed 0's slope 0.21 to 0.42), its T=5 model "
        "aims more from memory (0.33 to 0.41), but the gap stays: over 300 episodes per cell +18 / +23, pooled +20 "
        "(95 % interval 16-25); against the stage-B-3000 row T=5 49:41 / 50:30; a T=10 stage B on seed 0: 54 % (49 % "
        "over 300 episodes, T=5 51 %)"),
    Row("rolling ball, hidden, the row above with one deterministic chunk per input (noise scale 0)", "rolling_ball_hidden",
        A2_RUNS,
        "the row above's models evaluated with the flow's starting noise at scale 0 (eval --noise-scale 0), "
        "the test-time setting with the widest mean gap on the selection seeds 300000-300099 (+27, scale 1 +20; 7 or 10 "
        "frames, a policy call every 6 or 7 frames and scale 0.5 did not widen it); over 300 episodes per cell +16 / +33, "
        "pooled +24 (95 % interval 19-29). It widens because T=1 loses more without the noise than T=5 does: against "
        "scale 1, T=1 -6 / -6 points, T=5 -8 / +4. The T=5 models run with one frame score 31 / 37 % (T=5 against "
        "them 23:10 / 36:12)", noise=0.0),
    Row("cup into sleeve", "cup_sleeve", {1: ("cs_b_t1", "cs_b_t1_s1"), 3: ("cs_b_t3", "cs_b_t3_s1"), 5: ("cs_b_t5", "cs_b_t5_s1")},
        "front camera, δ=5; its page adds 200 episodes per T=1 / T=5 cell, where the gap closes; seed 1 ran on an AMD "
        "CPU, seed 0 on an Intel one (a first seed-1 run there had 0 / 5 / 10 %, its files lost: see its page)"),
    Row("pen into bottle", "pen_bottle", {1: ("pb_b_t1", "pb_b_t1_s1"), 3: ("pb_b_t3", "pb_b_t3_s1"), 5: ("pb_b_t5", "pb_b_t5_s1")},
        "front camera, δ=5; from single-frame models that moved the pen in 1 (seed 0) and 0 (seed 1) of 30 selection "
        "episodes; seed 1 ran on an AMD CPU, the rest on an Intel one"),
)


# what the experiments report adds to a label for a cell that is not the table's: the executor's table lift, one
# noise draw reused, an ablation trained causal inside each unit
NOT_PLAIN = ("lift", "fixed noise", "causal inside a unit")


def find_cell(cells: list[dict], run: str, frames: int, delta: int = 5, noise: float = 1.0,
              trained: str = PAPER_SAMPLING, held: bool = False) -> dict | None:
    """The first cell evaluating ``run`` at its own T on the table's seeds: plain (no jitter, no lift, a fresh
    noise draw per chunk at scale ``noise``: 1 is the flow's own), policy every ``delta`` frames, sliding unless T=1.
    An ablation's cells can share the run's name (its own run directory): one trained causal inside a unit, or with
    other history sampling than ``trained`` (labels from before the report named it carry none), is not the table's.
    ``held``: only cells that held the arms until the robot's turn, else only cells that did not."""
    for c in cells:
        label = c["label"]
        if not label.startswith(f"{run}:") or f"→ eval T={frames} " not in label:
            continue
        if any(marker in label for marker in NOT_PLAIN) or (HELD in label) != held:
            continue
        sampling = re.search(r", trained (δ[^,]*)", label)
        if sampling and sampling.group(1) != trained:
            continue
        scale = re.search(r", noise (\d[\d.]*)", label)  # the experiments report names a scale other than 1
        if (float(scale.group(1)) if scale else 1.0) != noise:
            continue
        if not re.search(rf" δ={delta}(?!\d)", label):  # also leaves out test-time jitter (δ~U{3..7})
            continue
        if c["seeds"][0] != EVAL_SEED0:  # a page's "more episodes" cells start later
            continue
        if frames == 1 or "sliding" in label:
            return c
    return None


def _run_key(path: str) -> tuple[str, str]:
    """(run directory, run) of a checkpoint or training log path: /work/runs20/bw_t5/final -> ("runs20", "bw_t5")."""
    p = Path(path)
    run = p.parent if p.name in ("final", "last", "train_log.jsonl") else p
    return run.parent.name, run.name


def training_entries(results_dir: Path) -> dict[tuple[str, str], dict]:
    """Every results page's training entries by (run directory, run): a chain's stages can sit on several pages
    (the shell game's runs 3, 4 and 5)."""
    out: dict[tuple[str, str], dict] = {}
    for path in sorted(results_dir.glob("*.json")):
        page = json.loads(path.read_text())
        if isinstance(page, dict) and isinstance(page.get("training"), list):
            out.update({_run_key(t["log"]): t for t in page["training"] if "log" in t and "config" in t})
    return out


def stages_behind(checkpoint: str, by_key: dict[tuple[str, str], dict]) -> tuple[dict[tuple[str, str], float], bool]:
    """The training stages that made ``checkpoint``: its own run and, through each one's --init, every run before it
    that a page has a training entry for, with their wall times in seconds (the last call's, for a resumed run);
    and whether that chain is whole (it reached a run trained from scratch, not one no page has a log of)."""
    out: dict[tuple[str, str], float] = {}
    key: tuple[str, str] | None = _run_key(checkpoint)
    while key in by_key and key not in out:
        entry = by_key[key]
        out[key] = float(entry.get("train_wall_s") or 0.0)
        init = entry["config"].get("init")
        key = _run_key(init) if init else None
    return out, key is None


def _checkpoint_of(cell: dict) -> str | None:
    found = re.search(r"--checkpoint (\S+)", cell.get("command") or "")
    return found.group(1) if found else None


def build(results_dir: Path = RESULTS_DIR, rows: tuple[Row, ...] = ROWS) -> dict:
    out = []
    entries = training_entries(results_dir)
    for row in rows:
        path = results_dir / f"{row.results}.json"
        entry: dict = {"task": row.task, "results": path.name, "setup": row.setup, "by_T": {}}
        if not path.exists():
            entry["not_run"] = row.not_run
            out.append(entry)
            continue
        cells = json.loads(path.read_text())["cells"]
        per_seed: dict[int, dict] = {}  # training seed index -> the stages behind its cells, each once
        whole: dict[int, bool] = {}  # ... and whether every one of their chains reached its first stage
        for frames, runs in row.runs.items():
            found = [find_cell(cells, run, frames, row.delta, row.noise, row.trained, row.held) for run in runs]
            entry["by_T"][str(frames)] = [None if c is None else {"run": run, "successes": c["successes"], "episodes": c["episodes"],
                                                                  "wilson95": c["wilson95"], "seeds": c["seeds"],
                                                                  **({"outcomes": c["outcomes"]} if "outcomes" in c else {})}
                                          for run, c in zip(runs, found)]
            for i, c in enumerate(found):
                checkpoint = _checkpoint_of(c) if c is not None else None
                if checkpoint:
                    stages, complete = stages_behind(checkpoint, entries)
                    per_seed.setdefault(i, {}).update(stages)
                    whole[i] = whole.get(i, True) and complete
        seeds = range(max(len(r) for r in row.runs.values()))
        entry["stages"] = [sorted(["/".join(k), round(v, 1)] for k, v in per_seed.get(i, {}).items()) for i in seeds]
        entry["stages_whole"] = [whole.get(i, False) for i in seeds]
        out.append(entry)
    return {"rows": out}


def _rate(cells: list[dict | None]) -> tuple[str, float | None]:
    got = [c for c in cells if c]
    if not got:
        return "–", None
    text = " / ".join(f"{100 * c['successes'] / c['episodes']:.0f}" if c else "–" for c in cells) + " %"
    mean = sum(c["successes"] / c["episodes"] for c in got) / len(got)
    return text, mean


def paired(a: dict | None, b: dict | None) -> tuple[int, int] | None:
    """(episodes a won and b lost, the reverse) for two cells on the same seeds with per-seed outcomes; else None.
    Cells of one task share their evaluation episodes, so the discordant pairs are what tells two policies apart."""
    if not a or not b or "outcomes" not in a or "outcomes" not in b or a.get("seeds") != b.get("seeds"):
        return None
    wins = sum(x == "1" and y == "0" for x, y in zip(a["outcomes"], b["outcomes"]))
    losses = sum(x == "0" and y == "1" for x, y in zip(a["outcomes"], b["outcomes"]))
    return wins, losses


def sign_test_p(wins: int, losses: int) -> float:
    """Two-sided exact sign test on the discordant pairs: the chance of a split at least this uneven if either
    policy were as likely to win each of them (binomial, p = 1/2)."""
    n, k = wins + losses, min(wins, losses)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n)


def _paired_text(by_T: dict) -> str:
    """"; paired 21:13 (p=0.23) / 9:7 (p=0.80)": per training seed, the episodes T=5 won and lost against T=1 on the
    same seeds, and the sign test's p."""
    pairs = [paired(a, b) for a, b in zip(by_T.get("5", []), by_T.get("1", []))]
    if not any(pairs):
        return ""
    return "; paired " + " / ".join(f"{p[0]}:{p[1]} ({_p_text(sign_test_p(*p))})" if p else "–" for p in pairs)


def _p_text(p: float) -> str:
    return "p<0.001" if p < 0.001 else f"p={p:.3f}" if p < 0.01 else f"p={p:.2f}"


def markdown(table: dict) -> str:
    header = ["task", "T=1 (single frame)", "T=3", "T=5", "T=5 − T=1 (mean, percentage points)", "episodes",
              "training (min)", "setup"]
    lines = []
    for e in table["rows"]:
        link = f"[{e['task']}]({e['results'].replace('.json', '.md')})"
        if "not_run" in e:
            lines.append([e["task"], e["not_run"], "", "", "", "", "", e["setup"]])
            continue
        texts, means = zip(*(_rate(e["by_T"].get(str(t), [])) for t in (1, 3, 5)))
        gap = f"{100 * (means[2] - means[0]):+.0f} pp" if means[0] is not None and means[2] is not None else "–"
        gap += _paired_text(e["by_T"])
        eps = {c["episodes"] for cs in e["by_T"].values() for c in cs if c}
        minutes = " / ".join(("" if whole else "≥") + f"{sum(w for _, w in st) / 60:.0f}" if st else "–"
                             for st, whole in zip(e.get("stages", []), e.get("stages_whole", [])))
        lines.append([link, *texts, gap, "/".join(str(n) for n in sorted(eps)) or "–", minutes or "–", e["setup"]])
    return format_table(header, lines)


def total_training_minutes(table: dict) -> float:
    """Every stage behind the table's cells, each counted once over all rows and seeds (rows that build on
    another row's models share its stages), in minutes."""
    stages = {run: wall for e in table["rows"] for seed in e.get("stages", []) for run, wall in seed}
    return sum(stages.values()) / 60


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m streampi.main_table", description=__doc__.splitlines()[0])
    ap.add_argument("--results-dir", type=Path, default=RESULTS_DIR)
    args = ap.parse_args(argv)
    table = build(args.results_dir)
    md = markdown(table)
    intro = ("# Main table\n\nSuccess rate per task, single-frame baseline (T=1) vs StreamPI (T=3, T=5), trained on the same "
             "data for the same steps; each cell gives training seed 0 / seed 1 (/ seed 2 / 3 / 4 where the setup names them) on the same "
             "evaluation seeds (100000..). "
             "Where the task's page has per-episode outcomes, the gap adds the paired count per training seed: episodes "
             "T=5 succeeded in and T=1 failed, and the reverse (the rest agree), with the two-sided sign test's p on those. "
             "Made by `python -m streampi.main_table` from the per-task results linked in the first column, which give "
             "the commands, wall times and the ablations. All of it ran on a 2-core CPU machine (no GPU).\n\n"
             "The training column sums, per training seed, the wall times of the stages behind the row's cells: each "
             "stage the cells' checkpoints came from and, through its --init, every stage before it that a results "
             "page has a training log of, each counted once (≥: the chain reaches a stage no page has a log of, so it is "
             "longer). It leaves out the recordings, the candidates a screen "
             "trained and dropped, and, for a resumed stage, its calls before the last; stages that ran side by "
             "side on the two cores add up as if one after the other.\n\n")
    outro = (f"\nEvery stage behind the table, each counted once over all rows and seeds: "
             f"{total_training_minutes(table) / 60:.1f} h of training.\n")
    (args.results_dir / "main_table.md").write_text(intro + md + "\n" + outro)
    (args.results_dir / "main_table.json").write_text(json.dumps(table, indent=1) + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
