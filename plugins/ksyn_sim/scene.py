"""Scene files of the simulated camera: a camera, a table and objects standing on it.

A scene is a YAML file in `plugins/ksyn_sim/scenes/` (select it by name, e.g. `mount_bulb`) or
anywhere (select it by path). Every position is in the robot base frame (x forward, y left, z up),
metres; angles in radians:

    camera:                      # where the RGB-D camera is; give look-at OR cam2base
      position_m: [1.0, 0.0, 0.55]
      look_at_m: [0.45, 0.0, 0.0]  # optical axis points here; image "up" is the world +z
      # cam2base: [[...], [...], [...], [0, 0, 0, 1]]   # 4x4, camera optical frame -> base
    table:
      size_m: [0.8, 1.0]         # x, y side lengths of the table top
      center_m: [0.45, 0.0]      # x, y of its centre
      height_m: 0.0              # z of the table top surface in the base frame
      color: [0.55, 0.42, 0.30]  # linear RGB 0..1 (optional)
    objects:                     # names from ksyn_runtime.objects (may be empty)
      - name: bulb
        position_m: [0.45, 0.10] # x, y of the object's origin on the table
        yaw_rad: 0.0             # rotation about z (optional, default 0)

`load_scene` checks every key and value and reports mistakes as `file:line:col: message`.
The camera optical frame is x right, y down, z forward (as `Cloud` says).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ksyn_runtime import safeyaml
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.objects import OBJECTS

#: The shipped scenes (package data of `ksyn_sim`, found with `importlib.resources`).
SCENES_DIR = Path(str(resources.files("ksyn_sim") / "scenes"))

_DEFAULT_TABLE_COLOR = (0.55, 0.42, 0.30)


class _Mapping(dict):
    """A YAML mapping that remembers where each key and the mapping itself are in the file."""

    lines: dict[str, tuple[int, int]]
    start: tuple[int, int]


class _Sequence(list):
    start: tuple[int, int]


class _LineLoader(safeyaml.Loader):
    pass


def _construct_mapping(loader: _LineLoader, node: yaml.MappingNode) -> _Mapping:
    out = _Mapping()
    out.lines = {}
    out.start = (node.start_mark.line + 1, node.start_mark.column + 1)
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        out[key] = loader.construct_object(value_node, deep=True)
        out.lines[str(key)] = (value_node.start_mark.line + 1, value_node.start_mark.column + 1)
    return out


def _construct_sequence(loader: _LineLoader, node: yaml.SequenceNode) -> _Sequence:
    out = _Sequence(loader.construct_object(n, deep=True) for n in node.value)
    out.start = (node.start_mark.line + 1, node.start_mark.column + 1)
    return out


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)


def scene_names() -> list[str]:
    """The scenes shipped in `plugins/ksyn_sim/scenes/`."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.yaml"))


