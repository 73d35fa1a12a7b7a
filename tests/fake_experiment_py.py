"""Stands in for ``python`` under scripts/exp_main_table.sh in tests/test_exp_scripts.py (``PY="python this.py"``).

``-m streampi.cli record|train|eval`` and ``-m streampi.experiments pick-looking`` do no work: each writes the files
the script looks for next (a finished recorder's summary line, ``final/``, ``last/config.json`` and a
``train_log.jsonl`` whose step costs T / threads seconds, ``<out>.json``, a
pick, a driver's success rate of $FAKE_DRIVER_SUCCESS % (default 100; ``bw=64.2,bdg=71.7`` gives each driver stage its
own; a record whose ``--out`` contains $FAKE_RECORD_FAILS fails instead); ``report`` nothing) and appends one JSON line to $FAKE_LOG: the subcommand, its ``--out`` and its flags. ``-c CODE ARGS`` (the
script's ``json_get``) runs the code for real.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path


def flag(args: list[str], name: str, default: str | None = None) -> str | None:
    """The last value of ``--name`` (argparse keeps the last), or ``default``."""
    values = [args[i + 1] for i, a in enumerate(args[:-1]) if a == name]
    return values[-1] if values else default


def many(args: list[str], name: str) -> list[str]:
    """The values after ``--name`` up to the next flag (``--candidates a b c``)."""
    i = args.index(name) + 1
    out = []
    while i < len(args) and not args[i].startswith("--"):
        out.append(args[i])
        i += 1
    return out


def record(args: list[str]) -> None:
    fails = os.environ.get("FAKE_RECORD_FAILS")  # a recorder that crashes before it finishes
    if fails and fails in flag(args, "--out"):
        raise SystemExit(f"fake_experiment_py: record failed (FAKE_RECORD_FAILS={fails})")
    meta = Path(flag(args, "--out")) / "meta"
    meta.mkdir(parents=True, exist_ok=True)
    (meta / "info.json").write_text(json.dumps({"total_episodes": int(flag(args, "--episodes"))}))
    print({"episodes": int(flag(args, "--episodes")), "wall_s": 0.0})  # the line the script greps for


def train(args: list[str]) -> None:
    out = Path(flag(args, "--out"))
    (out / "last").mkdir(parents=True, exist_ok=True)
    config = {"extra": {"train": {"seed": int(flag(args, "--seed")), "frames": int(flag(args, "--frames"))}}}
    (out / "last" / "config.json").write_text(json.dumps(config))
    steps, cost = int(flag(args, "--steps")), int(flag(args, "--frames")) / int(flag(args, "--threads", "1"))
    log = [{"step": s, "elapsed_s": round(s * cost, 2)} for s in range(10, steps + 1, 10)]  # 1 s a frame a step
    (out / "train_log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in log))
    if flag(args, "--stop-at") is None:  # a run stopped early has no final checkpoint
        (out / "final").mkdir(exist_ok=True)
        (out / "final" / "model.safetensors").write_bytes(b"")


def evaluate(args: list[str]) -> None:
    Path(flag(args, "--out") + ".json").write_text(json.dumps({"success_rate": 0.0}))


def report(args: list[str]) -> None:
    pass  # scripts/report_main_table.sh: only its arguments matter (the logged --eval and --train-log lists)


def pick_looking(args: list[str]) -> None:
    candidates = many(args, "--candidates")  # the first one wins: the order they were given in
    print(json.dumps({"chosen": candidates[0], "ranking": candidates}))


def driver_success(args: list[str]) -> None:
    driver = flag(args, "--driver")
    given = os.environ.get("FAKE_DRIVER_SUCCESS", "100")
    if "=" in given:  # per driver stage: runs/bdg_t5_s1/final is stage bdg
        stage = Path(driver).parent.name.split("_t")[0]
        given = dict(kv.split("=") for kv in given.split(",")).get(stage, "100")
    print(json.dumps({"driver": driver, "percent": float(given)}))


COMMANDS = {("streampi.cli", "record"): record, ("streampi.cli", "train"): train, ("streampi.cli", "eval"): evaluate,
            ("streampi.experiments", "pick-looking"): pick_looking, ("streampi.experiments", "report"): report,
            ("streampi.experiments", "driver-success"): driver_success}


def main(argv: list[str]) -> None:
    if argv[0] == "-c":  # json_get and the script's other one-liners
        sys.argv = ["-c", *argv[2:]]
        exec(compile(argv[1], "<-c>", "exec"), {"__name__": "__main__"})
        return
    if argv[0] != "-m" or (argv[1], argv[2]) not in COMMANDS:
        raise SystemExit(f"fake_experiment_py: unexpected command {argv}")
    module, command, args = argv[1], argv[2], argv[3:]
    COMMANDS[module, command](args)
    if command == "driver-success":  # a query that makes nothing: a rerun that reads it again still runs nothing
        return
    with open(os.environ["FAKE_LOG"], "a") as log:
        log.write(json.dumps({"command": command, "out": flag(args, "--out"), "args": args}) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
