"""The bus in one process: open_cell with fake backends, clients <-> nodes, bad payloads, safe shutdown."""

from __future__ import annotations

import json
import socket
import threading
import time

import bus_fakes
import numpy as np
import pytest
import zenoh
from ksyn_inspire.spec import SPEC as hm

from ksyn_runtime import codec
from ksyn_runtime.bus import RemoteError, key, open_cell, serve
from ksyn_runtime.bus.session import acquire_session, config_dict, release_session
from ksyn_runtime.cellconfig import parse_cell
from ksyn_runtime.errors import BusError, UserInputError
from ksyn_runtime.messages import ArmGoal, DetectResult, HandCommand, HandGoal, Pose, SynergyTrajectory
from ksyn_runtime.registry import get_plugin_manager


@pytest.fixture
def registry():
    return get_plugin_manager(extra_plugins=[("fake", bus_fakes.make_plugin())], autoload=False)


def wait_for(predicate, timeout_s: float = 3.0):
    """Poll `predicate` until it is truthy (returns its value) or fail after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"condition not met within {timeout_s} s")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_default_zenoh_config_has_no_sockets_and_no_scouting():
    conf = config_dict({})
    assert conf["listen/endpoints"] == [] and conf["connect/endpoints"] == []
    assert conf["scouting/multicast/enabled"] is False and conf["scouting/gossip/enabled"] is False
    assert conf["mode"] == "peer"
    assert config_dict({}, listen="tcp/127.0.0.1:7447")["mode"] == "router"
    assert config_dict({}, connect=["tcp/127.0.0.1:7447"])["mode"] == "client"
    twice = config_dict({}, listen=["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.1:7448"] * 2)
    assert twice["listen/endpoints"] == ["tcp/127.0.0.1:7447"] and twice["connect/endpoints"] == ["tcp/127.0.0.1:7448"]


@pytest.mark.parametrize("endpoint, match", [
    ("tcp/10.0.0.5:7447", "only loopback"), ("tcp/0.0.0.0:7447", "only loopback"), ("127.0.0.1:7447", "expected e.g."),
    ("tcp/127.0.0.1", "host:port"),
])
def test_non_loopback_or_malformed_endpoints_are_refused(endpoint, match):
    with pytest.raises(UserInputError, match=match):
        config_dict({}, connect=endpoint)
    with pytest.raises(UserInputError, match="needs --security"):      # an allow alone is not enough
        config_dict({"allow_remote_hosts": True}, connect="tcp/10.0.0.5:7447")


def test_one_session_per_process():
    """A second user with the same settings shares the session; other settings are refused."""
    a = acquire_session({})
    try:
        assert acquire_session({}) is a
        release_session()
        with pytest.raises(BusError, match="one session per process"):
            acquire_session({}, listen=f"tcp/127.0.0.1:{free_port()}")
    finally:
        release_session()


def test_flow_detect_plan_follow_move_through_clients(registry):
    """detect -> plan grasp -> hand follow (ack) -> state; arm move; tree published; all over the bus."""
    cfg = parse_cell(bus_fakes.fake_cell_yaml())
    seen_tree = []
    with open_cell(cfg, registry=registry) as cell:
        assert cell.name == "t" and set(cell.local) == {"sensor", "perception", "synergy", "hand", "arm"}
        sub = cell.session.declare_subscriber(key("t", "tree"), lambda s: seen_tree.append(codec.decode(s.payload.to_bytes())))
        pending = cell.perception.detect("bulb", timeout_s=3.0)
        result = pending.result()
        assert pending.done() and isinstance(result, DetectResult)
        det = result.detections[0]
        assert det.label == "bulb" and det.centroid_camera[2] > 0.5          # fake: mean of a cloud with z >= 0.5
        plan = cell.synergy.plan_grasp({"end_point": [-0.18, 0.21], "label": det.label}).result()
        assert isinstance(plan, SynergyTrajectory) and plan.primitive == "tripod"
        np.testing.assert_allclose(plan.mean[-1], [-0.18, 0.21])
        manip = cell.synergy.plan_manipulation({"end_point": [-0.05, 0.37], "primitive": "rotation"}).result()
        assert manip.primitive == "rotation"
        ack = cell.hand.follow(HandGoal(joint_names=hm.joint_names, goal_id="g1", t_s=plan.t, position_rad=plan.theta)).result()
        assert ack == {"ok": True, "goal_id": "g1"}
        state = wait_for(lambda: (s := cell.hand.state()) is not None and s.goal_id == "g1" and s)
        assert 0 <= cell.hand.state_age_s() < 5.0
        np.testing.assert_allclose(state.position_rad, plan.theta[-1])
        assert state.grip_force_n == pytest.approx(2.38)
        cell.hand.command(HandCommand(mode="position", joint_names=hm.joint_names, position_rad=np.full(6, 0.3)))
        wait_for(lambda: np.allclose(cell.hand.state().position_rad, 0.3))
        goal = ArmGoal(goal_id="a1", pose=Pose(position_m=np.array([0.4, 0.1, 0.3])))
        assert cell.arm.move(goal).result()["goal_id"] == "a1"
        arm = wait_for(lambda: (s := cell.arm.state()) is not None and s.goal_id == "a1" and s)
        np.testing.assert_allclose(arm.pose.position_m, [0.4, 0.1, 0.3])
        cell.publish_tree({"name": "root", "status": "RUNNING", "tick": 1})
        wait_for(lambda: seen_tree)
        assert seen_tree[0]["tick"] == 1
        sub.undeclare()
    hand = bus_fakes.CREATED["hand"]
    assert "stop" in hand.calls and hand.calls[-1] == "disconnect"
    assert hand.calls.index("stop", hand.calls.index("command:position")) < hand.calls.index("disconnect")
    assert not any(b.connected for b in bus_fakes.CREATED.values())


def test_remote_errors_and_timeouts_raise_bus_errors(registry):
    with open_cell(parse_cell(bus_fakes.fake_cell_yaml()), registry=registry) as cell:
        with pytest.raises(RemoteError, match="exploded on purpose") as err:
            cell.perception.detect("explode", timeout_s=2.0).result()
        assert err.value.remote_type == "RuntimeError"
        bad = cell.hand.follow(HandGoal(joint_names=hm.joint_names, goal_id="g", t_s=np.zeros(1), position_rad=np.full((1, 6), np.nan)))
        with pytest.raises(RemoteError, match="non-finite"):
            bad.result()
        assert cell.nodes["perception"].stats.errors == 1
        cell.nodes["perception"].close()
        with pytest.raises(BusError, match=r"no reply from ksyn/t/perception/detect within 0\.8 s"):
            cell.perception.detect("bulb", timeout_s=0.3).result()      # zenoh's own timeout ended it
        p = cell.synergy.plan_grasp({"end_point": [0.0, 0.0]})
        p.cancel()
        assert p.done()
        with pytest.raises(BusError, match="cancelled"):
            p.result()


def test_malformed_payloads_are_dropped_counted_and_the_nodes_keep_working(registry):
    with open_cell(parse_cell(bus_fakes.fake_cell_yaml()), registry=registry) as cell:
        s = cell.session
        s.put(key("t", "hand", "command"), b"garbage")
        s.put(key("t", "hand", "command"), codec.encode({"not": "a command"}))
        replies = list(s.get(key("t", "hand", "goal"), payload=b"\x00\x01", timeout=2.0))
        assert replies and replies[0].err is not None
        assert "CodecError" in codec.decode(replies[0].err.payload.to_bytes())["error"]
        hand_stats = cell.nodes["hand"].stats
        wait_for(lambda: hand_stats.malformed == 3)
        logs = []
        sub = s.declare_subscriber(key("t", "log"), lambda smp: logs.append(codec.decode(smp.payload.to_bytes())))
        cell.nodes["sensor"].close()                         # no more real clouds ...
        cell.nodes["perception"].close()
        # ... so a perception node of our own sees only a garbage cloud
        node = serve(bus_fakes.FakePerception(), "perception", s, "t")
        s.put(key("t", "sensor", "cloud"), b"KSYN\x01\xff\xff\xff\xff")
        with pytest.raises(BusError):
            cell.perception.detect("bulb", timeout_s=0.4).result()
        assert node.stats.malformed >= 1
        node.close()
        wait_for(lambda: any("malformed" in m["message"] for m in logs))
        sub.undeclare()
        cell.hand.command(HandCommand(mode="open"))          # still serving after all that
        wait_for(lambda: "command:open" in bus_fakes.CREATED["hand"].calls)
        assert cell.hand.follow(HandGoal(joint_names=hm.joint_names, goal_id="ok", t_s=np.zeros(1), position_rad=np.zeros((1, 6)))).result()["ok"]


def test_hand_node_never_feeds_the_watchdog_itself_and_stop_calls_stop(registry):
    with open_cell(parse_cell(bus_fakes.fake_cell_yaml()), registry=registry) as cell:
        hand = bus_fakes.CREATED["hand"]
        wait_for(lambda: cell.hand.states_received > 10)     # ~0.1 s of state at 100 Hz
        time.sleep(0.2)
        assert hand.calls == ["connect"]                     # no heartbeat, no command on its own
        cell.hand.stop()
        wait_for(lambda: "stop" in hand.calls)


def test_node_rates_follow_the_cell(registry):
    """Each node runs at its kind's rate_hz from the cell (the hand's default 100 Hz, >= 50)."""
    cfg = parse_cell(bus_fakes.fake_cell_yaml(), ["hand.rate_hz=250", "arm.rate_hz=20"])
    with open_cell(cfg, registry=registry) as cell:
        assert cell.nodes["hand"].rate_hz == 250 and cell.nodes["arm"].rate_hz == 20
        assert cell.nodes["sensor"].rate_hz == 20                     # fake_cell_yaml's sensor rate
        n0 = cell.hand.states_received
        wait_for(lambda: cell.hand.states_received >= n0 + 20)
    assert parse_cell(bus_fakes.fake_cell_yaml().replace("hand: {plugin: fake, rate_hz: 100}",
                                                         "hand: {plugin: fake}")).backends["hand"].rate_hz == 100


def test_remote_kind_served_by_another_session_is_used_and_a_missing_one_is_named(registry):
    """With connect=EP, kinds with a live server are not created locally; remote: true without one fails."""
    port = free_port()
    conf = zenoh.Config()
    for path, value in config_dict({}, listen=f"tcp/127.0.0.1:{port}").items():
        conf.insert_json5(path, json.dumps(value))
    other = zenoh.open(conf)                               # stands for another process
    try:
        remote_hand = bus_fakes.FakeHand()
        remote_hand.connect()
        node = serve(remote_hand, "hand", other, "t", rate_hz=100)
        cfg = parse_cell(bus_fakes.fake_cell_yaml(), ["hand.remote=true"])
        with open_cell(cfg, registry=registry, connect=f"tcp/127.0.0.1:{port}") as cell:
            assert cell.remote == ["hand"] and "hand" not in cell.local
            ack = cell.hand.follow(HandGoal(joint_names=hm.joint_names, goal_id="r1", t_s=np.zeros(1), position_rad=np.full((1, 6), 0.4))).result()
            assert ack["goal_id"] == "r1"
            wait_for(lambda: (s := cell.hand.state()) is not None and s.goal_id == "r1")
            assert remote_hand.calls[-1] == "follow:r1"
        wait_for(lambda: "stop" in remote_hand.calls)       # closing the cell stops the remote hand too
        node.close()
        cfg = parse_cell(bus_fakes.fake_cell_yaml(), ["arm.remote=true", "zenoh.query_timeout_s=1.0"])
        with pytest.raises(BusError, match="no live server for arm"):
            with open_cell(cfg, registry=registry, connect=f"tcp/127.0.0.1:{port}"):
                pass
    finally:
        other.close()


def test_callbacks_do_not_block_while_a_backend_is_slow(registry):
    """A detect that takes 0.5 s does not stop hand state from flowing (work is off the zenoh threads)."""
    with open_cell(parse_cell(bus_fakes.fake_cell_yaml()), registry=registry) as cell:
        perception = bus_fakes.CREATED["perception"]
        original = perception.detect
        gate = threading.Event()

        def slow(cloud, label=None):
            gate.wait(2.0)
            return original(cloud, label)

        perception.detect = slow
        pending = cell.perception.detect("bulb", timeout_s=3.0)
        n0 = cell.hand.states_received
        wait_for(lambda: cell.hand.states_received >= n0 + 5)
        assert not pending.done()
        gate.set()
        assert pending.result().detections[0].label == "bulb"


def test_bench_bus_reports_ratios(capsys):
    """`ksyn bench bus` runs and reports both ratios (no timing asserted: the numbers are for reading)."""
    from ksyn_runtime.cli import main

    assert main(["bench", "bus", "--repeat", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"codec_ratio", "query_ratio", "codec_cloud_ms", "query_rtt_us"} <= set(out)
    assert all(out[k] > 0 for k in ("codec_ratio", "query_ratio"))
    assert main(["bench", "bus", "--repeat", "1"]) == 2


def test_a_link_that_is_refused_or_unanswered_says_why_in_one_line_without_zenohs_source_path():
    """A TLS router refuses a plain-tcp client (or one of another CA) by silence: zenoh says only 'Timeout!'."""
    import socket

    from ksyn_runtime.bus.session import acquire_session
    from ksyn_runtime.errors import BusError

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(BusError) as err:
        acquire_session({"connect_timeout_s": 0.3}, connect=f"tcp/127.0.0.1:{port}")
    text = str(err.value)
    assert "\n" not in text and ".rs:" not in text and "cargo" not in text
    assert f"tcp/127.0.0.1:{port}" in text and "within 0.3 s" in text and "--security" in text


def test_a_cancelled_query_raises_even_if_its_reply_had_come():
    """A fast local node may answer before the caller cancels; what the caller gave up is not handed out."""
    from types import SimpleNamespace

    from ksyn_runtime.bus.clients import Pending

    answered = Pending("ksyn/t/synergy/plan", dict, 1.0)
    payload = SimpleNamespace(to_bytes=lambda: codec.encode({"ok": True}))
    answered._on_reply(SimpleNamespace(ok=SimpleNamespace(payload=payload), err=None))
    answered._on_done()
    assert answered.done()
    answered.cancel()
    with pytest.raises(BusError, match="cancelled"):
        answered.result()
    waiting = Pending("ksyn/t/synergy/plan", dict, 1.0)
    waiting.cancel()
    with pytest.raises(BusError, match="cancelled"):
        waiting.result()
    waiting._on_reply(SimpleNamespace(ok=SimpleNamespace(payload=payload), err=None))   # late: ignored
    with pytest.raises(BusError, match="cancelled"):
        waiting.result()
