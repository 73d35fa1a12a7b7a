"""``make check-lerobot``: open datasets written by ``streampi record`` with LeRobot's own reader.

    .venv/bin/python scripts/check_lerobot.py --lerobot-python .venv-lerobot/bin/python
    .venv/bin/python scripts/check_lerobot.py --dataset /work/runs/sg2_easy_touch   # an existing one, read only

Records a small dataset per video codec with ``streampi record``, reads it with our reader
(``streampi.data.lerobot.LeRobotDataset``) and with LeRobot's ``LeRobotDataset("local/<name>",
root=<dir>)`` (package ``lerobot-dataset`` 0.4.4, module ``ledataset``), and compares every frame:
indices, timestamp, state, action and task string must be identical; images are compared as
uint8 against our decoded frames (pass: max abs diff <= IMAGE_MAX_ABS_DIFF; PSNR reported). It also reads history windows through
LeRobot's ``delta_timestamps`` (the episode bounds ``dataset_from/to_index``) and one episode
alone (``episodes=[e]``). Writes docs/results/lerobot_check.json and .md.

Two processes, two venvs: LeRobot's reader needs its own pins (numpy 2.2, av 15, pandas, datasets,
torchvision, torchcodec) that clash with .venv, so this file also runs inside .venv-lerobot as
``--dump`` and hands its arrays back as an .npz. The top level imports only the standard library
for that reason; each side imports its libraries inside its functions.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CODECS = ("libsvtav1", "libx264")  # the two codecs `streampi record --codec` offers
WINDOW_PAST = (-2, -1, 0)  # history window (frames) read through LeRobot's delta_timestamps
WINDOW_FUTURE = tuple(range(8))  # action chunk window (frames)
# Images: the same mp4 decoded by LeRobot (torchcodec) and by us (PyAV). AV1 and H.264 decoding is
# bit-exact by the codecs' specs, so only the YUV -> RGB conversion could round differently between
# FFmpeg builds; allow that much per pixel and no more (measured: 0 with FFmpeg 5 and FFmpeg 7). A frame
# off by one differs by up to 240 here, while its PSNR (about 33 dB on these mostly static scenes) would
# pass a PSNR threshold, so the check is on the max abs difference; PSNR is reported as a figure.
IMAGE_MAX_ABS_DIFF = 2
FFMPEG_LIBS = ("avutil", "avcodec", "avformat", "avdevice", "avfilter", "swscale", "swresample")


# ============================================================================ LeRobot side (.venv-lerobot)


def _torchvision_workaround() -> bool:
    """Let the PyPI torchvision 0.28 wheel import beside the CPU torch; True if it was needed.

    That wheel is built against a CUDA torch, so its C++ ops library (torchvision/_C.so) does not
    load next to torch 2.13.0+cpu, and torchvision's Python code then fails at import because it
    registers meta kernels for ``torchvision::nms``/``qnms``, operators that only _C would define.
    Defining the two schemas first (without kernels) lets the import pass. LeRobot's dataset code
    never calls them (it only needs torchvision for image transforms), so nothing is faked.
    """
    import importlib.util

    import torch

    spec = importlib.util.find_spec("torchvision")
    libs = list(Path(spec.submodule_search_locations[0]).glob("_C*.so")) if spec else []
    try:
        if libs:
            torch.ops.load_library(str(libs[0]))
            return False
    except (OSError, RuntimeError):
        pass
    lib = torch.library.Library("torchvision", "FRAGMENT")
    lib.define("nms(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
    lib.define("qnms(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
    _torchvision_workaround.lib = lib  # a Library deregisters its definitions when collected
    return True


def _offline_env() -> None:
    # LeRobot falls back to the Hugging Face Hub when a local file is missing; refuse that loudly.
    os.environ["HF_HUB_OFFLINE"] = "1"
    os.environ["HF_DATASETS_OFFLINE"] = "1"


def probe() -> dict:
    """What the LeRobot venv can do: torchcodec's FFmpeg, versions, where PyAV's FFmpeg lies."""
    import importlib.metadata as md
    import importlib.util

    out: dict = {"python": sys.version.split()[0]}
    for pkg in ("torch", "torchvision", "torchcodec", "lerobot-dataset", "av", "numpy", "pandas", "datasets", "pyarrow"):
        out[pkg] = md.version(pkg)
    av_spec = importlib.util.find_spec("av")
    out["av_libs"] = str(Path(av_spec.origin).parent.parent / "av.libs")
    try:
        from torchcodec._core import ops

        out["ffmpeg_major"] = int(ops.ffmpeg_major_version)
        out["torchcodec_core"] = Path(str(ops.core_library_path)).name
    except Exception as e:  # torchcodec raises RuntimeError listing every FFmpeg it tried
        out["torchcodec_error"] = str(e).splitlines()[0][:300]
    return out


def dump(root: Path, out_npz: Path) -> dict:
    """Read ``root`` with LeRobot's LeRobotDataset and save every frame's fields to ``out_npz``."""
    _offline_env()
    tv_patched = _torchvision_workaround()
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from ledataset.datasets.lerobot_dataset import LeRobotDataset

    t0 = time.perf_counter()
    ds = LeRobotDataset(f"local/{root.name}", root=root)
    meta = ds.meta
    video_keys = list(meta.video_keys)
    n = len(ds)
    cols: dict[str, list] = {k: [] for k in ("index", "frame_index", "episode_index", "task_index", "timestamp", "observation.state", "action")}
    images: dict[str, list] = {k: [] for k in video_keys}
    tasks, residual = [], 0.0
    for i in range(n):
        item = ds[i]
        for k in cols:
            cols[k].append(item[k].numpy())
        tasks.append(item["task"])
        for k in video_keys:
            x = item[k].numpy()  # (3, H, W) float32 in [0, 1]: LeRobot divides uint8 by 255
            u = np.round(x * 255.0)
            residual = max(residual, float(np.abs(x * 255.0 - u).max()))
            images[k].append(u.astype(np.uint8).transpose(1, 2, 0))
    read_s = time.perf_counter() - t0

    # History windows: LeRobot clamps to the episode's [dataset_from_index, dataset_to_index).
    fps = meta.fps
    front = video_keys[0]
    deltas = {front: [d / fps for d in WINDOW_PAST], "observation.state": [d / fps for d in WINDOW_PAST], "action": [d / fps for d in WINDOW_FUTURE]}
    dsw = LeRobotDataset(f"local/{root.name}", root=root, delta_timestamps=deltas)
    probe_idx = []
    for e in range(meta.total_episodes):
        a, b = int(meta.episodes[e]["dataset_from_index"]), int(meta.episodes[e]["dataset_to_index"])
        probe_idx += sorted({a, a + 1, (a + b) // 2, b - 2, b - 1})
    win: dict[str, list] = {k: [] for k in ("state", "state_pad", "action", "action_pad", "front", "front_pad")}
    for i in probe_idx:
        item = dsw[i]
        win["state"].append(item["observation.state"].numpy())
        win["state_pad"].append(item["observation.state_is_pad"].numpy())
        win["action"].append(item["action"].numpy())
        win["action_pad"].append(item["action_is_pad"].numpy())
        win["front"].append(np.round(item[front].numpy() * 255.0).astype(np.uint8).transpose(0, 2, 3, 1))
        win["front_pad"].append(item[f"{front}_is_pad"].numpy())

    # One episode alone (LeRobot's filtered path maps absolute to relative indices).
    last = meta.total_episodes - 1
    dse = LeRobotDataset(f"local/{root.name}", root=root, episodes=[last])
    sub_index = np.array([int(dse[j]["index"]) for j in range(len(dse))])
    sub_state = np.stack([dse[j]["observation.state"].numpy() for j in range(len(dse))])

    arrays = {k.replace(".", "_"): np.stack(v) for k, v in cols.items()}
    arrays.update({f"img_{k}": np.stack(v) for k, v in images.items()})
    arrays.update({f"win_{k}": np.stack(v) for k, v in win.items()})
    arrays.update(win_index=np.array(probe_idx), sub_index=sub_index, sub_state=sub_state)
    np.savez(out_npz, **arrays)
    stats = {k: {s: np.asarray(v).tolist() for s, v in meta.stats[k].items()} for k in ("observation.state", "action", *video_keys)}
    info = {
        "len": n,
        "total_episodes": meta.total_episodes,
        "total_frames": meta.total_frames,
        "fps": fps,
        "video_keys": video_keys,
        "tasks": [str(t) for t in meta.tasks.sort_values("task_index").index],
        "episode_lengths": [int(meta.episodes[e]["length"]) for e in range(meta.total_episodes)],
        "item_tasks": tasks,
        "stats": stats,
        "video_backend": ds.video_backend,
        "uint8_residual": residual,
        "torchvision_patched": tv_patched,
        "read_s": round(read_s, 2),
        "sub_episode": last,
        **probe(),
    }
    return info


# ============================================================================ our side (.venv)


def ffmpeg_from_pyav(av_libs: Path, into: Path) -> Path:
    """A folder of links from FFmpeg's plain sonames to the copies bundled with PyAV.

    torchcodec needs FFmpeg's shared libraries (major 4..8) and finds them by soname; where the
    system has none (Debian's ffmpeg package not installed), the ones inside PyAV's wheel work,
    but they carry hashed names (libavcodec-7ee0753d.so.61.19.101), so they get plain links
    (libavcodec.so.61) on LD_LIBRARY_PATH. The folder av.libs itself goes there too: the libraries'
    own dependencies (libdav1d-<hash>.so...) are then found by name, since $ORIGIN in their RPATH is
    the folder of the link, not of the file it points to.
    """
    into.mkdir(parents=True, exist_ok=True)
    for p in sorted(av_libs.iterdir()):
        m = re.fullmatch(r"lib(\w+?)-[0-9a-f]{8}\.so\.(\d+)(\..*)?", p.name)
        if m and m.group(1) in FFMPEG_LIBS:
            link = into / f"lib{m.group(1)}.so.{m.group(2)}"
            if not link.exists():
                link.symlink_to(p)
    return into


def _ffmpeg_major_of_libavcodec(sonames: list[int]) -> int | None:
    # libavcodec's soname major -> FFmpeg release major (FFmpeg 4..8 ship libavcodec 58..62)
    return sonames[-1] - 54 if sonames else None


def run_lerobot(python: str, args: list[str], env: dict) -> dict:
    """Run this file in the LeRobot venv; its last stdout line is a JSON object."""
    res = subprocess.run([python, __file__, *args], env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"LeRobot side failed ({' '.join(args[:2])}):\n{res.stderr[-4000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def lerobot_env(python: str, work: Path, force_pyav: bool) -> tuple[dict, dict]:
    """Environment for the LeRobot side: offline, private HF cache, an FFmpeg torchcodec can load."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(HF_HOME=str(work / "hf_home"), HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", OMP_NUM_THREADS="1")
    info = run_lerobot(python, ["--probe"], env)
    source = "system"
    if force_pyav or "ffmpeg_major" not in info:
        libs = ffmpeg_from_pyav(Path(info["av_libs"]), work / "ffmpeg_libs")
        env["LD_LIBRARY_PATH"] = os.pathsep.join(filter(None, [str(libs), info["av_libs"], env.get("LD_LIBRARY_PATH")]))
        pyav_major = sorted(int(p.name.rsplit(".", 1)[1]) for p in libs.glob("libavcodec.so.*"))
        info = run_lerobot(python, ["--probe"], env)
        if "ffmpeg_major" not in info:
            raise RuntimeError(f"torchcodec finds no FFmpeg, not even PyAV's: {info.get('torchcodec_error')}")
        # torchcodec tries FFmpeg 8, 7, ... 4 and keeps the first that loads: say which one it took.
        source = "PyAV's bundled libraries (av.libs)" if info["ffmpeg_major"] == _ffmpeg_major_of_libavcodec(pyav_major) else "system"
    info["ffmpeg_source"] = source
    return env, info


