"""Demonstrations: the CSV format of teleoperated (or simulated) grasps and manipulations, and its loader.

A demonstration is one primitive performed once on one object: a time series of hand joint angles
recorded while a person teleoperates the hand (the paper's Sec. II-A), from which training builds
the synergy subspace (Eq. 1) and the per-primitive references (GMR, KMP). One file holds one
demonstration:

    # ksyn demonstration v1
    # source: simulated teleoperation (the sim plugin), not human data
    # hand: inspire
    # object: lemon
    # primitive: rotation
    # grasp: tripod
    t,little,ring,middle,index,thumb_bend,thumb_rotation
    0.000,0.210000,0.205000,1.020000,0.980000,0.310000,1.120000
    0.010,0.210100,0.205300,1.021000,0.981000,0.310200,1.120400
    ...

Rules (the loader enforces every one and names file, line and column when one is broken):

- Comment lines `# key: value` come before the header; keys are lower-case words. `hand` (the
  name of a hand some plugin publishes, see `ksyn plugins`), `object` and `primitive` are
  required; `grasp` (the grasp the object is held in) is expected on manipulations. The first line may be `# ksyn demonstration v1` (the format
  version; another version is refused). Other keys (`source`, `seed`, ...) are kept as metadata.
- `primitive` is a grasp (`tripod`, `precision`, `power`) or a manipulation (`rotation`,
  `translation`, `press`).
- The header is `t` followed by every joint of the hand exactly once, in any order (columns are
  reordered to the hand's order on load). Units: `t` in seconds, joints in radians.
- At least two rows; every value a finite number; `t` strictly increasing; joint values inside the
  hand's joint limits (with a 0.05 rad tolerance for sensor noise).
- Blank lines are ignored; nothing but blank lines may follow the last row.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hands.spec import HandSpec
from ksyn_runtime.paths import atomic_write_bytes

FORMAT_LINE = "ksyn demonstration v1"
GRASPS: tuple[str, ...] = ("tripod", "precision", "power")
MANIPULATIONS: tuple[str, ...] = ("rotation", "translation", "press")
PRIMITIVES: tuple[str, ...] = GRASPS + MANIPULATIONS
#: Slack beyond the joint limits that a recorded value may have (encoder noise), radians.
LIMIT_TOLERANCE_RAD = 0.05
_KEY = re.compile(r"^[a-z][a-z0-9_]*$")


@dataclass(frozen=True, kw_only=True)
class Demonstration:
    """One demonstrated primitive on one object.

    `t`: shape (n_samples,), seconds, strictly increasing. `theta`: shape (n_samples, n_joints),
    radians, columns in `joint_names` order. `grasp` is the grasp the object is held in during a
    manipulation (None for grasps). `meta` keeps the file's other `# key: value` lines.
    """

    t: np.ndarray
    theta: np.ndarray
    object: str
    primitive: str
    hand: str
    joint_names: tuple[str, ...]
    grasp: str | None = None
    meta: dict[str, str] = field(default_factory=dict)
    source: str = ""

    @property
    def kind(self) -> str:
        """`"grasp"` or `"manipulation"`."""
        return "grasp" if self.primitive in GRASPS else "manipulation"

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])


#: How a loader finds a hand's spec by name: `Registry.hand_spec` of the process-wide registry.
SpecLookup = Callable[[str], HandSpec]


def published_spec(hand: str) -> HandSpec:
    """The spec a plugin publishes as `hand` (UserInputError listing the published hands)."""
    from ksyn_runtime.registry import default_registry

    return default_registry().hand_spec(hand)


def joint_limits(hand: str, spec_of: SpecLookup | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper joint limits (radians) of `hand`, in its joint order."""
    spec = (spec_of or published_spec)(hand)
    return np.array(spec.lower_rad), np.array(spec.upper_rad)


# ------------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------------
def format_demo(demo: Demonstration) -> str:
    """The CSV text of `demo` (see the module docstring); times to 1 µs, angles to 1 µrad."""
    lines = [f"# {FORMAT_LINE}"]
    meta = dict(demo.meta)
    source = meta.pop("source", None)
    if source is not None:
        lines.append(f"# source: {source}")
    lines += [f"# hand: {demo.hand}", f"# object: {demo.object}", f"# primitive: {demo.primitive}"]
    if demo.grasp is not None:
        lines.append(f"# grasp: {demo.grasp}")
    lines += [f"# {k}: {v}" for k, v in meta.items()]
    lines.append(",".join(("t", *demo.joint_names)))
    for ti, row in zip(demo.t, demo.theta, strict=True):
        lines.append(f"{ti:.6f}," + ",".join(f"{v:.6f}" for v in row))
    return "\n".join(lines) + "\n"


