"""MCAP run logs: valid for mcap's own reader, Foxglove JSON validates, a SIGKILLed writer leaves a prefix."""

from __future__ import annotations

import base64
import json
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
from mcap.reader import make_reader

from ksyn_runtime import codec
from ksyn_runtime.bus import open_cell
from ksyn_runtime.cellconfig import parse_cell
from ksyn_runtime.cli import main as ksyn_main
from ksyn_runtime.messages import (
    Cloud,
    Detection,
    DetectResult,
    HandCommand,
    HandGoal,
    HandState,
)
from ksyn_runtime.recording import KsynDecoderFactory, Recorder, iter_samples, summarize
from ksyn_runtime.recording import schemas as fx
from ksyn_runtime.registry import get_plugin_manager

TRANSFORMS = """\
transforms:
  cam2marker: {xyz: [0.55, 0.0, 0.55], rpy: [-2.35619449, 0.0, 1.57079633]}
  marker2base: {xyz: [0.45, 0.0, 0.0], rpy: [0.0, 0.0, 0.3]}
"""


@pytest.fixture(scope="module")
def run_log(tmp_path_factory) -> Path:
    """One short recorded run on the fake cell: detect, plan, follow, commands, tree, outcome."""
    path = tmp_path_factory.mktemp("runs") / "run.mcap"
    registry = get_plugin_manager(extra_plugins=[("fake", bus_fakes.make_plugin())], autoload=False)
    cfg = parse_cell(bus_fakes.fake_cell_yaml() + TRANSFORMS)
    with open_cell(cfg, registry=registry, log_path=path, attachments={"task.yaml": b"name: demo\n"},
                   metadata={"seed": 7, "task": "demo"}) as cell:
        cell.perception.detect("bulb", timeout_s=3.0).result()
        plan = cell.synergy.plan_grasp({"end_point": [-0.18, 0.21]}).result()
        cell.hand.follow(HandGoal(goal_id="g1", t_s=plan.t, position_rad=plan.theta)).result()
        cell.hand.command(HandCommand(mode="heartbeat"))
        for tick in range(3):
            cell.publish_tree({"tick": tick, "root": {"name": "mount_bulb", "status": "RUNNING"}})
        cell.log("info", "hello from the test")
        _wait_until_recorded(cell.recorder, {"ksyn/t/hand/state": 11, "ksyn/t/arm/state": 1, "ksyn/t/sensor/cloud": 1,
                                             "ksyn/t/log": 1, "ksyn/t/tree": 3})
        cell.set_outcome("FAILURE", "detect failed after 3 retries", "detect_bulb")
    return path


def _wait_until_recorded(recorder: Recorder, at_least: dict[str, int], timeout_s: float = 30.0) -> None:
    """Until the recorder has written `at_least` samples per topic (the backends' loops publish on
    their own threads), bounded by `timeout_s`; no fixed sleep."""
    deadline = time.monotonic() + timeout_s
    while True:
        assert recorder.flush(timeout_s)
        missing = {t: n for t, n in at_least.items() if recorder.counts.get(t, 0) < n}
        if not missing:
            return
        assert time.monotonic() < deadline, f"not recorded within {timeout_s} s: {missing} ({recorder.counts})"
        time.sleep(0.01)


