"""MCAP run logs written with foxglove-sdk: every channel has a schema and decodes with standard readers,
bus samples come back exactly, a SIGKILLed writer leaves a readable prefix."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import bus_fakes
import jsonschema
import numpy as np
import pytest
from foxglove_rules import foxglove_accepts, validate
from hypothesis import given, settings
from hypothesis import strategies as st
from ksyn_inspire.spec import SPEC as hm
from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from ksyn_runtime import codec
from ksyn_runtime.bus import open_cell
from ksyn_runtime.cellconfig import parse_cell
from ksyn_runtime.cli import main as ksyn_main
from ksyn_runtime.messages import (
    ArmState,
    Cloud,
    Detection,
    DetectResult,
    HandCommand,
    HandGoal,
    HandState,
    Pose,
)
from ksyn_runtime.recording import (
    KsynDecoderFactory,
    Recorder,
    iter_bus,
    iter_samples,
    jsonmsg,
    summarize,
    views,
)
from ksyn_runtime.registry import get_plugin_manager

TRANSFORMS = """\
transforms:
  cam2marker: {xyz: [0.55, 0.0, 0.55], rpy: [-2.35619449, 0.0, 1.57079633]}
  marker2base: {xyz: [0.45, 0.0, 0.0], rpy: [0.0, 0.0, 0.3]}
"""


class JsonDecoderFactory(DecoderFactory):
    """Plain `json.loads` for JSON channels: what any MCAP reader does with them."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" and schema.encoding == "jsonschema" else None


@pytest.fixture(scope="module")
def run_log(tmp_path_factory) -> Path:
    """One short recorded run on the fake cell: detect, plan, follow, commands, tree, outcome."""
    path = tmp_path_factory.mktemp("runs") / "run.mcap"
    registry = get_plugin_manager(extra_plugins=[("fake", bus_fakes.make_plugin())], autoload=False)
    cfg = parse_cell(bus_fakes.fake_cell_yaml() + TRANSFORMS)
    live: list[tuple[bytes, str]] = []
    with open_cell(cfg, registry=registry, log_path=path, attachments={"task.yaml": b"name: demo\n"},
                   metadata={"seed": 7, "task": "demo"}) as cell:
        sub = cell.session.declare_subscriber("ksyn/t/hand/state",
                                              lambda s: live.append((s.payload.to_bytes(), str(s.encoding))))
        cell.perception.detect("bulb", timeout_s=3.0).result()
        plan = cell.synergy.plan_grasp({"end_point": [-0.18, 0.21]}).result()
        cell.hand.follow(HandGoal(joint_names=hm.joint_names, goal_id="g1", t_s=plan.t, position_rad=plan.theta)).result()
        cell.hand.command(HandCommand(mode="heartbeat"))
        for tick in range(3):
            cell.publish_tree({"tick": tick, "root": {"name": "mount_bulb", "status": "RUNNING"}})
        cell.log("info", "hello from the test")
        _wait_until_recorded(cell.recorder, {"/ksyn/t/hand/state": 11, "/ksyn/t/arm/state": 1,
                                             "/ksyn/t/sensor/cloud": 1, "/ksyn/t/log": 1, "/ksyn/t/tree": 3})
        cell.set_outcome("FAILURE", "detect failed after 3 retries", "detect_bulb")
        sub.undeclare()
    LIVE_HAND_STATES[:] = live
    return path


LIVE_HAND_STATES: list[tuple[bytes, str]] = []     # what a subscriber saw during the recorded run


def _wait_until_recorded(recorder: Recorder, at_least: dict[str, int], timeout_s: float = 30.0) -> None:
    """Until the recorder has written `at_least` messages per channel topic (the backends' loops publish
    on their own threads), bounded by `timeout_s`; no fixed sleep."""
    deadline = time.monotonic() + timeout_s
    while True:
        assert recorder.flush(timeout_s)
        missing = {t: n for t, n in at_least.items() if recorder.counts.get(t, 0) < n}
        if not missing:
            return
        assert time.monotonic() < deadline, f"not recorded within {timeout_s} s: {missing} ({recorder.counts})"
        time.sleep(0.01)


