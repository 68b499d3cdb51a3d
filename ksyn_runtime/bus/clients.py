"""Clients of the backends on the bus, with the shape skills use (`cell.hand.follow(goal)`...).

Queries return a `Pending` at once (a tick never blocks); its `result()` gives the reply or
raises the remote error as a `RemoteError` (a `BusError`), or a `BusError` on timeout. State
topics are subscribed; `state()` decodes the latest sample (None until the first one came).
"""

from __future__ import annotations

import threading
import time
from typing import Any, Generic, TypeVar

from ksyn_runtime import codec
from ksyn_runtime.bus import wire
from ksyn_runtime.bus.keys import key
from ksyn_runtime.errors import BusError
from ksyn_runtime.messages import ArmGoal, ArmState, Cloud, DetectResult, HandCommand, HandGoal, HandState

T = TypeVar("T")


class RemoteError(BusError):
    """The node answered with an error; `remote_type` is the name of the exception it raised."""

    def __init__(self, message: str, remote_type: str = "", key_expr: str = "") -> None:
        self.remote_type = remote_type
        self.key_expr = key_expr
        super().__init__(message)


class Pending(Generic[T]):
    """The future answer of one query: `done()`, `result()`, `cancel()`."""

    def __init__(self, key_expr: str, expected: type | tuple[type, ...] | None, timeout_s: float) -> None:
        self.key_expr = key_expr
        self.timeout_s = timeout_s
        self._expected = expected
        self._event = threading.Event()
        self._value: Any = None
        self._error: BusError | None = None
        self._token: Any = None

    # -- zenoh side (callbacks: store only) -----------------------------------------------------
    def _on_reply(self, reply: Any) -> None:
        if self._event.is_set() or self._value is not None or self._error is not None:
            return
        try:
            if reply.ok is not None:
                self._value = reply.ok.payload.to_bytes()
            else:
                self._error = self._remote_error(reply.err.payload.to_bytes())
        except Exception as exc:  # a reply we cannot read is an error of this query, not of zenoh
            self._error = BusError(f"{self.key_expr}: unreadable reply: {exc}")

    def _on_done(self) -> None:
        if self._value is None and self._error is None:
            self._error = BusError(f"no reply from {self.key_expr} within {self.timeout_s:.1f} s "
                                   f"(is its node running? see 'ksyn serve')")
        self._event.set()

    def _remote_error(self, data: bytes) -> BusError:
        try:
            info = codec.decode(data)
            return RemoteError(f"{self.key_expr}: {info.get('error', 'Error')}: {info.get('message', '')}",
                               str(info.get("error", "")), self.key_expr)
        except Exception:
            text = data.decode("utf-8", "replace")[:200]
            return RemoteError(f"{self.key_expr}: {text}", "", self.key_expr)

    # -- caller side ------------------------------------------------------------------------------
    def done(self) -> bool:
        """True once the reply, an error or the timeout came."""
        return self._event.is_set()

    def result(self, timeout_s: float | None = None) -> T:
        """The reply (waits for it; at most the query's own timeout). Raises the remote error."""
        if not self._event.wait(self.timeout_s + 1.0 if timeout_s is None else timeout_s):
            raise BusError(f"no reply from {self.key_expr} yet")
        if self._error is not None:
            raise self._error
        if isinstance(self._value, bytes):
            try:
                value = codec.decode(self._value)
            except codec.CodecError as exc:
                raise BusError(f"{self.key_expr}: malformed reply: {exc}") from exc
            if self._expected is not None and not isinstance(value, self._expected):
                raise BusError(f"{self.key_expr}: expected a {getattr(self._expected, '__name__', self._expected)} "
                               f"reply, got {type(value).__name__}")
            self._value = value
        return self._value

    def cancel(self) -> None:
        """Give up on the reply; `result()` then raises `BusError`, also when a reply had already come
        (a fast local node may answer before the caller cancels: what was given up is not handed out)."""
        finished = self._event.is_set()
        self._error = BusError(f"{self.key_expr}: cancelled")
        self._value = None
        if not finished and self._token is not None:
            try:
                self._token.cancel()
            except Exception:  # already finished
                pass
        self._event.set()


def query(session: Any, key_expr: str, request: Any, expected: type | tuple[type, ...] | None,
          timeout_s: float) -> Pending:
    """Send `request` (codec-encoded) to the queryable at `key_expr`; returns at once."""
    import zenoh

    pending: Pending = Pending(key_expr, expected, timeout_s)
    token = zenoh.CancellationToken() if hasattr(zenoh, "CancellationToken") else None
    pending._token = token
    kwargs = {"cancellation_token": token} if token is not None else {}
    try:
        session.get(key_expr, zenoh.handlers.Callback(pending._on_reply, drop=pending._on_done),
                    payload=codec.encode(request), encoding=wire.encoding(request, "Request"), timeout=float(timeout_s), **kwargs)
    except Exception as exc:
        pending._error = BusError(f"{key_expr}: query failed: {exc}")
        pending._event.set()
    return pending


