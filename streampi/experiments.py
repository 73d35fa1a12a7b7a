"""Collecting experiment results into ``docs/results/``: one JSON, one markdown table, PNG plots.

    python -m streampi.experiments report --name shell_game_t1_vs_t5 \
        --eval runs/sg_t1/final/eval_T1.json runs/sg_t5/final/eval_T5_sliding.json ... \
        --train-log runs/sg_t1/train_log.jsonl runs/sg_t5/train_log.jsonl

The training and evaluation commands themselves are in ``scripts/exp_*.sh`` (one per experiment).
"""
from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from streampi.bench.report import RESULTS_DIR, format_table, machine
from streampi.evaluate import HELD
from streampi.probes import fixed_interval_indices, image_sensitivity, open_loop_aim


def _label(r: dict) -> str:
    c = r["config"]
    ckpt = json.loads((Path(c["checkpoint"]) / "config.json").read_text())
    train = ckpt.get("extra", {}).get("train", {})
    spacing = "δ~U{3..7}" if c["jitter"] else f"δ={c.get('interval', 5)}"  # frames between policy steps
    run = Path(c["checkpoint"]).parent.name
    views = ckpt.get("model", {}).get("num_views", 1)
    extra = (f", {views} views" if views > 1 else "") + (f", lift {100 * c['table_lift']:g} cm" if c.get("table_lift") else "")
    extra += f", noise {c['noise_scale']:g}" if c.get("noise_scale", 1.0) != 1.0 else ""
    extra += ", fixed noise" if c.get("fixed_noise") else ""
    extra += ", keypoints" if ckpt.get("model", {}).get("vision", {}).get("keypoints") else ""
    extra += ", causal inside a unit" if ckpt.get("model", {}).get("intra_unit") == "causal" else ""
    extra += _training_spacing(train, c)
    extra += ", state hidden" if c.get("hide_state") else ""
    extra += f", {HELD}" if c.get("hold_until_turn") else ""
    extra += ", seeded noise" if r.get("noise_seeding") == "per episode" else ""
    return f"{run}: train T={train.get('frames', '?')}, {train.get('steps', '?')} steps → eval T={c['frames']} {c['cache']} {spacing}{extra}"


def _training_spacing(train: dict, c: dict) -> str:
    """The last stage's history spacing, when it is not the one the cell evaluates at: an ablation trained with
    δ=1 or with the paper's random intervals shares the chain's run names (its own run directory)."""
    if train.get("interval") == "random":
        masked = " + masking" if train.get("mask", "none") != "none" else ""
        return f", trained δ~U{{{train.get('delta_min', 3)}..{train.get('delta_max', 7)}}}{masked}"
    if "delta" in train and not c["jitter"] and train["delta"] != c.get("interval", 5):
        return f", trained δ={train['delta']}"
    return ""


