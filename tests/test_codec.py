"""The bus codec: round trips of every message type, and malformed payloads refused cleanly."""

from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from ksyn_inspire.spec import SPEC as hm

from ksyn_runtime import codec
from ksyn_runtime.messages import (
    ArmGoal,
    ArmState,
    Cloud,
    Detection,
    DetectResult,
    HandCommand,
    HandGoal,
    HandState,
    Pose,
    SynergyTrajectory,
)

DTYPES = ["bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64", "float16", "float32",
          "float64"]


def assert_value_equal(a, b) -> None:
    """Deep equality of decoded values: arrays by dtype, shape and bits (NaN == NaN)."""
    assert type(a) is type(b), (type(a), type(b))
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes()
    elif dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_value_equal(getattr(a, f.name), getattr(b, f.name))
    elif isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            assert_value_equal(a[k], b[k])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_value_equal(x, y)
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b)
    else:
        assert a == b


arrays = st.sampled_from(DTYPES).flatmap(
    lambda dt: hnp.arrays(np.dtype(dt), hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5)))
scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**62, 2**62), st.floats(allow_nan=True),
                    st.text(max_size=20))
trees = st.recursive(
    st.one_of(scalars, arrays),
    lambda children: st.one_of(st.lists(children, max_size=4), st.tuples(children, children),
                               st.dictionaries(st.text(max_size=8), children, max_size=4)),
    max_leaves=12)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trees)
def test_round_trip_of_any_tree_of_scalars_arrays_lists_tuples_dicts(value):
    """Whatever the tree (including keys like '$nd' and NaN floats), decode(encode(x)) == x."""
    assert_value_equal(codec.decode(codec.encode(value)), value)


vec = hnp.arrays(np.float64, 6, elements=st.floats(-10, 10))


@st.composite
def messages(draw):
    n = draw(st.integers(0, 20))
    pts = draw(hnp.arrays(np.float32, (n, 3), elements=st.floats(-5, 5, width=32)))
    cloud = Cloud(points=pts, colors=draw(st.none() | hnp.arrays(np.uint8, (n, 3))), width=n, height=1,
                  stamp_s=draw(st.floats(0, 1e6)), seq=draw(st.integers(0, 2**31)))
    det = Detection(label=draw(st.text(max_size=10)), score=draw(st.floats(0, 1)),
                    centroid_camera=draw(hnp.arrays(np.float64, 3)), extent_camera=np.ones(3),
                    centroid_base=draw(st.none() | hnp.arrays(np.float64, 3)), indices=np.arange(n),
                    probabilities={"bulb": 0.7, "lemon": 0.3})
    k = draw(st.integers(1, 8))
    traj = SynergyTrajectory(t=np.linspace(0, 1, k), mean=np.zeros((k, 2)), cov=np.ones((k, 2, 2)),
                             E=np.ones((6, 2)), theta0=draw(vec), theta=np.zeros((k, 6)), primitive="tripod",
                             joint_names=hm.joint_names)
    state = HandState(joint_names=hm.joint_names, stamp_s=1.5, position_rad=draw(vec), target_rad=draw(vec), force_n=draw(vec),
                      current_a=draw(vec), finger_status=["idle", "moving", "reached", "contact", "fault", "idle"],
                      goal_status="active", grip_force_n=draw(st.floats(0, 20)), synergy=np.array([-0.18, 0.21]))
    pose = Pose(position_m=draw(hnp.arrays(np.float64, 3)), orientation=np.array([1.0, 0, 0, 0]))
    return draw(st.sampled_from([
        cloud, det, DetectResult(detections=[det, det], plane=np.array([0, 0, 1.0, -0.5]), timing_ms={"a": 1.0}),
        traj, HandGoal(joint_names=hm.joint_names, goal_id="g", t_s=traj.t, position_rad=traj.theta, force_limit_n=np.full(6, 5.0),
                       stop_on_contact=True, object_extent_m=np.ones(3)),
        HandCommand(mode="position", joint_names=hm.joint_names, position_rad=draw(vec), speed=0.5), state, pose,
        ArmGoal(goal_id="a", pose=pose), ArmState(stamp_s=2.0, pose=pose, goal_status="done"),
        {"op": "grasp", "request": {"label": "bulb", "extent_m": np.ones(3), "via": [{"t": 0.5, "e": [0.1]}]}},
    ]))


@settings(max_examples=150, deadline=None)
@given(messages())
def test_round_trip_of_every_message_type(msg):
    """Every dataclass of ksyn_runtime.messages comes back field by field, arrays bit-exact."""
    out = codec.decode(codec.encode(msg))
    assert_value_equal(out, msg)


def test_decoded_arrays_are_writable_and_independent():
    """A backend may modify decoded arrays in place without touching the payload."""
    data = codec.encode(Cloud(points=np.zeros((4, 3), np.float32)))
    a, b = codec.decode(data), codec.decode(data)
    a.points[0, 0] = 7.0
    assert b.points[0, 0] == 0.0