def resolve_scene_path(name_or_path: str | Path) -> Path:
    """The file of a scene given by name (a shipped scene) or by path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise UserInputError(f"scene file not found: {p}")
        return p
    candidate = SCENES_DIR / f"{name_or_path}.yaml"
    if not candidate.is_file():
        raise UserInputError(f"unknown scene {str(name_or_path)!r}; shipped scenes: {', '.join(scene_names())} "
                             "(or give a path to a .yaml file)")
    return candidate


def confine_scene(name_or_path: str | Path, cell: Any) -> None:
    """Refuse a scene file named in a cell outside the folders the cell's files may come from.

    `cell` is the dict backends receive; its `allow_dirs` are the task's folder, the cell file's, the
    shipped library and `--allow-dir` folders, and the shipped scenes are always allowed. A cell
    without `allow_dirs` (a backend built in code) is not confined. Every backend that reads a scene
    named in a cell (the sim camera, the MuJoCo world) checks it here.
    """
    if not isinstance(cell, dict) or "allow_dirs" not in cell or isinstance(name_or_path, dict):
        return
    from ksyn_runtime.safeyaml import confined_file

    confined_file(resolve_scene_path(name_or_path), [SCENES_DIR, *cell["allow_dirs"]], "scene",
                  "--allow-dir DIR or the cell's allow_dirs")


class _Checker:
    """Reads typed values out of the YAML tree, raising file:line:col errors."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def error(self, message: str, where: tuple[int, int] | None) -> UserInputError:
        line, col = where if where else (None, None)
        return UserInputError(message, str(self.path), line, col)

    def mapping(self, value: Any, what: str, where: tuple[int, int] | None, allowed: set[str]) -> _Mapping:
        if not isinstance(value, dict):
            raise self.error(f"{what} must be a mapping, got {type(value).__name__}", where)
        unknown = [k for k in value if k not in allowed]
        if unknown:
            k = unknown[0]
            raise self.error(f"{what}: unknown key {k!r}; allowed: {', '.join(sorted(allowed))}",
                             value.lines.get(str(k)) if isinstance(value, _Mapping) else where)
        return value

    def where(self, mapping: Any, key: str) -> tuple[int, int] | None:
        if isinstance(mapping, _Mapping):
            return mapping.lines.get(key, mapping.start)
        return None

    def vector(self, mapping: dict, key: str, what: str, n: int, default: Any = None) -> np.ndarray:
        where = self.where(mapping, key)
        if key not in mapping:
            if default is None:
                raise self.error(f"{what}: missing key {key!r} (a list of {n} numbers)",
                                 getattr(mapping, "start", None))
            return np.asarray(default, float)
        value = mapping[key]
        if (not isinstance(value, list) or len(value) != n
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)):
            raise self.error(f"{what}.{key} must be a list of {n} numbers, got {value!r}", where)
        arr = np.asarray(value, float)
        if not np.all(np.isfinite(arr)):
            raise self.error(f"{what}.{key} must be finite, got {value!r}", where)
        return arr

    def number(self, mapping: dict, key: str, what: str, default: float | None = None) -> float:
        if key not in mapping:
            if default is None:
                raise self.error(f"{what}: missing key {key!r} (a number)", getattr(mapping, "start", None))
            return float(default)
        value = mapping[key]
        if not isinstance(value, int | float) or isinstance(value, bool) or not np.isfinite(value):
            raise self.error(f"{what}.{key} must be a finite number, got {value!r}", self.where(mapping, key))
        return float(value)


