"""The message schema: round trips, and every kind of bad payload is refused with DecodeError."""
import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from nodes import messages as M
from nodes.keys import SPECS, Keys, expand
from streampi.types import ActionChunk, CachedFrame


def _smooth_image(h=48, w=64):
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x * 255 // w, y * 255 // h, (x + y) * 255 // (w + h)], -1).astype(np.uint8)


def samples() -> list[M.Message]:
    img = _smooth_image()
    q = np.linspace(-1, 1, 7).astype(np.float32)
    chunk = ActionChunk(np.random.default_rng(0).normal(size=(50, 14)).astype(np.float32), 12.5,
                        cache_frames=[CachedFrame(3, 12.0), CachedFrame(4, 12.4)], timings={"step": 0.02},
                        source="expert:shell_game")
    return [
        M.Image.from_array("front", img, 1.5, 7),
        M.Image.from_array("left_wrist", img, 1.5, 7, jpeg_quality=90),
        M.JointState("left", 2.0, q, q * 0.5, seq=3),
        M.JointState("right", 2.0, q),
        M.JointCommand("right", 2.1, q, seq=9),
        M.Chunk.from_chunk(chunk, seq=11, sent=12.6),
        M.CacheStatus.from_status({"policy": "sliding", "frames": 5, "capacity": 5,
                                   "entries": [{"seq": 1, "timestamp": 0.5}], "hits": 3}, 3.0),
        M.Status("executor", 4.0, "holding", {"ticks": 10, "rejected": 0}, {"watchdog": True, "age": 0.2}),
        M.Instruction("put the pen in the bottle", 5.0),
        M.CacheReset(5.0, "operator"),
        M.EStop(True, 6.0, "dashboard", "button"),
        M.Hold(True, 6.5, "sim", "shell_game: not the robot's turn"),
        M.EpisodeResult("shell_game", 3, True, 240, 8.0, 7.0, "success", {"touched": [False, True, False], "answer": 1}),
        M.WorldState("cup_sleeve", 8.0, {"cup": [0.1, 0.2, 0.3, 1, 0, 0, 0], "phase": "grasp"}, seed=2, seq=5),
        M.SimReset("pen_bottle", 4),
        M.SimReset(),
        M.SimResetReply(True, "pen_bottle", 4, "put the pen in the bottle"),
    ]


def _eq(a, b):
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_eq(x, y) for x, y in zip(a, b))
    return a == b


@pytest.mark.parametrize("msg", samples(), ids=lambda m: m.KIND)
def test_round_trip(msg):
    back = M.decode(msg.encode(), type(msg))
    assert type(back) is type(msg)
    for name in msg.__dataclass_fields__:
        assert _eq(getattr(msg, name), getattr(back, name)), name


def test_every_kind_has_a_sample_and_keys_name_known_kinds():
    assert {m.KIND for m in samples()} == set(M.KINDS)
    assert all(s.message in M.KINDS or s.message == "" for s in SPECS.values())


def test_images_decode_to_pixels():
    img = _smooth_image()
    raw = M.decode(M.Image.from_array("front", img, 0.0, 0).encode(), "image")
    assert np.array_equal(raw.to_array(), img)
    jpg = M.decode(M.Image.from_array("front", img, 0.0, 0, jpeg_quality=95).encode(), "image")
    assert jpg.encoding == "jpeg" and len(jpg.data) < img.nbytes
    assert np.abs(jpg.to_array().astype(int) - img).mean() < 4  # lossy, but close on a smooth image


def test_episode_outcome_sends_a_closest_so_far_that_never_got_a_value_as_none():
    msg = M.EpisodeResult("rolling_ball", 1, False, 10, 0.3, 1.0, "reset", {"closest_cm": math.inf, "xs": [1.0, -math.inf]})
    back = M.decode(msg.encode(), M.EpisodeResult)
    assert back.outcome == {"closest_cm": None, "xs": [1.0, None]}
    old = msgpack.packb({"k": "episode", "v": M.VERSION, "b": {k: v for k, v in msg._body().items() if k != "outcome"}})
    assert M.decode(old, M.EpisodeResult).outcome == {}  # a sender from before the field


def test_chunk_converts_back_to_action_chunk():
    msg = samples()[5]
    c = M.decode(msg.encode(), M.Chunk).to_chunk()
    assert c.actions.shape == (50, 14) and c.cache_frames[1] == CachedFrame(4, 12.4)
    assert c.source == "expert:shell_game" and math.isclose(c.timestamp, 12.5)


def _body_of(msg):
    return msgpack.unpackb(msg.encode(), raw=False)


def _repack(env):
    return msgpack.packb(env, use_bin_type=True)


