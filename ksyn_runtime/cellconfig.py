"""Cell configuration: which backend plugin serves each kind, its parameters, Eq. 6 transforms, zenoh.

A cell file (default: `cells/sim.yaml` of the shipped task library, `ksyn_runtime.paths.default_cell()`):

    name: sim
    clock: {type: sim, rate: 1.0}          # or {type: wall}
    zenoh: {listen: [], connect: []}       # see ksyn_runtime.bus.session
    sensor:     {plugin: sim, params: {scene: mount_bulb}, rate_hz: 1}
    perception: {plugin: ksyn}
    synergy:    {plugin: kernelized}
    hand:       {plugin: sim, rate_hz: 100, remote: false}
    arm:        {plugin: sim}
    transforms:                            # P_o^b = T_m^b T_c^m P_o^c (Eq. 6)
      cam2marker: {xyz: [0, -0.45, 0.5], rpy: [-2.408, 0, 0]}
      marker2base: [[1,0,0,0.55],[0,1,0,0],[0,0,1,0],[0,0,0,1]]
    world: {scene: mount_bulb, timestep_s: 0.002}   # a simulated world's settings (physics cells)

The `world` mapping is passed on as it is (`cell["world"]`); the plugin that builds the world
checks it. Per kind: `plugin` (the backend name in the registry), `params` (keyword arguments of its
factory), `rate_hz` (how often its node publishes state or frames) and `remote` (with
`--connect`, this kind must be served by another process). Overrides, as on the command line:

    --set hand=inspire                 # plugin of a kind
    --set hand.port=/dev/ttyUSB0       # one parameter (value parsed as YAML: 3 -> int, [1,2] -> list)
    --set hand.rate_hz=200             # a kind's own setting (plugin, params, rate_hz, remote)
    --set clock.rate=10  --set name=cell2  --set zenoh.listen=[tcp/127.0.0.1:7447]

Every mistake is a `UserInputError` naming the file and line (or the `--set` argument).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ksyn_runtime import safeyaml
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import ALL_KINDS, OPTIONAL_KINDS

#: Keys of a kind's section that are settings of ksyn, not parameters of the backend.
KIND_KEYS = ("plugin", "params", "rate_hz", "remote")
TOP_KEYS = ("name", "clock", "zenoh", "security", "transforms", "recording", "allow_dirs", "world", *ALL_KINDS)
TRANSFORM_NAMES = ("cam2marker", "marker2base")
ZENOH_KEYS = ("mode", "listen", "connect", "multicast_scouting", "gossip_scouting", "allow_remote_hosts",
              "query_timeout_s", "connect_timeout_s", "config")
#: Longest bus timeout a cell may set (s): past this a stuck peer looks like a hang.
MAX_TIMEOUT_S = 600.0
#: Default publish rate of each kind's node (Hz); the hand's must be >= 50 (DESIGN.md §4).
DEFAULT_RATE_HZ = {"sensor": 1.0, "perception": 0.0, "synergy": 0.0, "hand": 100.0, "arm": 50.0, "teleop": 30.0}


@dataclass
class BackendConfig:
    """One kind of a cell: which plugin, its parameters, how its node runs."""

    kind: str
    plugin: str
    params: dict[str, Any] = field(default_factory=dict)
    rate_hz: float = 0.0
    remote: bool = False


@dataclass
class CellConfig:
    """A loaded, validated cell."""

    name: str
    backends: dict[str, BackendConfig]
    transforms: dict[str, np.ndarray]          # 4×4 homogeneous, cam2marker and marker2base
    zenoh: dict[str, Any]
    clock: dict[str, Any]
    recording: dict[str, Any] = field(default_factory=dict)
    #: Settings of a simulated world (e.g. the MuJoCo plugin's), checked by the plugin that builds it.
    world: dict[str, Any] = field(default_factory=dict)
    security: dict[str, Any] = field(default_factory=dict)   # {"dir": absolute path} or {}
    path: str = "<cell>"
    text: str = ""                             # the YAML source, for the log's attachments
    overrides: list[str] = field(default_factory=list)
    allow_dirs: list[str] = field(default_factory=list)   # folders files named in the cell may come from

    def file_roots(self) -> list[str]:
        """Where files named by the cell's settings (a scene...) may be: the cell file's folder, the
        shipped task library, `allow_dirs` (cell key and `--allow-dir`)."""
        roots = [str(safeyaml.shipped_library())]
        if self.path and not self.path.startswith("<"):
            roots.insert(0, str(Path(self.path).resolve().parent))
        return [*roots, *(d for d in self.allow_dirs if d not in roots)]

    @property
    def cam2base(self) -> np.ndarray:
        """T_m^b T_c^m (Eq. 6): camera frame to robot base frame."""
        return self.transforms["marker2base"] @ self.transforms["cam2marker"]

    def to_dict(self) -> dict[str, Any]:
        """The plain dict every backend factory receives as `cell=` (transforms as 4×4 arrays)."""
        return {
            "name": self.name,
            "path": self.path,
            "clock": dict(self.clock),
            "zenoh": copy.deepcopy(self.zenoh),
            "recording": dict(self.recording),
            "allow_dirs": self.file_roots(),
            "world": copy.deepcopy(self.world),
            "security": dict(self.security),
            "transforms": {**{k: v.copy() for k, v in self.transforms.items()}, "cam2base": self.cam2base},
            **{k: {"plugin": b.plugin, "params": copy.deepcopy(b.params), "rate_hz": b.rate_hz,
                   "remote": b.remote} for k, b in self.backends.items()},
        }

    def to_yaml(self) -> str:
        """The effective config (after overrides) as YAML, for logs and `--set` debugging."""
        data = self.to_dict()
        data.pop("path")
        data["allow_dirs"] = list(self.allow_dirs)
        data["transforms"] = {k: np.round(v, 9).tolist() for k, v in data["transforms"].items()
                              if k in TRANSFORM_NAMES}
        return yaml.safe_dump(data, sort_keys=False)


# -- YAML with positions --------------------------------------------------------------------------
class _Marks:
    """Line/column of every key path in a YAML document (1-based)."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.at: dict[tuple, tuple[int, int]] = {}
        self.budget = safeyaml.Budget(path)

    def error(self, msg: str, keys: tuple = ()) -> UserInputError:
        for n in range(len(keys), -1, -1):
            if keys[:n] in self.at:
                line, col = self.at[keys[:n]]
                return UserInputError(msg, self.path, line, col)
        return UserInputError(msg, self.path)