def test_log_is_valid_for_mcaps_own_reader(run_log):
    """The seeking reader sees the summary; counts agree with our non-seeking scan; values decode."""
    with open(run_log, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[KsynDecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        counts = {topics_by_id.topic: n for topics_by_id, n in
                  ((summary.channels[cid], n) for cid, n in summary.statistics.channel_message_counts.items())}
        decoded = {}
        for _schema, channel, _message, value in reader.iter_decoded_messages():
            decoded.setdefault(channel.topic, value)
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    info = summarize(run_log)
    assert info["complete"] and not info["truncated"]
    assert {c["topic"]: c["count"] for c in info["channels"]} == counts
    for k in ("sensor/cloud", "perception/detections", "synergy/trajectory", "hand/state", "hand/goal/accepted",
              "hand/command", "arm/state", "tree", "log"):
        assert f"ksyn/t/{k}" in topics and topics[f"ksyn/t/{k}"].message_encoding == "ksyn-codec"
    assert counts["ksyn/t/tree"] == 3 and counts["ksyn/t/hand/state"] > 10
    assert isinstance(decoded["ksyn/t/hand/state"], HandState)
    assert isinstance(decoded["ksyn/t/perception/detections"], DetectResult)
    assert decoded["/t/tree"]["value"]["tick"] == 0
    assert attachments["task.yaml"] == b"name: demo\n" and b"name: t" in attachments["cell.yaml"]
    assert metadata["ksyn.outcome"] == {"status": "FAILURE", "reason": "detect failed after 3 retries",
                                        "failed_node": "detect_bulb"}
    assert metadata["ksyn.run"]["seed"] == "7" and metadata["ksyn.backends"]["hand"] == "fake"
    assert info["outcome"] == "FAILURE" and info["failed_node"] == "detect_bulb"


def test_foxglove_and_ksyn_json_channels_validate_against_their_schemas(run_log):
    """Every JSON message validates against the JSON Schema stored with its channel."""
    with open(run_log, "rb") as f:
        reader = make_reader(f)
        n_checked: dict[str, int] = {}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding != "json":
                continue
            assert schema.encoding == "jsonschema"
            js = json.loads(schema.data)
            assert js["title"] == schema.name
            jsonschema.validate(json.loads(message.data), js)
            n_checked[schema.name] = n_checked.get(schema.name, 0) + 1
    assert {"foxglove.PointCloud", "foxglove.FrameTransform", "foxglove.SceneUpdate", "ksyn.HandState",
            "ksyn.HandCommand", "ksyn.ArmState", "ksyn.Json"} <= set(n_checked)


def test_schemas_reject_wrong_messages():
    """The schemas are not vacuous: a missing field or a wrong type fails validation."""
    cloud = fx.point_cloud(Cloud(points=np.zeros((2, 3), np.float32)), 5)
    jsonschema.validate(cloud, fx.POINT_CLOUD)
    for broken in ({k: v for k, v in cloud.items() if k != "fields"}, {**cloud, "point_stride": -1},
                   {**cloud, "timestamp": {"sec": 1, "nsec": 2_000_000_000}}):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(broken, fx.POINT_CLOUD)


def test_point_cloud_json_packs_the_finite_points_and_colours():
    pts = np.array([[0.1, 0.2, 0.3], [np.nan, 0, 0], [1.0, -2.0, 3.5]], np.float32)
    cols = np.array([[255, 0, 0], [0, 0, 0], [1, 2, 3]], np.uint8)
    msg = fx.point_cloud(Cloud(points=pts, colors=cols, frame_id="camera"), 1_500_000_000)
    assert msg["timestamp"] == {"sec": 1, "nsec": 500_000_000} and msg["point_stride"] == 16
    raw = np.frombuffer(base64.b64decode(msg["data"]), np.uint8).reshape(-1, 16)
    assert raw.shape[0] == 2                                     # the NaN point is gone
    np.testing.assert_array_equal(raw[:, :12].copy().view(np.float32), pts[[0, 2]])
    np.testing.assert_array_equal(raw[:, 12:15], cols[[0, 2]])
    many = fx.point_cloud(Cloud(points=np.zeros((1000, 3), np.float32)), 0, max_points=100)
    assert len(base64.b64decode(many["data"])) // many["point_stride"] == 100


def test_frame_transforms_compose_to_cam2base():
    """base <- marker <- camera, as Foxglove composes them, equals T_m^b T_c^m (Eq. 6)."""
    cell = parse_cell(bus_fakes.fake_cell_yaml() + TRANSFORMS)
    tfs = fx.frame_transforms(cell.transforms, 0)
    assert [(t["parent_frame_id"], t["child_frame_id"]) for t in tfs] == [("base", "marker"), ("marker", "camera")]

    def matrix(tf):
        q = tf["rotation"]
        x, y, z, w = q["x"], q["y"], q["z"], q["w"]
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, [tf["translation"][c] for c in "xyz"]
        return T

    np.testing.assert_allclose(matrix(tfs[0]) @ matrix(tfs[1]), cell.cam2base, atol=1e-9)


def test_scene_update_puts_a_cube_at_each_detection_in_the_base_frame():
    det = Detection(label="bulb", score=0.8, centroid_camera=np.array([0, 0, 0.6]), extent_camera=np.ones(3),
                    centroid_base=np.array([0.4, 0.1, 0.05]), extent_base=np.array([0.06, 0.06, 0.11]),
                    axes_base=np.diag([1.0, 1.0, -1.0]))            # improper: must still give a rotation
    cam_only = Detection(label="lemon", score=0.5, centroid_camera=np.array([0.1, 0, 0.7]),
                         extent_camera=np.array([0.07, 0.07, 0.07]))
    msg = fx.scene_update(DetectResult(detections=[det, cam_only]), 10)
    jsonschema.validate(msg, fx.SCENE_UPDATE)
    a, b = msg["entities"]
    assert a["frame_id"] == "base" and b["frame_id"] == "camera"
    assert a["cubes"][0]["pose"]["position"] == {"x": 0.4, "y": 0.1, "z": 0.05}
    assert a["cubes"][0]["size"] == {"x": 0.06, "y": 0.06, "z": 0.11}
    q = a["cubes"][0]["pose"]["orientation"]
    assert np.isclose(sum(v * v for v in q.values()), 1.0)
    assert a["texts"][0]["text"].startswith("bulb")


def test_hand_state_json_keeps_what_the_plots_need():
    st = HandState(stamp_s=1.0, position_rad=np.arange(6.0), target_rad=np.zeros(6), force_n=np.full(6, 1.5),
                   current_a=np.array([0.1, 0.2, np.nan, 0.4, 0.5, 0.6]), finger_status=["contact"] * 6,
                   grip_force_n=3.57, synergy=np.array([-0.19, 0.21]))
    msg = fx.hand_state(st, 0)
    jsonschema.validate(msg, fx.HAND_STATE)
    assert msg["grip_force_n"] == 3.57 and msg["synergy"] == [-0.19, 0.21] and msg["current_a"][2] is None
    json.dumps(msg, allow_nan=False)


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
        return codec.encode(HandState(stamp_s=i * 1e-3, position_rad=np.full(6, i * 1e-3), target_rad=np.zeros(6),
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


def test_sigkilled_writer_leaves_a_readable_prefix(tmp_path):
    """Kill -9 mid-run: the non-seeking reader recovers every message flushed before, in order."""
    path = tmp_path / "killed.mcap"
    tests = str(Path(__file__).resolve().parent)
    proc = subprocess.Popen([sys.executable, "-c", CHILD.format(tests=tests, path=str(path))],
                            stdout=subprocess.PIPE, text=True, env={**os.environ, "KSYN_NO_AUTOLOAD": "1"})
    try:
        line = proc.stdout.readline()
        assert line.startswith("FLUSHED"), line
        flushed = int(line.split()[1])
        assert proc.stdout.readline().strip() == "WRITING"     # 300 more queued after the flush
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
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