def record(out: Path, codec: str, episodes: int, task: str, image_size: int) -> float:
    """Record with the real CLI, the way a user would; returns wall seconds."""
    cmd = [str(Path(sys.executable).with_name("streampi")), "record", "--task", task, "--episodes", str(episodes),
           "--out", str(out), "--codec", codec, "--image-size", str(image_size)]
    t = time.perf_counter()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "TQDM_DISABLE": "1"}
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


def compare(root: Path, theirs_npz: Path, theirs: dict) -> dict:
    """Our reader against LeRobot's, field by field; returns counts of mismatches and image figures."""
    import numpy as np

    from streampi.data import video
    from streampi.data.lerobot import LeRobotDataset, image_key

    ours = LeRobotDataset(root)
    t = dict(np.load(theirs_npz))
    n = ours.num_frames
    res: dict = {"frames": n, "episodes": ours.num_episodes, "lerobot_len": theirs["len"], "mismatch": {}}
    mm = res["mismatch"]

    def exact(name: str, a, b) -> None:
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape:
            mm[name] = f"shape {a.shape} vs {b.shape}"
        else:  # bitwise for floats: the same float32 must come back
            same = a.view(np.uint8) == b.view(np.uint8) if a.dtype == b.dtype and a.dtype.kind == "f" else a == b
            mm[name] = int((~same.reshape(a.shape[0], -1).all(1)).sum()) if a.ndim else int(not same)

    exact("index", ours.index, t["index"])
    exact("frame_index", ours.frame_index, t["frame_index"])
    exact("episode_index", ours.episode_index, t["episode_index"])
    exact("task_index", ours.task_index, t["task_index"])
    exact("timestamp", ours.timestamp.astype(np.float32), t["timestamp"].astype(np.float32))
    exact("observation.state", ours.state, t["observation_state"])
    exact("action", ours.action, t["action"])
    our_tasks = [ours.task(int(e)) for e in ours.episode_index]
    mm["task"] = sum(a != b for a, b in zip(our_tasks, theirs["item_tasks"])) + abs(len(our_tasks) - len(theirs["item_tasks"]))
    meta_ok = {
        "total_episodes": theirs["total_episodes"] == ours.num_episodes,
        "total_frames": theirs["total_frames"] == n == theirs["len"],
        "fps": theirs["fps"] == ours.fps,
        "tasks": theirs["tasks"] == ours.tasks,
        "episode_lengths": theirs["episode_lengths"] == [e["length"] for e in ours.episodes],
        "video_keys": theirs["video_keys"] == [image_key(c) for c in ours.cameras],
        "stats": all(np.array_equal(np.asarray(theirs["stats"][k][s], np.float64), np.asarray(ours.stats[k][s], np.float64))
                     for k in theirs["stats"] for s in ours.stats[k]),
    }
    res["meta_equal"] = meta_ok

    # Images: LeRobot (torchcodec) vs our decode (PyAV) of the same mp4, per camera.
    frames = {cam: np.concatenate([ours.episode_frames(e, cam) for e in range(ours.num_episodes)]) for cam in ours.cameras}
    res["images"] = {}
    for cam in ours.cameras:
        a, b = frames[cam], t[f"img_{image_key(cam)}"]
        if a.shape != b.shape:
            res["images"][cam] = {"error": f"shape {a.shape} vs {b.shape}"}
            continue
        d = np.abs(a.astype(np.int16) - b.astype(np.int16))
        res["images"][cam] = {"max_abs_diff": int(d.max()), "mean_abs_diff": float(d.mean()),
                              "identical_pixels": float((d == 0).mean()),
                              "psnr_db": None if d.max() == 0 else video.psnr(a, b)}  # None: identical (PSNR infinite)

    # History windows: expected = our arrays at the indices clamped to the episode, pads outside it.
    idx = t["win_index"]
    bounds = ours.bounds[ours.episode_index[idx]]  # (P, 2)
    win_bad = 0
    for name, deltas, ours_arr, key in (("state", WINDOW_PAST, ours.state, "win_state"), ("action", WINDOW_FUTURE, ours.action, "win_action"),
                                        ("front", WINDOW_PAST, frames[ours.cameras[0]], "win_front")):
        want = idx[:, None] + np.asarray(deltas)[None]
        pad = (want < bounds[:, :1]) | (want >= bounds[:, 1:])
        clamped = np.clip(want, bounds[:, :1], bounds[:, 1:] - 1)
        if name == "front":  # decoded video: the same tolerance as the per-frame check
            bad = np.abs(ours_arr[clamped].astype(np.int16) - t[key].astype(np.int16)).max() > IMAGE_MAX_ABS_DIFF
        else:
            bad = not np.array_equal(ours_arr[clamped], t[key])
        win_bad += int(bad) + int(not np.array_equal(pad, t[f"{key}_pad"]))
    res["windows"] = {"probed_frames": int(len(idx)), "mismatches": win_bad}
    a, b = ours.bounds[theirs["sub_episode"]]
    res["single_episode"] = {"episode": theirs["sub_episode"], "ok": bool(np.array_equal(t["sub_index"], np.arange(a, b)) and np.array_equal(t["sub_state"], ours.state[a:b]))}
    res["uint8_residual"] = theirs["uint8_residual"]
    res["lerobot_read_s"] = theirs["read_s"]
    res["passed"] = (all(v == 0 for v in mm.values()) and all(meta_ok.values()) and win_bad == 0 and res["single_episode"]["ok"]
                     and theirs["uint8_residual"] < 1e-3 and all(r.get("max_abs_diff", 256) <= IMAGE_MAX_ABS_DIFF for r in res["images"].values()))
    return res


