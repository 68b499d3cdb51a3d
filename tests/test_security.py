"""The authenticated bus: certificates, TLS-only links, zenoh access control by role, endpoint checks.

Every session here is on 127.0.0.1 with scouting off. The spoofing tests open several raw zenoh
sessions in this process (the one-session rule is ksyn's, not zenoh's): a served sim hand on a
router with the `hand` certificate, and clients with the `runner`, `monitor` and `operator` ones.
"""

from __future__ import annotations

import json
import re
import socket
import stat
import time
from pathlib import Path

import numpy as np
import pytest

from ksyn_runtime import codec
from ksyn_runtime.bus.security import (
    ACCESS,
    ACTIONS,
    ROLES,
    Security,
    access_control,
    access_table_markdown,
    init_dir,
)
from ksyn_runtime.bus.session import config_dict, make_config
from ksyn_runtime.cli import main
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import HandCommand, HandGoal, HandState

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("certs")
    init_dir(d)
    return d


# -- certificates ----------------------------------------------------------------------------------
def test_init_writes_a_ca_and_one_certificate_per_role_with_private_keys(certs):
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    ca = x509.load_pem_x509_certificate((certs / "ca.pem").read_bytes())
    for role in ROLES:
        cert = x509.load_pem_x509_certificate((certs / f"{role}.pem").read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == role
        ca.public_key().verify(cert.signature, cert.tbs_certificate_bytes, ec.ECDSA(cert.signature_hash_algorithm))
        sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert sans.get_values_for_type(x509.DNSName) == ["localhost"]
        assert [str(ip) for ip in sans.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
        assert stat.S_IMODE((certs / f"{role}.key").stat().st_mode) == 0o600
    assert stat.S_IMODE((certs / "ca.key").stat().st_mode) == 0o600


def test_security_init_cli_refuses_overwrite_and_unknown_roles(tmp_path, capsys):
    d = tmp_path / "c"
    assert main(["security", "init", str(d), "--roles", "runner,monitor"]) == 0
    assert sorted(p.name for p in d.iterdir()) == ["ca.key", "ca.pem", "monitor.key", "monitor.pem",
                                                   "runner.key", "runner.pem"]
    ca = (d / "ca.pem").read_bytes()
    assert main(["security", "init", str(d), "--roles", "hand"]) == 0       # joins the same CA
    assert (d / "ca.pem").read_bytes() == ca
    assert main(["security", "init", str(d), "--roles", "runner"]) == 2
    assert main(["security", "init", str(d), "--roles", "boss"]) == 2
    err = capsys.readouterr().err
    assert "runner.pem exists (use --force" in err and "unknown role 'boss'" in err


def test_extra_hosts_join_the_subject_alternative_names(tmp_path):
    from cryptography import x509

    init_dir(tmp_path, ("hand",), hosts=("10.0.0.7", "cell-pc.lab"))
    cert = x509.load_pem_x509_certificate((tmp_path / "hand.pem").read_bytes())
    sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert sans.get_values_for_type(x509.DNSName) == ["localhost", "cell-pc.lab"]
    assert [str(ip) for ip in sans.get_values_for_type(x509.IPAddress)] == ["127.0.0.1", "10.0.0.7"]
    with pytest.raises(UserInputError, match="neither an IP address nor a host name"):
        init_dir(tmp_path / "x", ("hand",), hosts=("bad host!",))


def test_a_missing_certificate_is_a_clear_error(tmp_path):
    init_dir(tmp_path, ("runner",))
    with pytest.raises(UserInputError, match=r"hand\.pem not found .*ksyn security init"):
        Security(str(tmp_path), "hand").check()


# -- endpoint checks on the merged configuration ---------------------------------------------------
def test_with_security_every_endpoint_is_tls_and_access_control_is_on_for_a_listener(certs):
    sec = Security(str(certs), "hand")
    with pytest.raises(UserInputError, match="with --security every link is TLS; use tls/127.0.0.1:7447"):
        config_dict({}, listen="tcp/127.0.0.1:7447", security=sec)
    conf = config_dict({}, listen="tls/127.0.0.1:7447", security=sec)
    assert conf["transport/link/tls/enable_mtls"] is True
    assert conf["transport/link/tls/listen_certificate"] == str(certs / "hand.pem")
    assert conf["access_control"]["enabled"] is True and conf["access_control"]["default_permission"] == "deny"
    client = config_dict({}, connect="tls/127.0.0.1:7447", security=Security(str(certs), "runner"))
    assert client["access_control"] == {"enabled": False}       # the router enforces
    assert client["transport/link/tls/connect_certificate"] == str(certs / "runner.pem")


@pytest.mark.parametrize("override", [
    {"listen/endpoints": ["tcp/0.0.0.0:7447"]},
    {"listen": {"endpoints": ["tcp/0.0.0.0:7447"]}},
    {"listen/endpoints": {"router": ["tcp/10.0.0.5:7447"]}},
    {"connect/endpoints": ["tcp/192.168.1.2:7447"]},
])
def test_a_raw_zenoh_config_cannot_bind_past_the_loopback_check(override):
    with pytest.raises(UserInputError, match="only loopback hosts"):
        make_config({"config": override, "allow_remote_hosts": True})


def test_a_raw_zenoh_config_cannot_weaken_tls_or_access_control(certs):
    import zenoh

    sec = Security(str(certs), "hand")
    conf = make_config({"config": {"access_control": {"enabled": False},
                                   "transport/link/tls/enable_mtls": False}},
                       listen="tls/127.0.0.1:7447", security=sec)
    assert isinstance(conf, zenoh.Config)
    assert json.loads(conf.get_json("access_control/enabled")) is True
    assert json.loads(conf.get_json("access_control/default_permission")) == "deny"
    assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True
    with pytest.raises(UserInputError, match="plugins_loading"):
        make_config({"config": {"plugins_loading/enabled": True}})


def test_remote_hosts_need_both_security_and_an_explicit_allow(certs):
    sec = Security(str(certs), "runner")
    with pytest.raises(UserInputError, match="needs --security DIR and --allow-remote"):
        config_dict({"allow_remote_hosts": True}, connect="tcp/10.0.0.5:7447")
    with pytest.raises(UserInputError, match="pass --allow-remote"):
        config_dict({}, connect="tls/10.0.0.5:7447", security=sec)
    conf = config_dict({"allow_remote_hosts": True}, connect="tls/10.0.0.5:7447", security=sec)
    assert conf["connect/endpoints"] == ["tls/10.0.0.5:7447"]


def test_serve_with_a_raw_config_for_all_interfaces_exits_2(capsys):
    argv = ["serve", "hand", "--plugin", "sim", "--listen", f"tcp/127.0.0.1:{free_port()}",
            "--set", 'zenoh.config={"listen/endpoints": ["tcp/0.0.0.0:7447"]}']
    assert main(argv) == 2
    assert "tcp/0.0.0.0:7447" in capsys.readouterr().err


def test_cell_security_dir_is_relative_to_the_cell_file(tmp_path):
    from ksyn_runtime.cellconfig import load_cell

    text = (ROOT / "tasks" / "cells" / "sim.yaml").read_text() + "security: {dir: certs}\n"
    (tmp_path / "cell.yaml").write_text(text)
    assert load_cell(tmp_path / "cell.yaml").security == {"dir": str((tmp_path / "certs").resolve())}
    (tmp_path / "bad.yaml").write_text(text.replace("security: {dir: certs}", "security: {folder: certs}"))
    with pytest.raises(UserInputError, match="security: unknown key 'folder'"):
        load_cell(tmp_path / "bad.yaml")


# -- the access table --------------------------------------------------------------------------------
def test_access_table_covers_every_role_with_known_actions():
    assert tuple(ACCESS) == ROLES
    for role, actions in ACCESS.items():
        assert set(actions) <= set(ACTIONS), role
    assert set(ACCESS["monitor"]) == {"sub", "watch"}
    assert ACCESS["operator"]["put"] == ("hand/stop", "arm/stop")
    acl = access_control()
    assert {s["cert_common_names"][0] for s in acl["subjects"]} == set(ROLES)
    assert all(r["permission"] == "allow" for r in acl["rules"])


def test_readme_shows_the_access_table_of_the_code():
    readme = (ROOT / "README.md").read_text()
    assert access_table_markdown() in readme


# -- spoofing with real sessions ---------------------------------------------------------------------
class _Seen:
    def __init__(self) -> None:
        self.states: list[HandState] = []
        self.raw: list[bytes] = []

    def __call__(self, sample) -> None:
        data = sample.payload.to_bytes()
        self.raw.append(data)
        try:
            self.states.append(codec.decode(data))
        except codec.CodecError:
            pass


def _wait(pred, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


@pytest.fixture
def secure_hand(certs):
    """A sim hand served on a TLS router with the `hand` certificate; yields (endpoint, hand, open_client)."""
    import zenoh
    from ksyn_sim.hand import SimHand

    from ksyn_runtime.bus.nodes import serve

    ep = f"tls/127.0.0.1:{free_port()}"
    router = zenoh.open(make_config({}, listen=ep, security=Security(str(certs), "hand")))
    hand = SimHand(watchdog_s=1.0)
    hand.connect()
    node = serve(hand, "hand", router, "sim")
    clients = []

    def open_client(role: str):
        s = zenoh.open(make_config({"connect_timeout_s": 5.0}, connect=ep, security=Security(str(certs), role)))
        clients.append(s)
        return s

    try:
        yield ep, hand, open_client
    finally:
        for s in clients:
            s.close()
        node.close()
        hand.disconnect()
        router.close()


def _position_goal(goal_id: str, start: np.ndarray, spec) -> HandGoal:
    end = np.where(spec.closing_mask, (spec.lower_rad + spec.upper_rad) / 2, start)
    return HandGoal(goal_id=goal_id, t_s=np.array([0.0, 0.3]), position_rad=np.stack([start, end]),
                    joint_names=spec.joint_names)


def test_monitor_cannot_spoof_state_liveliness_goals_or_commands(secure_hand):
    ep, hand, open_client = secure_hand
    spec = hand.spec
    runner, monitor = open_client("runner"), open_client("monitor")
    runner_seen, monitor_seen = _Seen(), _Seen()
    runner.declare_subscriber("ksyn/sim/hand/state", runner_seen)
    monitor.declare_subscriber("ksyn/sim/**", monitor_seen)
    assert _wait(lambda: len(runner_seen.states) > 3 and len(monitor_seen.raw) > 3)   # both may read

    # a spoofed hand/state never reaches the runner
    n = spec.n_joints
    fake = HandState(stamp_s=0.0, position_rad=np.zeros(n), target_rad=np.zeros(n), force_n=np.full(n, 99.0),
                     current_a=np.zeros(n), finger_status=["idle"] * n, fault="spoofed",
                     joint_names=spec.joint_names)
    for _ in range(5):
        monitor.put("ksyn/sim/hand/state", codec.encode(fake))
    time.sleep(0.5)
    assert not any(s.fault == "spoofed" for s in runner_seen.states)

    # a fake liveliness token of a backend is not seen
    token = monitor.liveliness().declare_token("ksyn/sim/perception/alive")
    time.sleep(0.5)
    alive = [str(r.ok.key_expr) for r in runner.liveliness().get("ksyn/sim/*/alive", timeout=2.0) if r.ok]
    assert alive == ["ksyn/sim/hand/alive"]
    token.undeclare()

    # a goal query gets no ack, and commands do not move the hand
    before = hand.state().position_rad.copy()
    replies = list(monitor.get("ksyn/sim/hand/goal", payload=codec.encode(_position_goal("evil", before, spec)),
                               timeout=1.0))
    assert [r for r in replies if r.ok is not None] == []
    target = spec.closed_limit_rad.copy()
    for _ in range(5):
        monitor.put("ksyn/sim/hand/command", codec.encode(HandCommand(mode="position", position_rad=target,
                                                                      joint_names=spec.joint_names)))
        monitor.put("ksyn/sim/hand/command", codec.encode(HandCommand(mode="heartbeat")))
    time.sleep(0.5)
    np.testing.assert_array_equal(hand.state().position_rad, before)
    assert hand.state().goal_id != "evil"

    # the runner's goal is acked and moves the hand: the same checks can fail
    replies = list(runner.get("ksyn/sim/hand/goal", payload=codec.encode(_position_goal("ok", before, spec)),
                              timeout=2.0))
    assert [codec.decode(r.ok.payload.to_bytes())["goal_id"] for r in replies if r.ok is not None] == ["ok"]
    assert _wait(lambda: np.abs(hand.state().position_rad - before).max() > 0.1)


def test_operator_may_stop_the_hand_but_not_command_it_and_a_monitor_may_not_stop_it(secure_hand):
    ep, hand, open_client = secure_hand
    spec = hand.spec
    runner, operator, monitor = open_client("runner"), open_client("operator"), open_client("monitor")
    time.sleep(0.3)
    start = hand.state().position_rad.copy()
    slow = HandGoal(goal_id="slow", t_s=np.array([0.0, 5.0]), joint_names=spec.joint_names,
                    position_rad=np.stack([start, np.where(spec.closing_mask, spec.closed_limit_rad, start)]))
    assert [r.ok is not None for r in runner.get("ksyn/sim/hand/goal", payload=codec.encode(slow), timeout=2.0)]
    assert _wait(lambda: hand.state().goal_status == "active")
    operator.put("ksyn/sim/hand/command", codec.encode(HandCommand(mode="open")))
    monitor.put("ksyn/sim/hand/stop", codec.encode({}))
    time.sleep(0.3)
    assert hand.state().goal_status == "active"      # the operator's command and the monitor's stop are dropped
    operator.put("ksyn/sim/hand/stop", codec.encode({}))
    assert _wait(lambda: hand.state().goal_status == "aborted")
    cleared = [codec.decode(r.ok.payload.to_bytes()) for r in
               operator.get("ksyn/sim/hand/clear_error", payload=codec.encode({}), timeout=2.0) if r.ok is not None]
    assert cleared == [{"ok": True, "fault": ""}]                  # the operator may clear a fault ...
    assert [r for r in monitor.get("ksyn/sim/hand/clear_error", payload=codec.encode({}), timeout=1.0)
            if r.ok is not None] == []                             # ... a monitor may not


def test_a_client_without_a_certificate_or_on_plain_tcp_cannot_connect(secure_hand, certs):
    import zenoh

    ep, _, _ = secure_hand
    bare = zenoh.Config()
    for path, value in {"mode": "client", "connect/endpoints": [ep], "scouting/multicast/enabled": False,
                        "connect/timeout_ms": 1500,
                        "transport/link/tls/root_ca_certificate": str(certs / "ca.pem")}.items():
        bare.insert_json5(path, json.dumps(value))
    with pytest.raises(Exception, match="Unable to connect"):
        zenoh.open(bare)
    plain = zenoh.Config()
    for path, value in {"mode": "client", "connect/endpoints": [ep.replace("tls/", "tcp/")],
                        "scouting/multicast/enabled": False, "connect/timeout_ms": 1500}.items():
        plain.insert_json5(path, json.dumps(value))
    with pytest.raises(Exception, match="Unable to connect"):
        zenoh.open(plain)


def test_a_certificate_of_another_ca_cannot_connect(secure_hand, tmp_path):
    import zenoh

    ep, _, _ = secure_hand
    init_dir(tmp_path, ("runner",))                    # same role name, a stranger's CA
    with pytest.raises(Exception, match="Unable to connect"):
        zenoh.open(make_config({"connect_timeout_s": 1.5}, connect=ep, security=Security(str(tmp_path), "runner")))


# -- README ------------------------------------------------------------------------------------------
def test_readme_table_lists_every_role_once():
    readme = (ROOT / "README.md").read_text()
    rows = re.findall(r"^\| (\w+) \|", readme, flags=re.M)
    assert [r for r in rows if r in ROLES] == list(ROLES)


def test_through_a_router_of_another_role_each_role_keeps_its_rights(certs):
    """perception is the router; hand and runner are its clients: the hand's queryable, state and token
    reach the runner through it, and a monitor's query and fake state do not reach the hand or runner."""
    import zenoh

    ep = f"tls/127.0.0.1:{free_port()}"
    sessions = []

    def open_as(role: str, **kw):
        s = zenoh.open(make_config({"connect_timeout_s": 5.0}, security=Security(str(certs), role), **kw))
        sessions.append(s)
        return s

    try:
        open_as("perception", listen=ep)
        hand, runner, monitor = (open_as(r, connect=ep) for r in ("hand", "runner", "monitor"))
        asked = []

        def answer(q):
            asked.append(q.payload.to_bytes() if q.payload is not None else b"")
            q.reply(q.key_expr, b"ack")
            q.drop()

        hand.declare_queryable("ksyn/sim/hand/goal", answer)
        token = hand.liveliness().declare_token("ksyn/sim/hand/alive")     # kept: a dropped token is undeclared
        commands = []
        hand.declare_subscriber("ksyn/sim/hand/command", lambda s: commands.append(s.payload.to_bytes()))
        seen = []
        runner.declare_subscriber("ksyn/sim/hand/state", lambda s: seen.append(s.payload.to_bytes()))
        time.sleep(0.5)
        for _ in range(3):
            hand.put("ksyn/sim/hand/state", b"real")
            monitor.put("ksyn/sim/hand/state", b"fake")
            monitor.put("ksyn/sim/hand/command", b"evil")
            runner.put("ksyn/sim/hand/command", b"go")
        assert [r.ok.payload.to_bytes() for r in monitor.get("ksyn/sim/hand/goal", payload=b"m", timeout=1.0)
                if r.ok is not None] == []
        assert [r.ok.payload.to_bytes() for r in runner.get("ksyn/sim/hand/goal", payload=b"r", timeout=2.0)
                if r.ok is not None] == [b"ack"]
        assert _wait(lambda: len(seen) >= 3 and len(commands) >= 3)
        time.sleep(0.3)
        assert set(seen) == {b"real"} and set(commands) == {b"go"} and asked == [b"r"]
        alive = [str(r.ok.key_expr) for r in runner.liveliness().get("ksyn/sim/*/alive", timeout=2.0) if r.ok]
        assert alive == ["ksyn/sim/hand/alive"]
        token.undeclare()
    finally:
        for s in reversed(sessions):
            s.close()


def _resign(directory: Path, role: str, *, days: tuple[int, int] = (-1, 30), subject_of: str | None = None,
            ca_dir: Path | None = None) -> None:
    """Rewrite `role`'s certificate: a validity window in days from now, another CN, or another CA."""
    import datetime
    import shutil

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization

    ca_dir = ca_dir or directory
    if subject_of is not None:
        for ext in ("pem", "key"):
            shutil.copy(directory / f"{subject_of}.{ext}", directory / f"{role}.{ext}")
        return
    ca = x509.load_pem_x509_certificate((ca_dir / "ca.pem").read_bytes())
    ca_key = serialization.load_pem_private_key((ca_dir / "ca.key").read_bytes(), None)
    old = x509.load_pem_x509_certificate((directory / f"{role}.pem").read_bytes())
    now = datetime.datetime.now(datetime.UTC)
    builder = (x509.CertificateBuilder().subject_name(old.subject).issuer_name(ca.subject)
               .public_key(old.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now + datetime.timedelta(days=days[0]))
               .not_valid_after(now + datetime.timedelta(days=days[1])))
    for ext in old.extensions:
        if not isinstance(ext.value, x509.AuthorityKeyIdentifier):
            builder = builder.add_extension(ext.value, ext.critical)
    (directory / f"{role}.pem").write_bytes(builder.sign(ca_key, hashes.SHA256()).public_bytes(
        serialization.Encoding.PEM))


@pytest.mark.parametrize("damage, words", [
    ("expired", r"runner\.pem.*expired on \d{4}-\d\d-\d\d"),
    ("future", r"runner\.pem.*not valid before \d{4}-\d\d-\d\d"),
    ("other_ca", r"runner\.pem.*not signed by .*ca\.pem"),
    ("other_role", r"runner\.pem.*is the certificate of 'monitor', not of 'runner'"),
    ("other_key", r"runner\.key.*does not belong to .*runner\.pem"),
])
def test_a_certificate_that_zenoh_would_refuse_silently_is_refused_at_once_naming_why(tmp_path, damage, words):
    """Expired, another CA, another role's: zenoh only times out 10 s later, or its ACL drops every message."""
    import shutil

    init_dir(tmp_path / "c")
    d = tmp_path / "c"
    if damage == "expired":
        _resign(d, "runner", days=(-30, -1))
    elif damage == "future":
        _resign(d, "runner", days=(2, 30))
    elif damage == "other_ca":
        init_dir(tmp_path / "other")
        _resign(d, "runner", ca_dir=tmp_path / "other")
    elif damage == "other_role":
        _resign(d, "runner", subject_of="monitor")
    else:
        shutil.copy(d / "hand.key", d / "runner.key")
    with pytest.raises(UserInputError, match=words):
        Security(str(d), "runner").check()
    Security(str(d), "hand").check()               # the others are fine