def cam2base_look_at(position_m: np.ndarray, look_at_m: np.ndarray,
                     up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """The 4×4 camera-optical-to-base transform of a camera at `position_m` looking at `look_at_m`.

    Optical frame: z along the view direction, x to the image's right, y down (image "up" is `up`).
    """
    z = np.asarray(look_at_m, float) - np.asarray(position_m, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("camera looks straight along the up direction; the image orientation is undefined")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, position_m
    return T


def load_scene(name_or_path: str | Path) -> dict[str, Any]:
    """Load and check a scene file; returns a plain dict with the camera pose as a 4×4 array.

    Returns `{"name", "path", "cam2base" (4×4), "table": {"size_m" (2,), "center_m" (2,),
    "height_m", "color" (3,)}, "objects": [{"name", "x", "y", "yaw_rad"}]}`.
    """
    path = resolve_scene_path(name_or_path)
    chk = _Checker(path)
    try:
        text = safeyaml.read_text(path, "scene file")
        safeyaml.check_characters(text, str(path))
        doc = yaml.load(text, Loader=_LineLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = (mark.line + 1, mark.column + 1) if mark else None
        raise chk.error(f"not valid YAML: {getattr(exc, 'problem', exc)}", where) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserInputError(f"cannot read scene file: {exc}", str(path)) from None
    doc = chk.mapping(doc, "scene", (1, 1), {"camera", "table", "objects", "description"})
    for key in ("camera", "table"):
        if key not in doc:
            raise chk.error(f"scene: missing key {key!r}", (1, 1))

    cam = chk.mapping(doc["camera"], "camera", chk.where(doc, "camera"), {"position_m", "look_at_m", "cam2base"})
    if "cam2base" in cam:
        if "position_m" in cam or "look_at_m" in cam:
            raise chk.error("camera: give either cam2base or position_m + look_at_m, not both",
                            chk.where(cam, "cam2base"))
        value, where = cam["cam2base"], chk.where(cam, "cam2base")
        try:
            T = np.asarray(value, float)
        except (TypeError, ValueError):
            T = np.zeros(0)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise chk.error(f"camera.cam2base must be a 4x4 matrix (list of 4 rows of 4 numbers), got {value!r}",
                            where)
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise chk.error("camera.cam2base: the upper-left 3x3 block is not a rotation matrix", where)
    else:
        pos = chk.vector(cam, "position_m", "camera", 3)
        at = chk.vector(cam, "look_at_m", "camera", 3)
        if np.linalg.norm(at - pos) < 1e-6:
            raise chk.error("camera.look_at_m equals camera.position_m", chk.where(cam, "look_at_m"))
        try:
            T = cam2base_look_at(pos, at)
        except ValueError as exc:
            raise chk.error(f"camera: {exc}", chk.where(cam, "look_at_m")) from None

    tab = chk.mapping(doc["table"], "table", chk.where(doc, "table"), {"size_m", "center_m", "height_m", "color"})
    size = chk.vector(tab, "size_m", "table", 2)
    if np.any(size <= 0):
        raise chk.error(f"table.size_m must be positive, got {size.tolist()}", chk.where(tab, "size_m"))
    center = chk.vector(tab, "center_m", "table", 2, default=(0.0, 0.0))
    height = chk.number(tab, "height_m", "table", default=0.0)
    color = chk.vector(tab, "color", "table", 3, default=_DEFAULT_TABLE_COLOR)
    if np.any(color < 0) or np.any(color > 1):
        raise chk.error(f"table.color must be RGB in 0..1, got {color.tolist()}", chk.where(tab, "color"))

    objs = doc.get("objects") or []
    if not isinstance(objs, list):
        raise chk.error("objects must be a list", chk.where(doc, "objects"))
    objects = []
    for i, item in enumerate(objs):
        what = f"objects[{i}]"
        item = chk.mapping(item, what, getattr(objs, "start", None), {"name", "position_m", "yaw_rad"})
        name = item.get("name")
        if name not in OBJECTS:
            raise chk.error(f"{what}.name: unknown object {name!r}; known: {', '.join(OBJECTS)}",
                            chk.where(item, "name") if "name" in item else item.start)
        xy = chk.vector(item, "position_m", what, 2)
        yaw = chk.number(item, "yaw_rad", what, default=0.0)
        lo, hi = center - size / 2, center + size / 2
        if np.any(xy < lo) or np.any(xy > hi):
            raise chk.error(f"{what}.position_m {xy.tolist()} is off the table (x {lo[0]:.3f}..{hi[0]:.3f}, "
                            f"y {lo[1]:.3f}..{hi[1]:.3f})", chk.where(item, "position_m"))
        objects.append({"name": name, "x": float(xy[0]), "y": float(xy[1]), "yaw_rad": yaw})

    return {"name": path.stem, "path": str(path), "cam2base": T,
            "table": {"size_m": size, "center_m": center, "height_m": height, "color": color},
            "objects": objects}


def make_scene(objects: list[dict[str, Any]], *, cam2base: np.ndarray | None = None,
               table: dict[str, Any] | None = None, name: str = "generated") -> dict[str, Any]:
    """A scene dict built in code (same shape as `load_scene`'s), e.g. for training renders.

    Defaults: the camera and table of the shipped scenes (`DEFAULT_CAMERA`, `DEFAULT_TABLE`).
    """
    tab = dict(DEFAULT_TABLE)
    tab.update(table or {})
    return {"name": name, "path": "", "cam2base": DEFAULT_CAM2BASE if cam2base is None else np.asarray(cam2base),
            "table": {k: (np.asarray(v, float) if k != "height_m" else float(v)) for k, v in tab.items()},
            "objects": [{"name": o["name"], "x": float(o["x"]), "y": float(o["y"]),
                         "yaw_rad": float(o.get("yaw_rad", 0.0))} for o in objects]}


#: The camera of the shipped scenes: 0.55 m above the table top, 0.55 m behind the table's centre,
#: looking down at the middle of the table (about 45 degrees below the horizontal).
DEFAULT_CAMERA = {"position_m": (1.0, 0.0, 0.55), "look_at_m": (0.45, 0.0, 0.0)}
DEFAULT_CAM2BASE = cam2base_look_at(np.array(DEFAULT_CAMERA["position_m"]), np.array(DEFAULT_CAMERA["look_at_m"]))
DEFAULT_TABLE = {"size_m": (0.8, 1.0), "center_m": (0.45, 0.0), "height_m": 0.0, "color": _DEFAULT_TABLE_COLOR}