def _min_psnr(images: dict) -> str:
    vals = [i.get("psnr_db", float("nan")) for i in images.values()]
    vals = [float("inf") if v is None else v for v in vals]
    return f"{min(vals):.1f}" if min(vals) != float("inf") else "inf (identical)"


def write_results(results: dict, env_info: dict, args: argparse.Namespace, command: str) -> None:
    from streampi.bench.report import RESULTS_DIR, format_table, write

    rows = []
    for name, r in results.items():
        exact_ok = "yes" if all(v == 0 for v in r["mismatch"].values()) else "NO " + str({k: v for k, v in r["mismatch"].items() if v})
        img = r["images"]
        rows.append([name, r["episodes"], r["frames"], exact_ok, "yes" if all(r["meta_equal"].values()) else "NO",
                     max(i.get("max_abs_diff", -1) for i in img.values()), _min_psnr(img),
                     f"{r['windows']['probed_frames']} / {r['windows']['mismatches']}", "PASS" if r["passed"] else "FAIL"])
    headers = ["dataset", "episodes", "frames", "indices/ts/state/action/task exact", "meta+stats equal",
               "image max|diff|", "image PSNR dB (min cam)", "windows probed / bad", "result"]
    table = format_table(headers, rows)
    payload = {"lerobot": env_info, "task": args.task, "image_size": args.image_size, "datasets": results,
               "passed": all(r["passed"] for r in results.values())}
    out_dir = Path(args.results_dir) if args.results_dir else RESULTS_DIR
    write("lerobot_check", payload, table, command, out_dir=out_dir)
    psnr_inf = all(i.get("max_abs_diff") == 0 for r in results.values() for i in r["images"].values())
    md = [
        "# LeRobot reader check (`make check-lerobot`)",
        "",
        f"Datasets recorded with `streampi record --task {args.task} --episodes {args.episodes}` (3 cameras, "
        f"{args.image_size}x{args.image_size}, one dataset per codec), opened with LeRobot's "
        f"`LeRobotDataset(\"local/<name>\", root=<dir>)` offline (lerobot-dataset {env_info['lerobot-dataset']}, "
        f"video backend {env_info.get('video_backend', 'torchcodec')} {env_info['torchcodec']} on FFmpeg {env_info['ffmpeg_major']} "
        f"from {env_info['ffmpeg_source']}, torch {env_info['torch']}) and compared frame by frame with our reader.",
        "",
        table,
        "",
        "- Exact: `index`, `frame_index`, `episode_index`, `task_index`, `timestamp`, `observation.state`, `action` "
        "bitwise, and the task string of every frame; info totals, fps, tasks, episode lengths, video keys and "
        "stats.json as LeRobot loads them.",
        "- Images: LeRobot's float32 (3, H, W) frames times 255 are integers again (residual "
        f"{max(r['uint8_residual'] for r in results.values()):.1e}); compared as uint8 with our PyAV decode of the same mp4 (pass: max |diff| <= {IMAGE_MAX_ABS_DIFF})"
        + (" — identical pixels (PSNR inf)." if psnr_inf else "."),
        f"- Windows: `delta_timestamps` history {list(WINDOW_PAST)} frames (state, front camera) and action chunk "
        f"{WINDOW_FUTURE[0]}..{WINDOW_FUTURE[-1]} at the first, second, middle and last two frames of every episode: "
        "values at the episode-clamped indices and `*_is_pad` flags as expected; `episodes=[last]` alone gives that episode.",
        f"- Workarounds (scripts/check_lerobot.py): torchvision ops schema defined: {env_info.get('torchvision_patched')}; "
        f"FFmpeg for torchcodec: {env_info['ffmpeg_source']}.",
        "",
        f"Command: `{command}`",
        "",
    ]
    (out_dir / "lerobot_check.md").write_text("\n".join(md))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lerobot-python", default=str(REPO / ".venv-lerobot" / "bin" / "python"))
    ap.add_argument("--task", default="shell_game")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--image-size", type=int, default=96)
    ap.add_argument("--codecs", default=",".join(CODECS))
    ap.add_argument("--ffmpeg-from-pyav", action="store_true", help="give torchcodec PyAV's FFmpeg even where the system has one")
    ap.add_argument("--keep", default=None, help="record into this folder and keep it (default: a temporary folder)")
    ap.add_argument("--results-dir", default=None, help="default docs/results")
    ap.add_argument("--dataset", action="append", default=[], metavar="DIR",
                    help="check this existing dataset instead of recording (read only; printed, not written to docs/results)")
    # internal: the LeRobot side, run inside .venv-lerobot
    ap.add_argument("--probe", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--dump", nargs=2, metavar=("ROOT", "NPZ"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.probe:
        print(json.dumps(probe()))
        return 0
    if args.dump:
        print(json.dumps(dump(Path(args.dump[0]), Path(args.dump[1]))))
        return 0

    if not Path(args.lerobot_python).exists():
        print(f"no LeRobot venv at {args.lerobot_python}: run `make check-lerobot`", file=sys.stderr)
        return 2
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="check_lerobot_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        env, env_info = lerobot_env(args.lerobot_python, work, args.ffmpeg_from_pyav)
        results: dict = {}
        todo = [(Path(d).resolve(), None) for d in args.dataset] or [(work / f"{args.task}_{c}", c) for c in args.codecs.split(",")]
        for root, codec in todo:
            name = root.name
            rec_s = 0.0
            if codec is not None:
                if root.exists():
                    shutil.rmtree(root)
                rec_s = record(root, codec, args.episodes, args.task, args.image_size)
            theirs = run_lerobot(args.lerobot_python, ["--dump", str(root), str(work / f"{name}.npz")], env)
            env_info.update({k: theirs[k] for k in ("video_backend", "torchvision_patched")})
            r = compare(root, work / f"{name}.npz", theirs)
            r.update(codec=codec, record_s=round(rec_s, 1))
            results[name] = r
            print(json.dumps({name: r}, default=float))
        if args.dataset:
            print("check-lerobot (existing datasets):", "PASS" if all(r["passed"] for r in results.values()) else "FAIL")
            return 0 if all(r["passed"] for r in results.values()) else 1
        command = "make check-lerobot  # " + " ".join(["scripts/check_lerobot.py", *(argv if argv is not None else sys.argv[1:])])
        write_results(results, env_info, args, command)
        passed = all(r["passed"] for r in results.values())
        print("check-lerobot:", "PASS" if passed else "FAIL")
        return 0 if passed else 1
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
