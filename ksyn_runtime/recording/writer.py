"""The run recorder: every bus sample of a cell into one MCAP file, with foxglove-sdk, from a background thread.

Every channel has a schema and every bus sample is stored once (docs/wire-format.md, "Run logs"):

* `/ksyn/<cell>/<key>`: the sample of bus key `ksyn/<cell>/<key>` as lossless JSON with a JSON
  Schema named after its message (`ksyn.HandState`, `ksyn.TreeSnapshot`...), see `jsonmsg`;
  log lines (`/ksyn/<cell>/log`) are `foxglove.Log`;
* a cloud's arrays are not in its JSON: an organised cloud is `/<cell>/camera/depth`
  (`foxglove.RawImage` 16UC1, mm) and `/<cell>/camera/color` (`foxglove.CompressedImage` JPEG)
  with `/<cell>/camera/calibration` (`foxglove.CameraCalibration`), an unorganised one is
  `/<cell>/camera/points` (`foxglove.PointCloud`, every point); the JSON says where they are;
* views for Foxglove's 3D panel, derived and not replayed (channel metadata `ksyn.view`):
  `/<cell>/cloud` (`foxglove.PointCloud`, one point per voxel, at the sensor rate),
  `/<cell>/detections` (`foxglove.SceneUpdate`), `/tf` (`foxglove.FrameTransforms`: the static
  base <- marker <- camera and tool <- hand once, the arm's tool pose and the hand's links from
  its joint angles by URDF forward kinematics), `/robot_description` (the hand's URDF),
  `/<cell>/teleop/keypoints` (`foxglove.PointCloud`: the 21 tracked human hand keypoints of `ksyn teach`),
  `/world/objects` (`foxglove.FrameTransform` per object, parent `base`: a simulated world's truth,
  from `ksyn/<cell>/world/objects`, e.g. the MuJoCo cell's).

Crash safety: see `channels`. The zenoh callback only queues the payload; decoding, conversion and
writing happen in the writer thread, which flushes at least every `flush_interval_s`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import queue
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime import codec
from ksyn_runtime.bus.keys import cell_prefix
from ksyn_runtime.bus.ratelimit import LogLimiter
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import ArmState, Cloud, DetectResult, HandKeypoints, HandState
from ksyn_runtime.recording import jsonmsg, views
from ksyn_runtime.recording.channels import LogChannels

log = logging.getLogger("ksyn.recording")

RAW_ENCODING = "ksyn-codec"      # the bus codec's name (docs/wire-format.md); no log channel uses it
MAX_QUEUED_BYTES = 512 * 1024 * 1024
HAND_PREFIX = "hand/"            # Foxglove frame prefix of the hand's URDF links
TOOL_FRAME = "tool"
VIEW = {"ksyn.view": "1"}


@dataclass(frozen=True)
class HandDrawing:
    """What the recorder needs to draw the hand: its URDF, the joint map and the spec's joint ranges."""

    urdf: Path
    urdf_joints: dict[str, str]
    joint_names: tuple[str, ...]
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    open_rad: np.ndarray


def hand_description(cell: Any, registry: Any = None) -> HandDrawing | None:
    """The cell's hand drawing from its `HandSpec` (URDF, joint map, ranges); None without one."""
    from ksyn_runtime.hands.cell import cell_hand_name

    backends = getattr(cell, "backends", {}) or {}
    if backends.get("hand") is None:
        return None
    if registry is None:
        from ksyn_runtime.registry import default_registry

        registry = default_registry()
    try:
        spec = registry.hand_spec(cell_hand_name(cell, registry))
    except Exception:       # a hand without a published spec (e.g. a test fake) is simply not drawn
        return None
    if not getattr(spec, "urdf", None):
        return None
    return HandDrawing(Path(spec.urdf), dict(spec.urdf_joints), tuple(spec.joint_names), np.asarray(spec.lower_rad),
                       np.asarray(spec.upper_rad), np.asarray(spec.open_posture_rad))


