"""The world's truth for the log: object poses and per-finger contact forces, on `ksyn/<cell>/world/objects`.

One sample per `world.log_hz` of sim time (20 Hz by default) while the process has a zenoh session
(the cell's): `{"stamp_s", "transforms": [foxglove.FrameTransform-shaped dicts, parent "base",
child the object label], "finger_force_n": {joint: N}, "tool_m": [x, y, z], "tool_quat": [w, x, y, z]}` (the
physical wrist's tool frame, so a reader can say how an object sits in the hand: `object_in_tool`), plus, in a world with a
socket mechanism, `"socket": {"engaged", "turn_rad", "advance_m", "seated"}` (`ksyn_mujoco.socket`), and in a
world with the sprung lemon, `"lemon": {"compression_m", "mean_pressed_m", "pressed"}` (`ksyn_mujoco.lemon`), and in
a world with a spray bottle, `"spray": {"trigger_rad", "trigger_travel_m", "trigger_torque_nm"}`
(`ksyn_mujoco.spray`). The recorder stores
it like every `ksyn/<cell>/**` sample. This is the only place the plugin logs the world.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ksyn_mujoco.world import rotate_vector
from ksyn_runtime import codec
from ksyn_runtime.bus.keys import key
from ksyn_runtime.bus.session import current_session


def frame_transform(label: str, position: Any, quaternion: Any, stamp_s: float) -> dict[str, Any]:
    """A `foxglove.FrameTransform` (JSON form) of an object in the base frame; quaternion (w, x, y, z) in."""
    sec = int(stamp_s)
    w, x, y, z = (float(v) for v in quaternion)
    return {"timestamp": {"sec": sec, "nsec": int(round((stamp_s - sec) * 1e9))}, "parent_frame_id": "base",
            "child_frame_id": label, "translation": {"x": float(position[0]), "y": float(position[1]),
                                                     "z": float(position[2])},
            "rotation": {"x": x, "y": y, "z": z, "w": w}}


def snapshot(world: Any) -> dict[str, Any]:
    """The log sample of `world` now (lock held by the caller)."""
    stamp = world.stamp()
    transforms = [frame_transform(label, *world.object_pose(label), stamp) for label in world.object_labels]
    forces = world.digit_forces()
    tool, tool_q = world.tool_pose()
    out = {"stamp_s": stamp, "transforms": transforms,
           "finger_force_n": {n: float(f) for n, f in zip(world.facts.joint_names, forces, strict=True)},
           "tool_m": [float(v) for v in tool], "tool_quat": [float(v) for v in tool_q]}
    if getattr(world, "socket", None) is not None:
        st = world.socket.state(world.data)
        out["socket"] = {"engaged": st.engaged, "turn_rad": st.turn_rad, "advance_m": st.advance_m,
                         "seated": st.seated}
    if getattr(world, "lemon", None) is not None:
        out["lemon"] = lemon_sample(world.lemon.state(world.data))
    if getattr(world, "trigger", None) is not None:
        out[world.trigger.label] = trigger_sample(world.trigger.state(world.data))
    return out


def lemon_sample(state: Any) -> dict[str, Any]:
    """The lemon's skin state as logged: compression (m, the deepest pad), mean travel of the pressed pads, count."""
    return {"compression_m": state.compression_m, "mean_pressed_m": state.mean_pressed_m, "pressed": state.pressed}


def trigger_sample(state: Any) -> dict[str, float]:
    """The log's value of a spray trigger (`ksyn_mujoco.spray.TriggerState`)."""
    return {"trigger_rad": state.angle_rad, "trigger_travel_m": state.travel_m, "trigger_torque_nm": state.torque_nm}


def object_in_tool(samples: list[dict[str, Any]], label: str,
                   point_in_object_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Where a point of object `label` sits in the tool frame, per world-log sample: (n, 3), m.

    The point is given in the object's own frame (its origin by default). An object that moves with the
    palm keeps this constant whatever the wrist does; its spread is the object's slip in the hand
    (`slip_m`). In the world frame the same point also moves when the wrist turns under the load, which
    is not slip.
    """
    pos = np.array([[t["translation"][k] for k in "xyz"] for s in samples for t in s["transforms"]
                    if t["child_frame_id"] == label], float).reshape(-1, 3)
    if len(pos) != len(samples):
        raise ValueError(f"object {label!r} is not in every world sample")
    rot = np.array([[t["rotation"][k] for k in "wxyz"] for s in samples for t in s["transforms"]
                    if t["child_frame_id"] == label], float).reshape(-1, 4)
    tool = np.array([s["tool_m"] for s in samples], float).reshape(-1, 3)
    tool_q = np.array([s["tool_quat"] for s in samples], float).reshape(-1, 4)
    point = pos + rotate_vector(rot, np.asarray(point_in_object_m, float))
    conj = tool_q * np.array([1.0, -1.0, -1.0, -1.0])
    return rotate_vector(conj, point - tool)


def slip_m(in_tool: np.ndarray) -> float:
    """The largest distance (m) an object point moved in the hand from where it was at the first sample."""
    in_tool = np.asarray(in_tool, float).reshape(-1, 3)
    return float(np.linalg.norm(in_tool - in_tool[0], axis=1).max()) if len(in_tool) else 0.0


class WorldLog:
    """A world listener that publishes `snapshot`s while a session is open."""

    def __init__(self, cell_name: str) -> None:
        self.key = key(cell_name, "world", "objects")
        self._pub: Any = None
        self._session: Any = None

    def __call__(self, world: Any) -> None:
        session = current_session()
        if session is None:
            self._pub = self._session = None
            return
        if session is not self._session:
            self._pub = session.declare_publisher(self.key)
            self._session = session
        self._pub.put(codec.encode(snapshot(world)))
