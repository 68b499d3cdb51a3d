"""Foxglove well-known messages (protobuf, via foxglove-sdk) made from ksyn messages, and back.

* `voxel_cloud`: `foxglove.PointCloud` of one point per occupied voxel (its centre, the colour of
  its first point), the light 3D view of a cloud;
* `depth_images` / `cloud_from_images`: an organised cloud as the pair a depth camera itself gives,
  `foxglove.RawImage` `16UC1` depth in millimetres (0 = no return) and `foxglove.CompressedImage`
  JPEG colour, with the pinhole `foxglove.CameraCalibration` fitted to the cloud; the cloud comes
  back from them at the sensor's precision (1 mm depth, as a RealSense reports it);
* `scene_update` (detections as boxes and labels), `frame_transform`, `log_message` / `log_value`.

Everything here is pure apart from the JPEG codec (Pillow, in memory).
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np
from foxglove import messages as fs

from ksyn_runtime.messages import Cloud, DetectResult

DEPTH_SCALE_M = 0.001          # metres per unit of a 16UC1 depth image
JPEG_QUALITY = 90


def timestamp(t_ns: int) -> fs.Timestamp:
    return fs.Timestamp(int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000))


def stamp_ns(stamp_s: float) -> int:
    """A message's `stamp_s` (seconds) as integer nanoseconds, never negative."""
    return max(0, int(round(float(stamp_s) * 1e9))) if math.isfinite(stamp_s) else 0


