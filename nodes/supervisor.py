"""``streampi launch <stack.toml>``: one OS process per node, restarts, health, ordered shutdown.

The supervisor hosts the Zenoh router session the nodes connect to (PyPI has no zenohd), starts
each node as ``python -m streampi node <type> ...`` in its own process group with its own log
file, restarts it on failure with exponential backoff up to a maximum count, follows health
through the nodes' liveliness tokens and heartbeats, and on SIGINT/SIGTERM stops the nodes in
reverse start order (SIGINT, then SIGKILL of the whole group after a grace period).

Stack file (TOML):

    robot = "sim"                      # key namespace streampi/<robot>/
    log_dir = "logs"                   # per-node log files + status.json (relative to the cwd)
    [router]                           # the hosted router; enabled = false uses zenoh.json5 as is
    listen = ["tcp/127.0.0.1:7447"]
    connect = []                       # other hosts' routers (multi-machine)
    [[node]]
    name = "sim"                       # instance name (liveliness token, log file)
    type = "sim"                       # node module (streampi node <type>); default: name
    args = ["--task", "shell_game"]
    restart = "on-failure"             # "no" | "on-failure" | "always"
    max_restarts = 5                   # in a row (a node up 30 s starts a new count)
    backoff = 0.5                      # first restart delay [s], doubled each time, capped at 10 s
    health_timeout = 0.0               # > 0: kill (then restart) a node whose heartbeat stopped this long
    startup_timeout = 60.0             #   ... or that sent none this long after its start
    env = { OMP_NUM_THREADS = "1" }
"""
from __future__ import annotations

import argparse
import collections
import ctypes
import json
import logging
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nodes import messages as M
from nodes.keys import Keys
from nodes.node import DEFAULT_CONFIG, EXIT_GRACE_S, open_session, watch_alive, zenoh_config

log = logging.getLogger("streampi.supervisor")
REPO = Path(__file__).resolve().parents[1]
BACKOFF_CAP = 10.0
HEALTHY_AFTER = 30.0  # a node up this long gets its backoff and restart streak reset
# A signalled node ends itself hard after EXIT_GRACE_S (nodes/node.py); the supervisor waits that long and a
# margin more, so SIGKILL is left for a node whose own exit path hung.
STOP_GRACE = EXIT_GRACE_S + 1.0  # per node, SIGINT -> SIGKILL [s]
STOP_DEADLINE = 3 * STOP_GRACE  # whole shutdown [s]


@dataclass
class NodeSpec:
    name: str
    type: str
    args: list[str] = field(default_factory=list)
    restart: str = "on-failure"
    max_restarts: int = 5
    backoff: float = 0.5
    env: dict[str, str] = field(default_factory=dict)
    health_timeout: float = 0.0  # > 0: a running node silent (no heartbeat) this long is killed -> restart
    startup_timeout: float = 60.0  # with health_timeout: time allowed until the first heartbeat

    def __post_init__(self) -> None:
        if self.restart not in ("no", "on-failure", "always"):
            raise ValueError(f"node {self.name}: restart must be no, on-failure or always, not {self.restart!r}")


@dataclass
class StackSpec:
    robot: str
    nodes: list[NodeSpec]
    log_dir: Path
    router: bool = True
    router_listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    router_connect: list[str] = field(default_factory=list)
    zenoh_config: str = str(DEFAULT_CONFIG)


