"""The lamp socket as a mechanism: a fixed collar with a screw thread that catches a bulb's base.

The socket (catalogue `socket`: 3 cm radius, 4.5 cm high) is mounted on the table: a ring of
`COLLAR_SEGMENTS` boxes around a bore of `BORE_RADIUS_M` (the bulb's base, 1.4 cm radius, fits)
with a floor. Inside the bore sits the thread: a body on a hinge about the socket's axis. The hinge
is a torsion spring (`THREAD_STIFFNESS_NM_PER_RAD`) with friction, so the torque to turn rises as
the bulb turns in, and it ends at the seat after `SEAT_TURN` of a turn (clockwise seen from above
screws in, a right-hand thread): a seated bulb turns no further, so the grip must rise to turn it.

The thread catches the bulb as a real socket does when a bulb is pushed into it: once the base of
an upright bulb reaches the thread (within `CAPTURE_RADIUS_M` of the axis and `CAPTURE_DEPTH_M`
above the thread), a weld between thread and bulb is switched on, drawing the base onto the axis
and upright over `CATCH_DRAW_S`, at the height where it was caught (the thread takes the base where it meets it: a
catch that pulled the base along the axis would drag it through the fingers that hold it); from
then on the bulb turns with the thread, and the weld's offset along the axis follows the turn
(`PITCH_M` per turn: the helix), so the bulb advances into the socket as it turns. The bore is wide
enough for a base held off the axis by the bulb's tilt in the hand (the mouth's lead-in). Nothing else of
the bulb is special: its body, mass and friction are the catalogue's and the cell's, and the hand
must turn it.

`Socket.add(spec, ...)` builds it into a `mujoco.MjSpec`; `Socket.bind(model)` finds its ids in the
compiled model; `Socket.update(model, data)` (every physics step) engages the thread;
`Socket.state(data)` reports the turn (rad, screw-in positive), the advance (m) and whether it seated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: The bore the bulb's base enters, m: the base cylinder's 1.4 cm radius plus 9 mm, so a base held off
#: the hand's axis by the bulb's tilt in the hand (about 8 mm at 6 degrees) enters without landing on the rim.
BORE_RADIUS_M = 0.023
COLLAR_SEGMENTS = 12
#: Thread pitch (m per turn; an E27 thread is 3.6 mm) and the turn after which the bulb is seated.
PITCH_M = 0.0036
SEAT_TURN = 0.3
#: Torsion spring of the thread (N m/rad) and its dry friction (N m): the torque to turn rises from
#: the friction at the catch to about 0.02 N m at the seat.
THREAD_STIFFNESS_NM_PER_RAD = 0.008
THREAD_FRICTION_NM = 0.002
#: The thread's reflected inertia (kg m^2): MuJoCo's constraint stiffness scales with the effective
#: inertia, so a light thread would let the catch's weld twist instead of turning the thread.
THREAD_INERTIA_KGM2 = 1e-4
#: Where the thread catches a bulb: its base within this of the axis (m), this far above the thread (m),
#: and tilted less than this (rad).
CAPTURE_RADIUS_M = 0.012
CAPTURE_DEPTH_M = 0.004
#: ... or this far past the thread into the bore (m), where it is caught as it is.
CAPTURE_BELOW_M = 0.006
CAPTURE_TILT_RAD = 0.35
#: The catch's constraint softness (MuJoCo's solref time constant, s, and solimp). MuJoCo scales a
#: constraint's stiffness by the mass and inertia it moves: for a 30 g bulb the default (0.02 s) holds
#: the caught base against the fingers' newtons like a 1.5 kN/m, 0.5 N m/rad spring, so the grip tilts
#: the bulb in the thread by 15 degrees. A thread holds a bulb rigidly: the shortest stable time
#: constant (two physics steps of 2 ms) and a hard impedance.
CATCH_TIMECONST_S = 0.004
CATCH_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
#: The thread draws a caught base onto its axis and upright over this time (s), as a socket's lead-in
#: guides it, not in one step: a rigid catch that snapped a base 7 mm onto the axis at once would
#: load the fingers that hold the bulb with tens of newtons for a moment.
CATCH_DRAW_S = 0.2
#: How deep in the bore the thread starts (m below the socket's top).
THREAD_DEPTH_M = 0.01


@dataclass
class SocketState:
    """The thread's state: engaged (a bulb caught), turn (rad, screw-in positive), advance (m), seated."""

    engaged: bool
    turn_rad: float
    advance_m: float
    seated: bool


