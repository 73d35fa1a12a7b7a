"""``streampi bench transport``: one-way latency of frames and chunks through the message layer,
against raw Zenoh bytes of the same size, in one run.

Topology as in the stack: a router session hosted here, a publishing client here, a subscribing
client in a second process (so shared memory and the process boundary are real). Latency is the
receiver's clock after ``decode`` (validated message, pixels addressable) minus the sender's clock
before ``encode``; both processes read the same host monotonic clock. A "frame" is the three
cameras of one time step (3 x 224 x 224 x 3): it has arrived when the last of its three images has.
JPEG compression/decompression is a camera/consumer cost and is reported separately.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import struct
import subprocess
import sys
import time

import numpy as np

from nodes import messages as M
from nodes.keys import Keys
from nodes.node import open_session, zenoh_config
from streampi.types import ACTION_DIM, CAMERAS, ActionChunk

NS = Keys("bench")
CASES = ("frame_raw", "frame_jpeg", "chunk")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _frame(size: int, seq: int) -> dict[str, np.ndarray]:
    y, x = np.mgrid[0:size, 0:size]
    return {c: ((x + y * (k + 1) + seq) % 256).astype(np.uint8)[..., None].repeat(3, -1) for k, c in enumerate(CAMERAS)}


def _parts(case: str) -> int:
    return len(CAMERAS) if case.startswith("frame") else 1


# ---------------------------------------------------------------- receiver (second process)


def receiver(connect: str, shm: bool, mode: str) -> int:
    import zenoh

    cfg = zenoh_config(None, [connect], [], mode)
    cfg.insert_json5("transport/shared_memory/enabled", json.dumps(shm))
    session = open_session(cfg, wait=10.0)
    lat: dict[str, list[float]] = {}
    pending: dict[tuple[str, int], int] = {}  # (case, seq) -> parts still missing
    done = []

    def record(case: str, seq: int, stamp: float) -> None:
        key = (case, seq)
        left = pending.get(key, _parts(case.split(":")[1])) - 1
        if left:
            pending[key] = left
        else:
            pending.pop(key, None)
            lat.setdefault(case, []).append(time.monotonic() - stamp)

    def on_msg(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        _, layer, case, _part = key.split("/")  # bench/<layer>/<case>/<part>
        case = f"{layer}:{case}"
        data = sample.payload.to_bytes()
        if layer == "raw":
            seq, stamp = struct.unpack_from("<qd", data)
            record(case, seq, stamp)
        else:
            msg = M.decode(data)
            record(case, msg.seq, msg.sent if isinstance(msg, M.Chunk) else msg.timestamp)

    sub = session.declare_subscriber("bench/**", on_msg)
    end = session.declare_subscriber("bench_done", lambda s: done.append(1))
    token = session.liveliness().declare_token("bench_ready")
    t0 = time.monotonic()
    while not done and time.monotonic() - t0 < 600:
        time.sleep(0.05)
    time.sleep(0.2)
    for x in (token, end, sub):
        x.undeclare()
    session.close()
    print(json.dumps(lat))
    return 0


# ---------------------------------------------------------------- sender


def run(count: int, hz: float, size: int, shm: bool, quality: int, topology: str = "router") -> dict:
    """``router``: both ends are clients of a router session (the stack's layout, one extra hop);
    ``peer``: the receiver connects straight to the sender."""
    import zenoh

    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = None
    if topology == "router":
        router_cfg = zenoh_config(None, [], [ep], "router")
        router_cfg.insert_json5("transport/shared_memory/enabled", json.dumps(shm))
        router = zenoh.open(router_cfg)
        cfg, mode = zenoh_config(None, [ep], [], "client"), "client"
    else:
        cfg, mode = zenoh_config(None, [], [ep], "peer"), "peer"
    cfg.insert_json5("transport/shared_memory/enabled", json.dumps(shm))
    session = zenoh.open(cfg)
    child = subprocess.Popen([sys.executable, "-m", "streampi.bench.transport", "--receiver", ep, "--mode", mode,
                              *(["--no-shm"] if not shm else [])], stdout=subprocess.PIPE)
    ready = []
    ls = session.liveliness().declare_subscriber("bench_ready", lambda s: ready.append(1), history=True)
    t0 = time.monotonic()
    while not ready and time.monotonic() - t0 < 30:
        time.sleep(0.05)
    if not ready:
        child.kill()
        raise RuntimeError("receiver did not come up")
    time.sleep(0.5)  # let the subscription propagate through the router

    frames = [_frame(size, i) for i in range(8)]
    chunk = ActionChunk(np.random.default_rng(0).normal(size=(50, ACTION_DIM)).astype(np.float32), 0.0)
    jpeg_cost = {"encode": [], "decode": []}
    pubs = {}

    def pub(key: str):
        if key not in pubs:
            pubs[key] = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        return pubs[key]

    def message_blobs(case: str, seq: int, stamp: float, jpeg: dict | None) -> dict[str, bytes]:
        """Encoded messages of one time step, stamped ``stamp`` (taken before encoding)."""
        if case == "chunk":
            return {"c": M.Chunk.from_chunk(chunk, seq, sent=stamp).encode()}
        if jpeg is None:
            frame = frames[seq % len(frames)]
            return {c: M.Image.from_array(c, frame[c], stamp, seq).encode() for c in CAMERAS}
        return {c: M.Image(c, stamp, seq, im.width, im.height, "jpeg", im.data).encode() for c, im in jpeg.items()}

    # Raw and message layers alternate message by message (the order flips every step), so both see
    # the same machine load; raw Zenoh gets payloads of exactly the message sizes.
    period = 1.0 / hz
    for case in CASES:
        for seq in range(count + 10):  # the first 10 are warm-up, dropped below
            jpeg = None
            if case == "frame_jpeg":  # JPEG encoding is the camera's cost, measured apart from transport
                frame = frames[seq % len(frames)]
                t = time.perf_counter()
                jpeg = {c: M.Image.from_array(c, frame[c], 0.0, seq, quality) for c in CAMERAS}
                jpeg_cost["encode"].append((time.perf_counter() - t) / len(CAMERAS))
                t = time.perf_counter()
                jpeg[CAMERAS[0]].to_array()
                jpeg_cost["decode"].append(time.perf_counter() - t)
            sizes = {k: len(b) for k, b in message_blobs(case, seq, 0.0, jpeg).items()}
            fill = {k: bytes(n - 16) for k, n in sizes.items()}
            for layer in (("raw", "msg") if seq % 2 == 0 else ("msg", "raw")):
                stamp = time.monotonic()
                if layer == "msg":
                    blobs = message_blobs(case, seq, stamp, jpeg)
                else:  # no schema: a 16-byte (seq, stamp) header + filler
                    blobs = {k: struct.pack("<qd", seq, stamp) + f for k, f in fill.items()}
                for part, blob in blobs.items():
                    pub(f"bench/{layer}/{case}/{part}").put(blob)
                time.sleep(period / 2)
    time.sleep(0.5)
    session.put("bench_done", b"1")
    out, _ = child.communicate(timeout=60)
    ls.undeclare()
    for p in pubs.values():
        p.undeclare()
    session.close()
    if router is not None:
        router.close()
    lat = json.loads(out)
    sizes = {"frame_raw": 3 * size * size * 3, "frame_jpeg": None, "chunk": 50 * ACTION_DIM * 4}
    results = {}
    for case in CASES:
        row = {"bytes": sizes[case]}
        for layer in ("raw", "msg"):
            xs = np.array(lat.get(f"{layer}:{case}", [])[10:]) * 1e3
            row[layer] = {"n": int(xs.size), "p50_ms": float(np.percentile(xs, 50)) if xs.size else float("nan"),
                          "p99_ms": float(np.percentile(xs, 99)) if xs.size else float("nan"),
                          "lost": int(count - xs.size)}
        row["ratio_p50"] = row["msg"]["p50_ms"] / row["raw"]["p50_ms"]
        results[case] = row
    results["jpeg_ms"] = {"encode_per_image_p50": float(np.median(jpeg_cost["encode"]) * 1e3),
                          "decode_per_image_p50": float(np.median(jpeg_cost["decode"]) * 1e3)}
    return results


def summarize(res: dict, size: int, quality: int, shm: bool, count: int, hz: float) -> str:
    """Adds the targets to ``res`` (per topology) and returns the printed table."""
    from streampi.bench.report import format_table

    rows = []
    for topo, r_all in res.items():
        for case in CASES:
            r = r_all[case]
            rows.append([topo, case, r["bytes"] or "~", r["raw"]["p50_ms"], r["raw"]["p99_ms"], r["msg"]["p50_ms"],
                         r["msg"]["p99_ms"], r["ratio_p50"], r["raw"]["lost"] + r["msg"]["lost"]])
        r_all["targets"] = {"frame_p50_le_1ms": r_all["frame_raw"]["msg"]["p50_ms"] <= 1.0,
                            "msg_le_2x_raw": all(r_all[c]["ratio_p50"] <= 2.0 for c in CASES)}
    jpeg = next(iter(res.values()))["jpeg_ms"]
    table = format_table(["topology", "case", "bytes", "raw p50 ms", "raw p99 ms", "msg p50 ms", "msg p99 ms",
                          "msg/raw p50", "lost"], rows)
    return table + (
        f"\n\nframe = 3 cameras x {size}x{size}x3; JPEG q{quality} per image (not in the latencies above): "
        f"encode {jpeg['encode_per_image_p50']:.2f} ms, decode {jpeg['decode_per_image_p50']:.2f} ms"
        f"\nshared memory {'on' if shm else 'off'}; sender and receiver in two processes, {count} messages per "
        f"row and layer at {hz:g} Hz, raw and message layers interleaved")


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="streampi bench transport", description=__doc__.split("\n")[0])
    p.add_argument("--count", type=int, default=300, help="messages per case and layer")
    p.add_argument("--hz", type=float, default=60.0)
    p.add_argument("--size", type=int, default=224)
    p.add_argument("--jpeg-quality", type=int, default=90)
    p.add_argument("--no-shm", action="store_true", help="disable Zenoh shared memory")
    p.add_argument("--topology", action="append", choices=("router", "peer"), default=None,
                   help="router (the stack's layout; default) and/or peer (direct); repeatable")
    p.add_argument("--receiver", default=None, help=argparse.SUPPRESS)
    p.add_argument("--mode", default="client", help=argparse.SUPPRESS)
    p.add_argument("--out", default=None, help="results directory (default docs/results)")
    args = p.parse_args(argv)
    if args.receiver:
        return receiver(args.receiver, not args.no_shm, args.mode)
    from streampi.bench import report

    res = {topo: run(args.count, args.hz, args.size, not args.no_shm, args.jpeg_quality, topo)
           for topo in args.topology or ["router"]}
    table = summarize(res, args.size, args.jpeg_quality, not args.no_shm, args.count, args.hz)
    load = os.getloadavg()
    table += f"\nload average during the run (1/5/15 min): {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}"
    report.write("transport" + ("_noshm" if args.no_shm else ""),
                 {"results": res, "count": args.count, "hz": args.hz, "load_average": list(load)},
                 table, "streampi bench transport " + " ".join(argv), out_dir=args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