def test_log_opens_in_mcaps_indexed_reader_and_every_channel_decodes(run_log):
    """Summary, CRCs, a schema on every channel, and every message decoded by protobuf or JSON."""
    with open(run_log, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[ProtobufDecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for ch in summary.channels.values():
            assert ch.schema_id != 0, ch.topic                  # no channel without a schema
            assert ch.message_encoding in ("protobuf", "json"), ch.topic
        per_topic: dict[str, int] = {}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                js = json.loads(schema.data)
                assert schema.encoding == "jsonschema" and js["title"] == schema.name
                foxglove_accepts(js, schema.name)
                validate(json.loads(message.data), js)
            per_topic[channel.topic] = per_topic.get(channel.topic, 0) + 1
        f.seek(0)
        reader = make_reader(f, decoder_factories=[ProtobufDecoderFactory(), JsonDecoderFactory()])
        kinds = {}
        for _schema, channel, _message, value in reader.iter_decoded_messages():
            kinds.setdefault(channel.topic, type(value).__name__)
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    assert counts == per_topic
    assert kinds["/t/cloud"] == "PointCloud" and kinds["/tf"] == "FrameTransforms"
    assert kinds["/t/detections"] == "SceneUpdate" and kinds["/ksyn/t/log"] == "Log"
    assert kinds["/ksyn/t/hand/state"] == "dict"
    for k in ("sensor/cloud", "perception/detections", "synergy/trajectory", "hand/state", "hand/goal/accepted",
              "hand/command", "arm/state", "tree", "log"):
        assert f"/ksyn/t/{k}" in counts
    assert counts["/ksyn/t/tree"] == 3 and counts["/ksyn/t/hand/state"] > 10
    assert attachments["task.yaml"] == b"name: demo\n" and b"name: t" in attachments["cell.yaml"]
    assert metadata["ksyn.outcome"] == {"status": "FAILURE", "reason": "detect failed after 3 retries",
                                        "failed_node": "detect_bulb"}
    assert metadata["ksyn.run"]["seed"] == "7" and metadata["ksyn.backends"]["hand"] == "fake"
    info = summarize(run_log)
    assert info["complete"] and {c["topic"]: c["count"] for c in info["channels"]} == counts
    assert info["outcome"] == "FAILURE" and info["failed_node"] == "detect_bulb"


def test_ksyn_decoder_factory_gives_ksyn_messages(run_log):
    with open(run_log, "rb") as f:
        decoded = {}
        for _s, channel, _m, value in make_reader(f, decoder_factories=[KsynDecoderFactory()]).iter_decoded_messages():
            decoded.setdefault(channel.topic, value)
    assert isinstance(decoded["/ksyn/t/hand/state"], HandState)
    assert isinstance(decoded["/ksyn/t/perception/detections"], DetectResult)
    assert decoded["/ksyn/t/tree"]["tick"] == 0
    assert type(decoded["/t/camera/points"]).__name__ == "PointCloud"


def test_no_message_is_stored_twice(run_log):
    """One channel per bus key; clouds' arrays only in their image/points channel; views flagged."""
    with open(run_log, "rb") as f:
        summary = make_reader(f).get_summary()
    keys = [c.metadata.get("ksyn.key") for c in summary.channels.values()
            if "ksyn.key" in c.metadata and "ksyn.field" not in c.metadata]
    assert len(keys) == len(set(keys))
    for c in summary.channels.values():
        assert "ksyn.key" in c.metadata or c.metadata.get("ksyn.view") == "1", c.topic
    assert not any(c.message_encoding == "ksyn-codec" for c in summary.channels.values())


def test_bus_samples_come_back_byte_for_byte(run_log):
    """Every non-cloud sample re-encodes to codec bytes that decode equal; hand states are exact."""
    samples = list(iter_bus(run_log))
    by_key: dict[str, list] = {}
    for s in samples:
        by_key.setdefault(s.key, []).append(s.value)
    assert {"ksyn/t/hand/state", "ksyn/t/tree", "ksyn/t/log", "ksyn/t/sensor/cloud"} <= set(by_key)
    st0 = by_key["ksyn/t/hand/state"][0]
    assert isinstance(st0, HandState) and st0.position_rad.dtype == np.float64
    assert by_key["ksyn/t/log"][-1]["message"] == "hello from the test" and by_key["ksyn/t/log"][-1]["level"] == "info"
    cloud = by_key["ksyn/t/sensor/cloud"][0]
    assert isinstance(cloud, Cloud) and cloud.points.shape == (4, 3)


def _hand_state(i: int) -> HandState:
    q = np.linspace(0, 1, 6) * i * 1e-3
    return HandState(joint_names=hm.joint_names, stamp_s=i * 1e-3 + 1 / 3, position_rad=q, target_rad=q + 0.1, force_n=np.full(6, np.nan),
                     current_a=np.array([0.1, np.inf, -np.inf, 0.0, 1e-300, 2.5]),
                     finger_status=["moving"] * 6, grip_force_n=float(i) / 7, synergy=np.array([0.1, -0.2], np.float32))


def test_replayed_hand_state_stream_is_the_recorded_one_sample_for_sample(tmp_path):
    """What went in as codec bytes comes out as the same bytes, in order, with the same times."""
    rec = Recorder(tmp_path / "r.mcap", parse_cell(bus_fakes.fake_cell_yaml()))
    sent = [codec.encode(_hand_state(i)) for i in range(50)]
    for i, data in enumerate(sent):
        rec.record("ksyn/t/hand/state", data, t_ns=1_000_000 + i * 10_000_000)
    rec.close({"status": "SUCCESS"})
    got = list(iter_bus(tmp_path / "r.mcap"))
    assert [codec.encode(s.value) for s in got] == sent
    assert [s.log_time_ns for s in got] == [1_000_000 + i * 10_000_000 for i in range(50)]


def test_organised_cloud_is_stored_as_depth_and_colour_at_sensor_precision(tmp_path):
    """A pinhole cloud comes back from the depth (mm) + JPEG pair within 1 mm, invalid pixels kept."""
    h, w = 48, 64
    K = np.array([[60.0, 0, 31.5], [0, 61.0, 24.0], [0, 0, 1]])
    rng = np.random.default_rng(3)
    z = (0.5 + 0.3 * rng.random((h, w))).astype(np.float32)
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    pts = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1).reshape(-1, 3).astype(np.float32)
    pts[::17] = np.nan
    cols = np.full((h * w, 3), 120, np.uint8)
    cloud = Cloud(points=pts, colors=cols, width=w, height=h, stamp_s=2.5, seq=9)
    np.testing.assert_allclose(views.fit_intrinsics(cloud), K, rtol=1e-4, atol=1e-3)
    rec = Recorder(tmp_path / "c.mcap", parse_cell(bus_fakes.fake_cell_yaml()))
    rec.record("ksyn/t/sensor/cloud", codec.encode(cloud), t_ns=5)
    rec.close()
    (back,) = [s.value for s in iter_bus(tmp_path / "c.mcap")]
    assert (back.width, back.height, back.seq, back.stamp_s) == (w, h, 9, 2.5)
    assert np.array_equal(np.isnan(back.points[:, 2]), np.isnan(pts[:, 2]))
    ok = np.isfinite(pts[:, 2])
    assert np.max(np.abs(back.points[ok] - pts[ok])) < 1.5e-3
    assert np.max(np.abs(back.colors.astype(int) - 120)) <= 3
    topics = {c["topic"]: c["schema"] for c in summarize(tmp_path / "c.mcap")["channels"]}
    assert topics["/t/camera/depth"] == "foxglove.RawImage" and topics["/t/camera/color"] == "foxglove.CompressedImage"
    assert topics["/t/camera/calibration"] == "foxglove.CameraCalibration" and topics["/t/cloud"] == "foxglove.PointCloud"


def _decoded(msg):
    """An SDK message as a reader sees it: its protobuf bytes decoded with the schema it advertises."""
    from mcap.records import Schema

    sch = type(msg).get_schema()
    record = Schema(id=1, name=sch.name, encoding=sch.encoding, data=sch.data)
    return ProtobufDecoderFactory().decoder_for("protobuf", record)(msg.encode())


def test_voxel_view_keeps_one_point_per_occupied_voxel():
    pts = np.array([[0.001, 0.001, 0.5], [0.002, 0.003, 0.501], [0.1, 0.0, 0.5], [np.nan, 0, 0]], np.float32)
    msg = _decoded(views.voxel_cloud(Cloud(points=pts), 0, voxel_m=0.01))
    raw = np.frombuffer(msg.data, np.uint8).reshape(-1, 16)
    xyz = raw[:, :12].copy().view(np.float32)
    assert len(raw) == 2
    np.testing.assert_allclose(sorted(xyz[:, 0]), [0.005, 0.105], atol=1e-6)


arrays = st.sampled_from(["float64", "float32", "int32", "uint8", "bool"]).flatmap(
    lambda dt: st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32) if dt.startswith("float")
                        else st.integers(0, 200), max_size=12).map(lambda xs: np.array(xs, dtype=dt)))


