"""The live tree monitor: state from bus values, a log's timeline, the web server, read-only, loopback only."""

from __future__ import annotations

import json
import socket
import urllib.request

import bus_fakes
import numpy as np
import pytest

from ksyn_runtime import codec
from ksyn_runtime.cellconfig import parse_cell
from ksyn_runtime.cli import main as ksyn_main
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import HandState
from ksyn_runtime.monitor import BusFeed, MonitorServer, MonitorState, Timeline, parse_address
from ksyn_runtime.monitor.state import MAX_EVENTS, PLOT_WINDOW_S, clean_snapshot, running_skill

pytest.importorskip("starlette", reason="the monitor needs the [monitor] extra (starlette, uvicorn)")

NAMES = ["root", "open", "find", "grasp"]
JOINTS = ("little", "ring", "middle", "index", "thumb_bend", "thumb_rotation")
KINDS = ["sequence", "open_hand", "detect", "synergy_grasp"]


def snap(tick: int, statuses: list[str], feedback: str = "", board: dict | None = None) -> dict:
    return {"task": "demo", "tick": tick, "t_s": tick * 0.02, "status": statuses[0],
            "nodes": [{"name": n, "kind": k, "parent": -1 if i == 0 else 0, "status": s, "feedback": feedback}
                      for i, (n, k, s) in enumerate(zip(NAMES, KINDS, statuses, strict=True))],
            "blackboard": board or {}}


RUN = [["RUNNING", "RUNNING", "INVALID", "INVALID"],
       ["RUNNING", "SUCCESS", "RUNNING", "INVALID"],
       ["RUNNING", "SUCCESS", "SUCCESS", "RUNNING"],
       ["SUCCESS", "SUCCESS", "SUCCESS", "SUCCESS"]]


def hand(i: int, grip: float) -> HandState:
    q = np.full(6, 0.1 * i)
    return HandState(stamp_s=i * 0.01, position_rad=q, target_rad=q, force_n=np.zeros(6), current_a=np.zeros(6),
                     finger_status=["idle"] * 6, grip_force_n=grip, joint_names=JOINTS)


def test_state_follows_the_tree_and_logs_each_leaf_transition_once():
    state = MonitorState()
    for i, statuses in enumerate(RUN):
        state.on_value("tree", snap(i + 1, statuses, "working", {"detection": "Detection(label='bulb')"}), 10.0 + i)
        state.on_value("tree", snap(i + 1, statuses, "working"), 10.0 + i + 0.5)      # no change: no event
    messages = [e["message"] for e in state.events]
    assert messages == ["> open [open_hand]", "+ open: working", "> find [detect]", "+ find: working",
                        "> grasp [synergy_grasp]", "+ grasp: working"]
    assert [e["t_s"] for e in state.events] == [0.0, 1.0, 1.0, 2.0, 2.0, 3.0]
    version, text = state.current()
    out = json.loads(text)
    assert out["tree"]["status"] == "SUCCESS" and out["running"] is None
    assert [n["status"] for n in out["tree"]["nodes"]] == RUN[-1]
    assert state.current() == (version, text)                   # built once per change
    state.on_value("hand/state", hand(1, 2.5), 20.0)
    assert state.current()[0] == version + 1


def test_the_runners_leaf_event_lines_are_not_shown_twice():
    """Leaf events come from the snapshots; the runner's copies on the log (node `tree`) are skipped."""
    state = MonitorState()
    state.on_value("tree", snap(1, RUN[0]), 1.0)
    state.on_value("log", {"stamp_s": 1.0, "level": "info", "node": "tree", "message": "> open [open_hand]"}, 1.0)
    state.on_value("log", {"stamp_s": 1.1, "level": "warning", "node": "sim/hand", "message": "slow"}, 1.1)
    assert [(e["node"], e["message"]) for e in state.events] == [("tree", "> open [open_hand]"),
                                                                  ("sim/hand", "slow")]


def test_running_skill_is_the_deepest_running_leaf():
    s = clean_snapshot(snap(2, RUN[1], "looking"))
    assert running_skill(s) == {"name": "find", "kind": "detect", "feedback": "looking"}
    assert running_skill(clean_snapshot(snap(4, RUN[3]))) is None


def test_snapshots_are_checked_and_bounded():
    assert clean_snapshot({"nodes": "x"}) is None and clean_snapshot([1]) is None
    bad = snap(1, RUN[0], "x" * 5000)
    bad["nodes"][1]["status"] = "EXPLODED"
    s = clean_snapshot(bad)
    assert s["nodes"][1]["status"] == "INVALID" and len(s["nodes"][1]["feedback"]) == 300


