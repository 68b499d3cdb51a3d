"""Serving a backend on the bus: one node per backend, `serve(backend, kind, session, cell)`.

Every node follows the same rules (DESIGN.md §4, §9):

* zenoh callbacks only enqueue (a bounded queue; overflow is dropped and counted) or store the
  latest raw sample; a worker thread decodes and calls the backend, so a slow backend never blocks
  zenoh's threads;
* a malformed payload is dropped, counted in `node.stats` and logged on `ksyn/<cell>/log`,
  never raised into the node; repeated warnings of one cause are rate-limited (`LogLimiter`: the
  first in full, then one counted summary per `WARN_INTERVAL_S`), so a flood stays out of the log;
* the node declares a liveliness token `ksyn/<cell>/<kind>/alive` so a `--connect` run can see it.

The hand node never feeds the hand's watchdog on its own: only commands arriving over the bus do, so
a dead tree process lets the backend's watchdog hold the posture. `hand/stop` calls `stop()`
before anything else queued. Hand and arm nodes also follow the commander's liveliness token
(`ksyn/<cell>/runner/alive`, declared by a run or `ksyn teach` on a shared bus): when it goes, the
node stops its device at once, a few milliseconds after the commander died; the watchdog remains
for a commander that is alive but silent.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ksyn_runtime import codec
from ksyn_runtime.bus import wire
from ksyn_runtime.bus.keys import alive_key, commander_key, key
from ksyn_runtime.bus.ratelimit import LogLimiter
from ksyn_runtime.messages import ArmGoal, Cloud, HandCommand, HandGoal

log = logging.getLogger("ksyn.bus")

#: Interval of the counted summaries of a repeated warning (s).
WARN_INTERVAL_S = 5.0


@dataclass
class NodeStats:
    """Counters of one node (read them in tests and `ksyn serve` exit lines)."""

    received: int = 0
    malformed: int = 0          # payloads the codec refused, or of the wrong type
    overflow: int = 0           # dropped because the worker queue was full
    errors: int = 0             # backend calls that raised
    published: int = 0
    last_error: str = ""


class Node:
    """Base of the per-kind nodes: worker queue, stats, log publishing, liveliness."""

    kind = ""
    queue_size = 64

    def __init__(self, backend: Any, session: Any, cell: str, rate_hz: float = 0.0) -> None:
        self.backend = backend
        self.session = session
        self.cell = cell
        self.rate_hz = float(rate_hz)
        self.stats = NodeStats()
        self._queue: queue.Queue = queue.Queue(maxsize=self.queue_size)
        self._closing = threading.Event()
        self._declared: list[Any] = []     # publishers: undeclared after the threads stopped
        self._inputs: list[Any] = []       # subscribers, queryables, the liveliness token: undeclared first
        self._threads: list[threading.Thread] = []
        self._log_pub = session.declare_publisher(key(cell, "log"))
        self._declared.append(self._log_pub)
        self._limiter = LogLimiter(WARN_INTERVAL_S)

    # -- helpers used by subclasses -------------------------------------------------------------
    def key(self, *parts: str) -> str:
        return key(self.cell, self.kind, *parts)

    def _enqueue(self, item: Any) -> None:
        """From a zenoh callback: never blocks."""
        self.stats.received += 1
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.stats.overflow += 1

    def decode(self, payload: Any, expected: type | tuple[type, ...], topic: str) -> Any:
        """Decode a sample's payload; a malformed one is counted, logged, and returned as None."""
        try:
            value = codec.decode(payload.to_bytes() if hasattr(payload, "to_bytes") else payload)
            if not isinstance(value, expected):
                names = expected.__name__ if isinstance(expected, type) else "/".join(t.__name__ for t in expected)
                raise codec.CodecError(f"expected {names}, got {type(value).__name__}")
        except codec.CodecError as exc:
            self.stats.malformed += 1
            self.stats.last_error = str(exc)
            where = self.key(topic)
            self.warn(f"malformed {where}", f"dropped malformed payload on {where}: {exc}",
                      f"malformed samples on {where}")
            return None
        return value

    def publish(self, publisher: Any, value: Any) -> None:
        wire.put(publisher, value)
        self.stats.published += 1

    def log(self, level: str, message: str) -> None:
        """Log locally and on `ksyn/<cell>/log`."""
        getattr(log, level if level in ("debug", "info", "warning", "error") else "info")(
            "%s/%s: %s", self.cell, self.kind, message)
        try:
            wire.put(self._log_pub, {"stamp_s": time.time(), "level": level,
                                            "node": f"{self.cell}/{self.kind}", "message": message}, "LogLine")
        except Exception:  # the session is closing; the local log has it
            pass

    def warn(self, cause: str, message: str, what: str = "", level: str = "warning") -> None:
        """A warning rate-limited per `cause`: the first in full, then counted summaries."""
        for line in self._limiter.note(cause, message, what):
            self.log(level, line)

    def _thread(self, target: Callable[[], None], name: str) -> None:
        t = threading.Thread(target=self._guard(target), name=f"ksyn-{self.kind}-{name}", daemon=True)
        self._threads.append(t)
        t.start()

    def _guard(self, target: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            try:
                target()
            except Exception as exc:  # a node thread must report, not die silently
                self.stats.errors += 1
                self.stats.last_error = f"{type(exc).__name__}: {exc}"
                self.log("error", f"thread stopped: {self.stats.last_error}")
        return run

    def _work(self) -> None:
        """Worker loop: run queued items (callables) until closed."""
        while not self._closing.is_set():
            try:
                item = self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            if item is None:
                break
            self._call(item)

    def _call(self, item: Callable[[], None]) -> None:
        try:
            item()
        except Exception as exc:
            self.stats.errors += 1
            self.stats.last_error = f"{type(exc).__name__}: {exc}"
            self.warn(f"call {type(exc).__name__}", f"backend call failed: {self.stats.last_error}",
                      f"failed backend calls ({type(exc).__name__})", "error")

    def _reply_query(self, query: Any, compute: Callable[[], Any]) -> None:
        """Answer `query` with `compute()`'s value, or with the error as a reply error."""
        try:
            value = compute()
            payload, enc = wire.pack(value, "Reply")
        except Exception as exc:
            self.stats.errors += 1
            self.stats.last_error = f"{type(exc).__name__}: {exc}"
            self.warn(f"query {query.key_expr}", f"query on {query.key_expr} failed: {self.stats.last_error}",
                      f"failed queries on {query.key_expr}")
            try:
                err = {"error": type(exc).__name__, "message": str(exc)}
                query.reply_err(codec.encode(err), encoding=wire.encoding(err, "Error"))
            finally:
                query.drop()
            return
        try:
            query.reply(query.key_expr, payload, encoding=enc)
        finally:
            query.drop()

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> Node:
        """Declare the node's keys and start its threads."""
        self._declare()
        self._thread(self._work, "worker")
        token = self.session.liveliness().declare_token(alive_key(self.cell, self.kind))
        self._inputs.append(token)
        return self

    def _declare(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Stop threads and undeclare; does not disconnect the backend (its owner does)."""
        if self._closing.is_set():
            return
        for d in self._inputs:             # no new work once closing
            try:
                d.undeclare()
            except Exception:  # already gone with the session
                pass
        self._inputs.clear()
        self._closing.set()
        try:
            self._queue.put_nowait(None)
        except queue.Full:
            pass
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        for line in self._limiter.flush():      # the counts still held back
            self.log("warning", line)
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:  # already gone with the session
                pass
        self._declared.clear()

    def _periodic(self, period_s: float, step: Callable[[], None]) -> None:
        """Call `step` every `period_s` of wall time until closed (no drift, no burst catch-up)."""
        next_t = time.monotonic()
        while not self._closing.is_set():
            step()
            next_t += period_s
            delay = next_t - time.monotonic()
            if delay < 0:
                next_t = time.monotonic()
                delay = 0.0
            self._closing.wait(delay)


class SensorNode(Node):
    """Publishes the sensor's frames on `sensor/cloud` at most `rate_hz` times per second."""

    kind = "sensor"

    def _declare(self) -> None:
        self._pub = self.session.declare_publisher(self.key("cloud"))
        self._declared.append(self._pub)
        period = 1.0 / self.rate_hz if self.rate_hz > 0 else 0.0
        self._thread(lambda: self._periodic(period, self._step), "frames")

    def _step(self) -> None:
        try:
            cloud = self.backend.read(timeout_s=0.5)
        except Exception as exc:
            self.stats.errors += 1
            self.stats.last_error = f"{type(exc).__name__}: {exc}"
            self.log("error", f"read failed: {self.stats.last_error}")
            self._closing.wait(0.5)
            return
        if cloud is not None:
            self.publish(self._pub, cloud)


class PerceptionNode(Node):
    """Answers `perception/detect` on the latest cloud of `sensor/cloud`."""

    kind = "perception"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._latest: bytes | None = None
        self._latest_cond = threading.Condition()

    def _declare(self) -> None:
        self._inputs.append(self.session.declare_subscriber(key(self.cell, "sensor", "cloud"), self._on_cloud))
        self._inputs.append(self.session.declare_queryable(self.key("detect"), self._on_query))
        self._pub = self.session.declare_publisher(self.key("detections"))
        self._declared.append(self._pub)

    def _on_cloud(self, sample: Any) -> None:
        data = sample.payload.to_bytes()
        with self._latest_cond:
            self._latest = data
            self._latest_cond.notify_all()

    def _on_query(self, query: Any) -> None:
        self._enqueue(lambda: self._reply_query(query, lambda: self._detect(query)))

    def latest_cloud(self, timeout_s: float) -> Cloud:
        """The latest well-formed cloud, waiting up to `timeout_s` for one."""
        from ksyn_runtime.errors import BusError

        deadline = time.monotonic() + timeout_s
        while True:
            with self._latest_cond:
                while self._latest is None:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        raise BusError(f"no point cloud on {key(self.cell, 'sensor', 'cloud')} within "
                                       f"{timeout_s:.1f} s (is the sensor node running?)")
                    self._latest_cond.wait(remaining)
                data = self._latest
            cloud = self.decode(data, Cloud, "sensor/cloud")       # outside the lock: callbacks never wait
            if cloud is not None:
                return cloud
            with self._latest_cond:
                if self._latest is data:                           # dropped: wait for the next one
                    self._latest = None

    def _detect(self, query: Any) -> Any:
        request = self.decode(query.payload, dict, "detect") if query.payload is not None else {}
        if request is None:
            raise codec.CodecError("malformed detect request")
        label = request.get("label")
        timeout_s = float(request.get("timeout_s", 5.0))
        result = self.backend.detect(self.latest_cloud(timeout_s), label)
        self.publish(self._pub, result)
        return result


class SynergyNode(Node):
    """Answers `synergy/plan` queries: `{"op": "grasp"|"manipulation", "request": {...}}`."""

    kind = "synergy"

    def _declare(self) -> None:
        self._inputs.append(self.session.declare_queryable(self.key("plan"), self._on_query))
        self._pub = self.session.declare_publisher(self.key("trajectory"))
        self._declared.append(self._pub)

    def _on_query(self, query: Any) -> None:
        self._enqueue(lambda: self._reply_query(query, lambda: self._plan(query)))

    def _plan(self, query: Any) -> Any:
        msg = self.decode(query.payload, dict, "plan") if query.payload is not None else None
        if msg is None or msg.get("op") not in ("grasp", "manipulation") or not isinstance(msg.get("request"), dict):
            raise codec.CodecError("a plan request is {'op': 'grasp'|'manipulation', 'request': {...}}")
        fn = self.backend.plan_grasp if msg["op"] == "grasp" else self.backend.plan_manipulation
        traj = fn(msg["request"])
        self.publish(self._pub, traj)
        return traj


class _MotionNode(Node):
    """Shared by hand and arm: goal queryable with ack, stop subscriber, state publisher."""

    goal_type: type = object

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._stop_requested = threading.Event()

    def _declare(self) -> None:
        self._inputs.append(self.session.declare_queryable(self.key("goal"), self._on_goal))
        self._inputs.append(self.session.declare_subscriber(self.key("stop"), self._on_stop))
        self._inputs.append(self.session.liveliness().declare_subscriber(
            commander_key(self.cell), self._on_commander, history=True))
        self._accepted = self.session.declare_publisher(self.key("goal", "accepted"))
        self._state_pub = self.session.declare_publisher(self.key("state"))
        self._declared += [self._accepted, self._state_pub]
        rate = self.rate_hz if self.rate_hz > 0 else 50.0
        self._thread(lambda: self._periodic(1.0 / rate, self._publish_state), "state")

    def _on_goal(self, query: Any) -> None:
        self._enqueue(lambda: self._reply_query(query, lambda: self._accept(query)))

    def _accept(self, query: Any) -> dict[str, Any]:
        goal = self.decode(query.payload, self.goal_type, "goal") if query.payload is not None else None
        if goal is None:
            raise codec.CodecError(f"a {self.kind}/goal query carries a {self.goal_type.__name__}")
        self._start_goal(goal)
        self.publish(self._accepted, goal)
        return {"ok": True, "goal_id": goal.goal_id}

    def _start_goal(self, goal: Any) -> None:
        raise NotImplementedError

    def _on_commander(self, sample: Any) -> None:
        """The commanding process's token went (it died, or its link did): stop now, as `stop` does."""
        import zenoh

        if sample.kind == zenoh.SampleKind.DELETE:
            self.log("warning", f"commander {sample.key_expr} vanished: holding")
            self._on_stop(sample)

    def _on_stop(self, sample: Any) -> None:
        self.stats.received += 1
        self._stop_requested.set()
        try:
            self._queue.put_nowait(lambda: None)     # wake the worker
        except queue.Full:
            pass

    def _work(self) -> None:
        while not self._closing.is_set():
            try:
                item = self._queue.get(timeout=0.05)
            except queue.Empty:
                item = None
            if self._stop_requested.is_set():        # stop goes before anything queued
                self._stop_requested.clear()
                self._call(self.backend.stop)
            if item is not None:
                self._call(item)

    def _publish_state(self) -> None:
        try:
            state = self.backend.state()
        except Exception as exc:
            self.stats.errors += 1
            self.stats.last_error = f"{type(exc).__name__}: {exc}"
            return
        if state is not None:
            self.publish(self._state_pub, state)


class HandNode(_MotionNode):
    """The hand: `hand/goal` (follow), `hand/command`, `hand/stop`, `hand/state` at `rate_hz`.

    `hand/clear_error` (a query, no payload needed) calls the backend's `clear_error()` and answers
    `{"ok": True, "fault": <what the hand still reports>}`; a backend without one answers an error.
    """

    kind = "hand"
    goal_type = HandGoal

    def _declare(self) -> None:
        super()._declare()
        self._inputs.append(self.session.declare_subscriber(self.key("command"), self._on_command))
        self._inputs.append(self.session.declare_queryable(self.key("clear_error"), self._on_clear))

    def _on_clear(self, query: Any) -> None:
        self._enqueue(lambda: self._reply_query(query, self._clear))

    def _clear(self) -> dict[str, Any]:
        clear = getattr(self.backend, "clear_error", None)
        if clear is None:
            raise NotImplementedError(f"this hand backend ({type(self.backend).__name__}) has no clear_error")
        left = clear()
        self.log("info", f"clear_error over the bus: {'cleared' if not left else 'still reports ' + str(left)}")
        return {"ok": True, "fault": str(left or "")}

    def _on_command(self, sample: Any) -> None:
        payload = sample.payload.to_bytes()
        self._enqueue(lambda: self._command(payload))

    def _command(self, payload: bytes) -> None:
        cmd = self.decode(payload, HandCommand, "command")
        if cmd is not None:
            self.backend.command(cmd)

    def _start_goal(self, goal: HandGoal) -> None:
        self.backend.follow(goal)


class ArmNode(_MotionNode):
    """The arm: `arm/goal` (move), `arm/stop`, `arm/state` at `rate_hz`."""

    kind = "arm"
    goal_type = ArmGoal

    def _start_goal(self, goal: ArmGoal) -> None:
        self.backend.move(goal)


NODE_TYPES: dict[str, type[Node]] = {
    "sensor": SensorNode, "perception": PerceptionNode, "synergy": SynergyNode,
    "hand": HandNode, "arm": ArmNode,
}


def serve(backend: Any, kind: str, session: Any, cell: Any, rate_hz: float | None = None) -> Node:
    """Serve a connected `backend` of `kind` on `session` for `cell` (a name or CellConfig).

    Returns the started node; `node.close()` stops it (the backend stays connected).
    """
    from ksyn_runtime.cellconfig import DEFAULT_RATE_HZ, CellConfig
    from ksyn_runtime.errors import UserInputError

    if kind not in NODE_TYPES:
        raise UserInputError(f"unknown backend kind {kind!r}; kinds are {', '.join(NODE_TYPES)}")
    name = cell.name if isinstance(cell, CellConfig) else str(cell)
    if rate_hz is None:
        rate_hz = cell.backends[kind].rate_hz if isinstance(cell, CellConfig) else DEFAULT_RATE_HZ[kind]
    return NODE_TYPES[kind](backend, session, name, rate_hz=rate_hz).start()
