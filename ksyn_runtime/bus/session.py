"""The zenoh session: one per process, loopback-only and scouting-free unless configured otherwise.

Default (`zenoh: {}` in the cell): a peer with **no listening socket**, multicast and gossip
scouting off, so a run touches no network at all and every node talks through the in-process
session. `listen`/`connect` endpoints (`tcp/127.0.0.1:7447`) join several processes. Endpoints
other than loopback are refused unless the process runs with `--security DIR` (TLS with mutual
authentication and access control, `ksyn_runtime.bus.security`) and `--allow-remote` (or the cell's
`zenoh: {allow_remote_hosts: true}`); the check runs on the merged configuration, raw `zenoh.config`
entries included. Every link has a 1 s lease (`LEASE_MS`), so a frozen peer is dropped promptly.

Mode `auto` (the default) is `router` for a process that listens, `client` for one that only
connects, and `peer` for the in-process session. With scouting off, a zenoh router does not forward
between two *peers* connected to it (measured with eclipse-zenoh 1.10: 0 of 30 samples), while it
does route for clients (30 of 30). So `ksyn serve perception --listen EP` is the hub that
`ksyn serve hand --connect EP` and `ksyn run --connect EP` reach each other through.

`acquire_session(config)` hands out the process's single session (reference-counted, so the
runner's cell and a test's extra client share it); `release_session()` closes it with the last user.
"""

from __future__ import annotations

import json
import logging
import re
import threading
from typing import Any

from ksyn_runtime.bus.security import Security, access_control, tls_settings
from ksyn_runtime.errors import BusError, UserInputError

#: zenoh lease of every link, ms (zenoh's default is 10 s): a run learns of a frozen peer within it.
LEASE_MS = 1000

#: Hosts an endpoint may name without `allow_remote_hosts`.
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")


def check_endpoint(endpoint: str, allow_remote_hosts: bool = False, secure: bool = False) -> str:
    """Check `proto/host:port` syntax, and that the host is loopback unless allowed otherwise.

    A host other than loopback needs both `allow_remote_hosts` and `secure` (TLS with mutual
    authentication and access control, `--security DIR`); with `secure` every endpoint is `tls/`.
    """
    if not isinstance(endpoint, str):
        raise UserInputError(f"zenoh endpoint {endpoint!r}: expected a string like tcp/127.0.0.1:7447")
    proto, sep, rest = endpoint.partition("/")
    if not sep or proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream", "ws"):
        raise UserInputError(f"zenoh endpoint {endpoint!r}: expected e.g. tcp/127.0.0.1:7447")
    if secure and proto != "tls":
        raise UserInputError(f"zenoh endpoint {endpoint!r}: with --security every link is TLS; use "
                             f"tls/{rest if proto != 'unixsock-stream' else '127.0.0.1:7447'}")
    if proto == "unixsock-stream":
        return endpoint
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UserInputError(f"zenoh endpoint {endpoint!r}: expected host:port, e.g. tcp/127.0.0.1:7447")
    if host not in LOOPBACK_HOSTS:
        if not secure:
            raise UserInputError(f"zenoh endpoint {endpoint!r}: only loopback hosts ({', '.join(LOOPBACK_HOSTS)}) "
                                 "are allowed without --security; a remote host needs --security DIR and "
                                 "--allow-remote (or 'zenoh: {allow_remote_hosts: true}' in the cell)")
        if not allow_remote_hosts:
            raise UserInputError(f"zenoh endpoint {endpoint!r}: only loopback hosts ({', '.join(LOOPBACK_HOSTS)}) "
                                 "are allowed; pass --allow-remote (or set 'zenoh: {allow_remote_hosts: true}' "
                                 "in the cell) to use others")
    return endpoint


def _as_list(value: str | list[str] | tuple[str, ...] | None) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    return list(value)


def config_dict(settings: dict[str, Any] | None = None, listen: str | list[str] | None = None,
                connect: str | list[str] | None = None, security: Security | None = None) -> dict[str, Any]:
    """The zenoh settings as a flat `{json5 path: value}` dict (inspectable, comparable).

    The cell's raw `zenoh.config` entries come after ksyn's own, and the security sections after
    those, so an override can neither weaken TLS nor the access control; `make_config` checks the
    endpoints again on the merged result.
    """
    settings = dict(settings or {})
    allow = bool(settings.get("allow_remote_hosts", False))
    secure = security is not None
    # an endpoint given twice is one endpoint (zenoh would bind it twice and call the port in use)
    listen_eps = list(dict.fromkeys(_as_list(listen) or _as_list(settings.get("listen"))))
    connect_eps = list(dict.fromkeys(_as_list(connect) or _as_list(settings.get("connect"))))
    mode = settings.get("mode", "auto")
    if mode == "auto":      # a process others connect to routes between them (peers do not forward)
        mode = "router" if listen_eps else ("client" if connect_eps else "peer")
    out: dict[str, Any] = {
        "mode": mode,
        "listen/endpoints": [check_endpoint(e, allow, secure) for e in listen_eps],
        "connect/endpoints": [check_endpoint(e, allow, secure) for e in connect_eps],
        "scouting/multicast/enabled": bool(settings.get("multicast_scouting", False)),
        "scouting/gossip/enabled": bool(settings.get("gossip_scouting", False)),
    }
    if listen_eps or connect_eps:     # a silent link (peer frozen, cable cut) is dropped after the lease
        out["transport/link/tx/lease"] = LEASE_MS
        out["transport/link/tx/keep_alive"] = 4
    if connect_eps:             # wait for a listener that is still starting (a client fails at once)
        out["connect/timeout_ms"] = int(1000 * float(settings.get("connect_timeout_s", 10.0)))
    for path, value in (settings.get("config") or {}).items():
        out[str(path)] = value
    if security is not None:
        for name, value in tls_settings(security).items():
            out[f"transport/link/tls/{name}"] = value
        # Only a listener enforces: on a client the one face is the router, whose role is not a rule.
        out["access_control"] = access_control() if listen_eps else {"enabled": False}
    return out


