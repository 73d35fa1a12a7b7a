"""Watching a running stack from outside: ``Probe`` (a client session that records decoded
messages by key) and ``LaunchedStack`` (``streampi launch`` in a subprocess, for tests and
benchmarks such as ``streampi bench e2e``).

    with LaunchedStack(toml_text, tmp_dir) as stack, Probe("sim", stack.endpoint) as probe:
        probe.watch("chunk")
        assert probe.wait_for(lambda: probe.count("chunk") > 3, timeout=20)
"""
from __future__ import annotations

import collections
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import zenoh

from nodes import messages as M
from nodes.keys import SPECS, Keys
from nodes.node import open_session, watch_alive, zenoh_config
from nodes.supervisor import set_session_nice

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port free on loopback right now (tests run in parallel: never hard-code one)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate: Callable[[], Any], timeout: float, poll: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll)
    return bool(predicate())


class Probe:
    """Records what travels under ``streampi/<robot>/``: decoded messages per key, newest last."""

    def __init__(self, robot: str, connect: str | list[str], keep: int = 2000) -> None:
        self.keys = Keys(robot)
        cfg = zenoh_config(None, [connect] if isinstance(connect, str) else list(connect), [], "client")
        self.session = open_session(cfg, wait=20.0)
        self.rejects = M.Rejects()
        self._lock = threading.Lock()
        self._msgs: dict[str, collections.deque] = {}
        self._keep = keep
        self._subs: list[Any] = []
        self._pubs: dict[str, Any] = {}
        self.alive: dict[str, bool] = {}
        self._subs.append(watch_alive(self.session, self.keys, self._on_alive))

    def _on_alive(self, name: str, alive: bool) -> None:
        with self._lock:
            self.alive[name] = alive

    def watch(self, key_name: str, **fields: str) -> None:
        """Record messages on ``key_name`` (all cameras / arms / nodes unless ``fields`` pick one)."""
        spec = SPECS[key_name]
        key = self.keys.key(key_name, **fields) if fields or "{" not in spec.template else \
            f"{self.keys.prefix}/{spec.template.format(camera='*', arm='*', node='*')}"
        with self._lock:
            self._msgs.setdefault(key_name, collections.deque(maxlen=self._keep))

        def on_sample(sample: Any) -> None:
            msg = self.rejects.decode(sample.payload.to_bytes(), spec.message, str(sample.key_expr))
            if msg is not None:
                with self._lock:
                    self._msgs[key_name].append((time.monotonic(), msg))

        self._subs.append(self.session.declare_subscriber(key, on_sample))

    def messages(self, key_name: str) -> list[Any]:
        with self._lock:
            return [m for _, m in self._msgs.get(key_name, ())]

    def arrivals(self, key_name: str) -> list[tuple[float, Any]]:
        with self._lock:
            return list(self._msgs.get(key_name, ()))

    def count(self, key_name: str) -> int:
        with self._lock:
            return len(self._msgs.get(key_name, ()))

    def latest(self, key_name: str, where: Callable[[Any], bool] = lambda m: True) -> Any:
        with self._lock:
            for _, m in reversed(self._msgs.get(key_name, ())):
                if where(m):
                    return m
        return None

    def status_of(self, node: str) -> M.Status | None:
        """Latest heartbeat of ``node`` (needs ``watch("status")``)."""
        return self.latest("status", lambda m: m.node == node)

    def wait_for(self, predicate: Callable[[], Any], timeout: float, poll: float = 0.1) -> bool:
        return wait_for(predicate, timeout, poll)

    def put(self, key_name: str, payload: M.Message | bytes, **fields: str) -> None:
        """Publish a message (or raw bytes, to test how nodes cope with garbage)."""
        key = self.keys.key(key_name, **fields)
        if key not in self._pubs:
            # a probe's messages are few and must all arrive: the default (DROP) loses one now and then
            # when the router's link to a busy node is full, which made counting tests flaky
            self._pubs[key] = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._pubs[key].put(payload if isinstance(payload, bytes) else M.encode(payload))

    def query(self, key_name: str, request: M.Message, timeout: float = 10.0) -> list[M.Message]:
        out = []
        for reply in self.session.get(self.keys.key(key_name), payload=M.encode(request), timeout=timeout):
            if reply.ok is not None:
                out.append(M.decode(reply.ok.payload.to_bytes()))
        return out

    def close(self) -> None:
        for s in self._subs + list(self._pubs.values()):
            try:
                s.undeclare()
            except Exception:
                pass
        self.session.close()

    def __enter__(self) -> "Probe":
        return self

    def __exit__(self, *_: Any) -> None:
        self.close()


class LaunchedStack:
    """``streampi launch`` of a TOML text in a subprocess, with its log dir under ``workdir``.

    ``nice`` > 0 runs the supervisor and so every node it starts at that lower CPU priority (their scheduler
    autogroups included: ``set_session_nice``), for tests that share the CPU with something that stands for another
    machine (the dashboard test's browser)."""

    def __init__(self, toml_text: str, workdir: str | os.PathLike, port: int | None = None,
                 extra_args: list[str] | None = None, name: str = "stack", nice: int = 0) -> None:
        self.workdir = Path(workdir)
        self.port = port or free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.log_dir = self.workdir / f"{name}_logs"
        self.toml = self.workdir / f"{name}.toml"
        self.toml.write_text(toml_text)
        cmd = [sys.executable, "-m", "streampi", "launch", str(self.toml), "--log-dir", str(self.log_dir),
               "--router-listen", self.endpoint, "--no-table", *(extra_args or [])]
        if nice:
            cmd = ["nice", "-n", str(nice), *cmd]  # exec's the supervisor: self.proc.pid stays its pid
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH", "")]))
        self.out = open(self.workdir / f"{name}_supervisor.out", "wb")
        self.proc = subprocess.Popen(cmd, stdout=self.out, stderr=subprocess.STDOUT, env=env, cwd=str(REPO),
                                     start_new_session=True)
        if nice:
            set_session_nice(self.proc.pid, nice)

    def status(self) -> dict:
        try:
            return json.loads((self.log_dir / "status.json").read_text())
        except (OSError, ValueError):
            return {"nodes": []}

    def node(self, name: str) -> dict:
        return next((n for n in self.status()["nodes"] if n["name"] == name), {})

    def child_pids(self) -> list[int]:
        return [n["pid"] for n in self.status()["nodes"] if n.get("pid")]

    def stop(self, timeout: float = 10.0) -> float:
        """SIGINT the supervisor; returns how long it took to exit (kills it after ``timeout``)."""
        t0 = time.monotonic()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.out.close()
        return time.monotonic() - t0

    def logs(self) -> str:
        """Everything the supervisor and its nodes wrote (for assertion messages)."""
        parts = [(self.workdir / f"{self.toml.stem}_supervisor.out")]
        parts += sorted(self.log_dir.glob("*.log")) if self.log_dir.exists() else []
        return "\n".join(f"---- {p.name}\n{p.read_text(errors='replace')[-3000:]}" for p in parts if p.exists())

    def __enter__(self) -> "LaunchedStack":
        return self

    def __exit__(self, *_: Any) -> None:
        self.stop()


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a zombie still answers kill(0): look at its state
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False
