"""docs/wire-format.md: its numpy-only decoder reads the real codec's payloads; every sample says its encoding."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksyn_runtime import codec
from ksyn_runtime.messages import Cloud, Detection, DetectResult, HandState, Pose

DOC = Path(__file__).resolve().parents[1] / "docs" / "wire-format.md"


def _decoder():
    text = DOC.read_text()
    block = re.search(r"<!-- decoder -->\s*```python\n(.*?)```", text, re.S).group(1)
    assert "ksyn_runtime" not in block and "import ksyn" not in block       # numpy and the stdlib only
    namespace: dict = {}
    exec(compile(block, str(DOC), "exec"), namespace)
    return namespace["decode_ksyn"]


decode_ksyn = _decoder()


def _same(a, b) -> None:
    if isinstance(b, np.ndarray):
        assert isinstance(a, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    elif isinstance(b, dict):
        assert set(a) == set(b)
        for k in b:
            _same(a[k], b[k])
    elif isinstance(b, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    elif isinstance(b, float) and np.isnan(b):
        assert np.isnan(a)
    else:
        assert a == b


def _as_dicts(value):
    """The real codec's decoded value in the foreign decoder's shape (messages as dicts with $msg)."""
    import dataclasses

    if dataclasses.is_dataclass(value):
        return {"$msg": type(value).__name__, **{f.name: _as_dicts(getattr(value, f.name))
                                                 for f in dataclasses.fields(value)}}
    if isinstance(value, dict):
        return {k: _as_dicts(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_as_dicts(v) for v in value]
    return value


def test_foreign_decoder_reads_every_message_kind():
    det = Detection(label="bulb", score=0.8, centroid_camera=np.array([0.1, 0.2, 0.6]), extent_camera=np.ones(3),
                    indices=np.arange(5, dtype=np.int64), probabilities={"bulb": 0.8})
    values = [
        Cloud(points=np.array([[0.0, 1.0, np.nan]], np.float32), colors=np.array([[1, 2, 3]], np.uint8), width=1,
              height=1),
        DetectResult(detections=[det], plane=np.array([0, 0, 1.0, -0.5]), timing_ms={"total": 3.5}),
        HandState(stamp_s=1.5, joint_names=tuple("abcdef"), position_rad=np.arange(6.0), target_rad=np.zeros(6), force_n=np.ones(6),
                  current_a=np.full(6, 0.1), finger_status=["contact"] * 6, grip_force_n=2.38),
        {"tick": 3, "root": {"name": "x", "status": "RUNNING"}, "$weird": [1, (2, 3)]},
        Pose(position_m=np.zeros(3)),
    ]
    for v in values:
        _same(decode_ksyn(codec.encode(v)), _as_dicts(v))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3e4, 3e4, width=32), max_size=20), st.sampled_from(["float32", "float64", "int16"]),
       st.integers(1, 4))
def test_foreign_decoder_matches_the_codec_on_arrays(xs, dtype, cols):
    n = len(xs) // cols * cols
    arr = np.array(xs[:n], dtype=np.float64).astype(dtype, casting="unsafe").reshape(-1, cols)
    _same(decode_ksyn(codec.encode({"a": arr, "s": "t"})), {"a": arr, "s": "t"})


def test_foreign_decoder_refuses_bad_payloads():
    good = codec.encode({"a": np.zeros(4)})
    for bad in (b"nope", good[:4] + b"\x02" + good[5:], good[:-8]):
        with pytest.raises(ValueError):
            decode_ksyn(bad)


def test_encoding_names_type_and_version():
    st_ = HandState(stamp_s=0.0, joint_names=tuple("abcdef"), position_rad=np.zeros(6), target_rad=np.zeros(6), force_n=np.zeros(6),
                    current_a=np.zeros(6), finger_status=["idle"] * 6)
    assert codec.encoding_name(st_) == "application/x-ksyn-codec;v1;HandState"
    assert codec.encoding_name({"tick": 1}, "TreeSnapshot") == "application/x-ksyn-codec;v1;TreeSnapshot"
    assert codec.encoding_name([1]) == "application/x-ksyn-codec;v1;array"
    assert codec.parse_encoding("application/x-ksyn-codec;v1;HandState") == (1, "HandState")
    assert codec.parse_encoding("zenoh/bytes") is None


def test_every_bus_sample_of_a_cell_carries_its_encoding():
    """A real cell (fake backends): every put under ksyn/<cell>/** says media type, version and type."""
    import time

    import bus_fakes

    from ksyn_runtime.bus import open_cell
    from ksyn_runtime.cellconfig import parse_cell
    from ksyn_runtime.messages import HandCommand
    from ksyn_runtime.registry import get_plugin_manager

    registry = get_plugin_manager(extra_plugins=[("fake", bus_fakes.make_plugin())], autoload=False)
    seen: dict[str, set[str]] = {}
    with open_cell(parse_cell(bus_fakes.fake_cell_yaml()), registry=registry) as cell:
        sub = cell.session.declare_subscriber("ksyn/t/**", lambda s: seen.setdefault(str(s.key_expr), set()).add(
            str(s.encoding)))
        cell.perception.detect("bulb", timeout_s=3.0).result()
        cell.hand.command(HandCommand(mode="heartbeat"))
        cell.publish_tree({"tick": 0})
        cell.log("info", "x")
        wanted = {"ksyn/t/hand/state", "ksyn/t/perception/detections", "ksyn/t/tree", "ksyn/t/log"}
        deadline = time.monotonic() + 10
        while not wanted <= set(seen) and time.monotonic() < deadline:     # bounded wait, no fixed sleep
            time.sleep(0.01)
        sub.undeclare()
    assert seen["ksyn/t/hand/state"] == {"application/x-ksyn-codec;v1;HandState"}
    assert seen["ksyn/t/perception/detections"] == {"application/x-ksyn-codec;v1;DetectResult"}
    assert seen["ksyn/t/tree"] == {"application/x-ksyn-codec;v1;TreeSnapshot"}
    assert seen["ksyn/t/log"] == {"application/x-ksyn-codec;v1;LogLine"}
    for key, encs in seen.items():
        assert all(codec.parse_encoding(e) is not None for e in encs), (key, encs)