def quaternion_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix (Shepperd's branch choice)."""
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
    return x / n, y / n, z / n, w / n


def _quat(R: np.ndarray) -> fs.Quaternion:
    x, y, z, w = quaternion_xyzw(R)
    return fs.Quaternion(x=x, y=y, z=z, w=w)


def _vec3(v: Any) -> fs.Vector3:
    v = np.asarray(v, float).reshape(3)
    return fs.Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _identity_pose() -> fs.Pose:
    return fs.Pose(position=fs.Vector3(x=0.0, y=0.0, z=0.0), orientation=fs.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def frame_transform(parent: str, child: str, T: np.ndarray, t_ns: int) -> fs.FrameTransform:
    T = np.asarray(T, float)
    return fs.FrameTransform(timestamp=timestamp(t_ns), parent_frame_id=parent, child_frame_id=child,
                             translation=_vec3(T[:3, 3]), rotation=_quat(T[:3, :3]))


def pose_matrix(position: Any, orientation_wxyz: Any) -> np.ndarray:
    """4x4 of a ksyn `Pose` (quaternion w, x, y, z)."""
    w, x, y, z = (float(q) for q in np.asarray(orientation_wxyz, float).reshape(4))
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = np.asarray(position, float).reshape(3)
    return T


# -- clouds ----------------------------------------------------------------------------------------
def finite_rows(pts: np.ndarray) -> np.ndarray:
    """Mask of the (n, 3) points whose three coordinates are finite.

    Column by column: `np.isfinite(pts).all(axis=1)` reduces over a length-3 axis and is about ten
    times slower on a 640x480 cloud, a large part of the recorder's time per frame.
    """
    return np.isfinite(pts[:, 0]) & np.isfinite(pts[:, 1]) & np.isfinite(pts[:, 2])


def voxel_indices(points: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(index of the first finite point of each occupied voxel, integer voxel coordinates)."""
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    finite = np.flatnonzero(finite_rows(pts))
    if len(finite) == 0:
        return finite, np.zeros((0, 3), np.int64)
    cells = np.floor(pts[finite] / np.float32(voxel_m)).astype(np.int64)
    lo = cells.min(axis=0)
    span = cells.max(axis=0) - lo + 1
    linear = ((cells[:, 0] - lo[0]) * span[1] + (cells[:, 1] - lo[1])) * span[2] + (cells[:, 2] - lo[2])
    _, first = np.unique(linear, return_index=True)
    return finite[first], cells[first]


def voxel_cloud(cloud: Cloud, t_ns: int, voxel_m: float = 0.005, pixel_step: int = 2) -> fs.PointCloud:
    """`foxglove.PointCloud` with one point (the voxel centre, float32 x y z, RGBA) per occupied voxel.

    An organised cloud is first thinned to every `pixel_step`-th row and column (at table range a
    pixel spans about 1 mm, well under a voxel).
    """
    pts = np.asarray(cloud.points, np.float32).reshape(-1, 3)
    sel = None
    if pixel_step > 1 and cloud.width > 0 and cloud.height > 0 and cloud.width * cloud.height == len(pts):
        grid = np.arange(len(pts)).reshape(cloud.height, cloud.width)
        sel = grid[::pixel_step, ::pixel_step].ravel()
        pts = pts[sel]
    idx, cells = voxel_indices(pts, voxel_m)
    if sel is not None:
        idx = sel[idx]
    n = len(idx)
    buf = np.zeros((n, 16), np.uint8)
    centres = ((cells.astype(np.float64) + 0.5) * voxel_m).astype(np.float32)
    buf[:, :12] = centres.view(np.uint8).reshape(n, 12)
    colors = cloud.colors
    if colors is not None and len(colors) == len(np.asarray(cloud.points).reshape(-1, 3)):
        buf[:, 12:15] = np.asarray(colors, np.uint8).reshape(-1, 3)[idx]
    else:
        buf[:, 12:15] = 200
    buf[:, 15] = 255
    F = fs.PackedElementFieldNumericType
    fields = [fs.PackedElementField(name=c, offset=4 * i, type=F.Float32) for i, c in enumerate("xyz")]
    fields += [fs.PackedElementField(name=c, offset=12 + i, type=F.Uint8)
               for i, c in enumerate(("red", "green", "blue", "alpha"))]
    return fs.PointCloud(timestamp=timestamp(t_ns), frame_id=cloud.frame_id or "camera", pose=_identity_pose(),
                         point_stride=16, fields=fields, data=buf.tobytes())


def points_cloud(points: np.ndarray, colors: np.ndarray | None, frame_id: str, t_ns: int) -> fs.PointCloud:
    """Every point of an unorganised cloud, float32 x y z (+ RGBA when coloured): nothing dropped."""
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    n = len(pts)
    stride = 16 if colors is not None else 12
    buf = np.zeros((n, stride), np.uint8)
    buf[:, :12] = pts.view(np.uint8).reshape(n, 12)
    F = fs.PackedElementFieldNumericType
    fields = [fs.PackedElementField(name=c, offset=4 * i, type=F.Float32) for i, c in enumerate("xyz")]
    if colors is not None:
        buf[:, 12:15] = np.asarray(colors, np.uint8).reshape(-1, 3)
        buf[:, 15] = 255
        fields += [fs.PackedElementField(name=c, offset=12 + i, type=F.Uint8)
                   for i, c in enumerate(("red", "green", "blue", "alpha"))]
    return fs.PointCloud(timestamp=timestamp(t_ns), frame_id=frame_id, pose=_identity_pose(), point_stride=stride,
                         fields=fields, data=buf.tobytes())


def points_from_cloud_bytes(data: bytes, stride: int, n_fields_rgb: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """The inverse of `points_cloud`'s packing: (points (n, 3) float32, colours (n, 3) uint8 or None)."""
    raw = np.frombuffer(data, np.uint8).reshape(-1, stride)
    pts = raw[:, :12].copy().view(np.float32).reshape(-1, 3)
    cols = raw[:, 12:15].copy() if n_fields_rgb else None
    return pts, cols


def fit_intrinsics(cloud: Cloud) -> np.ndarray | None:
    """The pinhole K (3x3) of an organised cloud, by least squares on x/z against the pixel column/row.

    None when the cloud is not organised or has too few valid points to fit.
    """
    w, h = int(cloud.width), int(cloud.height)
    pts = np.asarray(cloud.points, np.float32).reshape(-1, 3)
    if w <= 0 or h <= 0 or w * h != len(pts):
        return None
    valid = finite_rows(pts) & (pts[:, 2] > 0)
    if valid.sum() < 16:
        return None
    i = np.flatnonzero(valid)[::7]      # a least-squares line through 1/7 of the pixels is as good
    u, v = (i % w).astype(np.float64), (i // w).astype(np.float64)
    xz = pts[i, 0].astype(np.float64) / pts[i, 2]
    yz = pts[i, 1].astype(np.float64) / pts[i, 2]
    a, b = np.polyfit(u, xz, 1)
    c, d = np.polyfit(v, yz, 1)
    if abs(a) < 1e-9 or abs(c) < 1e-9:
        return None
    fx, fy = 1.0 / a, 1.0 / c
    return np.array([[fx, 0.0, -b * fx], [0.0, fy, -d * fy], [0.0, 0.0, 1.0]])


def camera_calibration(K: np.ndarray, width: int, height: int, frame_id: str, t_ns: int) -> fs.CameraCalibration:
    K = np.asarray(K, float)
    P = np.zeros((3, 4))
    P[:, :3] = K
    return fs.CameraCalibration(timestamp=timestamp(t_ns), frame_id=frame_id, width=int(width), height=int(height),
                                distortion_model="plumb_bob", D=[0.0] * 5, K=[float(x) for x in K.ravel()],
                                R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], P=[float(x) for x in P.ravel()])


def depth_mm(cloud: Cloud) -> np.ndarray:
    """The organised cloud's z as uint16 millimetres (h, w); 0 where there is no valid point."""
    z = np.asarray(cloud.points, np.float32).reshape(-1, 3)[:, 2]
    mm = np.where(np.isfinite(z) & (z > 0), np.rint(z / np.float32(DEPTH_SCALE_M)), 0)
    return np.clip(mm, 0, 65535).astype(np.uint16).reshape(int(cloud.height), int(cloud.width))


def depth_image(cloud: Cloud, t_ns: int) -> fs.RawImage:
    d = depth_mm(cloud)
    return fs.RawImage(timestamp=timestamp(t_ns), frame_id=cloud.frame_id or "camera", width=d.shape[1],
                       height=d.shape[0], encoding="16UC1", step=2 * d.shape[1], data=d.astype("<u2").tobytes())


def jpeg(rgb: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, np.uint8), "RGB").save(out, format="JPEG", quality=quality)
    return out.getvalue()


def unjpeg(data: bytes) -> np.ndarray:
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB"), np.uint8)


def color_image(cloud: Cloud, t_ns: int) -> fs.CompressedImage | None:
    if cloud.colors is None:
        return None
    rgb = np.asarray(cloud.colors, np.uint8).reshape(int(cloud.height), int(cloud.width), 3)
    return fs.CompressedImage(timestamp=timestamp(t_ns), frame_id=cloud.frame_id or "camera", data=jpeg(rgb),
                              format="jpeg")


def cloud_from_images(depth: np.ndarray, K: np.ndarray, rgb: np.ndarray | None = None, **fields: Any) -> Cloud:
    """The organised cloud back from a depth image (uint16 mm) and K; NaN where depth is 0."""
    h, w = depth.shape
    K = np.asarray(K, float)
    z = depth.astype(np.float32) * np.float32(DEPTH_SCALE_M)
    u = np.arange(w, dtype=np.float32)[None, :]
    v = np.arange(h, dtype=np.float32)[:, None]
    pts = np.empty((h, w, 3), np.float32)
    pts[..., 0] = (u - np.float32(K[0, 2])) / np.float32(K[0, 0]) * z
    pts[..., 1] = (v - np.float32(K[1, 2])) / np.float32(K[1, 1]) * z
    pts[..., 2] = z
    pts[depth == 0] = np.nan
    colors = None if rgb is None else np.asarray(rgb, np.uint8).reshape(-1, 3).copy()
    return Cloud(points=pts.reshape(-1, 3), colors=colors, width=w, height=h, **fields)


# -- detections, logs -------------------------------------------------------------------------------
def _proper_rotation(axes: Any) -> np.ndarray:
    R = np.asarray(axes, float).reshape(3, 3)
    if np.linalg.det(R) < 0:
        R = R.copy()
        R[:, 2] *= -1
    return R


def scene_update(result: DetectResult, t_ns: int) -> fs.SceneUpdate:
    """`foxglove.SceneUpdate`: one box and label per detection, in the base frame when known."""
    stamp = timestamp(t_ns)
    entities = []
    for i, det in enumerate(result.detections):
        in_base = det.centroid_base is not None
        centre = det.centroid_base if in_base else det.centroid_camera
        extent = det.extent_base if in_base and det.extent_base is not None else det.extent_camera
        axes = det.axes_base if in_base and det.axes_base is not None else det.axes_camera
        if in_base and det.axes_base is None:
            axes = np.eye(3)
        pose = fs.Pose(position=_vec3(centre), orientation=_quat(_proper_rotation(axes)))
        text_pose = fs.Pose(position=_vec3(np.asarray(centre, float) + [0, 0, 0.6 * float(np.max(extent))]),
                            orientation=fs.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
        green = min(1.0, max(0.0, float(det.score)))
        entities.append(fs.SceneEntity(
            timestamp=stamp, frame_id="base" if in_base else "camera", id=f"detection{i}",
            lifetime=fs.Duration(0, 0), frame_locked=False,
            metadata=[fs.KeyValuePair(key="label", value=det.label),
                      fs.KeyValuePair(key="score", value=f"{det.score:.3f}")],
            cubes=[fs.CubePrimitive(pose=pose, size=_vec3(extent),
                                    color=fs.Color(r=1.0 - green, g=green, b=0.2, a=0.5))],
            texts=[fs.TextPrimitive(pose=text_pose, billboard=True, font_size=14.0, scale_invariant=True,
                                    color=fs.Color(r=1.0, g=1.0, b=1.0, a=1.0),
                                    text=f"{det.label} {det.score:.2f}")]))
    return fs.SceneUpdate(deletions=[fs.SceneEntityDeletion(timestamp=stamp, type=fs.SceneEntityDeletionType.All,
                                                            id="")], entities=entities)


_LEVELS = {"debug": 1, "info": 2, "warning": 3, "warn": 3, "error": 4, "fatal": 5, "critical": 5}
_LEVEL_NAMES = {1: "debug", 2: "info", 3: "warning", 4: "error", 5: "fatal"}
_LEVEL_MEMBERS = (fs.LogLevel.Unknown, fs.LogLevel.Debug, fs.LogLevel.Info, fs.LogLevel.Warning, fs.LogLevel.Error,
                  fs.LogLevel.Fatal)


def log_message(value: dict[str, Any], t_ns: int) -> fs.Log:
    """`foxglove.Log` of a bus log line `{"stamp_s", "level", "node", "message"}`."""
    level = _LEVEL_MEMBERS[_LEVELS.get(str(value.get("level", "")).lower(), 0)]
    stamp = value.get("stamp_s")
    ts = timestamp(stamp_ns(stamp)) if isinstance(stamp, int | float) else timestamp(t_ns)
    return fs.Log(timestamp=ts, level=level, message=str(value.get("message", "")), name=str(value.get("node", "")))


def log_value(msg: Any) -> dict[str, Any]:
    """The bus log line back from a decoded protobuf `foxglove.Log`."""
    stamp_s = msg.timestamp.seconds + msg.timestamp.nanos * 1e-9
    return {"stamp_s": stamp_s, "level": _LEVEL_NAMES.get(int(msg.level), "unknown"), "node": msg.name,
            "message": msg.message}
