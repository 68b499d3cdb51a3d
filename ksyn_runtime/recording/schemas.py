"""JSON Schemas and converters for the log's viewer channels (Foxglove's well-known schemas, JSON form).

Foxglove identifies ``foxglove.PointCloud``, ``foxglove.FrameTransform`` and ``foxglove.SceneUpdate``
by the schema name with message encoding ``json`` and schema encoding ``jsonschema``; the schemas
below follow the field layout of foxglove/schemas ``schemas/jsonschema/*.json`` (``bytes`` fields
are base64 strings in JSON). Hand and arm state, commands, tree snapshots and log lines get ksyn's
own JSON Schemas so that Foxglove's plot panel can follow joints, forces, currents, grip force and
synergy values. No protobuf dependency is needed.

Converters take decoded messages (``ksyn_runtime.messages``) and return JSON-ready dicts; they are
pure, so tests validate their output against the schemas with ``jsonschema``.
"""

from __future__ import annotations

import base64
import math
from typing import Any

import numpy as np

from ksyn_runtime.codec import to_jsonable
from ksyn_runtime.messages import ArmState, Cloud, DetectResult, HandCommand, HandState

# -- schema building blocks -----------------------------------------------------------------------
_NUM = {"type": "number"}
_STR = {"type": "string"}
_INT0 = {"type": "integer", "minimum": 0}


def _obj(title: str | None, props: dict[str, Any], required: tuple[str, ...] = (), **extra: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props, **extra}
    if title:
        out["title"] = title
    if required:
        out["required"] = list(required)
    return out


TIME = _obj("time", {"sec": _INT0, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
            ("sec", "nsec"))
DURATION = _obj("duration", {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0,
                                                                  "maximum": 999_999_999}}, ("sec", "nsec"))