def _construct(node: yaml.Node, keys: tuple, marks: _Marks) -> Any:
    marks.budget.spend(node)
    marks.at.setdefault(keys, (node.start_mark.line + 1, node.start_mark.column + 1))
    if isinstance(node, yaml.MappingNode):
        out: dict[str, Any] = {}
        for knode, vnode in node.value:
            key = _scalar(knode, marks)
            if key in out:
                raise UserInputError(f"duplicate key {key!r}", marks.path, knode.start_mark.line + 1,
                                     knode.start_mark.column + 1)
            marks.at[(*keys, key)] = (knode.start_mark.line + 1, knode.start_mark.column + 1)
            out[key] = _construct(vnode, (*keys, key), marks)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_construct(v, (*keys, i), marks) for i, v in enumerate(node.value)]
    return _scalar(node, marks)


def _scalar(node: yaml.Node, marks: _Marks) -> Any:
    if not isinstance(node, yaml.ScalarNode):
        raise UserInputError("a mapping key must be a plain value", marks.path, node.start_mark.line + 1,
                             node.start_mark.column + 1)
    loader = yaml.SafeLoader("")
    try:
        return loader.construct_object(node, deep=True)
    except yaml.YAMLError as exc:
        raise UserInputError(f"bad YAML value: {getattr(exc, 'problem', None) or exc}", marks.path,
                             node.start_mark.line + 1, node.start_mark.column + 1) from None
    finally:
        loader.dispose()