def test_plot_keeps_a_bounded_window_and_events_are_capped():
    state = MonitorState()
    for i in range(2000):                      # 20 s of hand state at 100 Hz
        state.on_value("hand/state", hand(i, 0.01 * i), i * 0.01)
    rows = json.loads(state.current()[1])["plot"]
    assert rows[-1][0] == pytest.approx(19.99) and rows[-1][1] == pytest.approx(19.99)
    assert rows[0][0] >= 19.99 - PLOT_WINDOW_S and 200 <= len(rows) <= 251      # at most 25 Hz over 10 s
    assert min(np.diff([r[0] for r in rows])) >= 0.04 - 1e-9
    assert rows[-1][2:] == pytest.approx([199.9] * 6)
    for i in range(MAX_EVENTS + 50):
        state.on_value("log", {"stamp_s": 0.0, "level": "info", "node": "n", "message": f"m{i}"}, 30.0)
    events = json.loads(state.current()[1])["events"]
    assert len(events) == MAX_EVENTS and events[-1]["message"] == f"m{MAX_EVENTS + 49}"


@pytest.mark.parametrize("text,expected", [("127.0.0.1:8080", ("127.0.0.1", 8080)), ("localhost:0", ("localhost", 0)),
                                           ("[::1]:9000", ("::1", 9000)), ("127.0.0.5:1", ("127.0.0.5", 1))])
def test_loopback_addresses_are_accepted(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["0.0.0.0:8080", "192.168.1.10:80", "[::]:80"])
def test_other_addresses_need_the_explicit_flag(text):
    with pytest.raises(UserInputError, match="--allow-remote-http"):
        parse_address(text)
    assert parse_address(text, allow_remote=True)[1] in (80, 8080)


@pytest.mark.parametrize("text", ["8080", "127.0.0.1:", "127.0.0.1:99999", "example.com:80", ":80"])
def test_malformed_addresses_are_user_errors(text):
    with pytest.raises(UserInputError):
        parse_address(text)


def test_cli_refuses_a_remote_bind_and_a_missing_log(capsys, tmp_path):
    assert ksyn_main(["monitor", "--connect", "tcp/127.0.0.1:1", "--http", "0.0.0.0:8080"]) == 2
    assert "loopback only" in capsys.readouterr().err
    assert ksyn_main(["monitor", "--log", str(tmp_path / "none.mcap")]) == 2
    assert "no such log file" in capsys.readouterr().err
    assert ksyn_main(["run", "tasks/mount_bulb.yaml", "--monitor", "10.0.0.1:8080", "--log-dir", str(tmp_path)]) == 2
    assert "--allow-remote-http" in capsys.readouterr().err


class OnlySubscribes:
    """A session that fails the test on anything but declaring subscribers."""

    def __init__(self) -> None:
        self.keys: list[str] = []
        self.callbacks: list = []

    def declare_subscriber(self, key_expr, handler):
        self.keys.append(str(key_expr))
        self.callbacks.append(handler)
        return self

    def undeclare(self) -> None:
        pass

    def __getattr__(self, name):
        raise AssertionError(f"the monitor must not use session.{name}")


class Sample:
    def __init__(self, key_expr: str, payload: bytes) -> None:
        self.key_expr = key_expr
        self.payload = type("P", (), {"to_bytes": lambda _self: payload})()


def test_bus_feed_only_subscribes_and_decodes_what_it_shows():
    session, state = OnlySubscribes(), MonitorState()
    feed = BusFeed(state, "sim").attach(session)
    assert session.keys == ["ksyn/sim/tree", "ksyn/sim/hand/state", "ksyn/sim/log"]
    cb = session.callbacks[0]
    cb(Sample("ksyn/sim/tree", codec.encode(snap(1, RUN[1]))))
    cb(Sample("ksyn/sim/hand/state", codec.encode(hand(3, 1.5))))
    cb(Sample("ksyn/sim/tree", b"garbage"))
    cb(Sample("ksyn/sim/hand/goal", codec.encode({"x": 1})))       # not shown: ignored
    out = json.loads(state.current()[1])
    assert out["cell"] == "sim" and out["running"]["name"] == "find"
    assert out["hand"]["grip_force_n"] == 1.5 and out["hand"]["position_rad"] == pytest.approx([0.3] * 6)
    assert feed.errors == 1 and state.samples == 2
    feed.close()


