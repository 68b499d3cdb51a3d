"""Typed messages exchanged between skills and backends (over the bus) and written to the log.

Plain dataclasses of numpy arrays and Python scalars, SI units throughout (metres, seconds,
radians, newtons, amperes). Field names are a contract: the bus codec, the recorder, the skills and
every backend use them. Every per-joint array travels with its `joint_names` (the order of the
hand's `HandSpec`): a backend refuses data for another hand's joints. The codec that turns them into bytes lives in `ksyn_runtime.codec`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(kw_only=True)
class Cloud:
    """A point cloud from a sensor, in the sensor's optical frame (x right, y down, z forward).

    `points`: float32, shape (n_points, 3), metres; may hold NaN for invalid pixels of an
    organized cloud. `colors`: uint8, shape (n_points, 3), RGB, or None. `width`/`height`: the
    image size of an organized cloud (width * height == n_points), or 0 for an unorganized one.
    """

    points: np.ndarray
    colors: np.ndarray | None = None
    frame_id: str = "camera"
    stamp_s: float = 0.0
    width: int = 0
    height: int = 0
    seq: int = 0


@dataclass(kw_only=True)
class Detection:
    """One object found by perception (Algorithm 1 of the paper).

    Centroids in metres, `extent_*` the side lengths (m) of the oriented bounding box along
    `axes_*` (3×3, columns are the box axes). `*_camera` are in the camera frame, `*_base` in
    the robot base frame (Eq. 6). `indices` index the input cloud's points, in its order.
    """

    label: str
    score: float
    centroid_camera: np.ndarray
    extent_camera: np.ndarray
    axes_camera: np.ndarray = field(default_factory=lambda: np.eye(3))
    centroid_base: np.ndarray | None = None
    extent_base: np.ndarray | None = None
    axes_base: np.ndarray | None = None
    n_points: int = 0
    indices: np.ndarray | None = None
    probabilities: dict[str, float] = field(default_factory=dict)


@dataclass(kw_only=True)
class DetectResult:
    """The answer of `perception/detect`: detections (best first), the table plane, timings.

    `plane` is (a, b, c, d) with ax + by + cz + d = 0 in the camera frame, or None if no plane was
    found. `reason` says why the list is empty ("" when it is not).
    """

    detections: list[Detection]
    plane: np.ndarray | None = None
    timing_ms: dict[str, float] = field(default_factory=dict)
    reason: str = ""


@dataclass(kw_only=True)
class SynergyTrajectory:
    """A plan in synergy space and its image in joint space (Eq. 8).

    `t`: shape (n_steps,), seconds from the start. `mean`: (n_steps, n_synergies) synergy
    coefficients; `cov`: (n_steps, n_synergies, n_synergies). `E`: (n_joints, n_synergies);
    `theta0`: (n_joints,) radians; `theta`: (n_steps, n_joints) radians, = mean @ E.T + theta0.
    """

    t: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    E: np.ndarray
    theta0: np.ndarray
    theta: np.ndarray
    joint_names: tuple[str, ...]
    primitive: str = ""


@dataclass(kw_only=True)
class HandGoal:
    """Follow a joint trajectory in the hand's own loop (`hand/goal`).

    `t_s` (n_steps,) seconds from the goal's start, `position_rad` (n_steps, n) with columns in
    `joint_names` order. A finger stops closing when its force passes `force_limit_n` or its
    motor current passes `current_limit_a` (a number or one per joint; None = the backend's safe
    default). `stop_on_contact` ends the goal
    with status "contact" once every finger that moves towards closing has stopped on contact.
    """

    goal_id: str
    joint_names: tuple[str, ...]
    t_s: np.ndarray
    position_rad: np.ndarray
    force_limit_n: np.ndarray | None = None
    current_limit_a: np.ndarray | None = None
    stop_on_contact: bool = False
    synergy: np.ndarray | None = None     # (n_steps, n_synergies), for the log only
    #: The object the plan was made for (label, oriented extent in metres). Real hands ignore it;
    #: the simulated hand uses it to place the virtual object between the fingers.
    object_label: str = ""
    object_extent_m: np.ndarray | None = None


@dataclass(kw_only=True)
class HandCommand:
    """A direct command to the hand (`hand/command`).

    `mode`: "position" (go to `position_rad` at `speed`, 0..1 of full speed), "hold" (stop
    where you are), "open" (fully open) or "heartbeat" (nothing but feeding the watchdog). Every
    command feeds the watchdog. `joint_names` is required with `position_rad` (the order of its
    entries); commands without positions need none.
    """

    mode: str
    position_rad: np.ndarray | None = None
    speed: float = 1.0
    joint_names: tuple[str, ...] = ()


@dataclass(kw_only=True)
class HandState:
    """The hand's feedback (`hand/state`), per joint in `joint_names` order.

    `finger_status` per finger: "idle", "moving", "reached", "contact" (stopped on force or current)
    or "fault". `goal_status`: "none", "active", "done", "contact", "aborted" or "watchdog".
    `grip_force_n`: the grasp's normal force magnitude on the object (0 without contact).
    """

    stamp_s: float
    joint_names: tuple[str, ...]
    position_rad: np.ndarray
    target_rad: np.ndarray
    force_n: np.ndarray
    current_a: np.ndarray
    finger_status: list[str]
    goal_id: str = ""
    goal_status: str = "none"
    grip_force_n: float = 0.0
    synergy: np.ndarray | None = None
    fault: str = ""


@dataclass(kw_only=True)
class HandKeypoints:
    """One frame of a tracked human hand (`teleop/keypoints`), from a `teleop` source.

    `points`: shape (21, 3), metres, MediaPipe's order (0 wrist, thumb 1-4, index 5-8, middle 9-12,
    ring 13-16, pinky 17-20), in the source's frame `frame_id` (any wrist pose: the retargeting
    estimates the wrist frame itself). `stamp_s`: when the frame was captured (the source's clock).
    """

    stamp_s: float
    points: np.ndarray
    frame_id: str = "camera"
    seq: int = 0
    score: float = 1.0
    side: str = "right"


@dataclass(kw_only=True)
class Pose:
    """A rigid pose: `position_m` (3,) and `orientation` quaternion (w, x, y, z) (4,)."""

    position_m: np.ndarray
    orientation: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    frame_id: str = "base"


@dataclass(kw_only=True)
class ArmGoal:
    """Move the tool (hand) frame to `pose` in the base frame at `speed_mps` (`arm/goal`)."""

    goal_id: str
    pose: Pose
    speed_mps: float = 0.25


@dataclass(kw_only=True)
class ArmState:
    """The arm's feedback (`arm/state`): tool pose, goal progress, fault text."""

    stamp_s: float
    pose: Pose
    goal_id: str = ""
    goal_status: str = "none"   # "none", "active", "done", "aborted"
    fault: str = ""
