"""The run recorder: every bus sample of a cell into one MCAP file, written from a background thread.

Channels:

* ``ksyn/<cell>/...`` (the key expression itself): every sample's codec bytes as they came,
  message encoding ``ksyn-codec`` (decode with ``ksyn_runtime.codec.decode``), no schema;
* ``/<cell>/cloud`` ``foxglove.PointCloud``, ``/tf`` ``foxglove.FrameTransform`` (base <- marker <- camera),
  ``/<cell>/detections`` ``foxglove.SceneUpdate``, ``/<cell>/hand/state``, ``/<cell>/hand/command``,
  ``/<cell>/arm/state``, ``/<cell>/tree``, ``/<cell>/log``, ``/<cell>/synergy/trajectory``: JSON with
  a JSON Schema, for Foxglove's 3D and plot panels.

Crash safety (DESIGN.md §10): chunks of 64 KiB, and the open chunk is closed and flushed to the file
at least every ``flush_interval_s`` (0.25 s), so a SIGKILL loses well under a second and the file's
prefix stays readable by the non-seeking reader (``ksyn log info`` recovers it). The zenoh callback
only copies the payload into a queue; conversion and writing happen in the writer thread.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from pathlib import Path
from typing import Any

from ksyn_runtime import codec
from ksyn_runtime.bus.keys import cell_prefix, key
from ksyn_runtime.messages import ArmState, Cloud, DetectResult, HandCommand, HandState, SynergyTrajectory
from ksyn_runtime.recording import schemas

log = logging.getLogger("ksyn.recording")

RAW_ENCODING = "ksyn-codec"
CHUNK_SIZE = 64 * 1024
MAX_QUEUED_BYTES = 512 * 1024 * 1024


class Recorder:
    """Record a cell's bus to ``path``; ``start(session)`` subscribes, ``close(outcome)`` finalises."""

    def __init__(self, path: str | Path, cell: Any, attachments: dict[str, bytes] | None = None,
                 metadata: dict[str, dict[str, str]] | None = None, flush_interval_s: float = 0.25) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.cell = cell
        self.cell_name = cell.name if hasattr(cell, "name") else str(cell)
        self.transforms = getattr(cell, "transforms", None)
        rec = getattr(cell, "recording", {}) or {}
        self.cloud_period_s = 1.0 / float(rec.get("foxglove_cloud_hz", 1.0)) if rec.get("foxglove_cloud_hz", 1.0) else 0.0
        self.cloud_points = int(rec.get("foxglove_cloud_points", 60000))
        self.flush_interval_s = flush_interval_s
        self.counts: dict[str, int] = {}
        self.dropped = 0
        self.errors = 0
        self._queued_bytes = 0
        self._lock = threading.Lock()
        self._queue: queue.Queue = queue.Queue()
        self._file = open(self.path, "wb")  # noqa: SIM115 - kept open for the run, closed in close()
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="ksyn")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._last_cloud_ns = -1
        self._views: dict[str, str] | None = None
        self._sub: Any = None
        self._thread: threading.Thread | None = None
        self._closed = False
        now = time.time_ns()
        for name, data in (attachments or {}).items():
            media = "application/yaml" if name.endswith((".yaml", ".yml")) else "application/octet-stream"
            self._writer.add_attachment(create_time=now, log_time=now, name=name, media_type=media, data=bytes(data))
        for name, values in (metadata or {}).items():
            self._writer.add_metadata(name, {str(k): str(v) for k, v in values.items()})
        if self.transforms is not None:
            self._write_tf(now)
        self._writer.flush()

    # -- input side -------------------------------------------------------------------------------
    def start(self, session: Any = None) -> Recorder:
        """Start the writer thread and, given a session, subscribe to ``ksyn/<cell>/**``."""
        self._thread = threading.Thread(target=self._run, name="ksyn-recorder", daemon=True)
        self._thread.start()
        if session is not None:
            self._sub = session.declare_subscriber(cell_prefix(self.cell_name), self._on_sample)
        return self

    def flush(self, timeout_s: float = 10.0) -> bool:
        """Wait until everything queued so far is written and flushed to the file (True if it was)."""
        if self._thread is None or self._closed:
            return False
        done = threading.Event()
        self._queue.put(done)
        return done.wait(timeout_s)

    def _on_sample(self, sample: Any) -> None:
        self.record(str(sample.key_expr), sample.payload.to_bytes())

    def record(self, key_expr: str, data: bytes, t_ns: int | None = None) -> None:
        """Queue one sample (never blocks; drops and counts beyond the memory budget)."""
        t_ns = time.time_ns() if t_ns is None else t_ns
        with self._lock:
            if self._closed or self._queued_bytes + len(data) > MAX_QUEUED_BYTES:
                self.dropped += 1
                return
            self._queued_bytes += len(data)
        self._queue.put((key_expr, data, t_ns))

    # -- writer thread ------------------------------------------------------------------------------
    def _run(self) -> None:
        last_flush = time.monotonic()
        dirty = False
        while True:
            # Block without a deadline while nothing waits to be flushed: an idle recorder that
            # polled with a zero timeout would spin and starve every other thread of the GIL.
            timeout = max(0.0, self.flush_interval_s - (time.monotonic() - last_flush)) if dirty else None
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = False
            if item is None:
                break
            if isinstance(item, threading.Event):        # flush() marker
                self._writer.flush()
                last_flush, dirty = time.monotonic(), False
                item.set()
                continue
            if item:
                key_expr, data, t_ns = item
                with self._lock:
                    self._queued_bytes -= len(data)
                try:
                    self._write_sample(key_expr, data, t_ns)
                except Exception as exc:  # one bad sample must not stop the log
                    self.errors += 1
                    log.warning("recorder: could not write %s: %s", key_expr, exc)
                dirty = True
            if dirty and time.monotonic() - last_flush >= self.flush_interval_s:
                self._writer.flush()
                last_flush = time.monotonic()
                dirty = False

    def _channel(self, topic: str, encoding: str, schema: str | None = None) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = 0
            if schema is not None:
                sid = self._schemas.get(schema, 0)
                if not sid:
                    sid = self._writer.register_schema(name=schema, encoding="jsonschema",
                                                       data=json.dumps(schemas.SCHEMAS[schema]).encode())
                    self._schemas[schema] = sid
            cid = self._writer.register_channel(topic=topic, message_encoding=encoding, schema_id=sid)
            self._channels[topic] = cid
        return cid

    def _add(self, topic: str, data: bytes, t_ns: int, encoding: str = "json", schema: str | None = None) -> None:
        cid = self._channel(topic, encoding, schema)
        seq = self.counts.get(topic, 0)
        self._writer.add_message(channel_id=cid, log_time=t_ns, publish_time=t_ns, data=data, sequence=seq)
        self.counts[topic] = seq + 1

    def _add_json(self, topic: str, schema: str, value: dict[str, Any], t_ns: int) -> None:
        self._add(topic, json.dumps(value, separators=(",", ":"), allow_nan=False).encode(), t_ns, "json", schema)

    def _write_tf(self, t_ns: int) -> None:
        for tf in schemas.frame_transforms(self.transforms, t_ns):
            self._add_json("/tf", "foxglove.FrameTransform", tf, t_ns)

    def _write_sample(self, key_expr: str, data: bytes, t_ns: int) -> None:
        self._add(key_expr, data, t_ns, RAW_ENCODING)
        view = self._view_of(key_expr)
        if view is None:
            return
        if view == "cloud" and (self._last_cloud_ns >= 0 and t_ns - self._last_cloud_ns < self.cloud_period_s * 1e9):
            return
        try:
            value = codec.decode(data)
        except codec.CodecError:
            self.errors += 1
            return
        prefix = f"/{self.cell_name}"
        if view == "cloud" and isinstance(value, Cloud):
            self._last_cloud_ns = t_ns
            self._add_json(f"{prefix}/cloud", "foxglove.PointCloud",
                           schemas.point_cloud(value, t_ns, self.cloud_points), t_ns)
            if self.transforms is not None:
                self._write_tf(t_ns)
        elif view == "detections" and isinstance(value, DetectResult):
            self._add_json(f"{prefix}/detections", "foxglove.SceneUpdate", schemas.scene_update(value, t_ns), t_ns)
        elif view == "hand_state" and isinstance(value, HandState):
            self._add_json(f"{prefix}/hand/state", "ksyn.HandState", schemas.hand_state(value, t_ns), t_ns)
        elif view == "hand_command" and isinstance(value, HandCommand):
            self._add_json(f"{prefix}/hand/command", "ksyn.HandCommand", schemas.hand_command(value, t_ns), t_ns)
        elif view == "arm_state" and isinstance(value, ArmState):
            self._add_json(f"{prefix}/arm/state", "ksyn.ArmState", schemas.arm_state(value, t_ns), t_ns)
        elif view == "trajectory" and isinstance(value, SynergyTrajectory):
            self._add_json(f"{prefix}/synergy/trajectory", "ksyn.Json", schemas.any_json(value, t_ns), t_ns)
        elif view in ("tree", "log"):
            self._add_json(f"{prefix}/{view}", "ksyn.Json", schemas.any_json(value, t_ns), t_ns)

    def _view_of(self, key_expr: str) -> str | None:
        if self._views is None:
            c = self.cell_name
            self._views = {key(c, "sensor", "cloud"): "cloud", key(c, "perception", "detections"): "detections",
                           key(c, "hand", "state"): "hand_state", key(c, "hand", "command"): "hand_command",
                           key(c, "arm", "state"): "arm_state", key(c, "synergy", "trajectory"): "trajectory",
                           key(c, "tree"): "tree", key(c, "log"): "log"}
        return self._views.get(key_expr)

    # -- end ----------------------------------------------------------------------------------------
    def close(self, outcome: dict[str, Any] | None = None) -> None:
        """Stop recording, write what is queued, the outcome metadata and the summary; close the file."""
        if self._closed:
            return
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:  # the session went first
                pass
        with self._lock:
            self._closed = True
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join()
        else:
            self._drain()
        self._writer.add_metadata("ksyn.outcome", {str(k): str(v) for k, v in (outcome or {}).items()})
        self._writer.add_metadata("ksyn.recorder", {"dropped": str(self.dropped), "errors": str(self.errors),
                                                    "messages": str(sum(self.counts.values()))})
        self._writer.finish()
        self._file.close()

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if isinstance(item, threading.Event):
                item.set()
                continue
            self._write_sample(*item)
