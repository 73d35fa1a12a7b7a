"""``python -m dashboards.soak --minutes 10``: does the dashboard keep up at 30 Hz without growing?

Runs the dashboard node as its own process against synthetic stack traffic over real Zenoh
(``dashboards.traffic``: three 224 px cameras at 30 Hz, raw RGB like the sim node or JPEG, arm
states, chunks + cache status
every 5 frames, executor status), with a headless Chromium page connected the whole time (the page
is what makes viser send every frame). Every ``--every`` seconds it samples the dashboard's RSS and
CPU, the frames it received and drew (from its heartbeat) and the frames the page displayed.
Writes ``docs/results/dashboard_soak.json`` (+ ``.png``: RSS and rates over time;
``dashboard_soak_nobrowser.*`` with ``--no-browser``, where a bare websocket client stands in for the
page: a dashboard with no client at all pushes nothing).
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from dashboards.traffic import SyntheticTraffic, client_config, router_config
from nodes import messages as M
from nodes.keys import Keys
from streampi.bench import report

REPO = Path(__file__).resolve().parents[1]
ROBOT = "soak"
# counts <img> src changes (each camera frame the page displayed) and <img> elements added
FRAME_COUNTER_JS = """() => {
    window.__frames = 0;
    new MutationObserver(ms => { for (const m of ms) {
        const t = m.target;
        if (m.type === "attributes" && t.tagName === "IMG" && t.src.startsWith("blob:")) window.__frames++;
        if (m.type === "childList") for (const n of m.addedNodes) if (n.tagName === "IMG") window.__frames++;
    } }).observe(document.body, {subtree: true, childList: true, attributes: true, attributeFilter: ["src"]});
}"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