def _endpoints(value: Any) -> list[Any]:
    """Endpoints of a merged zenoh config entry: a list, or a dict of lists per mode."""
    if value is None:
        return []
    if isinstance(value, dict):
        return [e for v in value.values() for e in _endpoints(v)]
    if isinstance(value, list):
        return value
    return [value]


def check_final(conf: Any, settings: dict[str, Any] | None, security: Security | None) -> None:
    """Check the merged `zenoh.Config` as zenoh will use it: endpoints, scouting, plugins."""
    allow = bool((settings or {}).get("allow_remote_hosts", False))
    for section in ("listen/endpoints", "connect/endpoints"):
        for ep in _endpoints(json.loads(conf.get_json(section))):
            check_endpoint(ep, allow, security is not None)
    if json.loads(conf.get_json("plugins_loading/enabled")):
        raise UserInputError("zenoh setting plugins_loading/enabled=true refused: a plugin (REST, storages) "
                             "opens sockets past ksyn's endpoint checks")


def make_config(settings: dict[str, Any] | None = None, listen: str | list[str] | None = None,
                connect: str | list[str] | None = None, security: Security | None = None):
    """A `zenoh.Config` from the cell's `zenoh` settings, the `--listen`/`--connect` flags and security."""
    import zenoh

    conf = zenoh.Config()
    for path, value in config_dict(settings, listen, connect, security).items():
        try:
            conf.insert_json5(path, json.dumps(value))
        except Exception as exc:  # zenoh raises its own ZError
            raise UserInputError(f"zenoh setting {path}={value!r} rejected: {exc}") from None
    check_final(conf, settings, security)
    return conf


def zenoh_reason(exc: BaseException) -> str:
    """zenoh's error text on one line, without the Rust source location it appends (`at /root/.cargo/...`)."""
    text = " ".join(str(exc).split())
    return re.sub(r"\s+at /\S+\.rs:\d+\.?", "", text).strip()


_lock = threading.Lock()
_session: Any = None
_session_key: str = ""
_users = 0


def acquire_session(settings: dict[str, Any] | None = None, listen: str | list[str] | None = None,
                    connect: str | list[str] | None = None, security: Security | None = None):
    """The process's zenoh session, opened on first use with these settings.

    A second user asking for different settings while the session is open gets a `BusError`:
    one zenoh session per process is the design (DESIGN.md §4).
    """
    global _session, _session_key, _users
    flat = config_dict(settings, listen, connect, security)
    key = json.dumps(flat, sort_keys=True)
    brief = {k: flat[k] for k in ("mode", "listen/endpoints", "connect/endpoints")}
    if security is not None:
        brief["security"] = f"{security.dir} as {security.role}"
    with _lock:
        if _session is not None and not _session.is_closed():
            if key != _session_key:
                raise BusError(f"a zenoh session is already open in this process with other settings "
                               f"(asked for {brief}); one session per process")
            _users += 1
            return _session
        import zenoh

        try:
            _session = zenoh.open(make_config(settings, listen, connect, security))
        except UserInputError:
            raise
        except Exception as exc:
            if "Address already in use" in str(exc):      # a user's choice of port, not a bus fault
                where = ", ".join(flat.get("listen/endpoints") or []) or "the listen endpoint"
                raise UserInputError(f"cannot listen on {where}: the port is in use (another 'ksyn serve', "
                                     "'log replay' or listening run?); choose another port") from None
            reason = zenoh_reason(exc)
            targets = flat.get("connect/endpoints") or []
            if targets and "Unable to connect" in reason:
                wait = flat.get("connect/timeout_ms", 0) / 1e3
                raise BusError(f"could not reach {', '.join(targets)} within {wait:g} s: no 'ksyn serve ... --listen' "
                               "there, or it refused this link (a --security router refuses plain tcp/ and "
                               "certificates of another CA; without --security a tls/ router cannot be "
                               "reached)") from None
            raise BusError(f"could not open the zenoh session: {reason}; settings {json.dumps(brief)}") from None
        _session_key = key
        _users = 1
        return _session


#: Longest wait for zenoh's close (wall seconds): a frozen router keeps a reconnect pending 10 s.
CLOSE_WAIT_S = 0.5


def _close(session: Any) -> None:
    try:
        session.close()
    except Exception as exc:  # a peer that froze: zenoh gives up on a clean close; we are done anyway
        logging.getLogger("ksyn.bus").warning("zenoh session close: %s", exc)


def release_session() -> None:
    """Give back one use of the process session; the last one closes it (waiting `CLOSE_WAIT_S` at most)."""
    global _session, _users
    with _lock:
        _users = max(0, _users - 1)
        if _users == 0 and _session is not None:
            session, _session = _session, None
            closer = threading.Thread(target=_close, args=(session,), name="ksyn-zenoh-close", daemon=True)
            closer.start()
            closer.join(CLOSE_WAIT_S)
            if closer.is_alive():
                logging.getLogger("ksyn.bus").warning(
                    "zenoh session still closing after %.1f s (a router that stopped answering); going on",
                    CLOSE_WAIT_S)


def current_session():
    """The process's open zenoh session, or None; takes no use of it (for publishers that live with it)."""
    with _lock:
        if _session is not None and not _session.is_closed():
            return _session
        return None