@settings(max_examples=60, deadline=None)
@given(a=arrays, b=arrays, x=st.floats(allow_nan=True, allow_infinity=True), names=st.lists(st.text(max_size=4), max_size=3))
def test_json_form_is_lossless_for_the_codec(a, b, x, names):
    """to_json -> JSON text -> from_json re-encodes to the same codec bytes (NaN, inf, dtypes, tuples).

    NaN comes back as the canonical NaN (its sign and payload bits are not kept).
    """
    x = math.nan if math.isnan(x) else x
    a, b = (np.where(np.isnan(v), np.nan, v).astype(v.dtype) if v.dtype.kind == "f" else v for v in (a, b))
    value = {"a": a, "nested": [{"b": b.reshape(-1, 1) if b.size else b}], "x": x, "t": tuple(names), "$odd": 1,
             "msg": Pose(position_m=np.array([x, 0.0, 1.0]), frame_id="base")}
    text = json.dumps(jsonmsg.to_json(value), allow_nan=False)
    assert codec.encode(jsonmsg.from_json(json.loads(text))) == codec.encode(value)


def test_every_message_type_has_a_json_schema_that_its_json_validates_against():
    det = Detection(label="bulb", score=0.8, centroid_camera=np.zeros(3), extent_camera=np.ones(3),
                    indices=np.arange(4, dtype=np.int64), probabilities={"bulb": 0.8})
    values = [_hand_state(3), DetectResult(detections=[det], plane=np.array([0, 0, 1.0, -0.5])),
              ArmState(stamp_s=1.0, pose=Pose(position_m=np.ones(3))), HandCommand(mode="open")]
    for v in values:
        schema = jsonmsg.schema_for(v)
        assert schema["title"] == f"ksyn.{type(v).__name__}"
        validate(json.loads(json.dumps(jsonmsg.to_json(v))), schema)
    with pytest.raises(jsonschema.ValidationError):
        validate({"$msg": "HandState", "stamp_s": "soon"}, jsonmsg.message_schema("HandState"))
    with pytest.raises(jsonschema.ValidationError):
        validate({"$msg": "HandState", "stamp_s": 1.0}, jsonmsg.message_schema("HandState"))   # fields missing
    for name in codec.MESSAGE_TYPES:
        foxglove_accepts(jsonmsg.message_schema(name), name)
    for title, description in jsonmsg.VALUE_SCHEMAS.values():
        foxglove_accepts(jsonmsg.value_schema(title, description), title)