def _parse(text: str, path: str) -> tuple[Any, _Marks]:
    marks = _Marks(path)
    node, loader = safeyaml.compose(text, path)
    loader.dispose()
    if node is None:
        raise UserInputError("the cell file is empty", path)
    return _construct(node, (), marks), marks


# -- loading and validation ----------------------------------------------------------------------
def load_cell(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = (),
              patch: dict[str, Any] | None = None) -> CellConfig:
    """Load and validate a cell file, then apply a task's `patch` and the `--set` `overrides`.

    `patch` is a task-level mapping such as `{"sensor": {"scene": "lemon_glass"}}`: per kind,
    `plugin`/`rate_hz`/`remote`/`params` are the kind's settings and any other key is a
    parameter. `overrides` (applied last, so the command line wins) are `KIND=PLUGIN` or
    `KEY.SUBKEY=YAML-VALUE` strings.
    """
    from ksyn_runtime.paths import default_cell, resolve_cell

    path = default_cell() if path is None else resolve_cell(path)
    text = safeyaml.read_text(path, "cell file")
    return parse_cell(text, overrides, patch, path=str(path))


def parse_cell(text: str, overrides: list[str] | tuple[str, ...] = (), patch: dict[str, Any] | None = None, *,
               path: str = "<cell>") -> CellConfig:
    """Like `load_cell` for YAML text already in memory (`path` only names it in errors)."""
    data, marks = _parse(text, path)
    if not isinstance(data, dict):
        raise marks.error(f"a cell file must be a mapping, got {type(data).__name__}")
    if patch:
        _apply_patch(data, patch)
    for item in overrides:
        _apply_override(data, item)
    cell = _validate(data, marks)
    cell.text = text
    cell.overrides = list(overrides)
    return cell


def _apply_patch(data: dict[str, Any], patch: dict[str, Any]) -> None:
    for key, value in patch.items():
        if key in ALL_KINDS and isinstance(value, dict):
            section = data.setdefault(key, {})
            if not isinstance(section, dict):
                continue            # reported by validation
            for k, v in value.items():
                if k == "params" and isinstance(v, dict):
                    section.setdefault("params", {}).update(copy.deepcopy(v))
                elif k in KIND_KEYS:
                    section[k] = copy.deepcopy(v)
                else:
                    params = section.setdefault("params", {})
                    if isinstance(params, dict):
                        params[k] = copy.deepcopy(v)
        elif isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(copy.deepcopy(value))
        else:
            data[key] = copy.deepcopy(value)


def _apply_override(data: dict[str, Any], item: str) -> None:
    where = f"--set {item if len(item) <= 80 else item[:77] + '...'}"
    key, eq, raw = item.partition("=")
    key = key.strip()
    if not eq or not key:
        raise UserInputError(f"{where}: expected KEY=VALUE, e.g. hand=inspire or hand.port=/dev/ttyUSB0")
    value = safeyaml.load_value(raw, where) if raw.strip() else ""
    parts = key.split(".")
    head = parts[0]
    if head not in TOP_KEYS:
        raise UserInputError(f"{where}: unknown key {head!r}; known: {', '.join(TOP_KEYS)}")
    if head in ALL_KINDS:
        section = data.setdefault(head, {})
        if not isinstance(section, dict):
            raise UserInputError(f"{where}: section {head!r} of the cell is not a mapping")
        if len(parts) == 1:
            if not isinstance(value, str) or not value:
                raise UserInputError(f"{where}: expected a plugin name, e.g. --set {head}=sim")
            if section.get("plugin") != value:
                section["params"] = {}       # another plugin's parameters would not fit
            section["plugin"] = value
            return
        if len(parts) == 2 and parts[1] in ("plugin", "rate_hz", "remote"):
            section[parts[1]] = value
            return
        target = section.setdefault("params", {})
        rest = parts[2:] if parts[1] == "params" else parts[1:]
        if not rest:
            raise UserInputError(f"{where}: name a parameter, e.g. {head}.params.port=...")
    else:
        if len(parts) == 1:
            data[head] = value
            return
        target = data.setdefault(head, {})
        rest = parts[1:]
    for p in rest[:-1]:
        if not isinstance(target, dict):
            raise UserInputError(f"{where}: {p!r} is inside a value that is not a mapping")
        target = target.setdefault(p, {})
    if not isinstance(target, dict):
        raise UserInputError(f"{where}: cannot set {rest[-1]!r} inside a value that is not a mapping")
    target[rest[-1]] = value