def _absolute_meshes(urdf_text: str, base: Path) -> str:
    """Mesh filenames made `file://` URLs next to the URDF, so a viewer on this machine finds them."""
    def fix(m: re.Match) -> str:
        name = m.group(2)
        if "://" in name or name.startswith("/"):
            return m.group(0)
        return f'{m.group(1)}"file://{(base / name).resolve()}"'
    return re.sub(r'(filename=)"([^"]*)"', fix, urdf_text)


class _NoFile:
    """The MCAP sink of a recorder without a file (`path=None`: a live view only)."""

    def attach(self, **_: Any) -> None:
        pass

    def write_metadata(self, *_: Any) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def log_file(path: str | Path) -> Path:
    """`path` made ready for a new log: its folder created; a `UserInputError` when it cannot be.

    Called before a cell opens (`ksyn run --log-dir`), so that a log folder that is a file or a place
    nobody may write is a one-line mistake before anything moves, not a failed cell.
    """
    path = Path(path)
    if path.is_dir():
        raise UserInputError("the log file is a folder; give a file name", str(path))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise UserInputError(f"the log folder {path.parent} is a file, not a folder", str(path)) from None
    except OSError as exc:
        raise UserInputError(f"cannot make the log folder {path.parent}: {exc.strerror or exc}", str(path)) from None
    if not path.parent.is_dir():
        raise UserInputError(f"the log folder {path.parent} is not a folder", str(path))
    return path