def load(path: str | os.PathLike, **overrides: Any) -> StackSpec:
    """Parse a stack TOML; ``overrides`` (robot, log_dir, router_listen, ...) win when not None."""
    path = Path(path)
    doc = tomllib.loads(path.read_text())
    unknown = set(doc) - {"robot", "log_dir", "router", "node", "zenoh_config"}
    if unknown:
        raise ValueError(f"{path}: unknown top-level keys {sorted(unknown)}")
    router = doc.get("router", {})
    nodes = []
    for entry in doc.get("node", []):
        entry = dict(entry)
        entry.setdefault("type", entry.get("name"))
        entry["args"] = [str(a) for a in entry.get("args", [])]
        nodes.append(NodeSpec(**entry))
    names = [n.name for n in nodes]
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: node names must be unique: {names}")
    spec = StackSpec(
        robot=doc.get("robot", "sim"), nodes=nodes, log_dir=Path(doc.get("log_dir", "logs")).absolute(),
        router=router.get("enabled", True), router_listen=list(router.get("listen", ["tcp/127.0.0.1:7447"])),
        router_connect=list(router.get("connect", [])), zenoh_config=doc.get("zenoh_config", str(DEFAULT_CONFIG)))
    for k, v in overrides.items():
        if v is not None:
            setattr(spec, k, Path(v) if k == "log_dir" else v)
    Keys(spec.robot)  # validates the namespace
    return spec


def _loopback(endpoint: str) -> str:
    """What a local node connects to for a router listening on ``endpoint``."""
    return endpoint.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")


def set_session_nice(pid: int, nice: int) -> None:
    """Set the scheduler autogroup niceness of ``pid``'s session (it must lead one, as start_new_session makes it).

    With Linux's autogroups on (``/proc/sys/kernel/sched_autogroup_enabled``), CPU is shared between sessions first,
    and a new session's group starts at nice 0 whatever the niceness of its processes: a niced stack's nodes would
    still each take a full share from everything else (measured: headless Chromium beside a ``nice 19`` stack got
    ~0.4 of two cores and answered a click in 10-60 s). No autogroups (kernel option off, not Linux): nothing to do,
    the process niceness alone counts."""
    try:
        with open(f"/proc/{pid}/autogroup", "w") as f:
            f.write(str(nice))
    except OSError:
        pass


def carry_niceness(pid: int) -> None:
    """A child started in its own session keeps this process's niceness there (see ``set_session_nice``)."""
    nice = os.getpriority(os.PRIO_PROCESS, 0)
    if nice > 0:
        set_session_nice(pid, nice)