def _log(tmp_path):
    from ksyn_runtime.recording import Recorder

    rec = Recorder(tmp_path / "run.mcap", parse_cell(bus_fakes.fake_cell_yaml()))
    t0 = 1_000_000_000_000
    for i, statuses in enumerate(RUN):                       # a snapshot every second
        rec.record("ksyn/t/tree", codec.encode(snap(i + 1, statuses, f"step {i}")), t_ns=t0 + i * 1_000_000_000)
    for i in range(31):                                      # hand state at 10 Hz, grip = t
        rec.record("ksyn/t/hand/state", codec.encode(hand(i, 0.1 * i)), t_ns=t0 + i * 100_000_000)
    rec.record("ksyn/t/log", codec.encode({"stamp_s": 0.0, "level": "warning", "node": "x", "message": "slow"}),
               t_ns=t0 + 1_500_000_000)
    rec.close({"status": "SUCCESS"})
    return tmp_path / "run.mcap"


def test_a_logs_timeline_gives_the_state_at_any_time(tmp_path):
    tl = Timeline.load(_log(tmp_path))
    assert tl.cell == "t" and tl.duration_s == pytest.approx(3.0)
    at = tl.state_at(1.7)
    assert [n["status"] for n in at["tree"]["nodes"]] == RUN[1] and at["running"]["name"] == "find"
    assert at["hand"]["grip_force_n"] == pytest.approx(1.7) and at["plot"][-1][0] == pytest.approx(1.7)
    assert [e["message"] for e in at["events"]][-1] == "slow"
    assert tl.state_at(0.0)["tree"]["tick"] == 1 and tl.state_at(99.0)["tree"]["status"] == "SUCCESS"
    assert tl.state_at(-5.0)["t_s"] == 0.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _first_event(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=10) as resp:
        assert resp.headers["content-type"].startswith("text/event-stream")
        for raw in resp:
            line = raw.decode().strip()
            if line.startswith("data: "):
                return json.loads(line[6:])
    raise AssertionError("no event")


def test_server_gives_every_browser_the_current_state_at_once():
    state = MonitorState("live", "test")
    state.on_value("tree", snap(2, RUN[1], "looking"), 0.0)
    server = MonitorServer("127.0.0.1", 0, state=state).start()
    try:
        assert server.port > 0
        page = urllib.request.urlopen(server.url, timeout=10).read().decode()
        assert '<script src="/static/monitor.js">' in page and "http" not in page.split("<body", 1)[1]
        js = urllib.request.urlopen(server.url + "static/monitor.js", timeout=10).read().decode()
        assert "data-node" not in js and "dataset.node" in js and "EventSource" in js
        a, b = _first_event(server.url + "api/stream"), _first_event(server.url + "api/stream")
        assert a == b and a["running"]["name"] == "find"
        with urllib.request.urlopen(server.url + "api/state", timeout=10) as resp:
            assert json.loads(resp.read())["tree"]["tick"] == 2
    finally:
        server.stop()


def test_server_of_a_log_answers_the_slider(tmp_path):
    server = MonitorServer("127.0.0.1", 0, timeline=Timeline.load(_log(tmp_path))).start()
    try:
        got = json.loads(urllib.request.urlopen(server.url + "api/state?t=2.5", timeout=10).read())
        assert got["mode"] == "log" and [n["status"] for n in got["tree"]["nodes"]] == RUN[2]
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(server.url + "api/state?t=abc", timeout=10)
    finally:
        server.stop()


def test_a_busy_port_is_a_user_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(UserInputError, match="could not listen"):
            MonitorServer("127.0.0.1", s.getsockname()[1], state=MonitorState()).start()