def write_demo(path: str | Path, demo: Demonstration) -> Path:
    """Write `demo` to `path` atomically; returns the path."""
    path = Path(path)
    atomic_write_bytes(path, format_demo(demo).encode())
    return path


# ------------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------------
def parse_demo(text: str, path: str = "<string>", spec_of: SpecLookup | None = None) -> Demonstration:
    """Parse the CSV `text` of one demonstration; `path` is used in error messages.

    `spec_of` finds the hand's spec by the file's `# hand:` name (default: the hands plugins
    publish). Raises `UserInputError` (a `ValueError`) naming `path:line:col` for every broken rule.
    """
    meta: dict[str, str] = {}
    meta_line: dict[str, int] = {}
    head: _Head | None = None
    rows: list[list[float]] = []
    row_lines: list[int] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if head is None and line.startswith("#"):
            _parse_comment(line, path, lineno, meta, meta_line)
        elif line.startswith("#"):
            raise UserInputError("comment lines must come before the header", path, lineno, 1)
        elif head is None:
            head = _parse_head(raw, lineno, meta, meta_line, path, spec_of or published_spec)
        else:
            rows.append(_parse_row(raw, path, lineno, len(head.order) + 1))
            row_lines.append(lineno)
    if head is None:
        raise UserInputError("no header line (expected 't,' followed by the joint names)", path, 1)
    if len(rows) < 2:
        raise UserInputError(f"a demonstration needs at least 2 rows, found {len(rows)}", path,
                             row_lines[-1] if row_lines else head.line)
    data = np.asarray(rows, dtype=float)
    t, theta = data[:, 0], data[:, 1:][:, head.order]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise UserInputError(f"time must increase strictly: t = {t[i]:g} s after {t[i - 1]:g} s", path,
                             row_lines[i], 1)
    if t[-1] - t[0] > MAX_DEMO_S:
        i = int(np.argmax(t - t[0] > MAX_DEMO_S))
        raise UserInputError(f"t = {t[i]:g} s: a demonstration may last at most {MAX_DEMO_S:g} s", path,
                             row_lines[i], 1)
    _check_limits(theta, head.spec, path, row_lines)
    return Demonstration(t=t, theta=theta, object=head.object, primitive=head.primitive, hand=head.hand,
                         joint_names=head.spec.joint_names, grasp=head.grasp, meta=meta, source=str(path))


@dataclass(frozen=True)
class _Head:
    """What the comment lines and the header of a file say."""

    hand: str
    spec: HandSpec
    object: str
    primitive: str
    grasp: str | None
    order: list[int]
    line: int


def _parse_head(raw: str, lineno: int, meta: dict[str, str], meta_line: dict[str, int], path: str,
                spec_of: SpecLookup) -> _Head:
    """Check the metadata (popping the known keys from `meta`) and the header line."""
    for key in ("hand", "object", "primitive"):
        if key not in meta:
            raise UserInputError(f"missing '# {key}: ...' line before the header", path, lineno)
    hand = meta.pop("hand")
    try:
        spec = spec_of(hand)
    except (UserInputError, ValueError) as exc:
        raise UserInputError(str(exc), path, meta_line["hand"]) from None
    primitive = meta.pop("primitive")
    if primitive not in PRIMITIVES:
        raise UserInputError(f"unknown primitive {primitive!r}; known: {', '.join(PRIMITIVES)}", path,
                             meta_line["primitive"])
    grasp = meta.pop("grasp", None)
    if grasp is not None and grasp not in GRASPS:
        raise UserInputError(f"unknown grasp {grasp!r}; known: {', '.join(GRASPS)}", path, meta_line["grasp"])
    obj = meta.pop("object")
    if not _KEY.match(obj):
        raise UserInputError(f"object name {obj!r} must be a lower-case word (letters, digits, _)", path,
                             meta_line["object"])
    header = [c.strip() for c in raw.split(",")]
    order = _check_header(header, spec.joint_names, path, lineno)
    return _Head(hand, spec, obj, primitive, grasp, order, lineno)


#: Largest demonstration CSV read (a 60 s recording at 1 kHz of 6 joints is about 3 MB).
MAX_DEMO_BYTES = 64 << 20
#: The longest demonstration (s), as long as the longest `ksyn teach` session (`--max-duration`).
MAX_DEMO_S = 86400.0