class Recorder:
    """Record a cell's bus to `path`; `start(session)` subscribes, `close(outcome)` finalises.

    With `path=None` nothing is written: the channels only feed other sinks (the live server of
    `ksyn monitor --connect EP --live-port P`).

    `channels` (a `LogChannels`) may be given to share the SDK context with a live WebSocket
    server: `rec = Recorder(path, cell); rec.channels.start_live(8765)` streams what is logged.
    Messages written once (static transforms, robot description, camera calibration) are kept in
    `latched`; `relog_latched(topic)` re-sends them to the live servers (not the file), for a
    client that subscribes late.
    """

    def __init__(self, path: str | Path | None, cell: Any, attachments: dict[str, bytes] | None = None,
                 metadata: dict[str, dict[str, str]] | None = None, flush_interval_s: float = 0.25,
                 registry: Any = None, channels: LogChannels | None = None) -> None:
        self.path = Path(path) if path is not None else None
        if self.path is not None:
            log_file(self.path)
        self.cell = cell
        self.cell_name = cell.name if hasattr(cell, "name") else str(cell)
        self.transforms = getattr(cell, "transforms", None)
        rec = getattr(cell, "recording", {}) or {}
        view_hz = float(rec.get("cloud_view_hz", 0) or 0)
        self.cloud_view_period_ns = int(1e9 / view_hz) if view_hz > 0 else 0
        self.voxel_m = float(rec.get("cloud_voxel_m", 0.005))
        tf_hz = float(rec.get("hand_tf_hz", 20.0) or 0)
        self.tf_period_ns = int(1e9 / tf_hz) if tf_hz > 0 else 0
        self.flush_interval_s = flush_interval_s
        self.counts: dict[str, int] = {}
        self.dropped = 0
        self.errors = 0
        self.cpu_s = 0.0                     # thread CPU time spent converting and writing
        self._limiter = LogLimiter(5.0)      # one warning per channel, then counted summaries
        self._queued_bytes = 0
        self._lock = threading.Lock()
        self._queue: queue.Queue = queue.Queue()
        self.channels = channels or LogChannels()
        try:
            self._mcap = self.channels.open_mcap(self.path) if self.path is not None else _NoFile()
        except Exception as exc:  # foxglove-sdk raises its own FoxgloveError for an unwritable file
            raise UserInputError(f"cannot write the log: {exc}", str(self.path)) from None
        self._last_view_ns = -1
        self._sync_flush_ns: int | None = None
        self._last_hand_tf_ns = -1
        self._last_arm_tf_ns = -1
        self._K: np.ndarray | None = None
        self._robot: Any = None
        self._hand: HandDrawing | None = None
        self._retarget_plans: dict[tuple[str, ...], tuple] = {}
        self._sub: Any = None
        self._thread: threading.Thread | None = None
        self._closed = False
        self._prefix = f"ksyn/{self.cell_name}/"
        self._started = time.monotonic()
        self.latched: list[tuple[Any, Any, int]] = []
        self._encodings: dict[str, str] = {}     # key -> the zenoh encoding its first sample carried
        now = time.time_ns()
        for name, data in (attachments or {}).items():
            media = "application/yaml" if name.endswith((".yaml", ".yml")) else "application/octet-stream"
            self._mcap.attach(log_time=now, create_time=now, name=name, media_type=media, data=bytes(data))
        for name, values in (metadata or {}).items():
            self._mcap.write_metadata(name, {str(k): str(v) for k, v in values.items()})
        self._write_static(now, hand_description(cell, registry))
        self._mcap.flush()

    # -- input side -------------------------------------------------------------------------------
    def start(self, session: Any = None) -> Recorder:
        """Start the writer thread and, given a session, subscribe to `ksyn/<cell>/**`."""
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
        key_expr = str(sample.key_expr)
        if key_expr not in self._encodings:            # read by the writer thread after this put
            self._encodings[key_expr] = str(sample.encoding)
        self.record(key_expr, sample.payload.to_bytes())

    def record(self, key_expr: str, data: bytes, t_ns: int | None = None) -> None:
        """Queue one sample (never blocks; drops and counts beyond the memory budget)."""
        t_ns = time.time_ns() if t_ns is None else t_ns
        with self._lock:
            if self._closed or self._queued_bytes + len(data) > MAX_QUEUED_BYTES:
                self.dropped += 1
                return
            self._queued_bytes += len(data)
        self._queue.put((key_expr, data, t_ns))

    def write(self, key_expr: str, data: bytes, t_ns: int) -> None:
        """Convert and write one sample now, in the caller's thread, for a caller with no writer thread.

        The file is flushed every `flush_interval_s` of sample time, as the writer thread flushes it
        by wall time, so a benchmark that feeds a stream faster than real time writes the same chunks.
        """
        if self._thread is not None or self._closed:
            raise RuntimeError("Recorder.write is for a recorder that was not started")
        c0 = time.thread_time()
        self._write_one(key_expr, data, t_ns)
        if self._sync_flush_ns is None or t_ns - self._sync_flush_ns >= self.flush_interval_s * 1e9:
            if self._sync_flush_ns is not None:
                self._mcap.flush()
            self._sync_flush_ns = t_ns
        self.cpu_s += time.thread_time() - c0

    # -- writer thread ------------------------------------------------------------------------------
    def _run(self) -> None:
        last_flush = time.monotonic()
        dirty = False
        while True:
            # Block without a deadline while nothing waits to be flushed (an idle recorder costs nothing).
            timeout = max(0.0, self.flush_interval_s - (time.monotonic() - last_flush)) if dirty else None
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = False
            if item is None:
                break
            c0 = time.thread_time()
            if isinstance(item, threading.Event):        # flush() marker
                self._mcap.flush()
                last_flush, dirty = time.monotonic(), False
                self.cpu_s += time.thread_time() - c0
                item.set()
                continue
            if item:
                key_expr, data, t_ns = item
                with self._lock:
                    self._queued_bytes -= len(data)
                self._write_one(key_expr, data, t_ns)
                dirty = True
            if dirty and time.monotonic() - last_flush >= self.flush_interval_s:
                self._mcap.flush()
                last_flush = time.monotonic()
                dirty = False
            self.cpu_s += time.thread_time() - c0

    def _write_one(self, key_expr: str, data: bytes, t_ns: int) -> None:
        try:
            self._write_sample(key_expr, data, t_ns)
        except Exception as exc:  # one bad sample must not stop the log
            self.errors += 1
            for line in self._limiter.note(f"write {key_expr}", f"recorder: could not write {key_expr}: {exc}",
                                           f"samples not written on {key_expr}"):
                log.warning("%s", line)

    def _log(self, ch: Any, msg: Any, t_ns: int, latch: bool = False) -> None:
        self.channels.log(ch, msg, t_ns)
        if latch:
            with self._lock:
                self.latched = [x for x in self.latched if x[0] is not ch or ch.topic() == "/tf"] + [(ch, msg, t_ns)]
        topic = ch.topic()
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def relog_latched(self, topic: str) -> int:
        """Send the once-only messages of `topic` again to the live servers (a late subscriber needs them).

        They go to the topic's live twin only (see `LogChannels`): the file keeps each message once.
        Returns how many were sent.
        """
        with self._lock:
            if self._closed:
                return 0
            msgs = [msg for ch, msg, _ in self.latched if ch.topic() == topic]
        return self.channels.relog_live(topic, msgs, time.time_ns())

    def _bus_meta(self, key_expr: str, value: Any = None) -> dict[str, str]:
        enc = self._encodings.get(key_expr) or codec.encoding_name(value)
        return {"ksyn.key": key_expr, "ksyn.codec": str(codec.VERSION), "ksyn.encoding": enc}

    def _write_json(self, key_expr: str, value: Any, t_ns: int, extra: dict[str, Any] | None = None) -> None:
        tail = key_expr[len(self._prefix):] if key_expr.startswith(self._prefix) else key_expr
        topic = "/" + key_expr
        ch = self.channels.get(topic) or self.channels.json(topic, jsonmsg.schema_for(value, tail),
                                                            self._bus_meta(key_expr, value))
        obj = jsonmsg.to_json(value)
        if extra:
            obj.update(extra)
        self._log(ch, json.dumps(obj, separators=(",", ":"), allow_nan=False).encode(), t_ns)

    def _write_sample(self, key_expr: str, data: bytes, t_ns: int) -> None:
        try:
            value = codec.decode(data)
        except codec.CodecError as exc:
            self.errors += 1
            log.warning("recorder: undecodable sample on %s: %s", key_expr, exc)
            return
        tail = key_expr[len(self._prefix):] if key_expr.startswith(self._prefix) else ""
        if isinstance(value, Cloud):
            self._write_cloud(key_expr, value, t_ns)
        elif tail == "log" and isinstance(value, dict) and set(value) <= {"stamp_s", "level", "node", "message"}:
            ch = self.channels.typed("/" + key_expr, "Log", self._bus_meta(key_expr, value))
            self._log(ch, views.log_message(value, t_ns), t_ns)
        else:
            self._write_json(key_expr, value, t_ns)
            if isinstance(value, DetectResult):
                ch = self.channels.typed(f"/{self.cell_name}/detections", "SceneUpdate", VIEW)
                self._log(ch, views.scene_update(value, t_ns), t_ns)
            elif isinstance(value, HandState):
                self._write_hand_tf(value, t_ns)
            elif isinstance(value, ArmState):
                self._write_arm_tf(value, t_ns)
            elif tail == "world/objects" and isinstance(value, dict):
                self._write_world(value, t_ns)
            elif isinstance(value, HandKeypoints):
                ch = self.channels.typed(f"/{self.cell_name}/teleop/keypoints", "PointCloud", VIEW)
                self._log(ch, views.points_cloud(value.points, None, value.frame_id or "camera", t_ns), t_ns)

    def _write_world(self, value: dict[str, Any], t_ns: int) -> None:
        """A simulated world's truth (e.g. the MuJoCo cell's): one `foxglove.FrameTransform` per object."""
        ch = self.channels.typed("/world/objects", "FrameTransform", VIEW)
        for tf in value.get("transforms") or ():
            p, q = tf["translation"], tf["rotation"]
            T = views.pose_matrix([p["x"], p["y"], p["z"]], [q["w"], q["x"], q["y"], q["z"]])
            self._log(ch, views.frame_transform(tf["parent_frame_id"], tf["child_frame_id"], T, t_ns), t_ns)

    # -- clouds -------------------------------------------------------------------------------------
    def _write_cloud(self, key_expr: str, cloud: Cloud, t_ns: int) -> None:
        c = self.cell_name
        frame = cloud.frame_id or "camera"
        n = len(np.asarray(cloud.points).reshape(-1, 3))
        organised = cloud.width > 0 and cloud.height > 0 and cloud.width * cloud.height == n
        K = views.fit_intrinsics(cloud) if organised else None
        arrays: dict[str, Any]
        if K is not None:
            meta = {"ksyn.key": key_expr, "ksyn.field": "points"}
            if self._K is None or not np.allclose(K, self._K, rtol=1e-6, atol=1e-6):
                self._K = K
                cal = self.channels.typed(f"/{c}/camera/calibration", "CameraCalibration", meta, latched=True)
                self._log(cal, views.camera_calibration(K, cloud.width, cloud.height, frame, t_ns), t_ns, latch=True)
            self._log(self.channels.typed(f"/{c}/camera/depth", "RawImage", meta), views.depth_image(cloud, t_ns), t_ns)
            arrays = {"points": {"topic": f"/{c}/camera/depth", "kind": "depth16", "K": K.ravel().tolist()}}
            img = views.color_image(cloud, t_ns)
            if img is not None:
                ch = self.channels.typed(f"/{c}/camera/color", "CompressedImage", {**meta, "ksyn.field": "colors"})
                self._log(ch, img, t_ns)
                arrays["colors"] = {"topic": f"/{c}/camera/color", "kind": "jpeg"}
        else:
            meta = {"ksyn.key": key_expr, "ksyn.field": "points"}
            ch = self.channels.typed(f"/{c}/camera/points", "PointCloud", meta)
            self._log(ch, views.points_cloud(cloud.points, cloud.colors, frame, t_ns), t_ns)
            arrays = {"points": {"topic": f"/{c}/camera/points", "kind": "pointcloud"}}
            if cloud.colors is not None:
                arrays["colors"] = {"topic": f"/{c}/camera/points", "kind": "pointcloud"}
        header = dataclasses.replace(cloud, points=np.zeros((0, 3), np.float32), colors=None)
        self._write_json(key_expr, header, t_ns, {"$arrays": arrays})
        if self.cloud_view_period_ns and self._last_view_ns >= 0 and t_ns - self._last_view_ns < self.cloud_view_period_ns:
            return
        self._last_view_ns = t_ns
        ch = self.channels.typed(f"/{c}/cloud", "PointCloud", VIEW)
        self._log(ch, views.voxel_cloud(cloud, t_ns, self.voxel_m), t_ns)

    # -- transforms ---------------------------------------------------------------------------------
    def _tf(self, transforms: list[Any], t_ns: int, latch: bool = False) -> None:
        from foxglove.messages import FrameTransforms

        self._log(self.channels.typed("/tf", "FrameTransforms", VIEW, latched=True), FrameTransforms(transforms=transforms),
                  t_ns, latch)

    def _write_static(self, t_ns: int, hand: HandDrawing | None) -> None:
        tfs = []
        if self.transforms is not None:
            for parent, child, name in (("base", "marker", "marker2base"), ("marker", "camera", "cam2marker")):
                tfs.append(views.frame_transform(parent, child, self.transforms[name], t_ns))
        if hand is not None:
            from ksyn_runtime.urdf import Robot, UrdfError

            path = hand.urdf
            try:
                text = path.read_text()
                self._robot = Robot(text)
            except (OSError, UrdfError) as exc:
                log.warning("recorder: hand not drawn: %s: %s", path, exc)
                self._robot = None
            if self._robot is not None:
                self._hand = hand
                schema = {"title": "std_msgs/String", "type": "object", "properties": {"data": {"type": "string"}},
                          "description": "The hand's URDF (Foxglove URDF layer: topic /robot_description)"}
                ch = self.channels.json("/robot_description", schema, VIEW, latched=True)
                self._log(ch, json.dumps({"data": _absolute_meshes(text, path.parent)}).encode(), t_ns, latch=True)
                tfs.append(views.frame_transform(TOOL_FRAME, HAND_PREFIX + self._robot.root, np.eye(4), t_ns))
                for parent, child, T in self._robot.local_transforms({}):
                    if self._robot.by_child[child].kind == "fixed":
                        tfs.append(views.frame_transform(HAND_PREFIX + parent, HAND_PREFIX + child, T, t_ns))
        if tfs:
            self._tf(tfs, t_ns, latch=True)

    def _write_hand_tf(self, state: HandState, t_ns: int) -> None:
        if self._robot is None or (self._last_hand_tf_ns >= 0 and t_ns - self._last_hand_tf_ns < self.tf_period_ns):
            return
        self._last_hand_tf_ns = t_ns
        positions = self._urdf_positions(tuple(state.joint_names), np.asarray(state.position_rad, float).reshape(-1))
        tfs = [views.frame_transform(HAND_PREFIX + p, HAND_PREFIX + c, T, t_ns)
               for p, c, T in self._robot.local_transforms(positions) if self._robot.by_child[c].kind != "fixed"]
        self._tf(tfs, t_ns)

    def _urdf_positions(self, names: tuple[str, ...], q: np.ndarray) -> dict[str, float]:
        """URDF joint values of a hand state (its joints in its own order, mapped through the spec)."""
        from ksyn_runtime.urdf import retarget

        plan = self._retarget_plans.get(names)
        if plan is None:
            hand, robot = self._hand, self._robot
            rows = []
            for k, name in enumerate(names):
                joint = robot.by_name.get(hand.urdf_joints.get(name, ""))
                if joint is not None and name in hand.joint_names:
                    i = hand.joint_names.index(name)
                    rows.append((k, joint.name, hand.lower_rad[i], hand.upper_rad[i], hand.open_rad[i],
                                 joint.lower if np.isfinite(joint.lower) else 0.0,
                                 joint.upper if np.isfinite(joint.upper) else 0.0))
            cols = list(zip(*rows, strict=True)) if rows else [[]] * 7
            plan = self._retarget_plans[names] = (np.array(cols[0], int), list(cols[1]),
                                                  *(np.array(c, float) for c in cols[2:]))
        idx, urdf_names, lo, hi, op, ulo, uhi = plan
        if len(idx) == 0 or len(q) <= int(idx.max()):
            return {}
        values = retarget(q[idx], lo, hi, op, ulo, uhi)
        return dict(zip(urdf_names, values.tolist(), strict=True))

    def _write_arm_tf(self, state: ArmState, t_ns: int) -> None:
        if self._last_arm_tf_ns >= 0 and t_ns - self._last_arm_tf_ns < self.tf_period_ns:
            return
        self._last_arm_tf_ns = t_ns
        T = views.pose_matrix(state.pose.position_m, state.pose.orientation)
        self._tf([views.frame_transform(state.pose.frame_id or "base", TOOL_FRAME, T, t_ns)], t_ns)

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
        for line in self._limiter.flush():
            log.warning("%s", line)
        self._mcap.write_metadata("ksyn.outcome", {str(k): str(v) for k, v in (outcome or {}).items()} or
                                  {"status": "unknown"})
        wall = max(time.monotonic() - self._started, 1e-9)
        self._mcap.write_metadata("ksyn.recorder", {"dropped": str(self.dropped), "errors": str(self.errors),
                                                    "messages": str(sum(self.counts.values())),
                                                    "writer_cpu_s": f"{self.cpu_s:.3f}", "wall_s": f"{wall:.3f}",
                                                    "writer_cpu_share": f"{self.cpu_s / wall:.4f}"})
        self._mcap.close()
        self.channels.close()

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if isinstance(item, threading.Event):
                item.set()
                continue
            self._write_one(*item)