class _Latest:
    """Keeps the raw bytes of the latest sample on a key; decodes on demand (cached)."""

    def __init__(self, session: Any, key_expr: str, expected: type) -> None:
        self.key_expr = key_expr
        self.expected = expected
        self.received = 0
        self.malformed = 0
        self._raw: bytes | None = None
        self._decoded: Any = None
        self._t_received: float | None = None
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key_expr, self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        data = sample.payload.to_bytes()
        now = time.monotonic()
        with self._lock:
            self._raw = data
            self._decoded = None
            self._t_received = now
            self.received += 1

    def age_s(self) -> float | None:
        """Wall seconds since the latest sample arrived (None before the first)."""
        t = self._t_received
        return None if t is None else time.monotonic() - t

    def get(self) -> Any:
        with self._lock:
            raw, decoded = self._raw, self._decoded
        if decoded is not None or raw is None:
            return decoded
        try:
            value = codec.decode(raw)
            if not isinstance(value, self.expected):
                raise codec.CodecError(f"expected {self.expected.__name__}, got {type(value).__name__}")
        except codec.CodecError:
            with self._lock:
                self.malformed += 1
                if self._raw is raw:
                    self._raw = None
            return None
        with self._lock:
            if self._raw is raw:
                self._decoded = value
        return value

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # session already closed
            pass


class _Client:
    kind = ""

    def __init__(self, session: Any, cell: str, timeout_s: float = 10.0) -> None:
        self.session = session
        self.cell = cell
        self.timeout_s = timeout_s
        self._closers: list[Any] = []

    def key(self, *parts: str) -> str:
        return key(self.cell, self.kind, *parts)

    def close(self) -> None:
        for c in self._closers:
            c.close()
        self._closers.clear()


class SensorClient(_Client):
    """The latest frame on `sensor/cloud`."""

    kind = "sensor"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._cloud = _Latest(self.session, self.key("cloud"), Cloud)
        self._closers.append(self._cloud)

    def latest(self) -> Cloud | None:
        return self._cloud.get()


class PerceptionClient(_Client):
    kind = "perception"

    def detect(self, label: str | None, timeout_s: float = 5.0) -> Pending[DetectResult]:
        """Ask for detections of `label` (None: every object) on the latest cloud."""
        return query(self.session, self.key("detect"), {"label": label, "timeout_s": float(timeout_s)},
                     DetectResult, timeout_s + 0.5)


class SynergyClient(_Client):
    kind = "synergy"

    def plan_grasp(self, request: dict[str, Any], timeout_s: float | None = None) -> Pending:
        return self._plan("grasp", request, timeout_s)

    def plan_manipulation(self, request: dict[str, Any], timeout_s: float | None = None) -> Pending:
        return self._plan("manipulation", request, timeout_s)

    def _plan(self, op: str, request: dict[str, Any], timeout_s: float | None) -> Pending:
        from ksyn_runtime.messages import SynergyTrajectory

        return query(self.session, self.key("plan"), {"op": op, "request": request}, SynergyTrajectory,
                     self.timeout_s if timeout_s is None else timeout_s)


class _MotionClient(_Client):
    state_type: type = object

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._state = _Latest(self.session, self.key("state"), self.state_type)
        self._closers.append(self._state)
        self._stop_pub = self.session.declare_publisher(self.key("stop"))

    def _goal(self, goal: Any, timeout_s: float | None) -> Pending[dict]:
        return query(self.session, self.key("goal"), goal, dict, self.timeout_s if timeout_s is None else timeout_s)

    def stop(self) -> None:
        """Hold position now (`<kind>/stop`)."""
        wire.put(self._stop_pub, {}, "Stop")

    def state(self) -> Any:
        """The latest state, or None before the first one arrived."""
        return self._state.get()

    @property
    def states_received(self) -> int:
        return self._state.received

    def state_age_s(self) -> float | None:
        """Wall seconds since the latest state arrived: a large value means the node is gone."""
        return self._state.age_s()

    def close(self) -> None:
        super().close()
        try:
            self._stop_pub.undeclare()
        except Exception:  # session already closed
            pass


class HandClient(_MotionClient):
    kind = "hand"
    state_type = HandState

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._cmd_pub = self.session.declare_publisher(self.key("command"))

    def follow(self, goal: HandGoal, timeout_s: float | None = None) -> Pending[dict]:
        """Start following `goal`; the Pending's result is the node's ack `{"ok", "goal_id"}`."""
        return self._goal(goal, timeout_s)

    def command(self, cmd: HandCommand) -> None:
        """A direct command (position, hold, open, heartbeat); feeds the hand's watchdog."""
        wire.put(self._cmd_pub, cmd)

    def clear_error(self, timeout_s: float | None = None) -> Pending[dict]:
        """Clear the hand's driver fault (`hand/clear_error`); the reply says what is still reported."""
        return query(self.session, self.key("clear_error"), {}, dict,
                     self.timeout_s if timeout_s is None else timeout_s)

    def state(self) -> HandState | None:
        return self._state.get()


class ArmClient(_MotionClient):
    kind = "arm"
    state_type = ArmState

    def move(self, goal: ArmGoal, timeout_s: float | None = None) -> Pending[dict]:
        """Start moving to `goal`; the Pending's result is the node's ack."""
        return self._goal(goal, timeout_s)

    def state(self) -> ArmState | None:
        return self._state.get()