VECTOR3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM}, ("x", "y", "z"))
QUATERNION = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM}, ("x", "y", "z", "w"))
POSE = _obj("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION}, ("position", "orientation"))
COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM}, ("r", "g", "b", "a"))
NUMERIC_TYPE = {"title": "foxglove.NumericType", "oneOf": [
    {"title": name, "const": i} for i, name in enumerate(
        ("UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "FLOAT32", "FLOAT64"))]}
PACKED_FIELD = _obj("foxglove.PackedElementField", {"name": _STR, "offset": _INT0, "type": NUMERIC_TYPE},
                    ("name", "offset", "type"))

POINT_CLOUD = _obj("foxglove.PointCloud", {
    "timestamp": TIME, "frame_id": _STR, "pose": POSE, "point_stride": _INT0,
    "fields": {"type": "array", "items": PACKED_FIELD},
    "data": {"type": "string", "contentEncoding": "base64"},
}, ("timestamp", "frame_id", "pose", "point_stride", "fields", "data"),
    description="A collection of N-dimensional points")

FRAME_TRANSFORM = _obj("foxglove.FrameTransform", {
    "timestamp": TIME, "parent_frame_id": _STR, "child_frame_id": _STR,
    "translation": VECTOR3, "rotation": QUATERNION,
}, ("timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"),
    description="A transform between two reference frames in 3D space")

_CUBE = _obj("foxglove.CubePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR}, ("pose", "size", "color"))
_TEXT = _obj("foxglove.TextPrimitive", {"pose": POSE, "billboard": {"type": "boolean"}, "font_size": _NUM,
                                        "scale_invariant": {"type": "boolean"}, "color": COLOR, "text": _STR},
             ("pose", "billboard", "font_size", "scale_invariant", "color", "text"))
_KV = _obj("foxglove.KeyValuePair", {"key": _STR, "value": _STR}, ("key", "value"))
_ARRAY = {"type": "array"}
SCENE_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": TIME, "frame_id": _STR, "id": _STR, "lifetime": DURATION, "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": _KV},
    "arrows": _ARRAY, "cubes": {"type": "array", "items": _CUBE}, "spheres": _ARRAY, "cylinders": _ARRAY,
    "lines": _ARRAY, "triangles": _ARRAY, "texts": {"type": "array", "items": _TEXT}, "models": _ARRAY,
}, ("timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "cubes", "texts"))
SCENE_ENTITY_DELETION = _obj("foxglove.SceneEntityDeletion", {
    "timestamp": TIME, "type": {"title": "foxglove.SceneEntityDeletionType",
                                "oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}]},
    "id": _STR}, ("timestamp", "type", "id"))
SCENE_UPDATE = _obj("foxglove.SceneUpdate", {
    "deletions": {"type": "array", "items": SCENE_ENTITY_DELETION},
    "entities": {"type": "array", "items": SCENE_ENTITY},
}, ("deletions", "entities"), description="An update to the entities displayed in a 3D scene")

_VEC6 = {"type": "array", "items": {"type": ["number", "null"]}, "minItems": 6, "maxItems": 6}
_NUMS = {"type": "array", "items": {"type": ["number", "null"]}}
HAND_STATE = _obj("ksyn.HandState", {
    "timestamp": TIME, "stamp_s": _NUM, "joint_names": {"type": "array", "items": _STR},
    "position_rad": _VEC6, "target_rad": _VEC6, "force_n": _VEC6, "current_a": _VEC6,
    "finger_status": {"type": "array", "items": {"enum": ["idle", "moving", "reached", "contact", "fault"]}},
    "goal_id": _STR, "goal_status": _STR, "grip_force_n": _NUM, "synergy": _NUMS, "fault": _STR,
}, ("timestamp", "stamp_s", "joint_names", "position_rad", "target_rad", "force_n", "current_a", "finger_status",
    "goal_id", "goal_status", "grip_force_n", "synergy", "fault"),
    description="INSPIRE-order hand feedback: radians, newtons, amperes")
HAND_COMMAND = _obj("ksyn.HandCommand", {
    "timestamp": TIME, "mode": {"enum": ["position", "hold", "open", "heartbeat"]},
    "position_rad": {"type": ["array", "null"], "items": {"type": "number"}}, "speed": _NUM,
}, ("timestamp", "mode", "position_rad", "speed"), description="A direct hand command")
ARM_STATE = _obj("ksyn.ArmState", {
    "timestamp": TIME, "stamp_s": _NUM, "pose": POSE, "frame_id": _STR, "goal_id": _STR, "goal_status": _STR,
    "fault": _STR}, ("timestamp", "stamp_s", "pose", "frame_id", "goal_id", "goal_status", "fault"))
ANY_JSON = _obj("ksyn.Json", {"timestamp": TIME, "value": {}}, ("timestamp", "value"),
                description="A bus sample as JSON (tree snapshots, log lines, plans)")

SCHEMAS: dict[str, dict[str, Any]] = {s["title"]: s for s in (
    POINT_CLOUD, FRAME_TRANSFORM, SCENE_UPDATE, HAND_STATE, HAND_COMMAND, ARM_STATE, ANY_JSON)}


# -- converters ------------------------------------------------------------------------------------
def time_from_ns(t_ns: int) -> dict[str, int]:
    return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}


def quaternion_from_matrix(R: np.ndarray) -> dict[str, float]:
    """Unit quaternion (x, y, z, w keys) of a 3×3 rotation matrix (Shepperd's branch choice)."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    return {"x": x / n, "y": y / n, "z": z / n, "w": w / n}


def _vec3(v: Any) -> dict[str, float]:
    v = np.asarray(v, float).reshape(3)
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


_IDENTITY_POSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def point_cloud(cloud: Cloud, t_ns: int, max_points: int = 60000) -> dict[str, Any]:
    """``foxglove.PointCloud`` of the finite points (every k-th, at most ``max_points``), with RGB."""
    pts = np.asarray(cloud.points, np.float32).reshape(-1, 3)
    keep = np.isfinite(pts).all(axis=1)
    idx = np.flatnonzero(keep)
    if max_points > 0 and len(idx) > max_points:
        idx = idx[:: int(math.ceil(len(idx) / max_points))]
    n = len(idx)
    has_rgb = cloud.colors is not None and len(cloud.colors) == len(pts)
    stride = 16 if has_rgb else 12
    buf = np.zeros((n, stride), np.uint8)
    buf[:, :12] = pts[idx].view(np.uint8).reshape(n, 12)
    fields = [{"name": c, "offset": 4 * i, "type": 7} for i, c in enumerate("xyz")]
    if has_rgb:
        buf[:, 12:15] = np.asarray(cloud.colors, np.uint8)[idx]
        buf[:, 15] = 255
        fields += [{"name": c, "offset": 12 + i, "type": 1} for i, c in enumerate(("red", "green", "blue", "alpha"))]
    return {"timestamp": time_from_ns(t_ns), "frame_id": cloud.frame_id or "camera", "pose": _IDENTITY_POSE,
            "point_stride": stride, "fields": fields, "data": base64.b64encode(buf.tobytes()).decode("ascii")}


def frame_transforms(transforms: dict[str, np.ndarray], t_ns: int) -> list[dict[str, Any]]:
    """``foxglove.FrameTransform`` records base <- marker <- camera (Eq. 6's chain)."""
    out = []
    for parent, child, name in (("base", "marker", "marker2base"), ("marker", "camera", "cam2marker")):
        T = np.asarray(transforms[name], float)
        out.append({"timestamp": time_from_ns(t_ns), "parent_frame_id": parent, "child_frame_id": child,
                    "translation": _vec3(T[:3, 3]), "rotation": quaternion_from_matrix(T[:3, :3])})
    return out


def _proper_rotation(axes: Any) -> np.ndarray:
    R = np.asarray(axes, float).reshape(3, 3)
    if np.linalg.det(R) < 0:
        R = R.copy()
        R[:, 2] *= -1
    return R


def scene_update(result: DetectResult, t_ns: int) -> dict[str, Any]:
    """``foxglove.SceneUpdate``: one cube and label per detection, in the base frame when known."""
    stamp = time_from_ns(t_ns)
    entities = []
    for i, det in enumerate(result.detections):
        in_base = det.centroid_base is not None
        centre = det.centroid_base if in_base else det.centroid_camera
        extent = det.extent_base if in_base and det.extent_base is not None else det.extent_camera
        axes = det.axes_base if in_base and det.axes_base is not None else det.axes_camera
        if in_base and det.axes_base is None:
            axes = np.eye(3)
        pose = {"position": _vec3(centre), "orientation": quaternion_from_matrix(_proper_rotation(axes))}
        text_pose = {"position": _vec3(np.asarray(centre, float) + [0, 0, 0.6 * float(np.max(extent))]),
                     "orientation": _IDENTITY_POSE["orientation"]}
        green = min(1.0, max(0.0, float(det.score)))
        entities.append({
            "timestamp": stamp, "frame_id": "base" if in_base else "camera", "id": f"detection{i}",
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
            "metadata": [{"key": "label", "value": det.label}, {"key": "score", "value": f"{det.score:.3f}"}],
            "arrows": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [], "models": [],
            "cubes": [{"pose": pose, "size": _vec3(extent), "color": {"r": 1.0 - green, "g": green, "b": 0.2, "a": 0.5}}],
            "texts": [{"pose": text_pose, "billboard": True, "font_size": 14.0, "scale_invariant": True,
                       "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": f"{det.label} {det.score:.2f}"}],
        })
    return {"deletions": [{"timestamp": stamp, "type": 1, "id": ""}], "entities": entities}


def _floats(v: Any) -> list[float | None]:
    return [None if not math.isfinite(x) else float(x) for x in np.asarray(v, float).ravel()]


def hand_state(state: HandState, t_ns: int) -> dict[str, Any]:
    """``ksyn.HandState`` JSON (non-finite numbers become null)."""
    return {"timestamp": time_from_ns(t_ns), "stamp_s": float(state.stamp_s), "joint_names": list(state.joint_names),
            "position_rad": _floats(state.position_rad), "target_rad": _floats(state.target_rad),
            "force_n": _floats(state.force_n), "current_a": _floats(state.current_a),
            "finger_status": list(state.finger_status), "goal_id": state.goal_id, "goal_status": state.goal_status,
            "grip_force_n": float(state.grip_force_n) if math.isfinite(state.grip_force_n) else 0.0,
            "synergy": _floats(state.synergy) if state.synergy is not None else [], "fault": state.fault}


def hand_command(cmd: HandCommand, t_ns: int) -> dict[str, Any]:
    pos = None if cmd.position_rad is None else [float(x) for x in np.nan_to_num(np.asarray(cmd.position_rad, float))]
    return {"timestamp": time_from_ns(t_ns), "mode": cmd.mode, "position_rad": pos, "speed": float(cmd.speed)}


def arm_state(state: ArmState, t_ns: int) -> dict[str, Any]:
    pose = {"position": _vec3(state.pose.position_m),
            "orientation": dict(zip(("w", "x", "y", "z"), (float(q) for q in state.pose.orientation), strict=True))}
    return {"timestamp": time_from_ns(t_ns), "stamp_s": float(state.stamp_s), "pose": pose,
            "frame_id": state.pose.frame_id, "goal_id": state.goal_id, "goal_status": state.goal_status,
            "fault": state.fault}


def any_json(value: Any, t_ns: int) -> dict[str, Any]:
    return {"timestamp": time_from_ns(t_ns), "value": to_jsonable(value)}