def _validate(data: dict[str, Any], marks: _Marks) -> CellConfig:
    unknown = [k for k in data if k not in TOP_KEYS]
    if unknown:
        raise marks.error(f"unknown key {unknown[0]!r}; known keys: {', '.join(TOP_KEYS)}", (unknown[0],))
    name = data.get("name")
    if not isinstance(name, str) or not name or any(c in name for c in "/*?$# "):
        raise marks.error(f"'name' must be a non-empty word without '/', '*', '?', '$', '#' or spaces, "
                          f"got {name!r}", ("name",))
    backends = {}
    for kind in ALL_KINDS:
        section = data.get(kind)
        if section is None and kind in OPTIONAL_KINDS:
            continue
        if section is None:
            raise marks.error(f"missing section {kind!r} (e.g. '{kind}: {{plugin: sim}}')")
        if isinstance(section, str):
            section = {"plugin": section}
        if not isinstance(section, dict):
            raise marks.error(f"{kind!r} must be a mapping with 'plugin' and 'params'", (kind,))
        bad = [k for k in section if k not in KIND_KEYS]
        if bad:
            raise marks.error(f"{kind}: unknown key {bad[0]!r}; known: {', '.join(KIND_KEYS)} "
                              f"(backend parameters go under 'params')", (kind, bad[0]))
        plugin = section.get("plugin")
        if not isinstance(plugin, str) or not plugin:
            raise marks.error(f"{kind}: 'plugin' must name a backend, got {plugin!r}", (kind, "plugin"))
        params = section.get("params") or {}
        if not isinstance(params, dict):
            raise marks.error(f"{kind}: 'params' must be a mapping, got {type(params).__name__}",
                              (kind, "params"))
        rate = section.get("rate_hz", DEFAULT_RATE_HZ[kind])
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0 <= rate <= 10000:
            raise marks.error(f"{kind}: 'rate_hz' must be a number in [0, 10000], got {rate!r}",
                              (kind, "rate_hz"))
        if kind == "hand" and rate < 50:
            raise marks.error(f"hand: 'rate_hz' must be >= 50 (hand state at 50 Hz or more), got {rate}",
                              (kind, "rate_hz"))
        remote = section.get("remote", False)
        if not isinstance(remote, bool):
            raise marks.error(f"{kind}: 'remote' must be true or false, got {remote!r}", (kind, "remote"))
        backends[kind] = BackendConfig(kind, plugin, dict(params), float(rate), remote)
    transforms = _transforms(data.get("transforms") or {}, marks)
    return CellConfig(name=name, backends=backends, transforms=transforms,
                      zenoh=_zenoh(data.get("zenoh") or {}, marks), clock=_clock(data.get("clock"), marks),
                      recording=_recording(data.get("recording") or {}, marks), path=marks.path,
                      world=_mapping(data.get("world") or {}, "world", marks),
                      allow_dirs=_allow_dirs(data.get("allow_dirs") or [], marks),
                      security=_security(data.get("security") or {}, marks))


def _allow_dirs(value: Any, marks: _Marks) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise marks.error("'allow_dirs' must be a list of folders", ("allow_dirs",))
    base = Path(marks.path).parent if not marks.path.startswith("<") else Path.cwd()
    out = []
    for i, d in enumerate(value):
        folder = (base / d).resolve()
        if not folder.is_dir():
            raise marks.error(f"allow_dirs: no such folder {d!r} (looked for {folder})", ("allow_dirs", i))
        out.append(str(folder))
    return out


