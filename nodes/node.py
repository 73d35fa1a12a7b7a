"""The shared node helper: session, manifest, validated pub/sub, liveliness, counters, shutdown.

Every node module declares a ``MANIFEST`` — the keys it reads, writes and serves, one line each —
and talks to Zenoh only through ``Node``, which refuses keys that are not in the manifest. The
supervisor, the docs and the tests read the same manifests, so they cannot drift apart.

    node = Node(MANIFEST, robot="sim")
    node.subscribe("chunk", on_chunk)                      # on_chunk(msg: messages.Chunk)
    pub = node.publisher("arm_command", arm="left")
    while node.running: ...; pub.put(msg)
    node.close()                                           # undeclare all + session.close()
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import zenoh

from nodes import messages as M
from nodes.keys import SPECS, Keys, check_name

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "zenoh.json5"
EXIT_GRACE_S = 4.0  # a signalled node that has not exited by then is ended hard (see install_signal_handlers)
HEARTBEAT_PERIOD = 0.5  # s


def now() -> float:
    """The stack's clock for message timestamps: this host's monotonic clock [s]."""
    return time.monotonic()


# ---------------------------------------------------------------- manifest


@dataclass(frozen=True)
class Port:
    """One key a node uses: ``key`` names an entry of ``nodes.keys.SPECS``."""

    key: str
    doc: str

    def __post_init__(self) -> None:
        if self.key not in SPECS:
            raise ValueError(f"unknown key {self.key!r}; add it to nodes/keys.py first")


@dataclass(frozen=True)
class Manifest:
    """What a node is, and every key it reads, writes, serves (queryables) and queries."""

    node: str
    doc: str
    reads: tuple[Port, ...] = ()
    writes: tuple[Port, ...] = ()
    serves: tuple[Port, ...] = ()
    queries: tuple[Port, ...] = ()

    def ports(self) -> Iterable[tuple[str, Port]]:
        for role in ("reads", "writes", "serves", "queries"):
            for p in getattr(self, role):
                yield role, p

    def keys(self, role: str) -> set[str]:
        return {p.key for p in getattr(self, role)}


# ---------------------------------------------------------------- session


def add_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments every node takes."""
    parser.add_argument("--robot", default=os.environ.get("STREAMPI_ROBOT", "sim"),
                        help="namespace: keys live under streampi/<robot>/ (default: sim)")
    parser.add_argument("--zenoh-config", default=os.environ.get("STREAMPI_ZENOH_CONFIG", str(DEFAULT_CONFIG)),
                        help="Zenoh JSON5 config (default: zenoh.json5 at the repo root)")
    parser.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                        help="Zenoh endpoint to listen on (repeatable)")
    parser.add_argument("--name", default=None, help="instance name (liveliness/status key); default: node type")
    parser.add_argument("--log-level", default=os.environ.get("STREAMPI_LOG_LEVEL", "INFO"))
    return parser


def zenoh_config(path: str | os.PathLike | None = None, connect: list[str] | None = None,
                 listen: list[str] | None = None, mode: str | None = None) -> zenoh.Config:
    """Load ``path`` (or built-in loopback defaults) and apply command-line overrides."""
    path = Path(path) if path else DEFAULT_CONFIG
    if path.exists():
        cfg = zenoh.Config.from_file(str(path))
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", '["tcp/127.0.0.1:7447"]')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("scouting/gossip/enabled", "false")
    if mode is not None:
        cfg.insert_json5("mode", json.dumps(mode))
    if connect is not None:
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen is not None:
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return cfg


def open_session(cfg: zenoh.Config, wait: float = 30.0, stop: threading.Event | None = None,
                 log: logging.Logger | None = None) -> zenoh.Session:
    """Open a session; a client retries for up to ``wait`` s while its router is not up yet."""
    deadline = time.monotonic() + wait
    warned = False
    while True:
        try:
            return zenoh.open(cfg)
        except zenoh.ZError as e:
            if time.monotonic() > deadline or (stop is not None and stop.is_set()):
                raise ConnectionError(f"could not open a Zenoh session: {e}") from None
            if not warned and log is not None:
                log.warning("waiting for a Zenoh router (%s)", str(e).split(" at ")[0])
                warned = True
            time.sleep(0.2)


# ---------------------------------------------------------------- node


class Publisher:
    """A declared publisher that only takes messages of its key's kind."""

    def __init__(self, node: "Node", key: str, kind: str, pub: zenoh.Publisher) -> None:
        self.node, self.key, self.kind, self._pub = node, key, kind, pub

    def put(self, msg: M.Message) -> None:
        if msg.KIND != self.kind:
            raise TypeError(f"{self.key} carries {self.kind!r} messages, not {msg.KIND!r}")
        self._pub.put(M.encode(msg))
        self.node.count(f"sent.{self.kind}")