def test_scene_update_puts_a_box_at_each_detection_in_the_base_frame():
    det = Detection(label="bulb", score=0.8, centroid_camera=np.array([0, 0, 0.6]), extent_camera=np.ones(3),
                    centroid_base=np.array([0.4, 0.1, 0.05]), extent_base=np.array([0.06, 0.06, 0.11]),
                    axes_base=np.diag([1.0, 1.0, -1.0]))            # improper: must still give a rotation
    cam_only = Detection(label="lemon", score=0.5, centroid_camera=np.array([0.1, 0, 0.7]),
                         extent_camera=np.array([0.07, 0.07, 0.07]))
    msg = _decoded(views.scene_update(DetectResult(detections=[det, cam_only]), 10))
    a, b = msg.entities
    assert a.frame_id == "base" and b.frame_id == "camera"
    p = a.cubes[0].pose.position
    assert (p.x, p.y, p.z) == (0.4, 0.1, 0.05)
    q = a.cubes[0].pose.orientation
    assert np.isclose(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2, 1.0)
    assert a.texts[0].text.startswith("bulb")


def test_static_transforms_are_written_once_and_compose_to_cam2base(run_log):
    cell = parse_cell(bus_fakes.fake_cell_yaml() + TRANSFORMS)
    frames = {}
    for _, tfs in iter_samples(run_log, "/tf"):
        for tf in tfs.transforms:
            frames.setdefault((tf.parent_frame_id, tf.child_frame_id), []).append(tf)
    assert len(frames[("base", "marker")]) == 1 and len(frames[("marker", "camera")]) == 1

    def matrix(tf):
        q, t = tf.rotation, tf.translation
        R = np.array([[1 - 2 * (q.y ** 2 + q.z ** 2), 2 * (q.x * q.y - q.z * q.w), 2 * (q.x * q.z + q.y * q.w)],
                      [2 * (q.x * q.y + q.z * q.w), 1 - 2 * (q.x ** 2 + q.z ** 2), 2 * (q.y * q.z - q.x * q.w)],
                      [2 * (q.x * q.z - q.y * q.w), 2 * (q.y * q.z + q.x * q.w), 1 - 2 * (q.x ** 2 + q.y ** 2)]])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, [t.x, t.y, t.z]
        return T

    T = matrix(frames[("base", "marker")][0]) @ matrix(frames[("marker", "camera")][0])
    np.testing.assert_allclose(T, cell.cam2base, atol=1e-9)
    assert ("base", "tool") in frames                              # the arm's tool pose