def _security(value: Any, marks: _Marks) -> dict[str, Any]:
    """`security: {dir: DIR}`: certificates of `ksyn security init`, relative to the cell file."""
    value = _mapping(value, "security", marks)
    bad = [k for k in value if k != "dir"]
    if bad:
        raise marks.error(f"security: unknown key {bad[0]!r}; known: dir", ("security", bad[0]))
    if "dir" not in value:
        return {}
    directory = value["dir"]
    if not isinstance(directory, str) or not directory:
        raise marks.error(f"security: 'dir' must name a folder of certificates, got {directory!r}",
                          ("security", "dir"))
    base = Path(marks.path).parent if marks.path not in ("<cell>", "") else Path.cwd()
    return {"dir": str((base / Path(directory).expanduser()).resolve())}


def _mapping(value: Any, key: str, marks: _Marks) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise marks.error(f"{key!r} must be a mapping, got {type(value).__name__}", (key,))
    return dict(value)


#: The `recording:` settings the recorder reads: a number in [lo, hi], or 0 (off) where zero_ok.
RECORDING_NUMBERS = {"cloud_view_hz": (0.01, 1000.0, True), "cloud_voxel_m": (0.0005, 1.0, False),
                     "hand_tf_hz": (0.01, 1000.0, True)}


def _recording(value: Any, marks: _Marks) -> dict[str, Any]:
    value = _mapping(value, "recording", marks)
    unknown = [k for k in value if k not in RECORDING_NUMBERS]
    if unknown:
        raise marks.error(f"recording: unknown key {unknown[0]!r}; known: {', '.join(RECORDING_NUMBERS)}",
                          ("recording", unknown[0]))
    for key, (lo, hi, zero_ok) in RECORDING_NUMBERS.items():
        v = value.get(key)
        if v is None or (zero_ok and v == 0 and not isinstance(v, bool)):
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
            raise marks.error(f"recording: {key!r} must be a number in [{lo:g}, {hi:g}]{' or 0' if zero_ok else ''}, "
                              f"got {v!r}", ("recording", key))
    return value


def _clock(value: Any, marks: _Marks) -> dict[str, Any]:
    if value is None:
        return {"type": "wall", "rate": 1.0}
    if isinstance(value, str):
        value = {"type": value}
    value = _mapping(value, "clock", marks)
    kind = value.get("type", "wall")
    if kind not in ("sim", "wall"):
        raise marks.error(f"clock: 'type' must be 'sim' or 'wall', got {kind!r}", ("clock", "type"))
    rate = value.get("rate", 1.0)
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0 < rate <= 1000:
        raise marks.error(f"clock: 'rate' must be a number in (0, 1000], got {rate!r}", ("clock", "rate"))
    if kind == "wall" and rate != 1:
        raise marks.error(f"clock: a wall clock runs at rate 1, got {rate!r} (use type: sim)", ("clock", "rate"))
    bad = [k for k in value if k not in ("type", "rate")]
    if bad:
        raise marks.error(f"clock: unknown key {bad[0]!r}; known: type, rate", ("clock", bad[0]))
    return {"type": kind, "rate": float(rate)}