class Node:
    """A Zenoh session bound to one robot namespace and one manifest."""

    def __init__(self, manifest: Manifest, robot: str = "sim", zenoh_config_path: str | None = None,
                 connect: list[str] | None = None, listen: list[str] | None = None, name: str | None = None,
                 session: zenoh.Session | None = None, heartbeat: bool = True, wait_router: float = 30.0) -> None:
        self.manifest = manifest
        self.name = check_name(name or manifest.node, "node name")
        self.keys = Keys(robot)
        self.log = logging.getLogger(f"streampi.{self.name}")
        self.stop_event = threading.Event()
        self.rejects = M.Rejects(self.log)
        self.state = "starting"  # shown in the heartbeat; nodes set "ok", "waiting", "holding", ...
        self.info: Callable[[], dict] = dict  # extra heartbeat info, overridden by nodes
        self._counters: dict[str, float] = {}
        self._lock = threading.Lock()
        self._errors_logged: set[str] = set()
        self._declared: list[Any] = []
        self.subscribed: set[str] = set()  # key names this node actually listens to (in its heartbeat)
        self._closed = False
        self._owns_session = session is None
        cfg = zenoh_config(zenoh_config_path, connect, listen)
        self.session = session if session is not None else open_session(cfg, wait_router, self.stop_event, self.log)
        self._token = self.session.liveliness().declare_token(self.keys.alive(self.name))
        self._status_pub = self.session.declare_publisher(self.keys.status(self.name))
        self._hb_thread = None
        if heartbeat:
            self._hb_thread = threading.Thread(target=self._heartbeat_loop, name=f"{self.name}-heartbeat", daemon=True)
            self._hb_thread.start()

    @classmethod
    def from_args(cls, manifest: Manifest, args: argparse.Namespace, **kw: Any) -> "Node":
        return cls(manifest, robot=args.robot, zenoh_config_path=args.zenoh_config, connect=args.connect,
                   listen=args.listen, name=args.name, **kw)

    # -- lifecycle

    @property
    def running(self) -> bool:
        return not self.stop_event.is_set()

    def stop(self, *_: Any) -> None:
        self.stop_event.set()

    def install_signal_handlers(self, grace: float = EXIT_GRACE_S) -> None:
        """SIGINT / SIGTERM end ``running``; the node's loop then returns and calls ``close``.

        A signalled process that has not exited ``grace`` seconds later is ended with ``os._exit``:
        when the supervisor (and the router it hosts) died, a blocked publisher or ``session.close()``
        can wait on a peer that is gone, and an orphaned node is worse than an unclean exit."""

        def on_signal(*_: Any) -> None:
            if not self.stop_event.is_set():
                timer = threading.Timer(grace, os._exit, args=(128 + signal.SIGTERM,))
                timer.daemon = True
                timer.start()
            self.stop()

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)

    def sleep(self, seconds: float) -> bool:
        """Sleep unless stopped; returns ``running``."""
        return not self.stop_event.wait(max(0.0, seconds))

    def close(self) -> None:
        """Undeclare everything and close the session (declared callbacks otherwise keep the process alive)."""
        if self._closed:
            return
        self._closed = True
        self.stop_event.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception:  # already gone with a closed session
                pass
        for entity in (self._status_pub, self._token):
            try:
                entity.undeclare()
            except Exception:
                pass
        if self._owns_session:
            self.session.close()

    def __enter__(self) -> "Node":
        return self

    def __exit__(self, *_: Any) -> None:
        self.close()

    # -- counters

    def count(self, name: str, n: float = 1) -> None:
        with self._lock:
            self._counters[name] = self._counters.get(name, 0) + n

    def counters(self) -> dict[str, float]:
        with self._lock:
            out = dict(self._counters)
        for kind, n in self.rejects.snapshot().items():
            out[f"rejected.{kind}"] = n
        return out

    def _error_once(self, where: str, exc: BaseException) -> None:
        self.count("handler_errors")
        if where not in self._errors_logged:
            self._errors_logged.add(where)
            self.log.exception("error in %s (further ones are only counted): %s", where, exc)

    # -- pub / sub

    def _check(self, key_name: str, role: str) -> str:
        if key_name not in self.manifest.keys(role):
            raise KeyError(f"node {self.manifest.node!r} does not declare {key_name!r} in its manifest's {role}")
        return SPECS[key_name].message

    def publisher(self, key_name: str, reliable: bool = False, priority: zenoh.Priority | None = None,
                  express: bool = False, **fields: str) -> Publisher:
        """``reliable`` blocks instead of dropping under congestion (frames, chunks, e-stop)."""
        kind = self._check(key_name, "writes")
        key = self.keys.key(key_name, **fields)
        kw: dict[str, Any] = {"express": express}
        kw["congestion_control"] = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
        if priority is not None:
            kw["priority"] = priority
        pub = self.session.declare_publisher(key, **kw)
        self._declared.append(pub)
        return Publisher(self, key, kind, pub)

    def subscribe(self, key_name: str, callback: Callable[[M.Message], None], **fields: str) -> None:
        """``callback(msg)`` runs on a Zenoh thread with a validated message; bad payloads are
        counted and dropped, and nothing the callback raises escapes into Zenoh."""
        kind = self._check(key_name, "reads")
        key = self.keys.key(key_name, **fields) if fields or "{" not in SPECS[key_name].template \
            else f"{self.keys.prefix}/{SPECS[key_name].template.format(camera='*', arm='*', node='*')}"

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                self.count(f"recv.{kind}")
                msg = self.rejects.decode(sample.payload.to_bytes(), kind, str(sample.key_expr))
                if msg is not None:
                    callback(msg)
            except M.DecodeError as e:  # e.g. a JPEG whose pixels do not match its header
                self.rejects.add(kind, str(e), str(sample.key_expr))
            except Exception as e:
                self._error_once(f"{key_name} callback", e)

        self._declared.append(self.session.declare_subscriber(key, on_sample))
        self.subscribed.add(key_name)

    def serve(self, key_name: str, handler: Callable[[M.Message], M.Message], **fields: str) -> None:
        """A queryable: ``handler(request) -> reply``; errors are replied as Zenoh errors."""
        kind = self._check(key_name, "serves")
        key = self.keys.key(key_name, **fields)

        def on_query(query: zenoh.Query) -> None:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                req = self.rejects.decode(payload, kind, key)
                if req is None:
                    query.reply_err(f"bad {kind} request")
                    return
                query.reply(key, M.encode(handler(req)))
            except Exception as e:
                self._error_once(f"{key_name} queryable", e)
                try:
                    query.reply_err(f"{type(e).__name__}: {e}")
                except Exception:
                    pass

        self._declared.append(self.session.declare_queryable(key, on_query))

    def query(self, key_name: str, request: M.Message, timeout: float = 5.0, **fields: str) -> list[M.Message]:
        """Send ``request`` to the key's queryable(s); returns the valid replies."""
        self._check(key_name, "queries")
        key = self.keys.key(key_name, **fields)
        out = []
        for reply in self.session.get(key, payload=M.encode(request), timeout=timeout):
            if reply.ok is None:
                self.log.warning("query %s failed: %s", key, reply.err.payload.to_string() if reply.err else "?")
                continue
            try:
                out.append(M.decode(reply.ok.payload.to_bytes()))
            except M.DecodeError as e:
                self.rejects.add("reply", str(e), key)
        return out

    def watch_alive(self, callback: Callable[[str, bool], None]) -> None:
        """``callback(node_name, alive)`` for every node of this robot namespace (history included)."""
        self._declared.append(watch_alive(self.session, self.keys, callback))

    # -- heartbeat

    def heartbeat(self) -> None:
        try:
            info = dict(self.info())
        except Exception as e:
            self._error_once("status info", e)
            info = {}
        info.setdefault("pid", os.getpid())
        info.setdefault("subscribed", sorted(self.subscribed))
        state = str(self.state)[:64]  # the schema's limit; the full text belongs in the log
        self._status_pub.put(M.encode(M.Status(self.name, now(), state, self.counters(), info)))

    def _heartbeat_loop(self) -> None:
        while not self.stop_event.wait(HEARTBEAT_PERIOD):
            try:
                self.heartbeat()
            except Exception as e:  # the session may be closing
                if not self._closed:
                    self._error_once("heartbeat", e)