class Socket:
    """The socket of one world (module docstring); `bulb` is the label the thread catches."""

    def __init__(self, label: str = "socket", bulb: str = "bulb") -> None:
        self.label, self.bulb = label, bulb
        self.engaged = False
        self.caught_above_m = 0.0          # the base's height over the thread when it was caught
        self._draw: tuple[np.ndarray, np.ndarray, float] = (np.zeros(7), np.zeros(7), 0.0)
        self._ids: dict[str, int] = {}

    def add(self, spec: Any, mj: Any, position: tuple[float, float, float], radius: float, height: float,
            friction: float) -> None:
        """Build the collar, floor and thread at `position` (the socket's base on the table)."""
        body = spec.worldbody.add_body(name=self.label, pos=list(position))
        fr = [friction, 0.005, 0.0001]
        wall = radius - BORE_RADIUS_M
        mid = BORE_RADIUS_M + wall / 2
        chord = 2 * radius * math.tan(math.pi / COLLAR_SEGMENTS)
        for k in range(COLLAR_SEGMENTS):
            a = 2 * math.pi * k / COLLAR_SEGMENTS
            body.add_geom(type=mj.mjtGeom.mjGEOM_BOX, size=[wall / 2, chord / 2, height / 2],
                          pos=[mid * math.cos(a), mid * math.sin(a), height / 2],
                          quat=[math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)], friction=fr,
                          rgba=[0.92, 0.92, 0.92, 1.0], contype=1, conaffinity=3, condim=4)
        floor = height - THREAD_DEPTH_M - PITCH_M * SEAT_TURN - 0.004
        body.add_geom(type=mj.mjtGeom.mjGEOM_CYLINDER, size=[BORE_RADIUS_M, floor / 2, 0.0],
                      pos=[0.0, 0.0, floor / 2], friction=fr, rgba=[0.3, 0.3, 0.3, 1.0], contype=1, conaffinity=3)
        thread = body.add_body(name=self.label + "_thread", pos=[0.0, 0.0, height - THREAD_DEPTH_M])
        seat = 360.0 if spec.compiler.degree else 2 * math.pi       # a spec's angles are degrees by default
        # the seat is the hinge's limit (a torque limit: the thread's 2 pi / pitch mechanical advantage
        # would load a limit on the advance with tens of newtons)
        thread.add_joint(name=self.label + "_turn", type=mj.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                                 stiffness=THREAD_STIFFNESS_NM_PER_RAD, frictionloss=THREAD_FRICTION_NM,
                                 range=[-seat * SEAT_TURN, seat * 0.01], limited=mj.mjtLimited.mjLIMITED_TRUE,
                                 damping=0.002, armature=THREAD_INERTIA_KGM2)
        thread.add_geom(type=mj.mjtGeom.mjGEOM_CYLINDER, size=[0.01, 0.001, 0.0], mass=0.005,
                        contype=0, conaffinity=0)
        catch = spec.add_equality(type=mj.mjtEq.mjEQ_WELD, name1=thread.name, name2=self.bulb,
                                  objtype=mj.mjtObj.mjOBJ_BODY, name=self.label + "_catch")
        catch.active = False
        catch.solref = [CATCH_TIMECONST_S, 1.0]
        catch.solimp = list(CATCH_SOLIMP)
        weld = np.zeros(len(catch.data))
        weld[6], weld[10] = 1.0, 1.0                 # relative pose identity, torque scale 1
        catch.data = weld

    def bind(self, model: Any, mj: Any) -> None:
        """Find the socket's ids in the compiled `model`."""
        self.caught_above_m = 0.0
        self._ids = {"thread": model.body(self.label + "_thread").id, "bulb": model.body(self.bulb).id,
                     "catch": model.equality(self.label + "_catch").id,
                     "turn": int(model.jnt_qposadr[model.joint(self.label + "_turn").id])}
        self.engaged = False

    def update(self, model: Any, data: Any) -> bool:
        """Engage the thread when the bulb's base is in the bore's mouth (every step); True once engaged."""
        if not self._ids:
            return False
        ids = self._ids
        if self.engaged:
            model.eq_data[ids["catch"], 3:10] = self._relpose(float(data.time)) + np.array(
                [0.0, 0.0, -PITCH_M * self.turn(data) / (2 * math.pi), 0.0, 0.0, 0.0, 0.0])  # the helix
            return True
        top = data.xpos[ids["thread"]]
        base = data.xpos[ids["bulb"]]
        up = data.xmat[ids["bulb"]].reshape(3, 3)[:, 2]
        lateral = float(np.hypot(*(base[:2] - top[:2])))
        above = float(base[2] - top[2])
        if lateral <= CAPTURE_RADIUS_M and -CAPTURE_BELOW_M <= above <= CAPTURE_DEPTH_M and up[2] >= math.cos(CAPTURE_TILT_RAD):
            # from the bulb's pose in the thread's frame now (no jump) to its base on the axis, upright,
            # held where it is about the axis (its yaw in the thread's frame) and at the height it was caught
            import mujoco

            qt, qb = data.xquat[ids["thread"]], data.xquat[ids["bulb"]]
            inv = np.zeros(4)
            mujoco.mju_negQuat(inv, qt)
            q_rel, p_rel = np.zeros(4), np.zeros(3)
            mujoco.mju_mulQuat(q_rel, inv, qb)
            mujoco.mju_rotVecQuat(p_rel, base - top, inv)
            yaw = 2 * math.atan2(q_rel[3], q_rel[0])
            self.caught_above_m = above
            self._draw = (np.concatenate([p_rel, q_rel]),
                          np.array([0.0, 0.0, above, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]),
                          float(data.time))
            model.eq_data[ids["catch"], 3:10] = self._draw[0]
            data.eq_active[ids["catch"]] = 1
            self.engaged = True
        return self.engaged

    def _relpose(self, t: float) -> np.ndarray:
        """The catch's target pose of the bulb in the thread's frame at time `t` (position, quaternion):
        drawn from where it was caught onto the axis, upright, over `CATCH_DRAW_S`."""
        start, end, t0 = self._draw
        a = min(max((t - t0) / CATCH_DRAW_S, 0.0), 1.0)
        pose = start + a * (end - start)
        q = pose[3:] if np.dot(start[3:], end[3:]) >= 0 else start[3:] + a * (-end[3:] - start[3:])
        pose[3:] = q / np.linalg.norm(q)
        return pose

    def turn(self, data: Any) -> float:
        """The thread's turn (rad), screw-in (clockwise seen from above) positive."""
        return -float(data.qpos[self._ids["turn"]])

    def state(self, data: Any) -> SocketState:
        """The turn (screw-in positive, rad), advance (m, into the socket positive) and whether it seated."""
        if not self._ids:
            return SocketState(False, 0.0, 0.0, False)
        turn = self.turn(data)
        advance = PITCH_M * max(turn, 0.0) / (2 * math.pi)
        return SocketState(self.engaged, turn, advance, turn >= 2 * math.pi * SEAT_TURN - 0.05)