def _zenoh(value: Any, marks: _Marks) -> dict[str, Any]:
    value = _mapping(value, "zenoh", marks)
    bad = [k for k in value if k not in ZENOH_KEYS]
    if bad:
        raise marks.error(f"zenoh: unknown key {bad[0]!r}; known: {', '.join(ZENOH_KEYS)}", ("zenoh", bad[0]))
    out: dict[str, Any] = {"mode": value.get("mode", "auto")}
    if out["mode"] not in ("auto", "peer", "client", "router"):
        raise marks.error(f"zenoh: 'mode' must be auto, peer, client or router, got {out['mode']!r}",
                          ("zenoh", "mode"))
    for key in ("listen", "connect"):
        eps = value.get(key) or []
        if isinstance(eps, str):
            eps = [eps]
        if not isinstance(eps, list) or not all(isinstance(e, str) for e in eps):
            raise marks.error(f"zenoh: '{key}' must be a list of endpoints like tcp/127.0.0.1:7447", ("zenoh", key))
        out[key] = list(eps)
    for key in ("multicast_scouting", "gossip_scouting", "allow_remote_hosts"):
        flag = value.get(key, False)
        if not isinstance(flag, bool):
            raise marks.error(f"zenoh: '{key}' must be true or false, got {flag!r}", ("zenoh", key))
        out[key] = flag
    for key in ("query_timeout_s", "connect_timeout_s"):
        timeout = value.get(key, 10.0)
        if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not 0 < timeout <= MAX_TIMEOUT_S:
            raise marks.error(f"zenoh: '{key}' must be a number of seconds in (0, {MAX_TIMEOUT_S:g}], got {timeout!r}",
                              ("zenoh", key))
        out[key] = float(timeout)
    out["config"] = _mapping(value.get("config") or {}, "zenoh", marks)
    return out


def _transforms(value: Any, marks: _Marks) -> dict[str, np.ndarray]:
    value = _mapping(value, "transforms", marks)
    bad = [k for k in value if k not in TRANSFORM_NAMES]
    if bad:
        raise marks.error(f"transforms: unknown transform {bad[0]!r}; known: {', '.join(TRANSFORM_NAMES)}",
                          ("transforms", bad[0]))
    return {name: transform_from_yaml(value.get(name), marks, ("transforms", name)) for name in TRANSFORM_NAMES}


def transform_from_yaml(value: Any, marks: _Marks | None = None, keys: tuple = ()) -> np.ndarray:
    """A 4×4 homogeneous transform from a 4×4 nested list or `{xyz: [3], rpy: [3]}` (radians).

    `rpy` is roll about x, pitch about y, yaw about z, applied in that order about the fixed axes
    (R = Rz(yaw) Ry(pitch) Rx(roll)). Missing means identity.
    """
    marks = marks or _Marks("<cell>")
    name = keys[-1] if keys else "transform"
    if value is None:
        return np.eye(4)
    if isinstance(value, dict):
        bad = [k for k in value if k not in ("xyz", "rpy")]
        if bad:
            raise marks.error(f"{name}: unknown key {bad[0]!r}; use xyz and rpy", (*keys, bad[0]))
        xyz = _vector(value.get("xyz", [0, 0, 0]), 3, f"{name}.xyz", marks, (*keys, "xyz"))
        rpy = _vector(value.get("rpy", [0, 0, 0]), 3, f"{name}.rpy", marks, (*keys, "rpy"))
        T = np.eye(4)
        T[:3, :3] = rotation_from_rpy(rpy)
        T[:3, 3] = xyz
        return T
    try:
        T = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        T = np.empty(0)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise marks.error(f"{name}: expected a 4x4 matrix of numbers or {{xyz: [..], rpy: [..]}}", keys)
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
        raise marks.error(f"{name}: the last row must be [0, 0, 0, 1], got {T[3].tolist()}", keys)
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-3) or np.linalg.det(R) < 0:
        raise marks.error(f"{name}: the upper-left 3x3 block is not a rotation (det {np.linalg.det(R):.3f})", keys)
    return T


def _vector(value: Any, n: int, name: str, marks: _Marks, keys: tuple) -> np.ndarray:
    ok = isinstance(value, list) and len(value) == n and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    if not ok:
        raise marks.error(f"{name}: expected {n} finite numbers, got {value!r}", keys)
    return np.asarray(value, dtype=float)


def rotation_from_rpy(rpy: np.ndarray) -> np.ndarray:
    """Rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll), angles in radians."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])