class Rate:
    """Fixed-rate loop timing on absolute deadlines (no drift); skips ahead after an overrun."""

    def __init__(self, hz: float) -> None:
        self.period = 1.0 / hz
        self.next = time.monotonic()
        self.overruns = 0

    def wait(self, stop: threading.Event) -> bool:
        """Sleep until the next tick; returns False when ``stop`` is set."""
        self.next += self.period
        delay = self.next - time.monotonic()
        if delay < 0:
            self.overruns += 1
            self.next = time.monotonic()
            return not stop.is_set()
        return not stop.wait(delay)


def setup_logging(level: str, name: str) -> None:
    logging.basicConfig(level=getattr(logging, str(level).upper(), logging.INFO),
                        format=f"%(asctime)s {name} %(levelname)s %(message)s")


def watch_alive(session: zenoh.Session, keys: Keys, callback: Callable[[str, bool], None]) -> Any:
    """Call ``callback(node_name, alive)`` as liveliness tokens under ``keys`` appear / vanish.
    Returns the subscriber (undeclare it before closing the session)."""

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            callback(keys.node_of_alive(str(sample.key_expr)), str(sample.kind).endswith("PUT"))
        except Exception:
            logging.getLogger("streampi.node").exception("liveliness callback failed")

    return session.liveliness().declare_subscriber(keys.alive_all(), on_sample, history=True)