def test_full_frame_cloud_round_trip_is_exact():
    """A 640×480 organized cloud with NaN holes and colours survives bit for bit."""
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(307200, 3)).astype(np.float32)
    pts[::7] = np.nan
    cloud = Cloud(points=pts, colors=rng.integers(0, 255, (307200, 3), dtype=np.uint8), width=640, height=480)
    data = codec.encode(cloud)
    assert len(data) < 307200 * 15 + 1024          # raw buffers, no text blow-up
    out = codec.decode(data)
    assert out.points.tobytes() == pts.tobytes() and out.width == 640


@pytest.mark.parametrize("bad", [
    object(), {1: "non-string key"}, np.array(["a", "b"]), np.array([1 + 2j]), {1.5, 2.5},
])
def test_unencodable_values_raise_codec_error(bad):
    with pytest.raises(codec.CodecError):
        codec.encode(bad)


def _good() -> bytes:
    return codec.encode(HandState(joint_names=hm.joint_names, stamp_s=1.0, position_rad=np.zeros(6), target_rad=np.zeros(6), force_n=np.zeros(6),
                                  current_a=np.zeros(6), finger_status=["idle"] * 6))


@pytest.mark.parametrize("payload, match", [
    (b"", "too short"),
    (b"NOPE" + b"\0" * 20, "not a ksyn payload"),
    (b"KSYN" + bytes([9]) + b"\0" * 20, "unsupported codec version"),
    (struct.pack("<4sBI", b"KSYN", 1, 10_000) + b"{}", "runs past"),
    (struct.pack("<4sBI", b"KSYN", 1, 3) + b"{x]", "malformed header"),
])
def test_malformed_headers_are_refused_with_a_reason(payload, match):
    with pytest.raises(codec.CodecError, match=match):
        codec.decode(payload)


def test_header_lies_are_refused():
    """Unknown types, fields, dtypes, and buffers that do not fit are CodecErrors, not crashes."""
    def forge(header: str, body: bytes = b"") -> bytes:
        h = header.encode()
        pad = -(9 + len(h)) % 8
        return struct.pack("<4sBI", b"KSYN", 1, len(h)) + h + b"\0" * pad + body

    with pytest.raises(codec.CodecError, match="unknown message type"):
        codec.decode(forge('{"v":{"$msg":"Evil","f":{}},"b":[]}'))
    with pytest.raises(codec.CodecError, match="unknown fields"):
        codec.decode(forge('{"v":{"$msg":"Pose","f":{"position_m":1,"evil":2}},"b":[]}'))
    with pytest.raises(codec.CodecError, match="missing"):
        codec.decode(forge('{"v":{"$msg":"Pose","f":{}},"b":[]}'))
    with pytest.raises(codec.CodecError, match="malformed buffer spec"):
        codec.decode(forge('{"v":{"$nd":0},"b":[["O8",[1],0,8]]}', b"\0" * 8))
    with pytest.raises(codec.CodecError, match="needs 24 bytes"):
        codec.decode(forge('{"v":{"$nd":0},"b":[["f8",[3],0,8]]}', b"\0" * 8))
    with pytest.raises(codec.CodecError, match="past the payload"):
        codec.decode(forge('{"v":{"$nd":0},"b":[["f8",[3],0,24]]}', b"\0" * 8))
    with pytest.raises(codec.CodecError, match="out of range"):
        codec.decode(forge('{"v":{"$nd":5},"b":[]}'))


def test_deeply_nested_headers_are_codec_errors_not_recursion_errors():
    deep = "[" * 100_000 + "]" * 100_000
    h = ('{"v":' + deep + ',"b":[]}').encode()
    payload = struct.pack("<4sBI", b"KSYN", 1, len(h)) + h
    with pytest.raises(codec.CodecError, match="malformed header"):
        codec.decode(payload)
    nested = '{"v":' + '{"a":' * 5000 + "1" + "}" * 5000 + ',"b":[]}'
    h = nested.encode()
    with pytest.raises(codec.CodecError):
        codec.decode(struct.pack("<4sBI", b"KSYN", 1, len(h)) + h)


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_corrupted_payloads_decode_or_raise_codec_error_only(data):
    """Truncation or flipped bytes anywhere: either a value or CodecError, never another exception."""
    good = _good()
    cut = data.draw(st.integers(0, len(good)))
    payload = bytearray(good[:cut] if data.draw(st.booleans()) else good)
    for _ in range(data.draw(st.integers(0, 4))):
        if payload:
            i = data.draw(st.integers(0, len(payload) - 1))
            payload[i] = data.draw(st.integers(0, 255))
    try:
        codec.decode(bytes(payload))
    except codec.CodecError:
        pass


def test_to_jsonable_gives_strict_json():
    """NaN and inf become null, arrays lists, messages dicts (for JSON log channels)."""
    import json

    value = codec.to_jsonable({"a": np.array([1.0, np.nan, np.inf]), "p": Pose(position_m=np.zeros(3)),
                               "f": float("nan"), "i": np.int64(3)})
    text = json.dumps(value, allow_nan=False)
    assert json.loads(text) == {"a": [1.0, None, None], "p": {"position_m": [0.0, 0.0, 0.0],
                                                             "orientation": [1.0, 0.0, 0.0, 0.0], "frame_id": "base"},
                                "f": None, "i": 3}