class Heartbeat:
    """The dashboard node's own status messages (counters + drawn frames)."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.msg: M.Status | None = None
        self._sub = session.declare_subscriber(keys.status("dashboard"), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        try:
            self.msg = M.decode(sample.payload.to_bytes(), "status")
        except M.DecodeError:
            pass

    def close(self) -> None:
        self._sub.undeclare()


def _plot(samples: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([s["t"] for s in samples]) / 60.0
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    rss = np.array([s["rss_mb"] for s in samples])
    a.plot(t, rss, "-o", ms=2)
    a.set_ylim(rss.min() - 25, rss.max() + 25)  # a +-25 MB window: flat means flat, not zoomed noise
    a.set_ylabel("dashboard RSS [MB]")
    a.set_title(f"{rss[0]:.1f} MB -> {rss[-1]:.1f} MB", fontsize=9)
    a.grid(alpha=0.3)
    for key, label in (("sent_hz", "published / camera"), ("recv_hz", "received / camera"),
                       ("drawn_hz", "sent to page / camera"), ("page_hz", "shown by page / camera")):
        b.plot(t, [s[key] for s in samples], label=label)
    b.set_ylabel("frames per second")
    b.set_xlabel("minutes")
    b.set_ylim(0, 40)
    b.legend(loc="lower right")
    b.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(minutes: float, every: float, browser: bool, out_dir: Path | None, hz: float = 30.0,
        encoding: str = "rgb8") -> dict:
    zport, hport = _free_port(), _free_port()
    router = zenoh.open(router_config(zport))
    session = zenoh.open(client_config(zport))
    traffic = SyntheticTraffic(session, ROBOT, encoding=encoding)
    stop = threading.Event()
    ticker = threading.Thread(target=traffic.run, args=(stop, hz), daemon=True)
    ticker.start()
    hb = Heartbeat(session, Keys(ROBOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "streampi", "node", "dashboard", "--robot", ROBOT, "--connect",
         f"tcp/127.0.0.1:{zport}", "--port", str(hport), "--log-level", "WARNING"],
        cwd=REPO, env=dict(os.environ, OMP_NUM_THREADS="1"),
    )
    samples: list[dict] = []
    try:
        page_ctx = None
        page = None
        deadline = time.monotonic() + 90
        while hb.msg is None and time.monotonic() < deadline:
            time.sleep(0.5)
        if hb.msg is None:
            raise RuntimeError("the dashboard node did not come up")
        if browser:
            from dashboards.browser import open_page

            page_ctx = open_page(f"http://127.0.0.1:{hport}", 1024, 700, timeout=90)
            page = page_ctx.__enter__()
            page.evaluate(FRAME_COUNTER_JS)
        else:  # a viser client that reads every message and draws nothing: with none, the dashboard pushes nothing
            from dashboards.browser import open_page_socket

            page_ctx = open_page_socket(hport)
            page_ctx.__enter__()
        t0 = time.monotonic()
        prev = None
        end = t0 + 60.0 * minutes
        while True:
            # the page first: on a loaded machine this call can take seconds; the rest is instant
            shown = page.evaluate("() => window.__frames") / 3.0 if page is not None else 0.0
            now = time.monotonic()
            st = hb.msg  # heartbeat, 2 Hz: counters up to 0.5 s old
            cur = {
                "t": now - t0,
                "cpu_s": _cpu_seconds(proc.pid),
                "recv": st.counters.get("recv.image", 0) / 3.0 if st else 0.0,
                "drawn": float(np.mean(list(st.info.get("drawn", {}).values()) or [0])) if st else 0.0,
                "page": shown,
                "sent": traffic.i,
            }
            if prev is not None:
                dt = cur["t"] - prev["t"]
                samples.append({
                    "t": round(cur["t"], 1),
                    "rss_mb": round(_rss_mb(proc.pid), 1),
                    "cpu_pct": round(100 * (cur["cpu_s"] - prev["cpu_s"]) / dt, 1),
                    "sent_hz": round((cur["sent"] - prev["sent"]) / dt, 2),
                    "recv_hz": round((cur["recv"] - prev["recv"]) / dt, 2),
                    "drawn_hz": round((cur["drawn"] - prev["drawn"]) / dt, 2),
                    "page_hz": round((cur["page"] - prev["page"]) / dt, 2),
                    "load1": round(os.getloadavg()[0], 2),  # the machine's load: shared with other work
                })
                s = samples[-1]
                print(f"{s['t']:7.1f} s  RSS {s['rss_mb']:7.1f} MB  cpu {s['cpu_pct']:5.1f} %  "
                      f"sent {s['sent_hz']:5.1f}  recv {s['recv_hz']:5.1f}  drawn {s['drawn_hz']:5.1f}  "
                      f"page {s['page_hz']:5.1f} Hz  load {s['load1']}", flush=True)
            prev = cur
            if now >= end or proc.poll() is not None:
                break
            time.sleep(min(every, max(0.0, end - time.monotonic())))
        alive = proc.poll() is None
        if page_ctx is not None:
            page_ctx.__exit__(None, None, None)
    finally:
        proc.send_signal(2)
        try:
            rc = proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = -9
        stop.set()
        ticker.join(timeout=5)
        hb.close()
        traffic.close()
        session.close()
        router.close()

    warm = [s for s in samples if s["t"] >= 60.0] or samples  # after the first minute (imports, caches)
    t = np.array([s["t"] for s in warm]) / 60.0
    rss = np.array([s["rss_mb"] for s in warm])
    slope = float(np.polyfit(t, rss, 1)[0]) if len(warm) >= 3 else float("nan")
    summary = {
        "minutes": minutes,
        "browser": browser,
        "encoding": encoding,
        "alive_at_end": alive,
        "exit_code": rc,
        "rss_first_mb": float(samples[0]["rss_mb"]) if samples else float("nan"),
        "rss_after_1min_mb": float(rss[0]) if len(rss) else float("nan"),
        "rss_end_mb": float(rss[-1]) if len(rss) else float("nan"),
        "rss_max_mb": float(rss.max()) if len(rss) else float("nan"),
        "rss_slope_mb_per_min": slope,
        **{f"mean_{k}": float(np.mean([s[k] for s in warm])) for k in
           ("sent_hz", "recv_hz", "drawn_hz", "page_hz", "cpu_pct", "load1")},
        **{f"min_{k}": float(np.min([s[k] for s in warm])) for k in ("recv_hz", "drawn_hz", "page_hz")},
    }
    table = report.format_table(
        ["minutes", "RSS 1 min [MB]", "RSS end [MB]", "slope [MB/min]", "recv [Hz]", "drawn [Hz]", "page [Hz]",
         "cpu [%]"],
        [[minutes, summary["rss_after_1min_mb"], summary["rss_end_mb"], slope, summary["mean_recv_hz"],
          summary["mean_drawn_hz"], summary["mean_page_hz"], summary["mean_cpu_pct"]]],
    )
    cmd = f"python -m dashboards.soak --minutes {minutes:g} --encoding {encoding}"
    cmd += "" if browser else " --no-browser"
    name = "dashboard_soak" if browser else "dashboard_soak_nobrowser"
    path = report.write(name, {"summary": summary, "samples": samples}, table, cmd, out_dir)
    _plot(samples, path.with_suffix(".png"), f"dashboard soak: 3 cameras x 224 px {encoding} at {hz:g} Hz"
          + (", headless Chromium page connected" if browser else ""))
    return summary


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dashboards.soak", description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--every", type=float, default=10.0, help="sampling period [s]")
    p.add_argument("--hz", type=float, default=30.0, help="camera rate of the synthetic traffic")
    p.add_argument("--browser", action=argparse.BooleanOptionalAction, default=True,
                   help="keep a headless Chromium page connected (default: yes)")
    p.add_argument("--encoding", choices=("rgb8", "jpeg"), default="rgb8",
                   help="camera frames as the sim node sends them by default (rgb8) or JPEG")
    p.add_argument("--out", default=None, help="results folder (default: docs/results)")
    args = p.parse_args(argv)
    s = run(args.minutes, args.every, args.browser, Path(args.out) if args.out else None, args.hz, args.encoding)
    return 0 if s["alive_at_end"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
