"""One MuJoCo world per cell process: the INSPIRE hand on a welded wrist, a table and the scene's objects.

Built with `mujoco.MjSpec`:

- the hand: the URDF of the hand spec (collision meshes only; visual meshes are dropped), its mimic
  joints compiled by MuJoCo into joint equality constraints, one position actuator per actuated joint
  whose stiffness is the spec's, 1 / C_h in the spec's radians (C_h the joint compliance of Eq. 4),
  and whose torque limit is the actuator's rated fingertip force (`max_force_n`) times `LEVER_M`
  (`actuator_gains`: the spec's radians map linearly onto the URDF's joint range, so both are
  converted to the URDF joint by that map's slope). The hand never collides with itself.
- the wrist: a free body carrying the hand, held by a weld equality to a mocap body that the arm
  backend moves (`World.set_wrist_target`): the hand is carried by the physics, not teleported.
  The tool frame (the pose the arm reports and takes) is the grasp centre between thumb and fingers
  (`TCP_IN_HAND_M`), with the fingers pointing down at the identity orientation, shifted to
  `world.grasp_centre_in_tool_m` (tool frame, m). The tasks approach to 8 cm above the detected
  centroid and close there (their tool frame is the kinematic cell's, whose hand holds the object
  8 cm below it), so the physics cell file puts the grasp centre 8 cm below the tool; see the cell
  file for the rest of its value (a calibration of where perception's centroid lies).
- the table (a box whose top is the scene's table height) and the scene's objects as free bodies,
  one geom per render primitive of the catalogue (cones become cylinders), with the catalogue's mass
  (split over the primitives by volume), friction, and the cell's `world.objects.<label>` overrides.
  The `socket` is a mechanism, not a free body: a fixed collar whose thread catches a bulb pushed
  into it and screws it in as it turns (`ksyn_mujoco.socket`). The `lemon` is a free body with a
  sprung skin that gives under a squeeze (`ksyn_mujoco.lemon`). The `spray` bottle carries a sprung
  trigger on a hinge, flush in its body (`ksyn_mujoco.spray`). An object's geoms outrank the
  hand's in contact mixing, so its friction (the cell's override) is the friction the hand feels.

The world steps in its own thread to the cell clock's time (a `SimClock` with rate > 1 runs it
faster than real time as far as the machine allows; it never skips time: it lags). Before every step
the controllers (hand, arm) set the actuators and the mocap target. Every `log_period_s` of sim
time it publishes the object poses and the per-finger contact forces (`ksyn_mujoco.worldlog`).

The world is shared by the backends of one cell in one process: `acquire_world(cell, clock)` builds
it on first use and `release_world` stops it with the last user.
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_mujoco.handspec import HandFacts, hand_facts, object_parts
from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.objects import OBJECTS

log = logging.getLogger("ksyn.mujoco.world")

#: The grasp centre between thumb and fingers in the hand's URDF base frame, metres: the midpoint of
#: thumb tip and index/middle tips where they are 6 cm apart on a tripod closure with the thumb
#: rotation the trained tripod plans use (117 degrees, URDF yaw 0.84), from the URDF's kinematics;
#: checked in simulation: the bulb held 1.5 cm off it in y slips out (tests/test_mujoco.py).
TCP_IN_HAND_M = (0.068, 0.035, 0.165)
#: Hand base orientation in the tool frame (w, x, y, z): half a turn about y, fingers point down (-z).
HAND_IN_TOOL_QUAT = (0.0, 0.0, 1.0, 0.0)
#: Lever from an actuated joint to its fingertip contact, metres (torque limit = force rating x lever).
LEVER_M = 0.05
#: Finger joints' reflected rotor inertia (kg m^2) and viscous damping (N m s/rad): the INSPIRE's
#: linear drives are geared and back-drive stiffly; chosen for a stable, well-damped position loop.
JOINT_ARMATURE = 0.001
JOINT_DAMPING = 0.05
#: World settings a cell may give under `world:`.
WORLD_KEYS = ("scene", "timestep_s", "objects", "log_hz", "friction", "grasp_centre_in_tool_m")
OBJECT_KEYS = ("mass_kg", "friction")
DEFAULT_FRICTION = 0.8
#: An object's geoms outrank the hand's and the table's in MuJoCo's contact mixing (which otherwise takes
#: the larger friction of the pair): a cell's `world.objects.<label>.friction` is the friction the hand
#: feels on that object, so a slippery object slips.
OBJECT_PRIORITY = 1
#: Most physics steps done while holding the lock once.
MAX_STEPS_PER_LOCK = 10

Controller = Callable[[Any, Any, float], None]


@dataclass(frozen=True)
class WorldSettings:
    """The checked `world:` section of a cell."""

    scene: str = "mount_bulb"
    timestep_s: float = 0.002
    objects: dict[str, dict[str, float]] | None = None
    log_hz: float = 20.0
    hand: str = "inspire"
    friction: float = DEFAULT_FRICTION
    grasp_centre_in_tool_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def from_cell(cls, cell: dict[str, Any] | None) -> WorldSettings:
        """The settings of `cell["world"]` (scene: the mujoco sensor's `scene` parameter wins, as tasks set it)."""
        cell = cell or {}
        raw = cell.get("world") or {}
        if not isinstance(raw, dict):
            raise UserInputError(f"world: must be a mapping, got {type(raw).__name__}")
        bad = [k for k in raw if k not in WORLD_KEYS]
        if bad:
            raise UserInputError(f"world: unknown key {bad[0]!r}; known: {', '.join(WORLD_KEYS)}")
        scene = raw.get("scene", "mount_bulb")
        sensor = cell.get("sensor") or {}
        if isinstance(sensor, dict) and sensor.get("plugin") == "mujoco":
            scene = (sensor.get("params") or {}).get("scene", scene)
        from ksyn_sim.scene import confine_scene, load_scene

        confine_scene(scene, cell)        # a scene file the cell names stays in the allowed folders
        load_scene(scene)                 # and is checked now, so that validate finds its mistakes
        dt = raw.get("timestep_s", 0.002)
        if isinstance(dt, bool) or not isinstance(dt, int | float) or not 0.0001 <= dt <= 0.01:
            raise UserInputError(f"world.timestep_s must be a number in [0.0001, 0.01] s, got {dt!r}")
        log_hz = raw.get("log_hz", 20.0)
        if isinstance(log_hz, bool) or not isinstance(log_hz, int | float) or not 1 <= log_hz <= 200:
            raise UserInputError(f"world.log_hz must be a number in [1, 200], got {log_hz!r}")
        friction = raw.get("friction", DEFAULT_FRICTION)
        _check_number(friction, "world.friction", 0.0, 5.0)
        centre = raw.get("grasp_centre_in_tool_m", [0.0, 0.0, 0.0])
        if not isinstance(centre, list | tuple) or len(centre) != 3:
            raise UserInputError(f"world.grasp_centre_in_tool_m must be 3 numbers (m), got {centre!r}")
        for i, v in enumerate(centre):
            _check_number(v, f"world.grasp_centre_in_tool_m[{i}]", -0.5, 0.5)
        objects = raw.get("objects") or {}
        if not isinstance(objects, dict) or len(objects) > 100:
            raise UserInputError("world.objects must be a mapping {label: {mass_kg, friction}} of at most 100 labels")
        checked: dict[str, dict[str, float]] = {}
        for label, values in objects.items():
            if label not in OBJECTS:
                raise UserInputError(f"world.objects: unknown object {label!r}; known: {', '.join(OBJECTS)}")
            if not isinstance(values, dict):
                raise UserInputError(f"world.objects.{label} must be a mapping with mass_kg and/or friction")
            bad = [k for k in values if k not in OBJECT_KEYS]
            if bad:
                raise UserInputError(f"world.objects.{label}: unknown key {bad[0]!r}; known: {', '.join(OBJECT_KEYS)}")
            if "mass_kg" in values:
                _check_number(values["mass_kg"], f"world.objects.{label}.mass_kg", 1e-4, 100.0)
            if "friction" in values:
                _check_number(values["friction"], f"world.objects.{label}.friction", 0.0, 5.0)
            checked[label] = {k: float(v) for k, v in values.items()}
        return cls(scene=str(scene), timestep_s=float(dt), objects=checked, log_hz=float(log_hz),
                   hand=_hand_name(cell), friction=float(friction),
                   grasp_centre_in_tool_m=tuple(float(v) for v in centre))


def _hand_name(cell: dict[str, Any]) -> str:
    """The cell's hand spec (`hand.params.spec`, else the hand backend's declared spec, e.g. inspire)."""
    from ksyn_runtime.hands.cell import cell_hand_name

    section = cell.get("hand")
    if not isinstance(section, dict) or not section.get("plugin"):
        return "inspire"
    return cell_hand_name(cell)


def _check_number(value: Any, name: str, lo: float, hi: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not lo <= value <= hi:
        raise UserInputError(f"{name} must be a number in [{lo:g}, {hi:g}], got {value!r}")


def _hand_urdf_text(urdf: str) -> str:
    """The URDF with its visual meshes dropped and MuJoCo's compiler told where the meshes are."""
    path = Path(urdf)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UserInputError(f"cannot read the hand's URDF: {exc}", str(path)) from None
    text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
    compiler = (f'<mujoco><compiler meshdir="{path.parent}/" discardvisual="true" '
                f'fusestatic="false" balanceinertia="true"/></mujoco>')
    text, n = re.subn(r"(<robot\b[^>]*>)", r"\1" + compiler, text, count=1)
    if n != 1:
        raise UserInputError("the hand's URDF has no <robot> element", str(path))
    return text


def rotate_vector(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """`v` (..., 3) rotated by the unit quaternion `q` (..., 4), (w, x, y, z); the two broadcast."""
    q, v = np.asarray(q, float), np.asarray(v, float)
    w, u = q[..., :1], q[..., 1:]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def actuator_gains(facts: HandFacts, urdf_span: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position gain (N m/rad) and torque limit (N m) of each actuator on its URDF joint.

    The spec's joint stiffness 1 / C_h and its torque limit are in the spec's radians; a spec radian
    is `s = urdf_span / spec_span` URDF radians (the linear map of `World.urdf_from_spec`). Work is
    the same in both coordinates, so a URDF joint torque is the spec torque / s and its stiffness is
    1 / (C_h s^2): a reference driven `d` spec radians past the contact presses with d / C_h N m.
    """
    s = np.asarray(urdf_span, float) / (facts.upper_rad - facts.lower_rad)
    kp = 1.0 / (np.asarray(facts.compliance_rad_per_nm, float) * s * s)
    torque = np.asarray(facts.max_force_n, float) * LEVER_M / s
    return kp, torque


def _part_volume(part: Any) -> float:
    a, b, c = part.size
    if part.shape == "box":
        return a * b * c
    if part.shape in ("cylinder", "cone"):
        return math.pi * a * a * c / (3.0 if part.shape == "cone" else 1.0)
    return 4.0 / 3.0 * math.pi * a * b * c


class World:
    """The MuJoCo model and data of one cell, stepped in a thread on the cell's clock (module docstring)."""

    def __init__(self, settings: WorldSettings, clock: Clock | None = None, *, cell_name: str = "mujoco",
                 facts: HandFacts | None = None) -> None:
        import mujoco
        from ksyn_sim.scene import load_scene

        self.mj = mujoco
        self.settings = settings
        self.clock: Clock = clock or WallClock()
        self.cell_name = cell_name
        self.facts = facts or hand_facts(settings.hand)
        self.scene = load_scene(settings.scene)
        t0 = time.perf_counter()
        self.model = self._build()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.build_s = time.perf_counter() - t0
        self.lock = threading.RLock()
        self.controllers: list[Controller] = []
        self.listeners: list[Callable[[World], None]] = []
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._t_origin = 0.0
        self.steps = 0
        self._next_log = 0.0
        #: Where the held object's axis is in the physical grasp-centre frame (m), sensed by the hand after a
        #: grasp (`held_point_in_tool`); the tool frame the arm reports and takes is shifted by it.
        self.held_offset = np.zeros(3)
        self._index()

    # ---- building ---------------------------------------------------------------------------------
    def _build(self) -> Any:
        mj = self.mj
        s = self.settings
        spec = mj.MjSpec()
        spec.option.timestep = s.timestep_s
        spec.option.cone = mj.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = 10.0
        wb = spec.worldbody
        tab = self.scene["table"]
        sx, sy = (float(v) for v in tab["size_m"])
        cx, cy = (float(v) for v in tab["center_m"])
        h = float(tab["height_m"])
        wb.add_geom(name="table", type=mj.mjtGeom.mjGEOM_BOX, size=[sx / 2, sy / 2, 0.02],
                    pos=[cx, cy, h - 0.02], friction=[s.friction, 0.005, 0.0001], contype=1, conaffinity=3)
        self.object_labels: list[str] = []
        self.socket: Any = None
        self.lemon: Any = None
        self.trigger: Any = None
        for obj in self.scene["objects"]:
            self._add_object(spec, obj, h)
        # wrist: mocap target + free body welded to it, carrying the hand
        home = np.array([0.30, 0.0, 0.40])
        wb.add_body(name="wrist_target", mocap=True, pos=home.tolist(), quat=[1, 0, 0, 0])
        wrist = wb.add_body(name="wrist", pos=home.tolist(), quat=[1, 0, 0, 0])
        wrist.add_freejoint(name="wrist_free")
        wrist.add_geom(type=mj.mjtGeom.mjGEOM_SPHERE, size=[0.01], mass=0.05, contype=0, conaffinity=0)
        q_hand = np.asarray(HAND_IN_TOOL_QUAT, float)
        tcp = np.asarray(s.grasp_centre_in_tool_m) - rotate_vector(q_hand, np.asarray(TCP_IN_HAND_M))
        frame = wrist.add_frame(pos=tcp.tolist(), quat=q_hand.tolist())
        hand = mj.MjSpec.from_string(_hand_urdf_text(self.facts.urdf))
        for g in hand.geoms:
            g.contype, g.conaffinity = 2, 1          # hand touches objects and table, never itself
            g.friction = [s.friction, 0.005, 0.0001]
        for j in hand.joints:                          # geared finger drives: reflected inertia and friction
            j.armature, j.damping = JOINT_ARMATURE, np.array([JOINT_DAMPING, 0.0, 0.0])
        frame.attach_body(hand.body("base"), "hand/", "")
        weld = spec.add_equality(type=mj.mjtEq.mjEQ_WELD, name1="wrist_target", name2="wrist",
                                 objtype=mj.mjtObj.mjOBJ_BODY)
        weld.data = np.array([0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0], float)   # anchor, relative pose = identity, torque scale
        weld.solref = [0.02, 1.0]
        span = np.array([float(np.ptp(spec.joint("hand/" + self.facts.urdf_joints[n]).range)) for n in self.facts.joint_names])
        kp, torque = actuator_gains(self.facts, span)
        for i, name in enumerate(self.facts.joint_names):
            act = spec.add_actuator(name=name, target="hand/" + self.facts.urdf_joints[name],
                                    trntype=mj.mjtTrn.mjTRN_JOINT)
            act.set_to_position(kp=float(kp[i]), kv=0.02)
            act.forcelimited = True
            act.forcerange = [-float(torque[i]), float(torque[i])]
        try:
            return spec.compile()
        except Exception as exc:  # MuJoCo's compile error, said as it said it
            raise UserInputError(f"MuJoCo cannot build the world: {exc}") from None

    def _add_object(self, spec: Any, obj: dict[str, Any], table_z: float) -> None:
        mj = self.mj
        label = obj["name"]
        model = OBJECTS[label]
        over = (self.settings.objects or {}).get(label, {})
        mass = float(over.get("mass_kg", model.mass_kg))
        friction = float(over.get("friction", self.settings.friction))
        parts = object_parts(label)
        if label == "socket":                       # a mechanism, not a free body (ksyn_mujoco.socket)
            from ksyn_mujoco.socket import Socket

            radius, _, height = parts[0].size
            self.socket = Socket(label)
            self.socket.add(spec, mj, (obj["x"], obj["y"], table_z), radius, height, friction)
            self.object_labels.append(label)
            return
        yaw = float(obj.get("yaw_rad", 0.0))
        if label == "lemon" and len(parts) == 1 and parts[0].shape == "ellipsoid":
            self._add_lemon(spec, obj, table_z, yaw, parts[0], mass, friction)
            return
        volumes = np.array([_part_volume(p) for p in parts])
        body = spec.worldbody.add_body(name=label, pos=[obj["x"], obj["y"], table_z + 0.0005],
                                       quat=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        body.add_freejoint(name=label + "_free")
        for part, vol in zip(parts, volumes, strict=True):
            a, b, c = part.size
            quat = [1.0, 0.0, 0.0, 0.0]
            if part.shape == "box":
                kind, size = mj.mjtGeom.mjGEOM_BOX, [a / 2, b / 2, c / 2]
            elif part.shape in ("cylinder", "cone"):
                kind, size = mj.mjtGeom.mjGEOM_CYLINDER, [a, c / 2, 0.0]
                if part.axis == "x":
                    quat = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]
            elif part.shape == "sphere":
                kind, size = mj.mjtGeom.mjGEOM_SPHERE, [a, 0.0, 0.0]
            else:
                kind, size = mj.mjtGeom.mjGEOM_ELLIPSOID, [a, b, c]
            body.add_geom(type=kind, size=size, pos=list(part.offset_m), quat=quat,
                          mass=mass * float(vol / volumes.sum()), friction=[friction, 0.005, 0.0001],
                          rgba=[*part.color, 1.0], contype=1, conaffinity=3, condim=4, priority=OBJECT_PRIORITY)
        if label == "spray":                        # the bottle's sprung trigger (ksyn_mujoco.spray)
            from ksyn_mujoco.spray import Trigger

            self.trigger = Trigger(label)
            self.trigger.add(spec, mj, body, friction, mount_radius_m=parts[0].size[0])
        self.object_labels.append(label)

    def _add_lemon(self, spec: Any, obj: dict[str, Any], table_z: float, yaw: float, part: Any, mass: float,
                   friction: float) -> None:
        """The lemon as a sprung-skin mechanism (`ksyn_mujoco.lemon`), not a rigid ellipsoid."""
        from ksyn_mujoco.lemon import Lemon

        self.lemon = Lemon(obj["name"])
        self.lemon.add(spec, self.mj, (obj["x"], obj["y"], table_z), yaw, part.size, mass, friction, (*part.color, 1.0))
        self.object_labels.append(obj["name"])

    def _index(self) -> None:
        m, mj = self.model, self.mj
        self.body_of = {label: m.body(label).id for label in self.object_labels}
        self.wrist_id = m.body("wrist").id
        self.table_geom = m.geom("table").id
        self.mocap_id = int(m.body_mocapid[m.body("wrist_target").id])
        self.actuator_ids = np.array([m.actuator(n).id for n in self.facts.joint_names])
        self.joint_qpos = np.array([m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in self.actuator_ids])
        self.joint_qvel = np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in self.actuator_ids])
        lo = m.jnt_range[m.actuator_trnid[self.actuator_ids, 0]]
        self.urdf_lower, self.urdf_upper = lo[:, 0].copy(), lo[:, 1].copy()
        # each digit's bodies: the actuated joint's body and everything below it
        parent = m.body_parentid
        self.digit_of_body = np.full(m.nbody, -1)
        for i, a in enumerate(self.actuator_ids):
            root = m.jnt_bodyid[m.actuator_trnid[a, 0]]
            for b in range(m.nbody):
                x = b
                while x > 0 and x != root:
                    x = parent[x]
                if x == root:
                    self.digit_of_body[b] = i
        # thumb rotation and bend share the thumb's bodies: the bend (the closing joint) owns them
        names = list(self.facts.joint_names)
        #: the digit (joint index) whose links each joint moves: itself, or the bend for the thumb's rotation
        self.joint_digit = np.arange(len(names))
        if "thumb_rotation" in names and "thumb_bend" in names:
            rot, bend = names.index("thumb_rotation"), names.index("thumb_bend")
            self.digit_of_body[self.digit_of_body == rot] = bend
            self.joint_digit[rot] = bend
        self.hand_body = np.array([mj.mj_id2name(m, mj.mjtObj.mjOBJ_BODY, b).startswith("hand/")
                                   for b in range(m.nbody)])
        if self.socket is not None:
            if "bulb" in self.body_of:
                self.socket.bind(m, mj)
            else:
                self.socket = None                   # nothing to screw in: a plain fixed socket
        if self.lemon is not None:
            self.lemon.bind(m)
        if self.trigger is not None:
            self.trigger.bind(m)
        self.start_pos = {label: self.data.xpos[i].copy() for label, i in self.body_of.items()}

    # ---- joint units: the spec's radians (upper = open) <-> the URDF's joint angles (0 = open) ------
    def urdf_from_spec(self, theta: np.ndarray) -> np.ndarray:
        f = self.facts
        closure = (f.upper_rad - np.asarray(theta, float)) / (f.upper_rad - f.lower_rad)
        return self.urdf_lower + np.clip(closure, 0.0, 1.0) * (self.urdf_upper - self.urdf_lower)

    def spec_from_urdf(self, q: np.ndarray) -> np.ndarray:
        f = self.facts
        closure = (np.asarray(q, float) - self.urdf_lower) / (self.urdf_upper - self.urdf_lower)
        return f.upper_rad - closure * (f.upper_rad - f.lower_rad)

    def spec_rate(self, qdot: np.ndarray) -> np.ndarray:
        f = self.facts
        return -np.asarray(qdot, float) * (f.upper_rad - f.lower_rad) / (self.urdf_upper - self.urdf_lower)

    # ---- state read-outs (call with the lock held) ------------------------------------------------
    @property
    def t(self) -> float:
        return float(self.data.time)

    def hand_position(self) -> np.ndarray:
        return self.spec_from_urdf(self.data.qpos[self.joint_qpos])

    def hand_velocity(self) -> np.ndarray:
        return self.spec_rate(self.data.qvel[self.joint_qvel])

    def digit_forces(self) -> np.ndarray:
        """Normal contact force (N) on each digit from everything that is not the hand, per actuated joint."""
        m, d = self.model, self.data
        out = np.zeros(len(self.facts.joint_names))
        f6 = np.zeros(6)
        for k in range(d.ncon):
            c = d.contact[k]
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            for mine, other in ((b1, b2), (b2, b1)):
                i = self.digit_of_body[mine]
                if i >= 0 and not self.hand_body[other]:
                    self.mj.mj_contactForce(m, d, k, f6)
                    out[i] += abs(f6[0])
        return out

    def held_point_in_tool(self) -> np.ndarray | None:
        """The held object's centre in the wrist frame (m), from the digits' contacts; None without two.

        What the hand senses (contact positions and normals on its links, as tactile pads report them),
        not the object's pose: the least-squares meeting point of the contact normals' lines (the centre
        of a round object; on the axis of a cylinder), the contacts' mean when the normals are parallel.
        Contacts with the table are left out.
        """
        m, d = self.model, self.data
        points, normals = [], []
        for k in range(d.ncon):
            c = d.contact[k]
            if self.table_geom in (c.geom1, c.geom2):
                continue
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if (self.digit_of_body[b1] >= 0 and not self.hand_body[b2]) or (
                    self.digit_of_body[b2] >= 0 and not self.hand_body[b1]):
                points.append(np.array(c.pos))
                normals.append(np.array(c.frame[:3]))
        if len(points) < 2:
            return None
        a, b = np.zeros((3, 3)), np.zeros(3)
        for p, n in zip(points, normals, strict=True):
            proj = np.eye(3) - np.outer(n, n)
            a += proj
            b += proj @ p
        centre = np.linalg.solve(a, b) if np.linalg.cond(a) < 1e6 else np.mean(points, axis=0)
        q = self.data.xquat[self.wrist_id]
        return rotate_vector(np.array([q[0], -q[1], -q[2], -q[3]]), centre - self.data.xpos[self.wrist_id])

    def object_pose(self, label: str) -> tuple[np.ndarray, np.ndarray]:
        i = self.body_of[label]
        return self.data.xpos[i].copy(), self.data.xquat[i].copy()

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The tool frame of the physical wrist: position (3,), quaternion (w, x, y, z).

        The grasp-centre frame shifted by `held_offset`: over the held object once the hand sensed it.
        """
        q = self.data.xquat[self.wrist_id].copy()
        return self.data.xpos[self.wrist_id] + rotate_vector(q, self.held_offset), q

    def set_wrist_target(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        """Move the mocap target so that the tool frame (`tool_pose`) goes to `position`, `quaternion`."""
        self.data.mocap_pos[self.mocap_id] = np.asarray(position, float) - rotate_vector(
            np.asarray(quaternion, float), self.held_offset)
        self.data.mocap_quat[self.mocap_id] = quaternion

    def place_wrist(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        """Put wrist and target at a pose at once (start-up only, before any contact)."""
        self.set_wrist_target(position, quaternion)
        adr = self.model.jnt_qposadr[self.model.body_jntadr[self.wrist_id]]
        self.data.qpos[adr:adr + 3] = self.data.mocap_pos[self.mocap_id]
        self.data.qpos[adr + 3:adr + 7] = quaternion
        self.mj.mj_forward(self.model, self.data)

    # ---- stepping ---------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Run the controllers and one physics step, `n` times (lock held by the caller or not)."""
        with self.lock:
            for _ in range(n):
                t = self.t
                for ctl in self.controllers:
                    ctl(self.model, self.data, t)
                if self.socket is not None:
                    self.socket.update(self.model, self.data)
                self.mj.mj_step(self.model, self.data)
                self.steps += 1
                if self.t >= self._next_log:
                    self._next_log = self.t + 1.0 / self.settings.log_hz
                    for listener in self.listeners:
                        listener(self)

    def advance_to(self, t_s: float) -> bool:
        """Step towards sim time `t_s`, at most `MAX_STEPS_PER_LOCK` steps; True once there."""
        dt = self.model.opt.timestep
        n = int((t_s - self.t) / dt)
        if n <= 0:
            return True
        self.step(min(n, MAX_STEPS_PER_LOCK))
        return n <= MAX_STEPS_PER_LOCK

    def now(self) -> float:
        """The cell clock's time as world time (seconds since the world started)."""
        return self.clock.now() - self._t_origin

    def stamp(self) -> float:
        """The world's time as the cell clock's time (the stamp of states)."""
        return self._t_origin + self.t

    def start(self) -> None:
        """Start the stepping thread (idempotent)."""
        if self._thread is not None:
            return
        self._t_origin = self.clock.now() - self.t
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="ksyn-mujoco-world", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the stepping thread (idempotent)."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _run(self) -> None:
        while self._running.is_set():
            try:
                there = self.advance_to(self.now())
            except Exception as exc:  # a physics error must not kill the cell silently
                log.error("world step failed: %s", exc)
                self._running.clear()
                return
            time.sleep(0.001 if there else 0.0)     # let the tree and the nodes in between batches


# ---- one world per cell per process -------------------------------------------------------------
_worlds: dict[str, tuple[World, set[int]]] = {}
_worlds_lock = threading.Lock()


def acquire_world(cell: dict[str, Any] | None, clock: Clock | None, user: object) -> World:
    """The world of `cell` in this process (built on first use); `user` is counted until `release_world`."""
    name = str((cell or {}).get("name", "mujoco"))
    with _worlds_lock:
        entry = _worlds.get(name)
        if entry is None:
            from ksyn_mujoco.worldlog import WorldLog

            world = World(WorldSettings.from_cell(cell), clock, cell_name=name)
            world.listeners.append(WorldLog(name))
            entry = (world, set())
            _worlds[name] = entry
        entry[1].add(id(user))
        return entry[0]


def release_world(world: World, user: object, controller: Any = None) -> None:
    """Give back `user`'s use of `world` (and drop its `controller`); the last one stops and forgets it."""
    with world.lock:
        if controller in world.controllers:
            world.controllers.remove(controller)
    with _worlds_lock:
        entry = _worlds.get(world.cell_name)
        if entry is None or entry[0] is not world:
            return
        entry[1].discard(id(user))
        if not entry[1]:
            del _worlds[world.cell_name]
            world.stop()
