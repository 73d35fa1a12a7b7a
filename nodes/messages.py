"""Versioned msgpack messages: the only bytes that travel on StreamPI keys.

Envelope: ``{"k": kind, "v": VERSION, "b": body}``; arrays in a body are ``{"dt", "sh", "d"}``
(dtype string, shape, raw little-endian bytes). ``decode`` checks kind, version, field types,
shapes and finiteness and raises ``DecodeError``; ``Rejects.decode`` is the subscriber-side
wrapper that counts a bad payload, logs it once per kind and returns ``None`` instead.
"""
from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass, field
from typing import Any, ClassVar

import msgpack
import numpy as np

from streampi.types import ACTION_DIM, ARM_DIM, ARMS, CAMERAS, ActionChunk, CachedFrame

VERSION = 1
MAX_HORIZON = 1024
MAX_IMAGE_SIDE = 8192
_DTYPES = {"u1": np.uint8, "f4": np.float32, "f8": np.float64}
log = logging.getLogger("streampi.messages")


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected kind."""


# ---------------------------------------------------------------- field helpers


def _pack_array(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    code = {np.dtype(v): k for k, v in _DTYPES.items()}.get(a.dtype)
    if code is None:
        raise TypeError(f"unsupported array dtype {a.dtype}")
    return {"dt": code, "sh": list(a.shape), "d": a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()}


def _array(body: dict, name: str, shape: tuple[int | None, ...], dtype=np.float32) -> np.ndarray:
    """Unpack ``body[name]``; ``None`` in ``shape`` matches any length. Floats must be finite."""
    v = body.get(name)
    if not isinstance(v, dict) or set(v) != {"dt", "sh", "d"}:
        raise DecodeError(f"{name}: not an array")
    code, sh, data = v["dt"], v["sh"], v["d"]
    if code not in _DTYPES or not isinstance(sh, list) or not all(isinstance(n, int) and n >= 0 for n in sh):
        raise DecodeError(f"{name}: bad dtype/shape header")
    if len(sh) != len(shape) or any(want is not None and got != want for got, want in zip(sh, shape)):
        raise DecodeError(f"{name}: shape {tuple(sh)} != expected {shape}")
    dt = np.dtype(_DTYPES[code]).newbyteorder("<")
    if not isinstance(data, bytes) or len(data) != dt.itemsize * math.prod(sh):
        raise DecodeError(f"{name}: {len(data) if isinstance(data, bytes) else '?'} bytes do not fill shape {sh}")
    a = np.frombuffer(data, dtype=dt).reshape(sh).astype(dtype)
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise DecodeError(f"{name}: non-finite values")
    return a


def _get(body: dict, name: str, types: type | tuple[type, ...], optional: bool = False) -> Any:
    if name not in body:
        if optional:
            return None
        raise DecodeError(f"missing field {name!r}")
    v = body[name]
    if optional and v is None:
        return None
    if isinstance(v, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        raise DecodeError(f"{name}: bool where {types} expected")
    if not isinstance(v, types):
        raise DecodeError(f"{name}: {type(v).__name__} where {types} expected")
    return v


def _num(body: dict, name: str, optional: bool = False) -> float | None:
    v = _get(body, name, (int, float), optional)
    if v is None:
        return None
    if not math.isfinite(v):
        raise DecodeError(f"{name}: non-finite")
    return float(v)


def _int(body: dict, name: str, optional: bool = False) -> int | None:
    return _get(body, name, int, optional)


def _str(body: dict, name: str, max_len: int = 4096) -> str:
    v = _get(body, name, str)
    if len(v) > max_len:
        raise DecodeError(f"{name}: longer than {max_len}")
    return v


def _choice(body: dict, name: str, choices: tuple[str, ...]) -> str:
    v = _get(body, name, str)
    if v not in choices:
        raise DecodeError(f"{name}: {v!r} not in {choices}")
    return v


def plain(obj: Any, depth: int = 0) -> Any:
    """numpy-free, msgpack-able copy of ``obj`` (dicts with str keys, lists, numbers, str, bytes)."""
    if depth > 16:
        raise ValueError("nested too deep")
    if isinstance(obj, dict):
        return {str(k): plain(v, depth + 1) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v, depth + 1) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, (bool, int, float, str, bytes)):
        return obj
    if hasattr(obj, "__dict__"):  # small dataclasses, e.g. CachedFrame
        return plain(vars(obj), depth + 1)
    return str(obj)


def _finite_or_none(v: Any) -> Any:
    """``v`` (plain) with every non-finite float as None: a task's "closest so far" that never got a value is inf."""
    if isinstance(v, dict):
        return {k: _finite_or_none(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_finite_or_none(x) for x in v]
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _check_plain(v: Any, name: str, depth: int = 0) -> Any:
    """Free-form dict fields: only plain values, finite floats."""
    if depth > 16:
        raise DecodeError(f"{name}: nested too deep")
    if isinstance(v, dict):
        for k, x in v.items():
            if not isinstance(k, str):
                raise DecodeError(f"{name}: non-string key")
            _check_plain(x, f"{name}.{k}", depth + 1)
    elif isinstance(v, list):
        for x in v:
            _check_plain(x, name, depth + 1)
    elif isinstance(v, float):
        if not math.isfinite(v):
            raise DecodeError(f"{name}: non-finite")
    elif not (v is None or isinstance(v, (bool, int, str, bytes))):
        raise DecodeError(f"{name}: unsupported value {type(v).__name__}")
    return v


def _dict(body: dict, name: str) -> dict:
    v = _get(body, name, dict)
    return _check_plain(v, name)


def _frames(body: dict, name: str) -> tuple[CachedFrame, ...]:
    v = _get(body, name, list)
    if not all(type(e) is list and len(e) == 2 and type(e[0]) is int and type(e[1]) in (int, float) for e in v):
        raise DecodeError(f"{name}: entries must be [seq, timestamp]")
    if not all(math.isfinite(e[1]) for e in v):
        raise DecodeError(f"{name}: non-finite timestamp")
    return tuple(CachedFrame(e[0], float(e[1])) for e in v)


def _pack_frames(frames) -> list:
    out = []
    for f in frames:
        if isinstance(f, dict):
            out.append([int(f["seq"]), float(f["timestamp"])])
        else:
            out.append([int(f.seq), float(f.timestamp)])
    return out


# ---------------------------------------------------------------- messages


class Message:
    """Base: subclasses set KIND and implement ``_body`` / ``_from_body``."""

    KIND: ClassVar[str] = ""

    def _body(self) -> dict:
        raise NotImplementedError

    @classmethod
    def _from_body(cls, b: dict) -> "Message":
        raise NotImplementedError

    def encode(self) -> bytes:
        return encode(self)


@dataclass(frozen=True)
class Image(Message):
    """One camera frame. ``encoding`` is ``jpeg`` or ``rgb8`` (raw HxWx3, row-major)."""

    KIND: ClassVar[str] = "image"
    camera: str
    timestamp: float  # capture time [s, monotonic clock of the capturing host]
    seq: int
    width: int
    height: int
    encoding: str
    data: bytes

    @classmethod
    def from_array(cls, camera: str, img: np.ndarray, timestamp: float, seq: int,
                   jpeg_quality: int | None = None) -> "Image":
        """Pack an (H, W, 3) uint8 RGB image, JPEG-compressed when ``jpeg_quality`` is set."""
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"image must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
        h, w = img.shape[:2]
        if jpeg_quality is None:
            return cls(camera, float(timestamp), int(seq), w, h, "rgb8", np.ascontiguousarray(img).tobytes())
        import cv2

        ok, buf = cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise ValueError("JPEG encoding failed")
        return cls(camera, float(timestamp), int(seq), w, h, "jpeg", buf.tobytes())

    def to_array(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB; raises DecodeError when the pixels do not match the header."""
        if self.encoding == "rgb8":
            return np.frombuffer(self.data, np.uint8).reshape(self.height, self.width, 3)
        import cv2

        img = cv2.imdecode(np.frombuffer(self.data, np.uint8), cv2.IMREAD_COLOR)
        if img is None or img.shape != (self.height, self.width, 3):
            raise DecodeError(f"image/{self.camera}: JPEG does not decode to {self.height}x{self.width}x3")
        return np.ascontiguousarray(img[:, :, ::-1])

    def _body(self) -> dict:
        return {"camera": self.camera, "timestamp": self.timestamp, "seq": self.seq, "width": self.width,
                "height": self.height, "encoding": self.encoding, "data": self.data}

    @classmethod
    def _from_body(cls, b: dict) -> "Image":
        w, h = _int(b, "width"), _int(b, "height")
        if not (0 < w <= MAX_IMAGE_SIDE and 0 < h <= MAX_IMAGE_SIDE):
            raise DecodeError(f"image size {w}x{h} out of range")
        enc = _choice(b, "encoding", ("jpeg", "rgb8"))
        data = _get(b, "data", bytes)
        if enc == "rgb8" and len(data) != w * h * 3:
            raise DecodeError(f"rgb8 image: {len(data)} bytes != {w}*{h}*3")
        if enc == "jpeg" and not data.startswith(b"\xff\xd8"):
            raise DecodeError("jpeg image: no JPEG start marker")
        return cls(_choice(b, "camera", CAMERAS), _num(b, "timestamp"), _int(b, "seq"), w, h, enc, data)


@dataclass(frozen=True)
class JointState(Message):
    """Measured state of one arm: 6 joints [rad] + gripper [m]."""

    KIND: ClassVar[str] = "joint_state"
    arm: str
    timestamp: float
    position: np.ndarray  # (7,) float32
    velocity: np.ndarray | None = None  # (7,) float32
    seq: int = 0

    def _body(self) -> dict:
        b = {"arm": self.arm, "timestamp": float(self.timestamp), "seq": int(self.seq),
             "position": _pack_array(np.asarray(self.position, np.float32))}
        if self.velocity is not None:
            b["velocity"] = _pack_array(np.asarray(self.velocity, np.float32))
        return b

    @classmethod
    def _from_body(cls, b: dict) -> "JointState":
        vel = _array(b, "velocity", (ARM_DIM,)) if b.get("velocity") is not None else None
        return cls(_choice(b, "arm", ARMS), _num(b, "timestamp"), _array(b, "position", (ARM_DIM,)), vel,
                   _int(b, "seq"))


@dataclass(frozen=True)
class JointCommand(Message):
    """Joint + gripper position target for one arm."""

    KIND: ClassVar[str] = "joint_command"
    arm: str
    timestamp: float
    position: np.ndarray  # (7,) float32
    seq: int = 0
    source: str = "executor"
    # Which chunk the command came from (optional, for latency accounting, e.g. `streampi bench e2e`):
    # the policy seq and observation capture time of the newest chunk in the executor's plan.
    chunk_seq: int | None = None
    chunk_stamp: float | None = None

    def _body(self) -> dict:
        b = {"arm": self.arm, "timestamp": float(self.timestamp), "seq": int(self.seq), "source": self.source,
             "position": _pack_array(np.asarray(self.position, np.float32))}
        if self.chunk_seq is not None:
            b["chunk_seq"], b["chunk_stamp"] = int(self.chunk_seq), float(self.chunk_stamp)
        return b

    @classmethod
    def _from_body(cls, b: dict) -> "JointCommand":
        return cls(_choice(b, "arm", ARMS), _num(b, "timestamp"), _array(b, "position", (ARM_DIM,)),
                   _int(b, "seq"), _str(b, "source", 64), _int(b, "chunk_seq", optional=True),
                   _num(b, "chunk_stamp", optional=True))


@dataclass(frozen=True)
class Chunk(Message):
    """An action chunk on the wire; ``to_chunk()`` gives the shared ``ActionChunk``."""

    KIND: ClassVar[str] = "chunk"
    seq: int
    timestamp: float  # capture time of the observation it was computed from [s]
    dt: float
    actions: np.ndarray  # (H, 14) float32
    cache_frames: tuple[CachedFrame, ...] = ()
    timings: dict = field(default_factory=dict)
    source: str = "policy"  # "policy" or "expert:<task>"
    sent: float = 0.0  # when the policy node published it [s]

    @classmethod
    def from_chunk(cls, c: ActionChunk, seq: int, sent: float = 0.0) -> "Chunk":
        return cls(int(seq), float(c.timestamp), float(c.dt), np.asarray(c.actions, np.float32),
                   tuple(c.cache_frames), {k: float(v) for k, v in c.timings.items()}, c.source, float(sent))

    def to_chunk(self) -> ActionChunk:
        return ActionChunk(self.actions.copy(), self.timestamp, self.dt, list(self.cache_frames),
                           dict(self.timings), self.source)

    def _body(self) -> dict:
        return {"seq": self.seq, "timestamp": self.timestamp, "dt": self.dt, "source": self.source,
                "actions": _pack_array(np.asarray(self.actions, np.float32)), "sent": self.sent,
                "cache_frames": _pack_frames(self.cache_frames), "timings": plain(self.timings)}

    @classmethod
    def _from_body(cls, b: dict) -> "Chunk":
        dt = _num(b, "dt")
        if not 0 < dt < 10:
            raise DecodeError(f"dt {dt} out of range")
        actions = _array(b, "actions", (None, ACTION_DIM))
        if not 0 < actions.shape[0] <= MAX_HORIZON:
            raise DecodeError(f"horizon {actions.shape[0]} out of range")
        timings = _dict(b, "timings")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in timings.values()):
            raise DecodeError("timings: values must be numbers")
        return cls(_int(b, "seq"), _num(b, "timestamp"), dt, actions, _frames(b, "cache_frames"),
                   {k: float(v) for k, v in timings.items()}, _str(b, "source", 128), _num(b, "sent"))


@dataclass(frozen=True)
class CacheStatus(Message):
    """What the policy's KV cache holds (``StreamPolicy.cache_status()`` on the wire)."""

    KIND: ClassVar[str] = "cache_status"
    timestamp: float
    policy: str  # cache policy: "tumbling", "sliding", or "expert" (no cache)
    frames: int  # T
    capacity: int
    entries: tuple[CachedFrame, ...]
    extra: dict = field(default_factory=dict)  # anything else cache_status() reports

    @classmethod
    def from_status(cls, status: dict, timestamp: float) -> "CacheStatus":
        known = {"policy", "frames", "capacity", "entries"}
        return cls(float(timestamp), str(status.get("policy", "")), int(status.get("frames", 0)),
                   int(status.get("capacity", 0)), tuple(CachedFrame(int(e["seq"]), float(e["timestamp"]))
                                                         for e in status.get("entries", [])),
                   plain({k: v for k, v in status.items() if k not in known}))

    def _body(self) -> dict:
        return {"timestamp": self.timestamp, "policy": self.policy, "frames": self.frames,
                "capacity": self.capacity, "entries": _pack_frames(self.entries), "extra": plain(self.extra)}

    @classmethod
    def _from_body(cls, b: dict) -> "CacheStatus":
        return cls(_num(b, "timestamp"), _str(b, "policy", 64), _int(b, "frames"), _int(b, "capacity"),
                   _frames(b, "entries"), _dict(b, "extra"))


@dataclass(frozen=True)
class Status(Message):
    """Heartbeat of a node: its state, counters and free-form info (e.g. ``ChunkExecutor.status()``)."""

    KIND: ClassVar[str] = "status"
    node: str
    timestamp: float
    state: str  # "ok", "waiting", "holding", "estop", "error", ...
    counters: dict = field(default_factory=dict)  # name -> number
    info: dict = field(default_factory=dict)

    def _body(self) -> dict:
        return {"node": self.node, "timestamp": self.timestamp, "state": self.state,
                "counters": plain(self.counters), "info": plain(self.info)}

    @classmethod
    def _from_body(cls, b: dict) -> "Status":
        counters = _dict(b, "counters")
        if not all(isinstance(v, (int, float)) for v in counters.values()):
            raise DecodeError("counters: values must be numbers")
        return cls(_str(b, "node", 128), _num(b, "timestamp"), _str(b, "state", 64), counters, _dict(b, "info"))


@dataclass(frozen=True)
class Instruction(Message):
    """``source`` "sim": the task's own instruction (republished); anything else is an operator's,
    which the policy prefers until an operator sends an empty text."""

    KIND: ClassVar[str] = "instruction"
    text: str
    timestamp: float = 0.0
    source: str = ""

    def _body(self) -> dict:
        return {"text": self.text, "timestamp": self.timestamp, "source": self.source}

    @classmethod
    def _from_body(cls, b: dict) -> "Instruction":
        source = _str(b, "source", 64) if "source" in b else ""
        return cls(_str(b, "text", 1024), _num(b, "timestamp"), source)


@dataclass(frozen=True)
class CacheReset(Message):
    KIND: ClassVar[str] = "cache_reset"
    timestamp: float = 0.0
    reason: str = ""

    def _body(self) -> dict:
        return {"timestamp": self.timestamp, "reason": self.reason}

    @classmethod
    def _from_body(cls, b: dict) -> "CacheReset":
        return cls(_num(b, "timestamp"), _str(b, "reason", 256))


@dataclass(frozen=True)
class EStop(Message):
    """``engaged=True`` latches the e-stop; only an explicit ``engaged=False`` releases it."""

    KIND: ClassVar[str] = "estop"
    engaged: bool
    timestamp: float = 0.0
    source: str = ""
    reason: str = ""

    def _body(self) -> dict:
        return {"engaged": self.engaged, "timestamp": self.timestamp, "source": self.source, "reason": self.reason}

    @classmethod
    def _from_body(cls, b: dict) -> "EStop":
        return cls(_get(b, "engaged", bool), _num(b, "timestamp"), _str(b, "source", 128), _str(b, "reason", 256))


@dataclass(frozen=True)
class Hold(EStop):
    """``engaged=True`` holds the arms where they are, ``engaged=False`` lets them move again. Not latched and
    not a safety stop: a pause the task asks for (the shell game: until the game master lets go)."""

    KIND: ClassVar[str] = "hold"


@dataclass(frozen=True)
class EpisodeResult(Message):
    KIND: ClassVar[str] = "episode"
    task: str
    seed: int
    success: bool
    steps: int
    duration: float  # simulated seconds
    timestamp: float = 0.0
    reason: str = ""  # "success", "timeout", "reset"
    outcome: dict = field(default_factory=dict)  # the task's own account (Task.outcome(): e.g. the cups touched)

    def _body(self) -> dict:
        return {"task": self.task, "seed": self.seed, "success": self.success, "steps": self.steps,
                "duration": self.duration, "timestamp": self.timestamp, "reason": self.reason,
                "outcome": _finite_or_none(plain(self.outcome))}

    @classmethod
    def _from_body(cls, b: dict) -> "EpisodeResult":
        return cls(_str(b, "task", 128), _int(b, "seed"), _get(b, "success", bool), _int(b, "steps"),
                   _num(b, "duration"), _num(b, "timestamp"), _str(b, "reason", 256),
                   _dict(b, "outcome") if "outcome" in b else {})


@dataclass(frozen=True)
class WorldState(Message):
    """Privileged simulator state (``TaskEnv.privileged()``) for scripted experts; sim only."""

    KIND: ClassVar[str] = "world"
    task: str
    timestamp: float  # observation clock of the step it describes [s]
    data: dict
    seed: int = 0
    seq: int = 0

    def _body(self) -> dict:
        return {"task": self.task, "timestamp": self.timestamp, "data": plain(self.data), "seed": self.seed,
                "seq": self.seq}

    @classmethod
    def _from_body(cls, b: dict) -> "WorldState":
        return cls(_str(b, "task", 128), _num(b, "timestamp"), _dict(b, "data"), _int(b, "seed"), _int(b, "seq"))


@dataclass(frozen=True)
class SimReset(Message):
    """Query payload for ``sim/reset``: empty task keeps the current one; seed None picks the next."""

    KIND: ClassVar[str] = "sim_reset"
    task: str = ""
    seed: int | None = None

    def _body(self) -> dict:
        return {"task": self.task, "seed": self.seed}

    @classmethod
    def _from_body(cls, b: dict) -> "SimReset":
        return cls(_str(b, "task", 128), _int(b, "seed", optional=True))


@dataclass(frozen=True)
class SimResetReply(Message):
    KIND: ClassVar[str] = "sim_reset_reply"
    ok: bool
    task: str = ""
    seed: int = 0
    instruction: str = ""
    error: str = ""

    def _body(self) -> dict:
        return {"ok": self.ok, "task": self.task, "seed": self.seed, "instruction": self.instruction,
                "error": self.error}

    @classmethod
    def _from_body(cls, b: dict) -> "SimResetReply":
        return cls(_get(b, "ok", bool), _str(b, "task", 128), _int(b, "seed"), _str(b, "instruction", 1024),
                   _str(b, "error", 4096))


KINDS: dict[str, type[Message]] = {c.KIND: c for c in (
    Image, JointState, JointCommand, Chunk, CacheStatus, Status, Instruction, CacheReset, EStop, Hold,
    EpisodeResult, WorldState, SimReset, SimResetReply)}


# ---------------------------------------------------------------- encode / decode


def encode(msg: Message) -> bytes:
    return msgpack.packb({"k": msg.KIND, "v": VERSION, "b": msg._body()}, use_bin_type=True)


def decode(payload: bytes | bytearray | memoryview, expect: str | type[Message] | None = None) -> Message:
    """Parse and validate a payload; raises ``DecodeError`` on anything unexpected."""
    want = expect.KIND if isinstance(expect, type) else expect
    try:
        env = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True, use_list=True)
    except Exception as e:  # msgpack raises several unrelated types
        raise DecodeError(f"not msgpack: {type(e).__name__}") from None
    if not isinstance(env, dict) or set(env) != {"k", "v", "b"}:
        raise DecodeError("not a StreamPI message envelope")
    kind, version, body = env["k"], env["v"], env["b"]
    if version != VERSION:
        raise DecodeError(f"message version {version!r}, this build speaks {VERSION}")
    if kind not in KINDS:
        raise DecodeError(f"unknown message kind {kind!r}")
    if want is not None and kind != want:
        raise DecodeError(f"got a {kind!r} message where {want!r} was expected")
    if not isinstance(body, dict):
        raise DecodeError("body is not a map")
    try:
        return KINDS[kind]._from_body(body)
    except DecodeError:
        raise
    except Exception as e:  # a malformed field that slipped past the checks
        raise DecodeError(f"{kind}: {type(e).__name__}: {e}") from None


class Rejects:
    """Counts bad payloads per message kind and logs the first one of each kind."""

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self.counts: dict[str, int] = {}
        self._logged: set[str] = set()
        self._lock = threading.Lock()
        self._log = logger or log

    def add(self, kind: str, reason: str, key: str = "") -> None:
        with self._lock:
            self.counts[kind] = self.counts.get(kind, 0) + 1
            first = kind not in self._logged
            self._logged.add(kind)
        if first:
            self._log.warning("dropped a bad %s message on %s: %s (further ones are only counted)", kind, key, reason)

    def decode(self, payload: bytes, expect: str | type[Message], key: str = "") -> Message | None:
        kind = expect.KIND if isinstance(expect, type) else expect
        try:
            return decode(payload, kind)
        except DecodeError as e:
            self.add(kind, str(e), key)
            return None

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)

    @property
    def total(self) -> int:
        return sum(self.snapshot().values())