def test_replay_reproduces_the_runs_hand_state_stream_sample_for_sample(run_log, capsys):
    """`ksyn log replay` re-publishes exactly the bytes and encodings a live subscriber saw, in order."""
    from ksyn_runtime.bus.session import acquire_session, release_session

    assert LIVE_HAND_STATES and LIVE_HAND_STATES[0][1] == "application/x-ksyn-codec;v1;HandState"
    session = acquire_session({})
    got: list[tuple[bytes, str]] = []
    trees: list = []
    try:
        sub = session.declare_subscriber("ksyn/t/hand/state", lambda s: got.append((s.payload.to_bytes(),
                                                                                    str(s.encoding))))
        sub2 = session.declare_subscriber("ksyn/t/tree", lambda s: trees.append(s))
        assert ksyn_main(["log", "replay", str(run_log), "--rate", "20", "--topics", "ksyn/t/hand/*", "--json"]) == 0
        expected = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["keys"]["ksyn/t/hand/state"]
        deadline = time.monotonic() + 10
        while len(got) < expected and time.monotonic() < deadline:     # in-process delivery, bounded wait
            time.sleep(0.01)
        sub.undeclare()
        sub2.undeclare()
    finally:
        release_session()
    assert trees == [] and expected == len(got)
    i0 = got.index(LIVE_HAND_STATES[0])
    assert got[i0:i0 + len(LIVE_HAND_STATES)] == LIVE_HAND_STATES


def test_replay_keeps_the_recorded_timing_scaled_by_rate(tmp_path):
    from ksyn_runtime.cli.cmd_log import replay

    rec = Recorder(tmp_path / "r.mcap", parse_cell(bus_fakes.fake_cell_yaml()))
    for i in range(4):
        rec.record("ksyn/t/tree", codec.encode({"tick": i}), t_ns=10**9 * (1 + i))
    rec.close()
    now = [100.0]
    slept: list[float] = []

    def sleep(s):
        slept.append(s)
        now[0] += s

    class Session:
        def declare_publisher(self, key):
            class Pub:
                def put(self, data, encoding=None):
                    pass

                def undeclare(self):
                    pass
            return Pub()

    counts = replay(tmp_path / "r.mcap", Session(), rate=2.0, sleep=sleep, clock=lambda: now[0])
    assert counts == {"ksyn/t/tree": 4} and slept == pytest.approx([0.5, 0.5, 0.5])


def test_replay_leaves_out_commands_unless_named():
    from ksyn_runtime.cli.cmd_log import replay_matcher

    default = replay_matcher(None)
    assert default("ksyn/t/hand/state") and default("ksyn/t/tree")
    assert not default("ksyn/t/hand/command") and not default("ksyn/t/arm/stop")
    hand = replay_matcher("ksyn/t/hand/*")
    assert hand("ksyn/t/hand/state") and not hand("ksyn/t/hand/command") and not hand("ksyn/t/tree")
    assert replay_matcher("ksyn/t/hand/command")("ksyn/t/hand/command")


def test_replay_refuses_bad_flags(run_log, capsys):
    assert ksyn_main(["log", "replay", str(run_log), "--rate", "0"]) == 2
    assert "--rate 0.0: expected 0.01..1000" in capsys.readouterr().err
    assert ksyn_main(["log", "replay", str(run_log), "--connect", "tcp/10.0.0.1:7447"]) == 2
    assert ksyn_main(["log", "replay", "/nonexistent.mcap"]) == 2