BAD = {
    "random bytes": lambda env: b"\x93\xff\x00garbage",
    "empty": lambda env: b"",
    "wrong version": lambda env: _repack({**env, "v": 99}),
    "unknown kind": lambda env: _repack({**env, "k": "nope"}),
    "not a map": lambda env: _repack([1, 2, 3]),
    "missing field": lambda env: _repack({**env, "b": {k: v for k, v in list(env["b"].items())[1:]}}),
    "body not a map": lambda env: _repack({**env, "b": 5}),
}


@pytest.mark.parametrize("how", BAD)
@pytest.mark.parametrize("msg", samples(), ids=lambda m: m.KIND)
def test_bad_envelopes_are_refused(msg, how):
    env = _body_of(msg)
    if how == "missing field" and not env["b"]:
        pytest.skip("no fields")
    with pytest.raises(M.DecodeError):
        M.decode(BAD[how](env), type(msg))


def test_wrong_kind_is_refused():
    with pytest.raises(M.DecodeError, match="expected"):
        M.decode(M.Instruction("x").encode(), "chunk")


def test_nan_and_wrong_shapes_are_refused():
    bad_actions = [np.full((5, 14), np.nan, np.float32), np.zeros((5, 13), np.float32),
                   np.zeros((0, 14), np.float32), np.full((2, 14), np.inf, np.float32)]
    for a in bad_actions:
        payload = M.Chunk(1, 0.0, 1 / 30, a).encode()
        with pytest.raises(M.DecodeError):
            M.decode(payload, "chunk")
    for q in (np.zeros(6, np.float32), np.array([np.nan] * 7, np.float32)):
        with pytest.raises(M.DecodeError):
            M.decode(M.JointCommand("left", 0.0, q).encode(), "joint_command")
    with pytest.raises(M.DecodeError):
        M.decode(M.JointState("middle", 0.0, np.zeros(7, np.float32)).encode(), "joint_state")
    with pytest.raises(M.DecodeError):
        M.decode(M.Chunk(1, float("nan"), 1 / 30, np.zeros((2, 14), np.float32)).encode(), "chunk")
    with pytest.raises(M.DecodeError):
        M.decode(M.WorldState("t", 0.0, {"x": float("inf")}).encode(), "world")


def test_image_header_must_match_pixels():
    img = _smooth_image()
    good = M.Image.from_array("front", img, 0.0, 0)
    with pytest.raises(M.DecodeError):  # raw bytes do not fill width x height
        M.decode(M.Image("front", 0.0, 0, 65, 48, "rgb8", good.data).encode(), "image")
    with pytest.raises(M.DecodeError):
        M.decode(M.Image("back", 0.0, 0, 64, 48, "rgb8", good.data).encode(), "image")
    jpg = M.Image.from_array("front", img, 0.0, 0, jpeg_quality=80)
    lying = M.decode(M.Image("front", 0.0, 0, 32, 48, "jpeg", jpg.data).encode(), "image")
    with pytest.raises(M.DecodeError):  # checked when the pixels are decoded
        lying.to_array()


def test_rejects_counts_and_logs_once_per_kind(caplog):
    r = M.Rejects()
    for _ in range(3):
        assert r.decode(b"junk", "chunk") is None
    assert r.decode(b"junk", "image") is None
    assert r.decode(samples()[5].encode(), "chunk") is not None
    assert r.counts == {"chunk": 3, "image": 1} and r.total == 4
    assert sum("dropped a bad" in rec.message for rec in caplog.records) == 2


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes_never_escape_as_other_errors(data):
    for kind in M.KINDS:
        try:
            M.decode(data, kind)
        except M.DecodeError:
            pass


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.text(max_size=8), st.one_of(st.none(), st.integers(-2**63, 2**63 - 1), st.floats(), st.text(max_size=8),
                                                      st.binary(max_size=8), st.lists(st.floats(), max_size=4)),
                       max_size=8))
def test_random_bodies_never_escape_as_other_errors(body):
    for kind in M.KINDS:
        try:
            M.decode(msgpack.packb({"k": kind, "v": M.VERSION, "b": body}, use_bin_type=True), kind)
        except M.DecodeError:
            pass


def test_keys_layout():
    k = Keys("lab-a")
    assert k.image("front") == "streampi/lab-a/camera/front/image"
    assert k.arm_command("right") == "streampi/lab-a/arm/right/command"
    assert k.alive("policy") == "streampi/lab-a/@alive/policy"
    assert k.key("chunk") == "streampi/lab-a/policy/chunk"
    assert expand("camera/{camera}/image")[0] == "camera/front/image"
    for bad in ("a/b", "*", "", "@x", "a b"):
        with pytest.raises(ValueError):
            Keys(bad)
    with pytest.raises(ValueError):
        k.image("rear")
    with pytest.raises(ValueError):
        k.key("image")  # needs camera=
