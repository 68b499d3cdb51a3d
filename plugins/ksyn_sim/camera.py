"""The simulated RGB-D camera: ray-cast frames of a scene at RealSense D435 intrinsics.

Geometry: one ray per pixel through a pinhole with the D435's colour-camera intrinsics at 640×480,
fx = fy = 615 px, cx = 320, cy = 240 (`D435_INTRINSICS`; typical factory values of that sensor
are fx ≈ 615..617, cx ≈ 318..324, cy ≈ 238..244; the depth stream is aligned to colour, as
`rs2::align` gives it). Other image sizes scale these. Rays are cast with Open3D's
`RaycastingScene` against the table and each primitive of each object (one mesh per primitive,
so the hit's geometry id tells the object and the colour).

Depth noise (`DepthNoise`): the D435's RMS depth error is σ_z = z² · s / (f · b) (Intel's
"depth RMS error" formula, stereo disparity error propagated to depth), with baseline b = 50 mm,
depth focal length f = 383 px at 640×480 and sub-pixel matching noise s = 0.03 px, i.e.
σ_z ≈ 0.0015 · z² m (1.5 mm at 1 m, 0.5 mm at 0.6 m). It is applied along the ray, so a point's
x and y move with its depth as a re-projected disparity error does.

Invalid pixels (NaN, as an organized RealSense cloud has them):

- no hit, or depth outside the D435's range `RANGE_M` (0.1 m .. 3 m);
- stereo shadow: the point is hidden from the second imager, 50 mm along the camera's +x;
- depth edges: the far side of a depth jump larger than 1 cm + 2 % of the depth always; the near
  side with probability `edge_dropout` per frame (stereo matching fails at discontinuities).

Colour: the primitive's linear RGB, Lambert shading under an overhead light plus a head light,
gamma-encoded to sRGB, with Gaussian noise of `color_noise` (in 0..255 units) per channel.

The static part (ray hits, shading, masks) is cached per scene: a frame only adds fresh noise, so
`SimCamera.read` costs a few milliseconds. Example:

    cloud = render_scene("bench_5_objects", seed=1)        # organized 640x480 Cloud, camera frame
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d

from ksyn_runtime.messages import Cloud
from ksyn_runtime.sensors import FramePacer
from ksyn_sim.models import PartMesh, object_part_meshes, table_mesh
from ksyn_sim.scene import confine_scene, load_scene, resolve_scene_path

#: Colour-camera intrinsics of a RealSense D435 at 640×480 (pixels); see the module docstring.
D435_INTRINSICS = {"width": 640, "height": 480, "fx": 615.0, "fy": 615.0, "cx": 320.0, "cy": 240.0}
#: Usable depth range of the D435, metres.
RANGE_M = (0.1, 3.0)
#: Distance between the two imagers along the camera's x axis, metres.
BASELINE_M = 0.050

#: Label of pixels that hit nothing, and of the table; object i of the scene has label i + 1.
LABEL_NONE = -1
LABEL_TABLE = 0


@dataclass(frozen=True)
class DepthNoise:
    """The noise model of a frame (defaults: the D435 as the module docstring derives it)."""

    k_per_m: float = 0.0015       # σ_z = k · z², metres
    edge_jump_m: float = 0.01     # depth jump (plus edge_jump_rel · z) that makes an edge
    edge_jump_rel: float = 0.02
    edge_dropout: float = 0.5     # probability that a near-side edge pixel is invalid
    color_noise: float = 2.0      # σ of the colour noise, 0..255 units


def intrinsics(width: int = 640, height: int = 480) -> np.ndarray:
    """The 3×3 camera matrix K for a `width`×`height` image (the D435's, scaled)."""
    sx, sy = width / D435_INTRINSICS["width"], height / D435_INTRINSICS["height"]
    return np.array([[D435_INTRINSICS["fx"] * sx, 0.0, D435_INTRINSICS["cx"] * sx],
                     [0.0, D435_INTRINSICS["fy"] * sy, D435_INTRINSICS["cy"] * sy],
                     [0.0, 0.0, 1.0]])


def scene_parts(scene: dict[str, Any]) -> tuple[list[PartMesh], list[int]]:
    """The scene's meshes (table first) and each one's label (0 table, i + 1 object i)."""
    tab = scene["table"]
    meshes = [table_mesh(tuple(tab["size_m"]), tuple(tab["center_m"]), tab["height_m"], tuple(tab["color"]))]
    labels = [LABEL_TABLE]
    for i, obj in enumerate(scene["objects"]):
        for part in object_part_meshes(obj["name"], obj["x"], obj["y"], obj["yaw_rad"], tab["height_m"]):
            meshes.append(part)
            labels.append(i + 1)
    return meshes, labels


def _srgb(linear: np.ndarray) -> np.ndarray:
    """Linear RGB 0..1 to sRGB 0..255 (float)."""
    x = np.clip(linear, 0.0, 1.0)
    return 255.0 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


class SceneRenderer:
    """Casts the rays of one scene once and makes noisy frames of it.

    `window` = (u0, v0, u1, v1) renders only that pixel rectangle (u1, v1 exclusive), e.g. around
    one object for training; frames are then organized clouds of the window's size.
    """

    def __init__(self, scene: dict[str, Any] | str | Path, *, width: int = 640, height: int = 480,
                 window: tuple[int, int, int, int] | None = None, noise: DepthNoise | None = None) -> None:
        self.scene = scene if isinstance(scene, dict) else load_scene(scene)
        self.width, self.height = int(width), int(height)
        self.K = intrinsics(self.width, self.height)
        self.noise = noise or DepthNoise()
        self.window = window or (0, 0, self.width, self.height)
        self._static: dict[str, np.ndarray] | None = None

    # -- static part ---------------------------------------------------------------------------
    def _cast(self) -> dict[str, np.ndarray]:
        u0, v0, u1, v1 = self.window
        T = np.asarray(self.scene["cam2base"], float)
        R, origin = T[:3, :3], T[:3, 3]
        meshes, labels = scene_parts(self.scene)
        rc = o3d.t.geometry.RaycastingScene()
        for m in meshes:
            rc.add_triangles(o3d.core.Tensor(m.vertices), o3d.core.Tensor(m.triangles))
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        h, w = v1 - v0, u1 - u0
        n_px = h * w
        # ray directions with unit z in the camera frame, so the hit distance is the depth z
        dirs_cam = np.empty((h, w, 3), np.float32)
        dirs_cam[..., 0] = ((np.arange(u0, u1) - cx) / fx)[None, :]
        dirs_cam[..., 1] = ((np.arange(v0, v1) - cy) / fy)[:, None]
        dirs_cam[..., 2] = 1.0
        dirs_cam = dirs_cam.reshape(-1, 3)
        rays = np.empty((n_px, 6), np.float32)
        rays[:, :3] = origin
        rays[:, 3:] = dirs_cam @ R.T.astype(np.float32)
        hit = rc.cast_rays(o3d.core.Tensor(rays))
        z = hit["t_hit"].numpy()
        valid = np.isfinite(z)
        vi = np.flatnonzero(valid)
        gid = hit["geometry_ids"].numpy()[vi].astype(np.int64)
        normals = hit["primitive_normals"].numpy()[vi]
        lab = np.full(n_px, LABEL_NONE, np.int32)
        lab[vi] = np.asarray(labels, np.int32)[gid]
        # Lambert shading: overhead light (from +z, slightly forward) plus a head light along the view
        light = (np.array([-0.3, 0.0, 1.0]) / np.linalg.norm([-0.3, 0.0, 1.0])).astype(np.float32)
        d_valid = rays[vi, 3:]
        view_cos = np.abs(np.einsum("ij,ij->i", normals, d_valid)) / np.linalg.norm(d_valid, axis=1)
        shade = np.clip(0.30 + 0.50 * np.abs(normals @ light) + 0.25 * view_cos, 0.0, 1.05)
        color_of = np.asarray([m.color for m in meshes], np.float32)
        srgb = np.zeros((n_px, 3), np.float32)
        srgb[vi] = _srgb(color_of[gid] * shade[:, None])

        # stereo shadow: the segment from the hit point to the second imager must be free
        shadow = np.zeros(n_px, bool)
        if len(vi):
            pts = origin + d_valid * z[vi, None]
            to_second = (origin + R[:, 0] * BASELINE_M) - pts
            dist = np.linalg.norm(to_second, axis=1)
            srays = np.empty((len(vi), 6), np.float32)
            srays[:, 3:] = to_second / dist[:, None]
            srays[:, :3] = pts + srays[:, 3:] * 1e-4
            t2 = rc.cast_rays(o3d.core.Tensor(srays))["t_hit"].numpy()
            shadow[vi] = t2 < dist - 2e-3
        far_edge, near_edge = self._edges(z.reshape(h, w))
        return {"z": z, "dirs_cam": dirs_cam, "labels": lab, "srgb": srgb,
                "fixed_invalid": (~valid) | shadow | far_edge.ravel(), "near_edge": near_edge.ravel()}

    def _edges(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels on the far and on the near side of a depth discontinuity (4-neighbourhood)."""
        zf = np.where(np.isfinite(z), z, 1e3)
        far = np.zeros(z.shape, bool)
        near = np.zeros(z.shape, bool)
        thr = self.noise.edge_jump_m + self.noise.edge_jump_rel * zf
        for axis in (0, 1):
            d = np.diff(zf, axis=axis)
            t = thr[:-1, :] if axis == 0 else thr[:, :-1]
            a = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(None, -1))
            b = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
            jump_up = d > t        # the second pixel is farther
            jump_down = -d > t     # the first pixel is farther
            far[b] |= jump_up
            near[a] |= jump_up
            far[a] |= jump_down
            near[b] |= jump_down
        return far, near & ~far

    @property
    def static(self) -> dict[str, np.ndarray]:
        """The cached ray hits: depth, labels, shaded colours, masks (flat, row-major)."""
        if self._static is None:
            self._static = self._cast()
        return self._static

    # -- frames -------------------------------------------------------------------------------
    def frame(self, rng: np.random.Generator, *, stamp_s: float = 0.0, seq: int = 0) -> tuple[Cloud, np.ndarray]:
        """A noisy frame and the ground-truth label of each pixel (`LABEL_*` or object index + 1)."""
        s = self.static
        z_true = s["z"]
        n = z_true.size
        with np.errstate(invalid="ignore"):
            z = z_true + np.float32(self.noise.k_per_m) * z_true * z_true * rng.standard_normal(n, dtype=np.float32)
            invalid = s["fixed_invalid"] | (z < RANGE_M[0]) | (z > RANGE_M[1])
        invalid |= s["near_edge"] & (rng.random(n, dtype=np.float32) < self.noise.edge_dropout)
        z[invalid] = np.nan
        pts = s["dirs_cam"] * z[:, None]
        col = s["srgb"] + np.float32(self.noise.color_noise) * rng.standard_normal((n, 3), dtype=np.float32)
        colors = np.clip(np.rint(col), 0, 255).astype(np.uint8)
        u0, v0, u1, v1 = self.window
        labels = np.where(invalid, LABEL_NONE, s["labels"]).astype(np.int32)
        cloud = Cloud(points=pts, colors=colors, frame_id="camera", stamp_s=stamp_s,
                      width=u1 - u0, height=v1 - v0, seq=seq)
        return cloud, labels


def render_scene(scene: dict[str, Any] | str | Path, seed: int = 0, *, width: int = 640, height: int = 480) -> Cloud:
    """One organized frame (`width`×`height`, NaN where invalid) of `scene`, camera optical frame.

    `scene` is a dict from `load_scene`/`make_scene`, a shipped scene's name or a file path
    (the ray casting of a named or file scene is cached: a repeated call only draws new noise).
    """
    cloud, _ = render_labelled(scene, seed, width=width, height=height)
    return cloud


def render_labelled(scene: dict[str, Any] | str | Path, seed: int = 0, *, width: int = 640, height: int = 480,
                    window: tuple[int, int, int, int] | None = None) -> tuple[Cloud, np.ndarray]:
    """Like `render_scene`, plus each pixel's ground-truth label (-1 none/invalid, 0 table, i + 1 object i)."""
    if isinstance(scene, dict):
        renderer = SceneRenderer(scene, width=width, height=height, window=window)
    else:   # a scene file: reuse its cast rays while the file is unchanged
        path = resolve_scene_path(scene).resolve()
        renderer = _file_renderer(str(path), path.stat().st_mtime_ns, width, height, window)
    return renderer.frame(np.random.default_rng(seed))


@functools.lru_cache(maxsize=8)
def _file_renderer(path: str, mtime_ns: int, width: int, height: int,
                   window: tuple[int, int, int, int] | None) -> SceneRenderer:
    renderer = SceneRenderer(load_scene(path), width=width, height=height, window=window)
    _ = renderer.static
    return renderer


def object_pixels(scene: dict[str, Any], index: int, *, width: int = 640, height: int = 480) -> np.ndarray:
    """Image coordinates (u, v) of the 8 corners of object `index`'s bounding box, shape (8, 2).

    Corners behind the camera get NaN.
    """
    from ksyn_sim.models import pose_matrix
    from ksyn_sim.shapes import bounds_m

    obj = scene["objects"][index]
    lo, hi = bounds_m(obj["name"])
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    T = pose_matrix(obj["x"], obj["y"], obj["yaw_rad"], scene["table"]["height_m"])
    world = corners @ T[:3, :3].T + T[:3, 3]
    cam2base = np.asarray(scene["cam2base"], float)
    cam = (world - cam2base[:3, 3]) @ cam2base[:3, :3]
    uv = (cam @ intrinsics(width, height).T)[:, :2] / cam[:, 2:3]
    uv[cam[:, 2] <= 0] = np.nan
    return uv


def object_in_view(scene: dict[str, Any], index: int, *, width: int = 640, height: int = 480,
                   margin_px: int = 0) -> bool:
    """Whether object `index` lies wholly inside the image (with `margin_px` to spare)."""
    uv = object_pixels(scene, index, width=width, height=height)
    return bool(np.all(np.isfinite(uv)) and uv.min() >= margin_px and uv[:, 0].max() < width - margin_px
                and uv[:, 1].max() < height - margin_px)


def object_window(scene: dict[str, Any], index: int, *, width: int = 640, height: int = 480,
                  margin_px: int = 6) -> tuple[int, int, int, int]:
    """The pixel rectangle (u0, v0, u1, v1) that holds object `index` of `scene` in the image."""
    uv = object_pixels(scene, index, width=width, height=height)
    if not np.all(np.isfinite(uv)):
        return 0, 0, width, height
    u0, v0 = np.floor(np.min(uv, axis=0)).astype(int) - margin_px
    u1, v1 = np.ceil(np.max(uv, axis=0)).astype(int) + margin_px + 1
    return int(max(0, u0)), int(max(0, v0)), int(min(width, u1)), int(min(height, v1))


class SimCamera:
    """Sensor backend `sim`: frames of a scene at `rate_hz`, fresh noise each, on `clock`'s time.

    Parameters: `scene` (a shipped scene's name or a path), `rate_hz` (default 15), `seed`
    (noise of the frame sequence), `width`/`height` (default 640×480). `read` blocks until the
    next frame is due (at most `timeout_s`) and returns it, or None when it is not due in time.
    """

    def __init__(self, scene: str = "bench_5_objects", rate_hz: float = 15.0, seed: int = 0, *,
                 width: int = 640, height: int = 480, clock: Any = None, cell: Any = None) -> None:
        from ksyn_runtime.clock import WallClock
        from ksyn_runtime.errors import UserInputError

        if not (isinstance(rate_hz, int | float) and rate_hz > 0):
            raise UserInputError(f"sensor sim: rate_hz must be a positive number, got {rate_hz!r}")
        confine_scene(scene, cell)         # a scene file named in a cell stays in the allowed folders
        self.scene = load_scene(scene)     # checked now: a bad scene fails at construction
        self.rate_hz = float(rate_hz)
        for name, value, lo, hi in (("seed", seed, 0, 2**32 - 1), ("width", width, 16, 4096), ("height", height, 16, 4096)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
                raise UserInputError(f"sensor sim: {name} must be an integer in [{lo}, {hi}], got {value!r}")
        self.seed = int(seed)
        self.width, self.height = int(width), int(height)
        self.clock = clock or WallClock()
        self._renderer: SceneRenderer | None = None
        self._rng = np.random.default_rng(self.seed)
        self._seq = 0
        self._pacer = FramePacer(self.rate_hz, self.clock)
        self._lock = threading.Lock()

    @property
    def cam2base(self) -> np.ndarray:
        """The camera optical frame -> base transform of the scene (4×4)."""
        return np.asarray(self.scene["cam2base"], float)

    def connect(self) -> None:
        if self._renderer is None:
            self._renderer = SceneRenderer(self.scene, width=self.width, height=self.height)
            _ = self._renderer.static        # cast once, now
        self._pacer.reset()

    def disconnect(self) -> None:
        self._renderer = None

    def read(self, timeout_s: float = 1.0) -> Cloud | None:
        from ksyn_runtime.errors import DeviceNotConnectedError

        with self._lock:
            if self._renderer is None:
                raise DeviceNotConnectedError("sensor sim: call connect() first")
            stamp = self._pacer.wait(timeout_s)
            if stamp is None:
                return None
            cloud, _ = self._renderer.frame(self._rng, stamp_s=stamp, seq=self._seq)
            self._seq += 1
            return cloud
