"""The wrist frame of a human hand estimated from its 21 keypoints (MediaPipe order), MANO convention.

A hand tracker reports keypoints in the camera's (or the world's) frame, so the same hand posture
held another way gives other coordinates. Retargeting compares wrist-to-fingertip vectors, which
must be expressed in the hand's own frame: this module estimates that frame from the wrist (0), the
index MCP (5) and the middle MCP (9) and rotates the keypoints into it.

Convention (the one of dex-retargeting's MediaPipe detector, so its configurations apply unchanged):
the estimated frame has x from the middle MCP to the wrist, y the normal of the palm plane through
the three points and z = x cross y, its sign chosen so that z points from the middle towards the
index MCP. The operator-to-MANO rotation then permutes it into MANO's wrist axes (per hand side).
For keypoints already in the MANO wrist frame the operation is the identity (it is idempotent).
"""

from __future__ import annotations

import numpy as np

#: Keypoints per hand in MediaPipe's order (0 wrist, thumb 1-4, index 5-8, middle 9-12, ring 13-16,
#: pinky 17-20).
N_KEYPOINTS = 21
WRIST, INDEX_MCP, MIDDLE_MCP = 0, 5, 9
FINGERTIPS: tuple[int, ...] = (4, 8, 12, 16, 20)

#: Rotation from the estimated operator frame to MANO's wrist frame, per hand side.
OPERATOR2MANO: dict[str, np.ndarray] = {
    "right": np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "left": np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
}


def check_keypoints(keypoints: np.ndarray) -> np.ndarray:
    """`keypoints` as a float (21, 3) array; ValueError if the shape is wrong or a value is not finite."""
    kp = np.asarray(keypoints, dtype=float)
    if kp.shape != (N_KEYPOINTS, 3):
        raise ValueError(f"hand keypoints must have shape (21, 3), got {kp.shape}")
    if not np.all(np.isfinite(kp)):
        raise ValueError("hand keypoints must be finite numbers")
    return kp


def estimate_wrist_frame(keypoints: np.ndarray) -> np.ndarray:
    """The operator wrist frame (3, 3), columns x, y (palm normal), z, in the keypoints' coordinates.

    `keypoints` (21, 3) in any frame; translation does not matter. ValueError if the wrist, index MCP
    and middle MCP are (nearly) collinear, where no palm plane is defined.
    """
    kp = check_keypoints(keypoints)
    pts = kp[[WRIST, INDEX_MCP, MIDDLE_MCP]]
    x_vec = pts[0] - pts[2]
    centred = pts - pts.mean(axis=0, keepdims=True)
    _, s, vt = np.linalg.svd(centred)
    if s[1] <= 1e-9 * max(s[0], 1e-12):
        raise ValueError("wrist, index and middle knuckles are collinear: no palm plane")
    normal = vt[2]
    x = x_vec - float(x_vec @ normal) * normal
    norm = float(np.linalg.norm(x))
    if norm < 1e-12:
        raise ValueError("wrist and middle knuckle coincide: no wrist frame")
    x = x / norm
    z = np.cross(x, normal)
    if float(z @ (pts[1] - pts[2])) < 0:
        normal = -normal
        z = -z
    return np.stack([x, normal, z], axis=1)


def to_wrist_frame(keypoints: np.ndarray, side: str = "right") -> np.ndarray:
    """`keypoints` (21, 3) moved to the wrist origin and rotated into MANO's wrist frame (21, 3).

    The result does not depend on where the hand is or how it is turned relative to the camera.
    `side` is "right" or "left".
    """
    if side not in OPERATOR2MANO:
        raise ValueError(f"hand side must be 'right' or 'left', got {side!r}")
    kp = check_keypoints(keypoints)
    centred = kp - kp[WRIST]
    return centred @ estimate_wrist_frame(centred) @ OPERATOR2MANO[side]