def load_demo(path: str | Path, spec_of: SpecLookup | None = None) -> Demonstration:
    """Read one demonstration CSV; errors name the file and line."""
    from ksyn_runtime.safeyaml import read_text

    path = Path(path)
    if not path.exists():
        raise UserInputError("no such file", str(path))
    return parse_demo(read_text(path, "demonstration", MAX_DEMO_BYTES), str(path), spec_of)


def find_demo_files(paths: Iterable[str | Path]) -> list[Path]:
    """The CSV files named by `paths`: files as given, folders searched recursively for `*.csv`."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.rglob("*.csv"))
            if not found:
                raise UserInputError("folder holds no *.csv demonstrations", str(p))
            out.extend(found)
        elif p.exists():
            out.append(p)
        else:
            raise UserInputError("no such file or folder", str(p))
    if not out:
        raise UserInputError("no demonstrations given")
    return out


def load_demos(paths: Iterable[str | Path], spec_of: SpecLookup | None = None) -> list[Demonstration]:
    """Load every demonstration under `paths` (files or folders); all must be for the same hand."""
    demos = [load_demo(p, spec_of) for p in find_demo_files(paths)]
    hands = {d.hand for d in demos}
    if len(hands) > 1:
        first = demos[0]
        other = next(d for d in demos if d.hand != first.hand)
        raise UserInputError(f"demonstrations for several hands: {first.hand!r} ({first.source}) and "
                             f"{other.hand!r}", other.source)
    return demos


def _parse_comment(line: str, path: str, lineno: int, meta: dict[str, str], meta_line: dict[str, int]) -> None:
    body = line[1:].strip()
    if body.startswith("ksyn demonstration"):
        if body != FORMAT_LINE:
            raise UserInputError(f"unsupported format {body!r}; this loader reads {FORMAT_LINE!r}",
                                 path, lineno, 3)
        return
    key, sep, value = body.partition(":")
    key, value = key.strip(), value.strip()
    if not sep or not _KEY.match(key) or not value:
        raise UserInputError(f"expected '# key: value', got {line!r}", path, lineno, 1)
    if key in meta:
        raise UserInputError(f"'{key}' given twice (first on line {meta_line[key]})", path, lineno, 3)
    meta[key], meta_line[key] = value, lineno


def _parse_row(raw: str, path: str, lineno: int, n_fields: int) -> list[float]:
    fields = raw.split(",")
    if len(fields) != n_fields:
        raise UserInputError(f"expected {n_fields} values (as the header), got {len(fields)}", path, lineno, 1)
    values, col = [], 1
    for text in fields:
        try:
            v = float(text)
        except ValueError:
            raise UserInputError(f"not a number: {text.strip()!r}", path, lineno, col) from None
        if not math.isfinite(v):
            raise UserInputError(f"value must be finite, got {text.strip()!r}", path, lineno, col)
        values.append(v)
        col += len(text) + 1
    return values


def _check_header(header: list[str], joints: tuple[str, ...], path: str, lineno: int) -> list[int]:
    """Column index (after `t`) of each of `joints`; errors name the bad column."""
    if header[0] != "t":
        raise UserInputError(f"first column must be 't' (seconds), got {header[0]!r}", path, lineno, 1)
    names = header[1:]
    col = len(header[0]) + 2
    seen: dict[str, int] = {}
    for name in names:
        if name not in joints:
            raise UserInputError(f"unknown joint {name!r}; joints of this hand: {', '.join(joints)}",
                                 path, lineno, col)
        if name in seen:
            raise UserInputError(f"joint {name!r} appears twice", path, lineno, col)
        seen[name] = len(seen)
        col += len(name) + 1
    missing = [j for j in joints if j not in seen]
    if missing:
        raise UserInputError(f"missing joint column(s): {', '.join(missing)}", path, lineno)
    return [seen[j] for j in joints]


def _check_limits(theta: np.ndarray, spec: HandSpec, path: str, row_lines: list[int]) -> None:
    lower, upper = spec.lower_rad, spec.upper_rad
    outside = (theta < lower - LIMIT_TOLERANCE_RAD) | (theta > upper + LIMIT_TOLERANCE_RAD)
    if outside.any():
        i, j = (int(k) for k in np.argwhere(outside)[0])
        name = spec.joint_names[j]
        raise UserInputError(f"{name} = {theta[i, j]:.4f} rad is outside the joint range "
                             f"[{lower[j]:.4f}, {upper[j]:.4f}] rad", path, row_lines[i])
