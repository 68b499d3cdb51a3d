"""A real simulated run's log: every channel decodes in mcap's indexed reader, perception re-runs from it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from foxglove_rules import foxglove_accepts
from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from ksyn_runtime.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHARED_URDF = ROOT.parent / "shared" / "models" / "inspire_hand"


class JsonFactory(DecoderFactory):
    """Plain JSON, after checking the channel's schema passes Foxglove's JSON Schema reader."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding != "json":
            return None
        foxglove_accepts(json.loads(schema.data), schema.name)
        return json.loads


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("simrun")
    code = main(["run", str(ROOT / "tasks" / "mount_bulb.yaml"), "--rate", "4", "--json", "--quiet",
                 "--log-dir", str(out)])
    assert code == 0
    return next(out.glob("*.mcap"))


@pytest.mark.slow
def test_sim_run_log_decodes_everywhere_and_draws_the_hand(sim_log):
    with open(sim_log, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[ProtobufDecoderFactory(), JsonFactory()])
        summary = reader.get_summary()
        decoded: dict[str, int] = {}
        frames: set[str] = set()
        for _schema, channel, _message, value in reader.iter_decoded_messages():
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
            if channel.topic == "/tf":
                frames.update(t.child_frame_id for t in value.transforms)
    topics = {c.topic for c in summary.channels.values()}
    assert set(decoded) == topics and all(c.schema_id for c in summary.channels.values())
    assert {"/sim/cloud", "/sim/camera/depth", "/sim/camera/color", "/sim/detections", "/ksyn/sim/hand/state",
            "/ksyn/sim/tree", "/ksyn/sim/synergy/trajectory"} <= topics
    assert decoded["/sim/cloud"] == decoded["/sim/camera/depth"]          # the view at the sensor rate
    from ksyn_runtime.recording.layout import layout_for, topics_of

    assert topics_of(layout_for("sim")) <= topics                        # the shipped layout's panels all have data
    assert decoded["/ksyn/sim/log"] >= 2                                 # the leaf events and the outcome
    assert {"camera", "marker", "tool"} <= frames
    if SHARED_URDF.is_dir() or any(ROOT.glob("plugins/*/third_party/inspire_hand")):
        assert "/robot_description" in topics and "hand/index_proximal" in frames


@pytest.mark.slow
def test_detect_from_log_reproduces_the_logged_detections(sim_log, capsys):
    assert main(["detect", "--from-log", str(sim_log), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert doc["agree"] and doc["frames"]
    frame = doc["frames"][0]
    assert "bulb" in frame["logged"] and frame["max_centroid_err_m"] <= 0.02


def test_match_detections_needs_the_same_label_within_the_tolerance():
    import numpy as np

    from ksyn_runtime.cli.cmd_perception import match_detections
    from ksyn_runtime.messages import Detection

    def det(label, x):
        return Detection(label=label, score=0.9, centroid_camera=np.array([x, 0.0, 0.6]), extent_camera=np.ones(3))

    ok = match_detections([det("bulb", 0.10)], [det("lemon", 0.10), det("bulb", 0.105)], 0.02)
    assert ok["agree"] and ok["max_centroid_err_m"] == pytest.approx(0.005)
    far = match_detections([det("bulb", 0.10)], [det("bulb", 0.2)], 0.02)
    assert not far["agree"]
    assert match_detections([det("bulb", 0.1)], [det("lemon", 0.1)], 0.02) == {
        "logged": ["bulb"], "rerun": ["lemon"], "max_centroid_err_m": None, "agree": False}


def test_detect_from_log_refuses_bad_input(tmp_path, capsys):
    assert main(["detect", "--from-log", str(tmp_path / "none.mcap")]) == 2
    assert main(["detect"]) == 2
    assert "needs FILE" in capsys.readouterr().err


@pytest.mark.slow
def test_a_sigkilled_sim_run_leaves_a_log_whose_prefix_decodes(tmp_path):
    """SIGKILL `ksyn run` once its log has clouds in it: the prefix has whole clouds and hand states."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from ksyn_runtime.messages import Cloud, HandState
    from ksyn_runtime.recording import iter_bus, summarize

    proc = subprocess.Popen([sys.executable, "-m", "ksyn_runtime", "run", str(ROOT / "tasks" / "mount_bulb.yaml"),
                             "--quiet", "--log-dir", str(tmp_path)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            logs = list(tmp_path.glob("*.mcap"))
            if logs and logs[0].stat().st_size > 600_000:      # a few clouds and many hand states flushed
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the run ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    (log,) = tmp_path.glob("*.mcap")
    info = summarize(log)
    assert info["truncated"] and info["messages"] > 0
    samples = list(iter_bus(log))
    clouds = [s.value for s in samples if isinstance(s.value, Cloud)]
    states = [s.value for s in samples if isinstance(s.value, HandState)]
    assert clouds and clouds[0].points.shape == (640 * 480, 3) and len(states) > 10
    assert main(["log", "info", str(log)]) == 0
