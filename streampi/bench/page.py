"""``streampi bench page``: gathers every results JSON in docs/results/ into one page,
docs/results/benchmarks.md (machines, commands, dates, the tables, target checks), and draws
docs/results/latency_vs_T.png (step latency vs T, stream vs recompute) from the latency results.

    streampi bench page                 # reads and writes docs/results/
    streampi bench page --results /tmp/r

Benchmarks come first in a fixed order (latency, e2e, transport, executor, sim); any other JSON
written by ``streampi.bench.report.write`` (checks, experiments) follows under "Other results".
A hand-written analysis in ``<name>.notes.md`` next to ``<name>.json`` is included in its section.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from streampi.bench.report import RESULTS_DIR

ORDER = ("latency", "e2e", "transport", "executor", "sim")
TITLES = {
    "latency": "StreamPolicy step latency vs T (streaming vs window recompute)",
    "e2e": "End-to-end reaction latency in the running stack",
    "transport": "Transport: frames and chunks through the message layer vs raw Zenoh",
    "executor": "Executor: per-tick compute and 200 Hz loop jitter",
    "sim": "Simulator step time",
}
PLOT = "latency_vs_T.png"


def load(results: Path) -> list[dict[str, Any]]:
    docs = []
    for path in sorted(results.glob("*.json")):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            print(f"streampi bench page: skipping {path.name}: {e}")
            continue
        if isinstance(doc, dict) and "benchmark" in doc:
            doc["_file"] = path.name
            notes = path.with_suffix(".notes.md")
            doc["_notes"] = notes.read_text() if notes.is_file() else ""
            docs.append(doc)
    return docs


def family(doc: dict) -> str | None:
    name = str(doc["benchmark"])
    for f in ORDER:
        if name == f or (f != "sim" and name.startswith(f)):
            return f
    return None


def machine_line(m: dict) -> str:
    cuda = f", GPU {m['cuda']}" if m.get("cuda") else ""
    return f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores{cuda}; Python {m.get('python', '?')}, torch {m.get('torch', '?')}"


def as_markdown(text: str) -> str:
    """A printed table as markdown: a blank line before any text that follows a table directly
    (GitHub would otherwise read it as one more table row)."""
    out: list[str] = []
    for line in text.rstrip().splitlines():
        if out and out[-1].startswith("|") and line.strip() and not line.startswith("|"):
            out.append("")
        out.append(line)
    return "\n".join(out)


def _pct(value: float, target: float) -> str:
    return f"{abs(value - target) / target * 100:.0f} %"


def latency_notes(doc: dict) -> list[str]:
    """Target checks, and for a missed one: by how much and where the time goes."""
    out = [f"Torch threads: {doc.get('threads')}; device {doc.get('device')}, {doc.get('dtype')}; "
           f"{doc.get('trials')} trials per configuration (round-robin); load average at start/end "
           f"{doc.get('loadavg_start')} / {doc.get('loadavg_end')} (the machine was shared with other jobs); "
           f"run took {doc.get('wall_s', 0):.0f} s.", ""]
    metric = doc.get("targets_metric", "step_ms mean")
    out += [f"Target ratios below use **{metric}**" + (
        " — the step's own CPU time (thread_time, 1 torch thread), which a loaded machine does not inflate the way "
        "it inflates wall time (the process waits for a core); the table gives wall mean ± std and median too, and "
        "the JSON has the ratios for every metric (`targets_by_metric`)." if "cpu" in metric else "."), ""]
    missed = False
    for t in doc.get("targets", []):
        head = f"- **{t['preset']} / {t['cache']}**: stream T={t['t_hi']} / T={t['t_lo']} = {t['stream_ratio']:.2f} "
        head += ("(target ≤ %.2f: met)" % t["stream_target"] if t["stream_met"] else
                 f"(target ≤ {t['stream_target']:.2f}: **missed** by {t['stream_ratio'] - t['stream_target']:.2f}, "
                 f"{_pct(t['stream_ratio'], t['stream_target'])})")
        if "recompute_ratio" in t:
            head += f"; recompute / stream at T={t['t_hi']} = {t['recompute_ratio']:.2f} "
            head += ("(target ≥ %.1f: met)" % t["recompute_target"] if t["recompute_met"] else
                     f"(target ≥ {t['recompute_target']:.1f}: **missed** by {t['recompute_target'] - t['recompute_ratio']:.2f}, "
                     f"{_pct(t['recompute_ratio'], t['recompute_target'])})")
        missed |= not t["stream_met"] or not t.get("recompute_met", True)
        out.append(head)
    if missed:
        out += ["", "Where the time goes (wall mean ms of the full-window step: preprocess / encode / denoise; "
                "and the step's CPU median):", ""]
        for r in doc.get("results", []):
            if r["frames"] in (min(doc["frames"]), max(doc["frames"])):
                out.append(f"- {r['preset']} {r['cache']} {r['mode']} T={r['frames']}: "
                           f"{r['preprocess_ms']['mean']:.1f} / {r['encode_ms']['mean']:.1f} / {r['denoise_ms']['mean']:.1f}"
                           f" (denoise = {r['denoise_ms']['mean'] / max(r['step_ms']['mean'], 1e-9) * 100:.0f} % of the step);"
                           f" CPU {r.get('step_cpu_ms', {}).get('median', float('nan')):.1f} ms")
    for name, text in doc.get("profiles", {}).items():
        out += ["", f"<details><summary>torch.profiler, {name} (operators by self time)</summary>", "", "```",
                text.rstrip(), "```", "</details>"]
    return out


def e2e_notes(doc: dict) -> list[str]:
    t = doc.get("target", {})
    ov = doc.get("preset_overrides")
    out = [f"Policy: {doc.get('checkpoint')}{f' {ov}' if ov else ''}, T={doc.get('frames')} "
           f"{doc.get('cache')}/{doc.get('mode')}, {doc.get('policy_threads')} torch thread(s); sim {doc.get('task')} "
           f"at {doc.get('image_size')} px, {doc.get('fps')} FPS; executor {doc.get('executor_hz')} Hz; "
           f"{doc.get('duration_s')} s measured per δ; load average {doc.get('loadavg_start')} / {doc.get('loadavg_end')}.", ""]
    if t:
        line = f"Reaction latency p50 (best δ) = {t['best_p50_ms']:.1f} ms: target ≤ {t['reaction_p50_ms']:.0f} ms "
        line += "met." if t["met"] else f"**missed** by {t['best_p50_ms'] - t['reaction_p50_ms']:.1f} ms ({_pct(t['best_p50_ms'], t['reaction_p50_ms'])})."
        out.append(line)
        if not t["met"]:
            out += ["", "Where the time goes (p50 per δ): capture → step start (waiting for the step, frame transport) + "
                    "policy step + publish → first command (chunk transport, executor submit, its first tick):", ""]
            for r in doc.get("runs", []):
                out.append(f"- δ={r['delta']}: {r['capture_to_step_start_ms']['median']:.1f} + {r['step_ms']['median']:.1f} + "
                           f"{r['publish_to_first_command_ms']['median']:.1f} ms; sim real-time factor "
                           f"{r.get('sim_real_time_factor')}; CPU % of one core per node {r.get('node_cpu_percent', {})}")
            out += ["", "The policy step is the largest part; its operator profile is in the latency section above."]
    return out


def plot(docs: list[dict], path: Path) -> bool:
    """latency_vs_T.png: per preset, step ms vs T for stream/recompute x cache: wall mean ± std
    (the paper's statistic) and, where measured, the step's CPU-time median (load-robust)."""
    series: dict[str, dict[tuple[str, str], list[tuple[int, float, float, float]]]] = {}
    for doc in docs:
        for r in doc.get("results", []):
            cpu = r.get("step_cpu_ms", {}).get("median", float("nan"))
            series.setdefault(r["preset"], {}).setdefault((r["mode"], r["cache"]), []).append(
                (r["frames"], r["step_ms"]["mean"], r["step_ms"]["std"], cpu))
    if not series:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(series), 2, figsize=(10.4, 4 * len(series)), squeeze=False)
    for row, (preset, lines) in zip(axes, sorted(series.items())):
        for (mode, cache), pts in sorted(lines.items()):
            pts.sort()
            style = {"marker": "o", "linestyle": "-" if mode == "stream" else "--", "label": f"{mode} ({cache})"}
            T = [p[0] for p in pts]
            row[0].errorbar(T, [p[1] for p in pts], yerr=[p[2] for p in pts], capsize=3, **style)
            row[1].plot(T, [p[3] for p in pts], **style)
        for ax, what in zip(row, ("wall time, mean ± std", "CPU time of the step, median")):
            ax.set_title(f"{preset}: {what}")
            ax.set_xlabel("frames T")
            ax.set_ylabel("ms per step")
            ax.set_ylim(bottom=0)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def render(docs: list[dict], plotted: bool) -> str:
    lines = ["# Benchmarks", "",
             "Generated by `streampi bench page` from the JSON files in this folder; each section gives the command "
             "that produced it, so every number can be re-measured. Timings on a shared machine vary with its load: "
             "compare numbers only within one run (each benchmark interleaves the cases it compares).", ""]
    machines = sorted({machine_line(d.get("machine", {})) for d in docs})
    lines += ["## Machines", ""] + [f"- {m}" for m in machines] + [""]
    groups: dict[str | None, list[dict]] = {}
    for d in docs:
        groups.setdefault(family(d), []).append(d)
    for fam in (*ORDER, None):
        for d in groups.get(fam, []):
            title = TITLES.get(fam, "") if fam else ""
            m = d.get("machine", {})
            lines += [f"## {d['benchmark']}" + (f": {title}" if title else ""), "",
                      f"Command: `{str(d.get('command', '?')).strip()}`  ", f"Date: {m.get('date', '?')}; machine: {machine_line(m)}, "
                      f"torch threads of the benchmark process {m.get('torch_threads', '?')}; file: [{d['_file']}]({d['_file']})", "",
                      as_markdown(d.get("table", "")), ""]
            if fam == "latency":
                lines += latency_notes(d) + [""]
            elif fam == "e2e":
                lines += e2e_notes(d) + [""]
            notes = d.get("_notes")
            if notes:  # hand-written analysis kept next to the JSON (<name>.notes.md)
                lines += [notes.rstrip(), ""]
        if fam == "latency" and plotted:
            lines += [f"![step latency vs T]({PLOT})", ""]
        if fam == "sim" and groups.get(None):
            lines += ["# Other results in this folder", ""]
    return "\n".join(lines).rstrip() + "\n"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="streampi bench page", description=__doc__.split("\n")[0])
    p.add_argument("--results", default=str(RESULTS_DIR), help="folder with the JSON files; the page goes here too")
    args = p.parse_args(argv)
    results = Path(args.results)
    docs = load(results)
    if not docs:
        print(f"streampi bench page: no results JSON in {results}")
        return 1
    plotted = plot([d for d in docs if family(d) == "latency"], results / PLOT)
    out = results / "benchmarks.md"
    out.write_text(render(docs, plotted))
    print(f"wrote {out}" + (f" and {results / PLOT}" if plotted else ""))
    return 0