def _die_with_parent() -> None:
    """Runs in the child before exec: SIGKILL it if the supervisor dies (even by kill -9).

    SIGKILL, not SIGTERM: a Python handler runs only when the main thread gets back to bytecode,
    and a node whose router died with the supervisor can sit in a blocking Zenoh call forever (seen:
    an orphaned camera node). Ordered shutdown is the supervisor's own job while it lives.
    The children are started from the supervisor's main thread, which lives as long as it does."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class Child:
    """One supervised node process and its restart bookkeeping."""

    def __init__(self, spec: NodeSpec) -> None:
        self.spec = spec
        self.proc: subprocess.Popen | None = None
        self.state = "pending"  # pending, running, backoff, exited, failed, stopped
        self.restarts = 0  # in total
        self.streak = 0  # restarts since the node last stayed up HEALTHY_AFTER seconds
        self.started_at = 0.0
        self.next_start = 0.0
        self.last_rc: int | None = None
        self.alive = False  # liveliness token seen
        self.heartbeat: M.Status | None = None
        self.heartbeat_at = 0.0
        self.unhealthy_kills = 0

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None


class Supervisor:
    def __init__(self, spec: StackSpec, table: bool | None = None) -> None:
        self.spec = spec
        self.keys = Keys(spec.robot)
        self.children = [Child(n) for n in spec.nodes]
        self.by_name = {c.spec.name: c for c in self.children}
        self.stop_event = threading.Event()
        self.table = sys.stdout.isatty() if table is None else table
        self.session = None
        self.events: collections.deque[str] = collections.deque(maxlen=8)  # shown under the table
        self._subs: list[Any] = []
        self._lock = threading.Lock()
        spec.log_dir.mkdir(parents=True, exist_ok=True)

    # -- zenoh

    def _open(self) -> None:
        if self.spec.router:
            cfg = zenoh_config(self.spec.zenoh_config, self.spec.router_connect, self.spec.router_listen, "router")
            cfg.insert_json5("connect/exit_on_failure", "false")  # remote routers may come later
        else:
            cfg = zenoh_config(self.spec.zenoh_config, self.spec.router_connect or None)
        # a router that cannot listen fails at once; clients wait a little for remote routers
        self.session = open_session(cfg, wait=0.0 if self.spec.router else 10.0, stop=self.stop_event, log=log)
        self._subs.append(watch_alive(self.session, self.keys, self._on_alive))
        self._subs.append(self.session.declare_subscriber(f"{self.keys.prefix}/status/*", self._on_status))

    def _on_alive(self, name: str, alive: bool) -> None:
        with self._lock:
            if name in self.by_name:
                self.by_name[name].alive = alive

    def _on_status(self, sample: Any) -> None:
        try:
            msg = M.decode(sample.payload.to_bytes(), M.Status)
        except M.DecodeError:
            return
        with self._lock:
            if msg.node in self.by_name:
                self.by_name[msg.node].heartbeat = msg
                self.by_name[msg.node].heartbeat_at = time.monotonic()

    # -- processes

    def command(self, spec: NodeSpec) -> list[str]:
        cmd = [sys.executable, "-m", "streampi", "node", spec.type, "--robot", self.spec.robot,
               "--name", spec.name, "--zenoh-config", str(self.spec.zenoh_config)]
        endpoints = [_loopback(ep) for ep in self.spec.router_listen] if self.spec.router else self.spec.router_connect
        for ep in endpoints:  # no router hosted here: the nodes join the routers named in [router] connect
            cmd += ["--connect", ep]
        return cmd + list(spec.args)

    def _start(self, child: Child) -> None:
        logf = open(self.spec.log_dir / f"{child.spec.name}.log", "ab", buffering=0)
        logf.write(f"\n==== {time.strftime('%Y-%m-%d %H:%M:%S')} start #{child.restarts}: "
                   f"{' '.join(self.command(child.spec))}\n".encode())
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **child.spec.env}
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH", "")]))
        child.proc = subprocess.Popen(self.command(child.spec), stdin=subprocess.DEVNULL, stdout=logf,
                                      stderr=subprocess.STDOUT, env=env, cwd=str(REPO), start_new_session=True,
                                      preexec_fn=_die_with_parent)
        carry_niceness(child.proc.pid)
        logf.close()  # the child holds its own descriptor
        child.state, child.started_at, child.alive, child.heartbeat = "running", time.monotonic(), False, None
        log.info("started %s (pid %d)", child.spec.name, child.proc.pid)

    def _reap(self, child: Child) -> None:
        """Notice an exit and decide on a restart."""
        if child.proc is None or child.state != "running":
            return
        rc = child.proc.poll()
        if rc is None:
            return
        child.last_rc, child.alive = rc, False
        if time.monotonic() - child.started_at > HEALTHY_AFTER:
            child.streak = 0  # it ran fine for a while: a fresh failure starts a new count
        wants = child.spec.restart == "always" or (child.spec.restart == "on-failure" and rc != 0)
        if not wants:
            child.state = "exited"
            log.info("%s exited (rc %s)", child.spec.name, rc)
        elif child.streak >= child.spec.max_restarts:
            child.state = "failed"
            log.error("%s exited (rc %s) after %d restarts in a row: giving up", child.spec.name, rc, child.streak)
        else:
            delay = min(BACKOFF_CAP, child.spec.backoff * (2 ** child.streak))
            child.state, child.next_start = "backoff", time.monotonic() + delay
            log.warning("%s exited (rc %s); restart in %.1f s", child.spec.name, rc, delay)

    def _check_health(self, child: Child) -> None:
        """A process that runs but stopped answering (hung, stopped) is killed; _reap restarts it."""
        spec = child.spec
        if spec.health_timeout <= 0 or child.state != "running" or child.proc is None:
            return
        t = time.monotonic()
        with self._lock:
            last = child.heartbeat_at if child.heartbeat is not None else None
        if last is not None and last >= child.started_at:
            silent, limit = t - last, spec.health_timeout
        else:
            silent, limit = t - child.started_at, spec.startup_timeout
        if silent > limit:
            log.error("%s sent no heartbeat for %.1f s: killing it", spec.name, silent)
            child.unhealthy_kills += 1
            _signal_group(child.proc, signal.SIGKILL)
            try:
                child.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                pass

    def step(self) -> None:
        """One supervision pass: health checks, reap exits, start due restarts."""
        for child in self.children:
            self._check_health(child)
            self._reap(child)
            if child.state == "backoff" and time.monotonic() >= child.next_start and not self.stop_event.is_set():
                child.restarts += 1
                child.streak += 1
                self._start(child)

    def shutdown(self) -> None:
        """Stop nodes in reverse start order: SIGINT each group, SIGKILL what is left in time."""
        started = time.monotonic()
        deadline = started + STOP_DEADLINE
        for child in reversed(self.children):
            if child.proc is None or child.proc.poll() is not None:
                continue
            _signal_group(child.proc, signal.SIGINT)
            try:
                child.proc.wait(timeout=max(0.05, min(STOP_GRACE, deadline - time.monotonic())))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop in time; killing its process group", child.spec.name)
        for child in self.children:
            if child.proc is not None:
                _signal_group(child.proc, signal.SIGKILL)  # also any grandchildren left in the group
                try:
                    child.proc.wait(timeout=1.0)
                except subprocess.TimeoutExpired:
                    pass
                child.state = "stopped"
        log.info("stopped in %.1f s", time.monotonic() - started)

    def close(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        if self.session is not None:
            self.session.close()

    # -- status

    def snapshot(self) -> list[dict[str, Any]]:
        now = time.monotonic()
        rows = []
        with self._lock:
            for c in self.children:
                hb = c.heartbeat
                fresh = hb is not None and now - c.heartbeat_at < 3.0
                rejected = sum(v for k, v in hb.counters.items() if k.startswith("rejected.")) if hb else 0
                rows.append({
                    "name": c.spec.name, "type": c.spec.type, "pid": c.pid, "process": c.state,
                    "alive": c.alive, "health": (hb.state if fresh else ("no heartbeat" if c.alive else "down")),
                    "restarts": c.restarts, "last_rc": c.last_rc, "unhealthy_kills": c.unhealthy_kills,
                    "uptime": round(now - c.started_at, 1) if c.state == "running" else 0.0,
                    "rejected": rejected,
                })
        return rows

    def _write_status(self, rows: list[dict[str, Any]]) -> None:
        doc = {"robot": self.spec.robot, "supervisor_pid": os.getpid(),
               "router": self.spec.router_listen if self.spec.router else [], "nodes": rows}
        tmp = self.spec.log_dir / "status.json.tmp"
        tmp.write_text(json.dumps(doc, indent=1))
        tmp.replace(self.spec.log_dir / "status.json")

    def _render(self, rows: list[dict[str, Any]]) -> str:
        head = f"StreamPI stack  robot={self.spec.robot}  router={','.join(self.spec.router_listen)}  " \
               f"logs={self.spec.log_dir}  (Ctrl-C stops)"
        cols = {"name": 16, "pid": 8, "process": 9, "alive": 6, "health": 30, "restarts": 9, "uptime": 8,
                "rejected": 8}
        lines = [head, "", " ".join(f"{c:<{w}}" for c, w in cols.items())]
        for r in rows:
            lines.append(" ".join(f"{str(r[c])[:w]:<{w}}" for c, w in cols.items()))
        if self.events:
            lines += ["", "recent events:"] + [f"  {e}" for e in self.events]
        return "\n".join(lines)

    # -- main loop

    def run(self) -> int:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.stop_event.set())
        try:
            try:
                self._open()
            except ConnectionError as e:
                where = ", ".join(self.spec.router_listen) if self.spec.router else ", ".join(self.spec.router_connect)
                log.error("%s (%s: is another stack running there? pick another with --router-listen)", e, where)
                return 1
            for child in self.children:
                if self.stop_event.is_set():
                    break
                self._start(child)
            last_print, last_line = 0.0, ""
            while not self.stop_event.wait(0.1):
                self.step()
                if time.monotonic() - last_print >= 1.0:
                    last_print = time.monotonic()
                    rows = self.snapshot()
                    self._write_status(rows)
                    if self.table:
                        sys.stdout.write("\x1b[H\x1b[J" + self._render(rows) + "\n")
                        sys.stdout.flush()
                    else:
                        line = " ".join(f"{r['name']}={r['process']}/{r['health']}" for r in rows)
                        if line != last_line:
                            print(line, flush=True)
                            last_line = line
            log.info("stopping")
        finally:
            self.shutdown()
            self._write_status(self.snapshot())
            self.close()
        return 0


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def select_nodes(spec: StackSpec, only: str | None, extra: list[str]) -> None:
    """``--only A,B`` keeps those nodes; each ``--args NODE=ARGS`` appends ARGS to that node's args (in place)."""
    by_name = {n.name: n for n in spec.nodes}
    for item in extra:
        name, sep, rest = item.partition("=")
        if not sep or name not in by_name:
            raise ValueError(f"--args {item!r}: give NODE=ARGS with NODE one of {sorted(by_name)}")
        by_name[name].args = [*by_name[name].args, *shlex.split(rest)]
    if only:
        keep = set(only.split(","))
        if keep - set(by_name):
            raise ValueError(f"--only: no node named {sorted(keep - set(by_name))} in the stack")
        spec.nodes = [n for n in spec.nodes if n.name in keep]


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="streampi launch", description="launch a stack of nodes from a TOML file")
    p.add_argument("stack", nargs="?", default=str(REPO / "launch" / "sim.toml"))
    p.add_argument("--robot", default=None, help="override the stack's robot namespace")
    p.add_argument("--log-dir", default=None)
    p.add_argument("--router-listen", action="append", default=None, metavar="ENDPOINT",
                   help="where the hosted router listens (default from the TOML: tcp/127.0.0.1:7447)")
    p.add_argument("--router-connect", action="append", default=None, metavar="ENDPOINT",
                   help="another host's router to link to (multi-machine)")
    p.add_argument("--only", default=None, help="comma-separated node names to start (default: all)")
    p.add_argument("--args", action="append", default=[], metavar="NODE=ARGS",
                   help="append ARGS (shell-split) to node NODE's args for this launch; a later flag wins, e.g. "
                        "--args 'sim=--seed 100000 --no-hold-until-turn'")
    p.add_argument("--table", action=argparse.BooleanOptionalAction, default=None,
                   help="live status table (default: when stdout is a terminal)")
    args = p.parse_args(argv)
    try:
        spec = load(args.stack, robot=args.robot, log_dir=args.log_dir, router_listen=args.router_listen,
                    router_connect=args.router_connect)
    except (OSError, ValueError, TypeError, tomllib.TOMLDecodeError) as e:
        print(f"streampi launch: {e}", file=sys.stderr)
        return 2
    try:
        select_nodes(spec, args.only, args.args)
    except ValueError as e:
        print(f"streampi launch: {e}", file=sys.stderr)
        return 2
    sup = Supervisor(spec, table=args.table)
    fmt = "%(asctime)s supervisor %(levelname)s %(message)s"
    handlers: list[logging.Handler] = [logging.FileHandler(spec.log_dir / "supervisor.log")]
    if sup.table:  # the table owns the terminal; events show under it
        handlers.append(_EventHandler(sup.events))
    else:
        handlers.append(logging.StreamHandler())
    logging.basicConfig(level=logging.INFO, format=fmt, handlers=handlers, force=True)
    return sup.run()


class _EventHandler(logging.Handler):
    def __init__(self, events: collections.deque) -> None:
        super().__init__(logging.INFO)
        self.events = events

    def emit(self, record: logging.LogRecord) -> None:
        self.events.append(f"{time.strftime('%H:%M:%S')} {record.levelname.lower()}: {record.getMessage()}")