def upper_median(values) -> float:
    """The middle value (the upper one of an even count): always one of the episodes' own numbers."""
    ordered = sorted(values)
    return ordered[len(ordered) // 2]


def touch_split(result: dict) -> tuple[int, int, int] | None:
    """Shell game: (episodes in which an arm touched any cup, of those the ones that touched only the right one,
    and the failures that touched the right one too), separating motor failures (no touch) and wrong choices from
    corrections: an episode ends at its success, so a failure that touched the right cup touched a wrong one first
    (or in the same frame). None for other tasks."""
    eps = result.get("episodes_detail") or []
    if not eps or "touched" not in eps[0]:
        return None
    touched = [e for e in eps if any(e["touched"])]
    only_right = sum(e["touched"][e["answer"]] and sum(e["touched"]) == 1 for e in touched)
    wrong_then_right = sum(e["touched"][e["answer"]] and not e["success"] for e in touched)
    return len(touched), only_right, wrong_then_right


LONG_ROLL_CM = 10.0  # about the median roll of the evaluation seeds


def per_seed(task: str, seeds: list[int], measure, **options) -> list:
    """``measure(env)`` right after resetting ``task`` to each seed: a result's per-episode quantity that the
    evaluation did not store yet, from the simulator (episodes are deterministic per seed)."""
    import sim

    env = sim.make(task, seed=seeds[0], image_size=16, **options)
    try:
        out = []
        for s in seeds:
            env.reset(seed=s)
            out.append(measure(env))
        return out
    finally:
        env.close()


def roll_lengths(seeds: list[int]) -> list[float]:
    """Rolling bottle: each seed's roll from launch to rest [cm]."""
    return per_seed("rolling_bottle", seeds, lambda env: env.roll_cm())


def bottle_split(result: dict) -> dict | None:
    """Rolling bottle: episodes in which an arm touched the bottle, raised it by more than 1 cm, the
    median closest approach of a grasp site to it (motor failures vs late or missed grasps), and success
    on short vs long rolls (where the bottle goes matters more on long ones); None for other tasks."""
    eps = result.get("episodes_detail") or []
    if not eps or "touched_bottle" not in eps[0]:
        return None
    rolls = [e["roll_cm"] for e in eps] if "roll_cm" in eps[0] else roll_lengths([e["seed"] for e in eps])
    long_ = [e["success"] for e, r in zip(eps, rolls) if r >= LONG_ROLL_CM]
    short = [e["success"] for e, r in zip(eps, rolls) if r < LONG_ROLL_CM]
    return {"touched": sum(e["touched_bottle"] for e in eps), "raised_1cm": sum(e["max_rise_cm"] > 1 for e in eps),
            "median_closest_cm": upper_median(e["closest_cm"] for e in eps), "short_roll": [sum(short), len(short)], "long_roll": [sum(long_), len(long_)]}


STRAIGHT_CM = 4.0  # rolling ball: a ball that drifts less than this sideways is caught by going straight ahead
UNSEEN_CM = 5.0  # hidden rolling ball: going to where it vanished misses by more than the catch radius


def unseen_drifts(seeds: list[int], hide_after: str) -> list[float]:
    """Hidden rolling ball: each seed's sideways drift after the ball vanishes [cm]."""
    return per_seed("rolling_ball", seeds, lambda env: env.unseen_drift_cm(), hide_after=hide_after)


def _successes(flags: list[bool]) -> list[int]:
    return [sum(flags), len(flags)]


def ball_split(result: dict) -> dict | None:
    """Rolling ball: episodes in which an arm touched the ball, the median closest approach of a grasp site
    to it in time, and success on near-straight rolls (sideways drift < STRAIGHT_CM: a policy that ignores
    the heading still meets them) vs angled ones (where the heading decides); with the ball hidden
    (``hide_after``), also success where it drifts more than UNSEEN_CM after it vanishes (only the frames in
    which it was seen can tell where it goes) vs less; None for other tasks."""
    eps = result.get("episodes_detail") or []
    if not eps or "drift_cm" not in eps[0]:
        return None
    out = {"touched": sum(e["touched_ball"] for e in eps), "median_closest_cm": upper_median(e["closest_cm"] for e in eps),
           "straight": _successes([e["success"] for e in eps if e["drift_cm"] < STRAIGHT_CM]),
           "angled": _successes([e["success"] for e in eps if e["drift_cm"] >= STRAIGHT_CM])}
    if "arm_y_cm" in eps[0]:
        out["placement"] = placement_fit(eps)
    hide_after = (result.get("config") or {}).get("options", {}).get("hide_after")
    if hide_after is not None:
        unseen = [e["unseen_drift_cm"] for e in eps] if "unseen_drift_cm" in eps[0] else unseen_drifts([e["seed"] for e in eps], hide_after)
        out["unseen_far"] = _successes([e["success"] for e, u in zip(eps, unseen) if u > UNSEEN_CM])
        out["unseen_near"] = _successes([e["success"] for e, u in zip(eps, unseen) if u <= UNSEEN_CM])
    return out


def placement_fit(eps: list[dict]) -> dict:
    """Rolling ball: how well the gripper nearest the crossing point follows it (``arm_y_cm`` against
    ``cross_y_cm``, the last moment before the crossing or the catch), fitted per arm the expert would send
    (pooled over both arms, picking the right side alone would give a slope). The expert's slopes and
    correlations are 1; a policy that puts its gripper in the same place whatever the ball does has both near 0.
    Also the median sideways offset over all episodes (the expert's: under 1 cm) and the median sideways miss and
    height above the ball's centre in the episodes that failed."""
    from sim.experts import arm_for

    out: dict = {}
    for arm in ("left", "right"):
        side = [e for e in eps if arm_for(e["cross_y_cm"] / 100) == arm]
        cross = np.array([e["cross_y_cm"] for e in side], float)
        placed = np.array([e["arm_y_cm"] for e in side], float)
        fit = len(side) > 2 and cross.std() > 0 and placed.std() > 0
        out[f"slope_{arm}"] = round(float(np.polyfit(cross, placed, 1)[0]), 2) if fit else None
        out[f"corr_{arm}"] = round(float(np.corrcoef(cross, placed)[0, 1]), 2) if fit else None
    sideways = [round(abs(e["arm_y_cm"] - e["cross_y_cm"]), 1) for e in eps]
    missed = [not e["success"] for e in eps]
    out["median_sideways_cm"] = upper_median(sideways)
    out["miss_median_sideways_cm"] = upper_median(d for d, m in zip(sideways, missed) if m) if any(missed) else None
    out["miss_median_height_cm"] = upper_median(e["arm_height_cm"] for e, m in zip(eps, missed) if m) if any(missed) else None
    return out


# what streampi.evaluate stores for every episode besides the task's outcome() (and its pattern, a label like the others)
_RUN_FIELDS = {"seed", "success", "frames", "rejected", "table_lifts", "mean_step_s", "swaps", "answer"}


def outcome_counts(result: dict) -> dict:
    """Any task's ``outcome()`` fields over the episodes: true counts of flags, medians of numbers and
    success per value of a label (e.g. the pen's pattern, the sleeve's position)."""
    eps = result.get("episodes_detail") or []
    fields = [k for k in (eps[0] if eps else {}) if k not in _RUN_FIELDS]
    out: dict = {}
    for k in fields:
        values = [e[k] for e in eps]
        if isinstance(values[0], bool):
            out[k] = sum(values)
        elif isinstance(values[0], (int, float)):
            out[f"median_{k}"] = upper_median(values)
        elif isinstance(values[0], str):
            out[f"success_by_{k}"] = {v: [sum(e["success"] for e in eps if e[k] == v), values.count(v)] for v in sorted(set(values))}
    return out


def outcome_text(result: dict) -> tuple[str, dict]:
    """The table's outcome column and its JSON fields, for the task the result comes from."""
    split = touch_split(result)
    if split:
        return (f"touched a cup {split[0]}/{result['episodes']}; only the right one {split[1]}/{split[0]}; "
                f"a wrong one first, then the right one {split[2]}"), \
            {"touched_any": split[0], "touched_only_right": split[1], "touched_wrong_then_right": split[2]}
    bottle = bottle_split(result)
    if bottle:
        (ks, ns), (kl, nl) = bottle["short_roll"], bottle["long_roll"]
        return (f"touched {bottle['touched']}/{result['episodes']}; raised >1 cm {bottle['raised_1cm']}; "
                f"closest {bottle['median_closest_cm']} cm (median); success on rolls < {LONG_ROLL_CM:.0f} cm {ks}/{ns}, "
                f"longer {kl}/{nl}"), bottle
    ball = ball_split(result)
    if ball:
        (ks, ns), (ka, na) = ball["straight"], ball["angled"]
        text = (f"touched {ball['touched']}/{result['episodes']}; closest {ball['median_closest_cm']} cm (median); "
                f"success on drifts < {STRAIGHT_CM:.0f} cm {ks}/{ns}, larger {ka}/{na}")
        if "unseen_far" in ball:
            (kf, nf), (kn, nn) = ball["unseen_far"], ball["unseen_near"]
            text += f"; after it vanished > {UNSEEN_CM:.0f} cm {kf}/{nf}, less {kn}/{nn}"
        if "placement" in ball:
            p = ball["placement"]
            text += (f"; gripper y vs crossing y, left / right arm: slope {p['slope_left']} / {p['slope_right']}, "
                     f"corr {p['corr_left']} / {p['corr_right']}; {p['median_sideways_cm']} cm off (median)")
            if p["miss_median_sideways_cm"] is not None:
                text += f"; misses {p['miss_median_sideways_cm']} cm sideways, {p['miss_median_height_cm']} cm high (medians)"
        return text, ball
    counts = outcome_counts(result)
    parts = []
    for k, v in counts.items():
        if k.startswith("success_by_"):
            parts.append(f"success by {k[len('success_by_'):]}: " + ", ".join(f"{lab} {a}/{n}" for lab, (a, n) in v.items()))
        elif k.startswith("median_"):
            parts.append(f"{k[len('median_'):]} {v} (median)")
        else:
            parts.append(f"{k} {v}/{result['episodes']}")
    return ("; ".join(parts) or "–"), counts


def table_rows(table: str) -> tuple[list[str], list[list[str]]]:
    """A ``format_table`` markdown table read back: (headers, rows of cell strings)."""
    lines = [ln.strip() for ln in table.splitlines() if ln.strip().startswith("|")]
    split = [ln[2:-2].split(" | ") for ln in lines]
    return split[0], split[2:]  # line 2 is the |---| rule


def cell_key(cell: dict) -> tuple[str, int, int]:
    """What makes a results cell itself: its label and its evaluation seeds (a label repeats when a cell gets
    more episodes on later seeds)."""
    return cell["label"], *cell["seeds"]


def kept_results(path: Path, given: set[tuple[str, int, int]], logs: set[str], headers: list[str]) -> tuple[list[dict], list[list[str]], list[dict]]:
    """From a committed results file: its cells whose ``cell_key`` is not among ``given`` (not evaluated
    again) with their table rows, and its training entries whose log is not among ``logs``. A page thus keeps
    what an earlier run directory measured after that directory is gone; the kept numbers are the committed
    ones, unchanged. The kept rows must have the new table's ``headers``."""
    old = json.loads(path.read_text())
    old_headers, rows = table_rows(old["table"])
    # row i is cell i (``report`` writes both in one order); a label may repeat (more episodes of a cell)
    if len(rows) != len(old["cells"]) or any(r[0] != c["label"] for r, c in zip(rows, old["cells"])):
        raise ValueError(f"{path}: its table rows do not match its cells one for one")
    kept = [(c, r) for c, r in zip(old["cells"], rows) if cell_key(c) not in given]
    if kept and old_headers != headers:
        raise ValueError(f"{path}: its table has the columns {old_headers}, the new cells {headers}; evaluate its cells again")
    return [c for c, _ in kept], [r for _, r in kept], [t for t in old["training"] if t["log"] not in logs]


def chain_offsets(configs: dict[Path, dict]) -> dict[Path, int]:
    """Steps trained before each run's first step, through the runs given: a run initialized from another given
    run's final checkpoint starts where that one ended (its offset plus its steps), any other run at 0."""
    by_final = {str(p.parent / "final"): p for p in configs}
    offsets: dict[Path, int] = {}

    def offset(p: Path, seen: frozenset = frozenset()) -> int:
        if p not in offsets:
            parent = by_final.get(str(configs[p].get("init")))
            offsets[p] = 0 if parent is None or parent in seen else offset(parent, seen | {p}) + int(configs[parent].get("steps", 0))
        return offsets[p]

    for p in configs:
        offset(p)
    return offsets


def seed_outcomes(result: dict) -> str | None:
    """An eval JSON's per-episode successes as "0110...", in seed order; None where it lacks some episode's."""
    detail = result.get("episodes_detail") or []
    if len(detail) != result["episodes"] or not all("seed" in e and "success" in e for e in detail):
        return None
    return "".join("1" if e["success"] else "0" for e in sorted(detail, key=lambda e: e["seed"]))


def seed_range(result: dict) -> list[int]:
    """An eval JSON's first and last evaluation seed (its episodes run on consecutive seeds)."""
    return [result["config"]["seed"], result["config"]["seed"] + result["episodes"] - 1]


def load_cell(spec: str) -> dict:
    """A cell with per-seed outcomes, as a results page stores it: from an eval JSON (``streampi eval --out``), or
    ``PAGE.json#LABEL`` for the cell of a committed page whose label starts with LABEL (e.g.
    ``docs/results/shell_game_budget_compact.json#bdg_t5: train T=5`` ; a label prefix must pick exactly one)."""
    path, _, label = spec.partition("#")
    data = json.loads(Path(path).read_text())
    if not label:
        outcomes = seed_outcomes(data)
        if outcomes is None:
            raise SystemExit(f"paired: {path} has no per-episode outcomes")
        try:
            name = _label(data)
        except OSError:  # its checkpoint is gone (a run directory cleaned up): the run's name is label enough
            name = f"{Path(data['config']['checkpoint']).parent.name}: eval T={data['config']['frames']}"
        return {"label": name, "successes": data["successes"], "episodes": data["episodes"],
                "seeds": seed_range(data), "outcomes": outcomes}
    found = [c for c in data.get("cells", []) if c["label"].startswith(label)]
    if len(found) != 1:
        raise SystemExit(f"paired: {len(found)} cells of {path} have a label starting with {label!r} (need one)")
    if "outcomes" not in found[0]:
        raise SystemExit(f"paired: the cell {found[0]['label']!r} of {path} has no per-episode outcomes")
    return found[0]


def compare_cells(a: dict, b: dict) -> dict:
    """Two cells on the same evaluation seeds: their rates, the episodes each won that the other lost, and the
    two-sided sign test's p on those (the pairs that agree say nothing about which policy is better)."""
    from streampi.main_table import paired, sign_test_p

    if a.get("seeds") != b.get("seeds"):
        raise SystemExit(f"paired: the cells ran on different seeds ({a.get('seeds')} and {b.get('seeds')})")
    wins, losses = paired(a, b)
    return {"a": a["label"], "b": b["label"], "a_successes": a["successes"], "b_successes": b["successes"],
            "episodes": a["episodes"], "a_won": wins, "b_won": losses, "sign_test_p": float(f"{sign_test_p(wins, losses):.4g}")}


def report(name: str, evals: list[Path], train_logs: list[Path], notes: str = "", out_dir: Path = RESULTS_DIR,
           keep: Path | None = None) -> Path:
    """One results page from eval JSONs and training logs; ``keep``: a committed results file whose cells
    and training entries that are not given again stay on the page (see ``kept_results``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = [json.loads(p.read_text()) for p in evals]
    rows, cells = [], []
    swap_keys = sorted({k for r in results for k in r["by_swaps"]})
    for r in results:
        lo, hi = r["wilson95"]
        label = _label(r)
        per_swap = [f"{100 * r['by_swaps'][k]['rate']:.0f} % ({r['by_swaps'][k]['episodes']})" if k in r["by_swaps"] else "–" for k in swap_keys]
        outcome, outcome_fields = outcome_text(r)
        outcomes = seed_outcomes(r)
        if outcomes is not None:  # so that cells on the same seeds can be paired (main_table.paired)
            outcome_fields["outcomes"] = outcomes
        rows.append([label, f"{r['successes']}/{r['episodes']}", f"{100 * r['success_rate']:.1f} %", f"{100 * lo:.0f}–{100 * hi:.0f} %", *per_swap,
                     outcome, f"{1000 * r['mean_policy_step_s']:.0f} ms"])
        cells.append({"label": label, "command": r.get("command"), "successes": r["successes"], "episodes": r["episodes"],
                      "success_rate": r["success_rate"], "wilson95": r["wilson95"], "by_swaps": r["by_swaps"],
                      "seeds": seed_range(r), "wall_s": r["wall_s"],
                      **outcome_fields})
    headers = ["model", "success", "rate", "95 % Wilson", *[f"{k} swaps" for k in swap_keys], "outcome", "policy step"]
    kept_train: list[dict] = []
    if keep is not None:
        kept_cells, kept_rows, kept_train = kept_results(keep, {cell_key(c) for c in cells}, {str(p) for p in train_logs}, headers)
        cells, rows = kept_cells + cells, kept_rows + rows
    table = format_table(headers, rows)

    out_dir.mkdir(parents=True, exist_ok=True)
    rates = [100 * c["success_rate"] for c in cells]
    # cells evaluated before evaluate.wilson held p at 0 or n successes can store a bound a rounding error inside
    # their rate (a committed 100/100 cell: 0.9999999999999999); matplotlib refuses negative errors
    err = [[max(0.0, 100 * (c["success_rate"] - c["wilson95"][0])) for c in cells],
           [max(0.0, 100 * (c["wilson95"][1] - c["success_rate"])) for c in cells]]
    chance = any(touch_split(r) for r in results)
    if len(cells) <= 8:  # bars and losses side by side
        fig, axes = plt.subplots(1, 2, figsize=(max(12, 6 + 0.9 * len(cells)), 4.8), gridspec_kw={"width_ratios": [max(1, len(cells) / 6), 1]})
        ax = axes[0]
        ax.bar(range(len(cells)), rates, yerr=err, capsize=4, color="#4a78c2")
        if chance:
            ax.axhline(100 / 3, color="grey", ls="--", lw=1, label="shell game: chance (1/3)")
        # "<run>: train T=.., N steps → eval T=.. <cache>" as "<run>\neval T=.. <cache>, <n> ep" (a label repeats
        # when a cell gets more episodes on later seeds), slanted so neighbours never overlap
        ticks = [f"{c['label'].split(':')[0]}\n{c['label'].split(' → ')[-1]}, {c['episodes']} ep" for c in cells]
        ax.set_xticks(range(len(cells)), ticks, fontsize=7, rotation=30, ha="right")
        ax.set_ylabel("success rate [%] (95 % Wilson)")
        ax.set_ylim(0, 100)
    else:  # many cells: one horizontal bar per row (a figure as wide as 100 upright bars is megabytes), losses below
        bars_in = 0.2 * len(cells) + 1
        fig, axes = plt.subplots(2, 1, figsize=(12, bars_in + 5), gridspec_kw={"height_ratios": [bars_in, 5]})
        ax = axes[0]
        ax.barh(range(len(cells)), rates, xerr=err, capsize=2, color="#4a78c2", height=0.7)
        if chance:
            ax.axvline(100 / 3, color="grey", ls="--", lw=1, label="shell game: chance (1/3)")
        ticks = [f"{c['label'].split(':')[0]}, {c['label'].split(' → ')[-1]}, {c['episodes']} ep" for c in cells]
        ax.set_yticks(range(len(cells)), ticks, fontsize=6)
        ax.set_ylim(len(cells) - 0.5, -0.5)  # the table's order, top to bottom
        ax.set_xlabel("success rate [%] (95 % Wilson)")
        ax.set_xlim(0, 100)
        ax.grid(axis="x", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    ax = axes[1]
    train = kept_train
    for t in kept_train:  # their loss curves are gone with their logs; the held-out points are in the entry
        if t["val_loss"]:
            ax.plot(*zip(*t["val_loss"]), "o--", label=f"{Path(t['log']).parent.name} (T={t['config'].get('frames', '?')}) held-out")
    configs = {p: json.loads((p.parent / "final" / "config.json").read_text())["extra"]["train"]
               if (p.parent / "final").exists() else {} for p in train_logs}
    by_t = len(train_logs) > 12  # a chain of stages per T and seed: one colour per T over the chain's steps
    offsets = chain_offsets(configs) if by_t else {p: 0 for p in train_logs}
    frames = sorted({str(c.get("frames", "?")) for c in configs.values()})
    labelled: set[str] = set()  # the T whose colour has a legend entry already
    for p in train_logs:
        recs = [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
        cfg = configs[p]
        label = f"{p.parent.name} (T={cfg.get('frames', '?')})"
        val = [r for r in recs if "val_loss" in r]
        steps = [offsets[p] + r["step"] for r in recs]
        if by_t:
            t = str(cfg.get("frames", "?"))
            colour = plt.cm.tab10(frames.index(t) % 10)
            ax.plot(steps, [r["loss"] for r in recs], color=colour, alpha=0.35, lw=0.8,
                    label=None if t in labelled else f"T={t}")
            labelled.add(t)
            if val:
                ax.plot([offsets[p] + r["step"] for r in val], [r["val_loss"] for r in val], "o", color=colour, ms=3)
        else:
            ax.plot(steps, [r["loss"] for r in recs], alpha=0.5, label=f"{label} train")
            if val:
                ax.plot([r["step"] for r in val], [r["val_loss"] for r in val], "o-", label=f"{label} held-out")
        train.append({"log": str(p), "config": cfg, "final_loss": recs[-1]["loss"] if recs else None,
                      "val_loss": [(r["step"], r["val_loss"]) for r in val], "train_wall_s": cfg.get("train_wall_s")})
    ax.set_xlabel("step, counted from the first stage of each chain (dots: held-out)" if by_t else "step")
    ax.set_ylabel("flow-matching loss")
    ax.set_yscale("log")
    n_lines = len(ax.get_legend_handles_labels()[1])
    if n_lines:
        ax.legend(fontsize=7, ncol=max(1, n_lines // 12), loc="upper left", bbox_to_anchor=(1.01, 1.0))
    with warnings.catch_warnings():  # a long legend beside the losses defeats tight_layout; bbox_inches makes room
        warnings.filterwarnings("ignore", "Tight layout not applied", UserWarning)
        fig.tight_layout()
    png = out_dir / f"{name}.png"
    fig.savefig(png, dpi=110, bbox_inches="tight")  # long tick labels and the outside legend stay on the canvas

    doc = {"experiment": name, "machine": machine(), "cells": cells, "training": train, "notes": notes, "table": table}
    (out_dir / f"{name}.json").write_text(json.dumps(doc, indent=2, default=float) + "\n")
    md = [f"# {name}", "", notes, "", table, "", f"![results]({png.name})", "", "## Commands", ""]
    md += [f"- `{c['command']}` (seeds {c['seeds'][0]}..{c['seeds'][1]}, {c['wall_s']} s)" for c in cells]
    md += ["", "## Training", ""]
    md += [f"- {t['log']}: final train loss {t['final_loss']:.4f}, held-out {t['val_loss'][-1][1] if t['val_loss'] else 'n/a'}, "
           f"wall {t['train_wall_s']} s, config `{json.dumps({k: t['config'].get(k) for k in ('frames', 'steps', 'batch_size', 'lr', 'seed', 'interval', 'delta', 'mask', 'intra_unit', 'overrides')})}`"
           for t in train]
    (out_dir / f"{name}.md").write_text("\n".join(md) + "\n")
    print(table)
    return out_dir / f"{name}.md"


def _decision_batch(model, stats, dataset: str, frames: int, episodes: list[int], offsets, delta: int):
    """Shell game samples at ``release + o`` for each episode and offset, history at a fixed
    interval ``delta``, every unit visible: (builder, SampleIndices, per-sample meta)."""
    from sim.tasks.shell_game import FPS, release_time
    from streampi.data.batches import BatchBuilder
    from streampi.data.framecache import FrameCache
    from streampi.data.lerobot import LeRobotDataset
    from streampi.types import CAMERAS

    ds = LeRobotDataset(dataset)
    cache = FrameCache.build(ds, cameras=CAMERAS[: model.config.num_views])
    builder = BatchBuilder(ds, cache, model.config, stats)
    targets, starts, ends, meta = [], [], [], []
    for e in episodes:
        a, b = ds.bounds[e]
        ep = ds.episodes[e]
        f_release = int(round(release_time(ep["extra/swaps"]) * FPS))
        for o in offsets:
            targets.append(a + f_release + o)
            starts.append(a)
            ends.append(b)
            meta.append({"episode": int(e), "swaps": int(ep["extra/swaps"]), "offset": int(o),
                         "final_slot": "LMR".index(ep["extra/pattern"][-1])})
    t, st, en = (np.asarray(x, np.int64) for x in (targets, starts, ends))
    return builder, fixed_interval_indices(t, st, en, frames, delta, model.config.action_horizon), meta


def decision_loss(checkpoint: str, dataset: str, frames: int, episodes: list[int], offsets: range = range(0, 12),
                  delta: int = 5, reps: int = 4, seed: int = 0) -> dict:
    """Shell game: flow-matching loss on the frames right after the game master lets go (the only
    frames whose action chunk depends on the hidden answer), history at a fixed interval ``delta``,
    all units visible, fixed noise. A model that uses its memory has a lower loss there."""
    import torch

    from streampi import checkpoint as ckpt

    model, stats = ckpt.load(checkpoint)
    model.eval()
    builder, idx, _ = _decision_batch(model, stats, dataset, frames, episodes, offsets, delta)
    losses = []
    with torch.no_grad():
        for r in range(reps):
            batch = builder.build(idx, np.random.default_rng([seed, r]))
            losses.append(float(model.loss(batch)))
    return {"checkpoint": checkpoint, "frames": frames, "delta": delta, "samples": len(idx.frames), "reps": reps,
            "loss": float(np.mean(losses)), "loss_per_rep": losses}


def nearest_reference_hits(pred, target, keys: list, slot) -> dict:
    """{key: [hit per sample]}: sample i hits when its prediction (N, H, A) is nearest (L2) to the
    reference of its own slot, a reference being the mean target of the samples with the same key
    and slot; a slot with no sample under a key is never chosen."""
    refs = {}  # (key, slot) -> mean target of the samples with that key and slot
    for k in set(keys):
        rows = np.array([kk == k for kk in keys])
        for s in range(3):
            if np.any(rows & (slot == s)):
                refs[k, s] = target[rows & (slot == s)].mean(0)
    out: dict = {}
    for i, key in enumerate(keys):
        d = [float(np.linalg.norm(pred[i] - refs[key, s])) if (key, s) in refs else np.inf for s in range(3)]
        out.setdefault(key, []).append(bool(int(np.argmin(d)) == slot[i]))
    return out


def decision_accuracy(checkpoint: str, dataset: str, frames: int, episodes: list[int], offsets=(0, 1, 2, 3, 6),
                      delta: int = 5, reps: int = 3, seed: int = 0) -> dict:
    """Shell game memory probe without a simulator: which cup does the sampled action chunk go for?

    At ``release + o`` (o < 0: the cue is still in view) the model samples a chunk from dataset
    frames (history at a fixed ``delta``). The expert's chunks for the three possible final slots
    at the same (swaps, offset) are the references (their mean over the episodes that end there);
    the prediction counts as the slot whose reference is nearest (normalized actions, L2). A model
    that remembers the cue scores ~100 % after the release, one that does not ~33 %."""
    import torch

    from streampi import checkpoint as ckpt

    model, stats = ckpt.load(checkpoint)
    model.eval()
    builder, idx, meta = _decision_batch(model, stats, dataset, frames, episodes, offsets, delta)
    keys = [(m["swaps"], m["offset"]) for m in meta]
    slot = np.array([m["final_slot"] for m in meta])
    hits: dict[tuple, list[bool]] = {}
    with torch.no_grad():
        for r in range(reps):
            batch = builder.build(idx, np.random.default_rng([seed, r]))
            g = torch.Generator().manual_seed(seed * 1000 + r)
            pred = model.sample_actions(batch["images"], batch["image_valid"], batch["tokens"], batch["token_valid"],
                                        batch["unit_valid"], generator=g).numpy()
            for key, h in nearest_reference_hits(pred, batch["actions"].numpy(), keys, slot).items():
                hits.setdefault(key, []).extend(h)
    by_key = {f"swaps={k[0]} offset={k[1]:+d}": float(np.mean(v)) for k, v in sorted(hits.items())}
    after = [h for k, v in hits.items() if k[1] >= 0 for h in v]
    return {"checkpoint": checkpoint, "frames": frames, "delta": delta, "reps": reps, "episodes": len(episodes),
            "accuracy_after_release": float(np.mean(after)) if after else None, "by_swaps_offset": by_key}


def shadow_accuracy(policy, seeds: range, perturb_std: float = 0.03, max_frames: int = 45, options: dict | None = None,
                    drive: str = "expert", interval: int = 5) -> dict:
    """Shell game memory probe on live frames: the expert drives, the policy only watches.

    The episode runs as a recording does (expert chunks through the executor, noise injection of
    ``perturb_std``); every ``interval`` frames the policy steps on the same live observation and its chunk
    counts as the cup whose expert chunk is nearest (L2, joints in rad), the references being the
    same expert told that each cup is the answer. Unlike the closed loop, the policy's own errors
    never feed back, so this separates remembering the cup from executing the reach. With
    ``drive="policy"`` the policy's chunks are executed instead (the closed loop, no noise), and the
    picks show where along the episode it changes its mind. ``policy``:
    anything with ``reset()`` and ``step(Observation) -> ActionChunk`` (a ``StreamPolicy``)."""
    import torch

    import sim
    from streampi.data.rollout import RolloutConfig, run_episode
    from streampi.types import ActionChunk

    env = sim.make("shell_game", seed=seeds[0], **{"level": "touch", "swaps": "none", **(options or {})})
    noise = perturb_std if drive == "expert" else 0.0  # the closed loop runs without injected noise
    hits: dict[int, list[bool]] = {}
    episodes = []
    for seed in seeds:
        env.seed = seed
        policy.reset()
        torch.manual_seed(seed)
        experts = [env.expert() for _ in range(3)]  # expert k believes cup k holds the ball
        picks: dict[int, int] = {}

        def source(obs):
            chunk = policy.step(obs)
            priv = env.privileged()
            refs = [e.act({**priv, "answer": k}, chunk.horizon) for k, e in enumerate(experts)]  # experts only read priv
            if priv["phase"] == "decide":
                picks[round(obs.timestamp * 30)] = int(np.argmin([np.linalg.norm(chunk.actions - r) for r in refs]))
            if drive == "policy":
                return chunk
            return ActionChunk(actions=refs[env.answer].copy(), timestamp=obs.timestamp, source=f"expert:{env.name}")

        run_episode(env, source, RolloutConfig(max_frames=max_frames, interval=interval, perturb_std=noise), np.random.default_rng(seed))
        for f, k in picks.items():
            hits.setdefault(f, []).append(k == env.answer)
        episodes.append({"seed": seed, "answer": int(env.answer), "picks": {str(f): k for f, k in sorted(picks.items())},
                         **env.outcome()})
    env.close()
    return {"drive": drive, "perturb_std": noise, "interval": interval, "seeds": [seeds[0], seeds[-1]],
            "accuracy_by_frame": {str(f): float(np.mean(v)) for f, v in sorted(hits.items())}, "episodes": episodes}


def serving_arms(dataset, episodes: range, task: str = "rolling_ball") -> list[str]:
    """The arm that catches each recorded episode's ball (``sim.experts.arm_for`` of where it crosses the
    arms' line), from the episode's seed: the simulator replays the launch."""
    import sim
    from sim.experts import arm_for

    seeds = [int(dataset.episodes[e]["extra/seed"]) for e in episodes]
    env = sim.make(task, seed=seeds[0], image_size=16)
    try:
        arms = []
        for s in seeds:
            env.reset(seed=s)
            arms.append(arm_for(float(env.cross_pos[1])))
    finally:
        env.close()
    return arms


def _probe(args, rounded: bool = True) -> dict:
    """``image-sensitivity`` / ``open-loop-aim`` on the episodes' frames ``--at`` (one result per frame)."""
    import torch

    from streampi import checkpoint as ckpt
    from streampi.data.batches import BatchBuilder
    from streampi.data.framecache import FrameCache
    from streampi.data.lerobot import LeRobotDataset
    from streampi.evaluate import trained_without_state
    from streampi.types import CAMERAS

    torch.set_num_threads(1)
    hide = args.hide_state or trained_without_state(args.checkpoint)
    model, stats = ckpt.load(args.checkpoint)
    ds = LeRobotDataset(args.dataset)
    builder = BatchBuilder(ds, FrameCache.build(ds, cameras=CAMERAS[: model.config.num_views]), model.config, stats)
    lo, hi = map(int, args.episodes.split(":"))
    bounds = ds.bounds[lo:hi]
    out = {"checkpoint": args.checkpoint, "frames": args.frames, "delta": args.delta, "episodes": args.episodes, "hide_state": hide}
    if args.cmd == "open-loop-aim":
        from robot.kinematics import TwoArmKinematics

        arms, kin = serving_arms(ds, range(lo, hi)), TwoArmKinematics()
    for f in (int(x) for x in args.at.split(",")):
        where = (model, builder, bounds[:, 0] + f, bounds[:, 0], bounds[:, 1])
        if args.cmd == "open-loop-aim":
            res = open_loop_aim(*where, arms, kin, args.frames, args.delta, draws=args.draws, hide_state=hide)
        else:
            res = image_sensitivity(*where, args.frames, args.delta, hide_state=hide)
        out[f"frame {f}"] = _rounded(res) if rounded else res
    return out


def pick_looking(args) -> dict:
    """``image-sensitivity`` of each of ``args.candidates`` at the frames ``--at``; ``ranking`` orders them by mean
    ratio, largest first, and the chosen one is its first. Stage-A candidates that differ only in their
    initialization reach about the same held-out loss whether or not they read the object the task is about
    (docs/results/rolling_ball_hidden.md); this measures it on training episodes, so the choice looks at no
    evaluation seed."""
    rows = []
    for checkpoint in args.candidates:
        res = _probe(argparse.Namespace(**{**vars(args), "cmd": "image-sensitivity", "checkpoint": checkpoint}), rounded=False)
        ratios = {k: v["ratio"] for k, v in res.items() if k.startswith("frame ")}
        rows.append({"checkpoint": checkpoint, "hide_state": res["hide_state"], **ratios,
                     "mean_ratio": sum(ratios.values()) / len(ratios)})
    ranking = [r["checkpoint"] for r in sorted(rows, key=lambda r: r["mean_ratio"], reverse=True)]  # stable on ties
    rows = [{k: float(f"{v:.4g}") if isinstance(v, float) else v for k, v in r.items()} for r in rows]
    return {"dataset": args.dataset, "at": args.at, "episodes": args.episodes, "frames": args.frames, "candidates": rows,
            "ranking": ranking, "chosen": ranking[0]}


def driver_success(dataset: str, driver: str) -> dict:
    """How often the checkpoint ``driver`` completed the DAgger episodes it drove in ``dataset`` (the recorder keeps
    every driven episode and stores who drove it and whether it succeeded): a DAgger round's strength, measured on
    its own training seeds."""
    from streampi.data.lerobot import LeRobotDataset

    driven = [e for e in LeRobotDataset(dataset).episodes if e.get("extra/driver") == driver]
    if not driven:
        raise SystemExit(f"driver-success: no episode of {dataset} was driven by {driver}")
    succeeded = sum(bool(e["extra/success"]) for e in driven)
    return {"dataset": dataset, "driver": driver, "driven": len(driven), "succeeded": succeeded,
            "percent": round(100 * succeeded / len(driven), 1)}


def _rounded(res: dict) -> dict:
    return {k: _rounded(v) if isinstance(v, dict) else round(v, 5) if isinstance(v, float) else v for k, v in res.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("report")
    r.add_argument("--name", required=True)
    r.add_argument("--eval", nargs="+", type=Path, required=True)
    r.add_argument("--train-log", nargs="*", type=Path, default=[])
    r.add_argument("--notes", default="")
    r.add_argument("--notes-file", type=Path, default=None)
    r.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    r.add_argument("--keep", type=Path, default=None,
                   help="a committed results JSON: its cells and training entries not given again stay on the page")
    p = sub.add_parser("decision-loss", help="shell game: loss right after the release, on held-out episodes")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--dataset", required=True)
    p.add_argument("--frames", type=int, required=True)
    p.add_argument("--last-episodes", type=int, default=10, help="the held-out episodes (train.py --val-episodes)")
    a = sub.add_parser("decision-accuracy", help="shell game: which cup the sampled chunk goes for, after the release")
    a.add_argument("--checkpoint", required=True)
    a.add_argument("--dataset", required=True)
    a.add_argument("--frames", type=int, required=True)
    a.add_argument("--episodes", default="all", help="'all' or a range a:b of episode indices")
    a.add_argument("--delta", type=int, default=5)
    a.add_argument("--offsets", default="0,1,2,3,6", help="frames after the release, comma-separated")
    sh = sub.add_parser("shadow-accuracy", help="shell game: which cup the policy would go for while the expert drives (live frames)")
    sh.add_argument("--checkpoint", required=True)
    sh.add_argument("--frames", type=int, required=True)
    sh.add_argument("--cache", default="sliding", choices=["sliding", "tumbling"])
    sh.add_argument("--episodes", type=int, default=30)
    sh.add_argument("--seed", type=int, default=200000, help="first seed (default: neither training nor evaluation seeds)")
    sh.add_argument("--perturb-std", type=float, default=0.03)
    sh.add_argument("--drive", default="expert", choices=["expert", "policy"], help="who moves the arms (policy: the closed loop)")
    sh.add_argument("--max-frames", type=int, default=45)
    sh.add_argument("--interval", type=int, default=5, help="frames between policy calls (= the history spacing)")
    probe_args = argparse.ArgumentParser(add_help=False)  # the probes' common flags (streampi/probes.py)
    probe_args.add_argument("--checkpoint", required=True)
    probe_args.add_argument("--dataset", required=True)
    probe_args.add_argument("--frames", type=int, default=1)
    probe_args.add_argument("--at", default="9", help="frame indices within each episode, comma-separated")
    probe_args.add_argument("--episodes", default="0:40", help="a range a:b of episode indices")
    probe_args.add_argument("--delta", type=int, default=5, help="history spacing (frames)")
    probe_args.add_argument("--hide-state", action="store_true", help="default: only for a checkpoint trained without the state")
    sub.add_parser("image-sensitivity", parents=[probe_args],
                   help="does the chunk change when another episode's images are shown (same state, noise)?")
    aim = sub.add_parser("open-loop-aim", parents=[probe_args],
                         help="rolling ball: does the chunk's end go where the expert's goes (slope per arm)?")
    aim.add_argument("--draws", type=int, default=2, help="noise draws averaged per sample")
    pick = sub.add_parser("pick-looking", parents=[probe_args], conflict_handler="resolve",
                          help="the checkpoint among --candidates whose chunks change most with the images (image-sensitivity)")
    pick.add_argument("--checkpoint", help=argparse.SUPPRESS)  # the probes' one checkpoint: here --candidates
    pick.add_argument("--candidates", nargs="+", required=True)
    ds = sub.add_parser("driver-success", help="how often a DAgger round's driver completed the episodes it drove")
    ds.add_argument("--dataset", required=True)
    ds.add_argument("--driver", required=True, help="the checkpoint path, as the recorder stored it")
    pr = sub.add_parser("paired", help="two cells on the same evaluation seeds, episode by episode (sign test)")
    pr.add_argument("a", help="an eval JSON, or PAGE.json#LABEL: a committed page's cell whose label starts with LABEL")
    pr.add_argument("b", nargs="+", help="one or more cells to hold against a, in the same forms")
    args = ap.parse_args(argv)
    if args.cmd == "paired":
        a = load_cell(args.a)
        rows = [{"a_from": args.a, "b_from": spec, **compare_cells(a, load_cell(spec))} for spec in args.b]
        print(json.dumps(rows, indent=1))
        print(format_table(["a", "b", "a succeeded", "b succeeded", "a won : b won", "sign test p"],
                           [[r["a_from"], r["b_from"], f"{r['a_successes']}/{r['episodes']}", f"{r['b_successes']}/{r['episodes']}",
                             f"{r['a_won']} : {r['b_won']}", f"{r['sign_test_p']:.2g}"] for r in rows]))
        return 0
    if args.cmd == "driver-success":
        print(json.dumps(driver_success(args.dataset, args.driver)))
        return 0
    if args.cmd in ("image-sensitivity", "open-loop-aim"):
        print(json.dumps(_probe(args), indent=1))
        return 0
    if args.cmd == "pick-looking":
        print(json.dumps(pick_looking(args), indent=1))
        return 0
    if args.cmd == "shadow-accuracy":
        import torch

        torch.set_num_threads(1)
        from streampi.evaluate import load_policy

        policy = load_policy(args.checkpoint, frames=args.frames, cache=args.cache)
        res = shadow_accuracy(policy, range(args.seed, args.seed + args.episodes), args.perturb_std, args.max_frames, drive=args.drive,
                              interval=args.interval)
        res = {"checkpoint": args.checkpoint, "frames": args.frames, "cache": args.cache, **res}
        print(json.dumps({k: v for k, v in res.items() if k != "episodes"}, indent=1))
        return 0
    if args.cmd == "decision-accuracy":
        from streampi.data.lerobot import LeRobotDataset

        n = LeRobotDataset(args.dataset).num_episodes
        lo, hi = (0, n) if args.episodes == "all" else map(int, args.episodes.split(":"))
        offsets = tuple(int(o) for o in args.offsets.split(","))
        print(json.dumps(decision_accuracy(args.checkpoint, args.dataset, args.frames, list(range(lo, hi)), offsets, args.delta), indent=1))
        return 0
    if args.cmd == "decision-loss":
        from streampi.data.lerobot import LeRobotDataset

        n = LeRobotDataset(args.dataset).num_episodes
        print(json.dumps(decision_loss(args.checkpoint, args.dataset, args.frames, list(range(n - args.last_episodes, n)))))
        return 0
    notes = args.notes_file.read_text() if args.notes_file else args.notes
    print(report(args.name, args.eval, args.train_log, notes, args.out_dir, keep=args.keep))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