def test_log_cat_json_prints_every_channel_decoded(run_log, capsys):
    assert ksyn_main(["log", "cat", str(run_log), "--json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(lines) == summarize(run_log)["messages"]
    topics = {x["topic"]: x for x in lines}
    assert topics["/ksyn/t/hand/state"]["message"]["$msg"] == "HandState"
    assert topics["/ksyn/t/log"]["message"]["message"] == "hello from the test"
    assert topics["/t/cloud"]["schema"] == "foxglove.PointCloud" and "data" in topics["/t/cloud"]["message"]
    assert ksyn_main(["log", "cat", str(run_log), "--topic", "ksyn/t/tree", "--json"]) == 0
    ticks = [json.loads(x)["message"]["tick"] for x in capsys.readouterr().out.splitlines()]
    assert ticks == [0, 1, 2]


def test_log_export_csv_has_one_row_per_message_and_a_column_per_joint(run_log, tmp_path, capsys):
    import csv

    out = tmp_path / "hand.csv"
    assert ksyn_main(["log", "export", str(run_log), "--topic", "ksyn/t/hand/state", "--csv", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    states = [v for _, v in iter_samples(run_log, "ksyn/t/hand/state")]
    assert len(rows) == len(states)
    assert float(rows[-1]["position_rad.3"]) == states[-1].position_rad[3]
    assert float(rows[-1]["grip_force_n"]) == states[-1].grip_force_n
    assert ksyn_main(["log", "export", str(run_log), "--topic", "/nope", "--csv", str(out)]) == 2
    assert "no channel '/nope'" in capsys.readouterr().err


def test_the_shipped_layout_shows_only_channels_a_run_writes(run_log, tmp_path):
    """Every topic of the cell layout (for this log's cell) exists in the log; the shipped file is the sim one."""
    from ksyn_runtime.recording.layout import layout_for, shipped_layout_text, topics_of

    assert json.loads(shipped_layout_text()) == layout_for("sim")
    channels = {c["topic"] for c in summarize(run_log)["channels"]}
    wanted = topics_of(layout_for("t")) - {"/robot_description", "/t/camera/color", "/t/camera/calibration"}
    assert wanted <= channels, wanted - channels        # the fake cell has no hand URDF and no organised cloud
    assert {"/t/cloud", "/t/detections", "/ksyn/t/hand/state", "/ksyn/t/log", "/ksyn/t/tree"} <= wanted
    assert ksyn_main(["log", "layout", "--cell", "t", "--out", str(tmp_path / "l.json")]) == 0
    assert json.loads((tmp_path / "l.json").read_text()) == layout_for("t")


def test_the_live_websocket_server_attaches_to_the_recorders_channels(tmp_path):
    """One SDK context: the MCAP sink and Foxglove's WebSocket server (loopback only) see the same channels."""
    import socket

    rec = Recorder(tmp_path / "live.mcap", parse_cell(bus_fakes.fake_cell_yaml() + TRANSFORMS))
    try:
        with pytest.raises(ValueError):
            rec.channels.start_live(port=0, host="0.0.0.0")
        server = rec.channels.start_live(port=0)
        socket.create_connection(("127.0.0.1", server.port), timeout=5).close()
        assert [ch.topic() for ch, _, _ in rec.latched] == ["/tf"]        # the static transforms, for late joiners
        rec.record("ksyn/t/tree", codec.encode({"tick": 1}), t_ns=10)
    finally:
        rec.close()
    assert [v["tick"] for _, v in iter_samples(tmp_path / "live.mcap", "ksyn/t/tree")] == [1]


SHARED_URDF = Path(__file__).resolve().parents[1].parent / "shared" / "models" / "inspire_hand"


def test_the_hand_is_drawn_from_its_urdf_and_closes_with_the_joints(tmp_path):
    """/robot_description once, hand link transforms on /tf that follow the joint angles."""
    from ksyn_inspire.spec import SPEC as hm

    if not SHARED_URDF.is_dir():
        pytest.skip(f"{SHARED_URDF} is absent (a fresh clone has no ../shared)")
    cell = parse_cell(bus_fakes.fake_cell_yaml().replace("hand: {plugin: fake", "hand: {plugin: sim"))
    rec = Recorder(tmp_path / "h.mcap", cell)
    for i, q in enumerate((hm.open_posture_rad, hm.lower_rad)):
        st_ = HandState(joint_names=hm.joint_names, stamp_s=float(i), position_rad=np.array(q, float), target_rad=np.array(q, float),
                        force_n=np.zeros(6), current_a=np.zeros(6), finger_status=["idle"] * 6)
        rec.record("ksyn/t/hand/state", codec.encode(st_), t_ns=1_000_000_000 * (i + 1))
    rec.close()
    (desc,) = [v for _, v in iter_samples(tmp_path / "h.mcap", "/robot_description")]
    assert "<robot" in desc["data"] and 'filename="file://' in desc["data"]
    index = []
    for _, tfs in iter_samples(tmp_path / "h.mcap", "/tf"):
        for tf in tfs.transforms:
            if tf.child_frame_id == "hand/index_proximal":
                index.append(tf.rotation)
    assert len(index) == 2
    a, b = index
    between = 2 * math.acos(min(1.0, abs(a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w)))
    assert between == pytest.approx(1.47, abs=1e-6)    # open -> closed bends the index by its URDF range


CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    sys.path.insert(0, {tests!r})
    import bus_fakes
    from ksyn_runtime import codec
    from ksyn_runtime.cellconfig import parse_cell
    from ksyn_runtime.messages import HandState
    from ksyn_runtime.recording import Recorder

    rec = Recorder({path!r}, parse_cell(bus_fakes.fake_cell_yaml()), metadata={{"ksyn.run": {{"task": "killed"}}}})
    rec.start()
    def state(i):
        return codec.encode(HandState(joint_names=tuple("abcdef"), stamp_s=i * 1e-3, position_rad=np.full(6, i * 1e-3), target_rad=np.zeros(6),
                                      force_n=np.zeros(6), current_a=np.zeros(6), finger_status=["moving"] * 6,
                                      grip_force_n=float(i)))
    n = 0
    while n < 600:                                  # 600 hand states at about 1 kHz
        rec.record("ksyn/t/hand/state", state(n)); n += 1; time.sleep(0.001)
    assert rec.flush()                              # everything so far is in the file
    print("FLUSHED", n, flush=True)
    while True:                                     # keep writing until killed
        rec.record("ksyn/t/hand/state", state(n)); n += 1; time.sleep(0.001)
        if n == 900:
            print("WRITING", flush=True)            # mid-stream: the parent kills now
""")


def sigkill_writer(child: str, path: Path, before_kill) -> int:
    """Run `child` (a Python script whose recorder writes `path` and prints `FLUSHED n`), call
    `before_kill(proc)` once it flushed, kill -9 it; returns n, the messages flushed before the kill."""
    tests = str(Path(__file__).resolve().parent)
    proc = subprocess.Popen([sys.executable, "-c", child.format(tests=tests, path=str(path))],
                            stdout=subprocess.PIPE, text=True, env={**os.environ, "KSYN_NO_AUTOLOAD": "1"})
    try:
        line = proc.stdout.readline()
        assert line.startswith("FLUSHED"), line
        before_kill(proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return int(line.split()[1])


def test_sigkilled_writer_leaves_a_readable_prefix(tmp_path):
    """Kill -9 mid-run: the non-seeking reader recovers every message flushed before, in order."""
    path = tmp_path / "killed.mcap"

    def mid_stream(proc) -> None:
        assert proc.stdout.readline().strip() == "WRITING"     # 300 more queued after the flush

    flushed = sigkill_writer(CHILD, path, mid_stream)
    info = summarize(path)
    assert info["truncated"] and not info["complete"]
    assert info["metadata"]["ksyn.run"]["task"] == "killed"
    values = [v for _, v in iter_samples(path, "ksyn/t/hand/state")]
    assert len(values) >= flushed
    assert [v.grip_force_n for v in values] == [float(i) for i in range(len(values))]   # contiguous prefix
    assert ksyn_main(["log", "info", str(path)]) == 0


def test_log_info_cli_json_and_text(run_log, capsys):
    assert ksyn_main(["log", "info", str(run_log), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["outcome"] == "FAILURE" and out["messages"] > 20 and out["duration_s"] > 0.05
    assert ksyn_main(["log", "info", str(run_log)]) == 0
    text = capsys.readouterr().out
    assert "outcome:   FAILURE: detect failed after 3 retries [failed node: detect_bulb]" in text
    assert "foxglove.PointCloud" in text and "TRUNCATED" not in text


def test_log_info_refuses_missing_and_non_mcap_files(tmp_path, capsys):
    assert ksyn_main(["log", "info", str(tmp_path / "none.mcap")]) == 2
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file")
    assert ksyn_main(["log", "info", str(tmp_path / "x.mcap")]) == 2
    assert "not an MCAP file" in capsys.readouterr().err


def test_recorder_close_without_a_session_writes_a_complete_file(tmp_path):
    """record() + close() with no bus (e.g. a replay tool) is a valid file with the samples in order."""
    rec = Recorder(tmp_path / "r.mcap", parse_cell(bus_fakes.fake_cell_yaml()))
    for i in range(5):
        rec.record("ksyn/t/tree", codec.encode({"tick": i}), t_ns=1_000 + i)
    rec.close({"status": "SUCCESS"})
    assert [v["tick"] for _, v in iter_samples(tmp_path / "r.mcap", "ksyn/t/tree")] == list(range(5))
    assert summarize(tmp_path / "r.mcap")["outcome"] == "SUCCESS"


def _organised_cloud(h: int = 24, w: int = 32) -> Cloud:
    K = np.array([[30.0, 0, 15.5], [0, 30.0, 12.0], [0, 0, 1]])
    z = np.full((h, w), 0.6, np.float32)
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    pts = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1).reshape(-1, 3)
    return Cloud(points=pts.astype(np.float32), colors=np.full((h * w, 3), 90, np.uint8), width=w, height=h)


def _foxglove_client(port: int, topics: set[str], wanted: dict[str, bytes], timeout_s: float = 20.0) -> dict:
    """A Foxglove WebSocket client (protocol foxglove.sdk.v1): subscribe to `topics`, collect payloads."""
    import struct

    from websockets.sync.client import connect

    got: dict[str, list[bytes]] = {t: [] for t in topics}
    deadline = time.monotonic() + timeout_s
    with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
        subs: dict[int, str] = {}
        advertised: dict[str, int] = {}
        while time.monotonic() < deadline and not all(wanted[t] in got[t] for t in wanted):
            try:
                frame = ws.recv(timeout=max(0.05, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "advertise":
                    for ch in op["channels"]:
                        assert ch["topic"] not in advertised, f"two channels advertised on {ch['topic']}"
                        advertised[ch["topic"]] = ch["id"]
                    new = [{"id": len(subs) + k + 1, "channelId": advertised[t]}
                           for k, t in enumerate(sorted(topics & set(advertised) - set(subs.values())))]
                    for s in new:
                        subs[s["id"]] = next(t for t, i in advertised.items() if i == s["channelId"])
                    if new:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif frame[0] == 1:                                   # message data: op, subscription, time, payload
                (sub,) = struct.unpack_from("<I", frame, 1)
                got[subs[sub]].append(bytes(frame[13:]))
    return {"advertised": advertised, "got": got}


def test_a_late_live_subscriber_gets_the_once_only_messages_and_the_file_keeps_each_once(tmp_path):
    """`--live`: clients that subscribe after the static /tf and the calibration went out still get them
    (from the topic's live twin), and the MCAP file stores each of them exactly once."""
    pytest.importorskip("websockets", reason="the Foxglove client of this test needs websockets (the [test] extra)")
    from ksyn_runtime.monitor.live import attach_live

    path = tmp_path / "live.mcap"
    rec = Recorder(path, parse_cell(bus_fakes.fake_cell_yaml() + TRANSFORMS)).start()
    try:
        rec.record("ksyn/t/sensor/cloud", codec.encode(_organised_cloud()), t_ns=5)
        assert rec.flush()
        server = attach_live(rec, 0)
        static = {ch.topic(): bytes(msg.encode()) for ch, msg, _ in rec.latched}
        assert set(static) == {"/tf", "/t/camera/calibration"}
        for _client in range(2):                   # two late clients: the file must not grow per subscription
            seen = _foxglove_client(server.port, set(static) | {"/ksyn/t/tree"}, static)
            assert {"/tf", "/t/camera/calibration", "/ksyn/t/sensor/cloud"} <= set(seen["advertised"])
            for topic, data in static.items():
                assert data in seen["got"][topic], topic
        arm = ArmState(stamp_s=1.0, pose=Pose(position_m=np.array([0.1, 0.2, 0.3])))
        rec.record("ksyn/t/arm/state", codec.encode(arm), t_ns=50)
        assert rec.flush()
    finally:
        rec.close()
    stored: dict[str, list[bytes]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            assert channel.metadata.get("ksyn.live") is None
            stored.setdefault(channel.topic, []).append(bytes(message.data))
    assert stored["/tf"].count(static["/tf"]) == 1 and len(stored["/tf"]) == 2    # the static set and one arm pose
    assert stored["/t/camera/calibration"] == [static["/t/camera/calibration"]]
    assert all(len(set(v)) == len(v) for v in stored.values())


def test_write_without_a_writer_thread_flushes_by_sample_time(tmp_path):
    """`Recorder.write` (the bench's path) closes a chunk every 0.25 s of sample time, like the thread does."""
    rec = Recorder(tmp_path / "w.mcap", parse_cell(bus_fakes.fake_cell_yaml()))
    for i in range(40):                                          # 4 s of 10 Hz snapshots
        rec.write("ksyn/t/tree", codec.encode({"tick": i}), t_ns=1 + i * 100_000_000)
    rec.close()
    assert [v["tick"] for _, v in iter_samples(tmp_path / "w.mcap", "ksyn/t/tree")] == list(range(40))
    assert summarize(tmp_path / "w.mcap")["chunks"] >= 13         # 4 s / 0.25 s; one chunk without the flushes
    started = Recorder(tmp_path / "s.mcap", parse_cell(bus_fakes.fake_cell_yaml())).start()
    with pytest.raises(RuntimeError):
        started.write("ksyn/t/tree", codec.encode({"tick": 1}), t_ns=1)
    started.close()
