"""Synthetic tabletop clouds for the perception tests (no renderer needed).

The camera sits at the origin looking along +z (optical frame: x right, y down); the table is the
plane y = TABLE_Y below it. Boxes stand on the table; only the faces that face the camera are
sampled, as a depth camera sees them, with 1 mm noise.
"""

from __future__ import annotations

import numpy as np

from ksyn_runtime.messages import Cloud

TABLE_Y = 0.35          # the table plane is y = 0.35 m: normal (0, -1, 0), d = 0.35 (camera side)
STEP = 0.003


def _grid(u_len: float, v_len: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    u = np.arange(0.0, u_len + 1e-9, step)
    v = np.arange(0.0, v_len + 1e-9, step)
    uu, vv = np.meshgrid(u, v)
    return uu.ravel(), vv.ravel()


def box_surface(center_xz: tuple[float, float], size: tuple[float, float, float], base_height: float = 0.0,
                step: float = STEP) -> np.ndarray:
    """Camera-facing faces of an axis-aligned box (sx along x, sy the height, sz along z) whose
    bottom is `base_height` above the table."""
    cx, cz = center_xz
    sx, sh, sz = size
    y0 = TABLE_Y - base_height          # bottom (larger y = lower)
    y1 = y0 - sh                        # top
    x0, z0 = cx - sx / 2, cz - sz / 2
    faces = []
    u, v = _grid(sx, sz, step)                      # top face, normal -y
    faces.append(np.stack([x0 + u, np.full_like(u, y1), z0 + v], axis=1))
    u, v = _grid(sx, sh, step)                      # front face (towards the camera), normal -z
    faces.append(np.stack([x0 + u, y1 + v, np.full_like(u, z0)], axis=1))
    u, v = _grid(sz, sh, step)                      # the side face that looks at the camera
    side_x = x0 if cx > 0 else x0 + sx
    faces.append(np.stack([np.full_like(u, side_x), y1 + v, z0 + u], axis=1))
    return np.concatenate(faces)


def table(x_range=(-0.4, 0.4), z_range=(0.5, 1.1), step: float = 0.005) -> np.ndarray:
    u, v = _grid(x_range[1] - x_range[0], z_range[1] - z_range[0], step)
    return np.stack([x_range[0] + u, np.full_like(u, TABLE_Y), z_range[0] + v], axis=1)


def scene(objects: list[np.ndarray], *, seed: int = 0, noise_m: float = 0.001, n_nan: int = 500,
          organized: bool = False) -> tuple[Cloud, np.ndarray]:
    """A cloud of the table plus `objects` (each an (n, 3) array), shuffled, with NaN rows.

    Returns `(cloud, truth)`: truth[i] = -2 for NaN rows, -1 for the table, k for object k.
    """
    rng = np.random.default_rng(seed)
    parts = [table()] + list(objects)
    truth = np.concatenate([np.full(len(p), k - 1) for k, p in enumerate(parts)])
    pts = np.concatenate(parts)
    pts = pts + rng.normal(0.0, noise_m, pts.shape)
    colors = np.zeros((len(pts), 3), np.uint8)
    palette = np.array([[200, 180, 150], [200, 30, 30], [30, 160, 40], [40, 60, 200], [220, 200, 40]])
    colors[:] = palette[(truth + 1) % len(palette)]
    pts = np.concatenate([pts, np.full((n_nan, 3), np.nan)])
    colors = np.concatenate([colors, np.zeros((n_nan, 3), np.uint8)])
    truth = np.concatenate([truth, np.full(n_nan, -2)])
    order = rng.permutation(len(pts))
    pts, colors, truth = pts[order], colors[order], truth[order]
    cloud = Cloud(points=pts.astype(np.float32), colors=colors)
    if organized:
        cloud.width, cloud.height = len(pts), 1
    return cloud, truth