def test_monitor_connect_serves_a_cell_published_by_another_process(tmp_path):
    """`ksyn monitor --connect EP` in its own process shows what this process publishes on the bus."""
    import subprocess
    import sys
    import time

    import zenoh

    from ksyn_runtime.bus.session import make_config

    ep, port = f"tcp/127.0.0.1:{_free_port()}", _free_port()
    session = zenoh.open(make_config({}, listen=ep))
    proc = subprocess.Popen([sys.executable, "-m", "ksyn_runtime", "monitor", "--connect", ep, "--http",
                             f"127.0.0.1:{port}", "--cell", "t", "--for-s", "60", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = json.loads(proc.stdout.readline())
        assert ready == {"status": "READY", "url": f"http://127.0.0.1:{port}/", "live": None}
        got = None
        for i in range(200):
            session.put("ksyn/t/tree", codec.encode(snap(i + 1, RUN[1], "looking")))
            session.put("ksyn/other/tree", codec.encode(snap(i + 1, RUN[3])))          # another cell: not shown
            got = json.loads(urllib.request.urlopen(ready["url"] + "api/state", timeout=5).read())
            if got["tree"] is not None:
                break
            time.sleep(0.05)
        assert got["cell"] == "t" and got["running"]["name"] == "find"
        assert [n["status"] for n in got["tree"]["nodes"]] == RUN[1]
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        session.close()
    assert proc.returncode == 0


def test_the_relay_streams_a_cell_without_writing_a_file(tmp_path, monkeypatch):
    """`ksyn monitor --connect EP --live-port P`: a file-less recorder, only subscribing, serving 127.0.0.1."""
    from ksyn_runtime.monitor.live import start_relay

    monkeypatch.chdir(tmp_path)
    session = OnlySubscribes()
    with pytest.raises(UserInputError, match="--cell"):
        start_relay(session, None, 0)
    relay = start_relay(session, "t", 0)
    try:
        assert session.keys == ["ksyn/t/**"] and relay.port > 0
        socket.create_connection(("127.0.0.1", relay.port), timeout=5).close()
        relay.recorder.record("ksyn/t/tree", codec.encode(snap(1, RUN[0])))
        assert relay.recorder.flush()
        assert relay.recorder.counts == {"/ksyn/t/tree": 1}
    finally:
        relay.close()
    assert list(tmp_path.iterdir()) == []


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_leaf = st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=400)
_node = st.dictionaries(st.sampled_from(["name", "kind", "parent", "status", "feedback"]),
                        _leaf | st.sampled_from(["RUNNING", "SUCCESS"]), max_size=5)
_snapshot = st.fixed_dictionaries({}, optional={
    "task": _leaf, "tick": st.integers(-5, 10**6) | _leaf, "t_s": st.floats() | _leaf, "status": _leaf,
    "nodes": st.lists(_node | _leaf, max_size=6) | _leaf,
    "blackboard": st.dictionaries(st.text(max_size=5), _leaf, max_size=4) | _leaf})


@settings(max_examples=150, deadline=None)
@given(_snapshot)
def test_any_bus_value_on_the_tree_key_is_refused_or_bounded(value):
    """Whatever arrives on `ksyn/<cell>/tree`, the state neither raises nor grows past its bounds."""
    state = MonitorState()
    try:
        state.on_value("tree", value, 0.0)
    except (TypeError, ValueError, OverflowError):
        pytest.fail("the monitor must not raise on a malformed snapshot")
    text = state.current()[1]
    snap = json.loads(text)["tree"]
    if snap is not None:
        assert all(len(n["feedback"]) <= 300 and n["status"] in ("INVALID", "RUNNING", "SUCCESS", "FAILURE")
                   for n in snap["nodes"])


def test_a_client_that_never_finishes_its_handshake_does_not_hold_the_live_view_open(tmp_path, monkeypatch):
    """A slowloris on the Foxglove port: the SDK's `stop()` waits for it forever, the run must not."""
    import threading
    import time

    from ksyn_runtime.monitor.live import start_relay
    from ksyn_runtime.recording import channels

    monkeypatch.setattr(channels, "LIVE_STOP_WAIT_S", 0.5, raising=False)
    monkeypatch.chdir(tmp_path)
    relay = start_relay(OnlySubscribes(), "t", 0)
    slow = socket.create_connection(("127.0.0.1", relay.port), timeout=5)
    try:
        slow.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n")       # and never the blank line
        time.sleep(0.2)
        closer = threading.Thread(target=relay.close, daemon=True)
        closer.start()
        closer.join(10.0)
        assert not closer.is_alive()
    finally:
        slow.close()


def _status_for_host(url: str, host: str) -> int:
    req = urllib.request.Request(url, headers={"Host": host})
    try:
        with urllib.request.urlopen(req, timeout=10) as resp:
            return resp.status
    except urllib.error.HTTPError as exc:
        return exc.code


def test_a_loopback_page_answers_only_to_loopback_host_names():
    """DNS rebinding: a page of evil.example whose name now resolves to 127.0.0.1 must not read the cell."""
    state = MonitorState("live", "test")
    state.on_value("tree", snap(2, RUN[1], "looking"), 0.0)
    server = MonitorServer("127.0.0.1", 0, state=state).start()
    try:
        api = server.url + "api/state"
        for host in (f"127.0.0.1:{server.port}", f"localhost:{server.port}", "localhost", f"[::1]:{server.port}"):
            assert _status_for_host(api, host) == 200, host
        for host in (f"evil.example:{server.port}", "evil.example", f"127.0.0.1.evil.example:{server.port}"):
            assert _status_for_host(api, host) == 400, host
            assert _status_for_host(server.url + "api/stream", host) == 400, host
    finally:
        server.stop()
    from ksyn_runtime.monitor.server import allowed_hosts

    # bound elsewhere (only with --allow-remote-http) the user serves other names on purpose
    assert allowed_hosts("0.0.0.0") == allowed_hosts("192.168.1.5") == ["*"]
    assert "evil.example" not in allowed_hosts("::1") and "[::1]" in allowed_hosts("::1")
