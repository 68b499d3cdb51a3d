"""Render geometry of the object catalogue: each object as a union of coloured parametric primitives.

The catalogue itself (names, splits, grasp types, sizes, stiffness, mass) is the core's
(`ksyn_runtime.objects`); what an object looks like to the simulated camera and how its parts sit is
the simulator's, here. Sizes are metres, colours linear RGB in 0..1. Sizes are typical of the
everyday objects named in the paper (a coke can is 66 mm x 122 mm); the paper gives no dimensions.

Primitive shapes: `box` (size = x, y, z side lengths), `cylinder` (size = radius, radius, height;
axis z unless `axis` says "x"), `sphere` (radius, radius, radius), `ellipsoid` (semi-axes x, y, z),
`cone` (base radius, base radius, height). `offset_m` is the primitive's centre relative to the
object's origin, which sits on the table plane below the object's centre. Every object's parts
span exactly the catalogue's `extent_m` (checked by the tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ksyn_runtime.objects import get_object


@dataclass(frozen=True)
class Part:
    shape: str                               # box | cylinder | sphere | ellipsoid | cone
    size: tuple[float, float, float]         # metres, see the module docstring
    offset_m: tuple[float, float, float]     # centre relative to the object origin
    color: tuple[float, float, float]        # RGB 0..1
    axis: str = "z"                          # cylinder axis: "z" upright, "x" lying


def half_extent(p: Part) -> np.ndarray:
    a, b, c = p.size
    if p.shape == "box":
        return np.array([a, b, c]) / 2
    if p.shape in ("cylinder", "cone"):
        return np.array([c / 2, a, b]) if p.axis == "x" else np.array([a, b, c / 2])
    if p.shape in ("sphere", "ellipsoid"):
        return np.array([a, b, c])
    raise ValueError(f"unknown primitive shape {p.shape!r}")


def _box(sx, sy, sz, color, z0=0.0, dx=0.0, dy=0.0):
    return Part("box", (sx, sy, sz), (dx, dy, z0 + sz / 2), color)


def _cyl(r, h, color, z0=0.0, axis="z"):
    if axis == "x":
        return Part("cylinder", (r, r, h), (0.0, 0.0, z0 + r), color, axis="x")
    return Part("cylinder", (r, r, h), (0.0, 0.0, z0 + h / 2), color)


def _sph(r, color, z0=0.0):
    return Part("sphere", (r, r, r), (0.0, 0.0, z0 + r), color)


def _ell(a, b, c, color):
    return Part("ellipsoid", (a, b, c), (0.0, 0.0, c), color)


SHAPES: dict[str, tuple[Part, ...]] = {
    # ---- training set, Fig. 3 (a)..(x) ----
    "ball": (_sph(0.033, (0.80, 0.90, 0.20)),),
    "biscuit": (_box(0.150, 0.060, 0.045, (0.75, 0.55, 0.30)),),
    "bottle": (_cyl(0.034, 0.190, (0.20, 0.50, 0.90)),
                                    _cyl(0.015, 0.025, (0.95, 0.95, 0.95), z0=0.190)),
    "bowl": (_cyl(0.070, 0.060, (0.90, 0.88, 0.80)),),
    "box": (_box(0.100, 0.080, 0.070, (0.70, 0.55, 0.35)),),
    "bulb": (_cyl(0.014, 0.028, (0.60, 0.60, 0.62)),
                                  _sph(0.030, (0.97, 0.96, 0.88), z0=0.024)),
    "coke_can": (_cyl(0.033, 0.122, (0.80, 0.05, 0.05)),),
    "cone": (Part("cone", (0.040, 0.040, 0.100), (0.0, 0.0, 0.050),
                                       (1.00, 0.50, 0.05)),),
    "cream": (_cyl(0.025, 0.120, (0.85, 0.88, 1.00)),),
    "smart_card": (_box(0.086, 0.006, 0.054, (0.15, 0.35, 0.75)),),
    "cube": (_box(0.050, 0.050, 0.050, (0.20, 0.70, 0.30)),),
    "disk": (_cyl(0.050, 0.018, (0.25, 0.30, 0.85)),),
    "duster": (_box(0.130, 0.050, 0.040, (0.30, 0.40, 0.90)),
                                    _box(0.130, 0.050, 0.010, (0.30, 0.30, 0.30), z0=0.040)),
    "eraser": (_box(0.060, 0.025, 0.015, (0.90, 0.35, 0.55)),),
    "glue": (_cyl(0.015, 0.095, (0.95, 0.85, 0.20)),),
    "highlighter": (_cyl(0.010, 0.120, (0.85, 1.00, 0.10), axis="x"),),
    "juice": (_box(0.065, 0.040, 0.120, (1.00, 0.60, 0.10)),),
    "lemon": (_ell(0.036, 0.026, 0.026, (0.95, 0.90, 0.15)),),
    "mobile": (_box(0.150, 0.075, 0.010, (0.08, 0.08, 0.10)),),
    "mouse": (_ell(0.055, 0.030, 0.019, (0.45, 0.45, 0.50)),),
    "screwdriver": (_cyl(0.012, 0.100, (0.80, 0.10, 0.10), axis="x"),
                                         Part("cylinder", (0.003, 0.003, 0.100), (0.100, 0.0, 0.012),
                                              (0.70, 0.70, 0.72), axis="x")),
    "soap": (_box(0.090, 0.060, 0.030, (0.60, 0.90, 0.60)),),
    "spray": (_cyl(0.033, 0.180, (0.95, 0.95, 0.95)),
                                   _box(0.045, 0.030, 0.055, (0.10, 0.40, 0.85), z0=0.180)),
    "sticky_notes": (_box(0.076, 0.076, 0.022, (1.00, 0.92, 0.35)),),
    # ---- test set, Fig. 8 (a)..(f) ----
    "glass": (_cyl(0.036, 0.120, (0.75, 0.85, 0.95)),),
    "cup": (_cyl(0.041, 0.095, (0.95, 0.95, 0.93)),),
    "conditioner": (_box(0.070, 0.045, 0.180, (0.60, 0.30, 0.70)),),
    "honey": (_cyl(0.035, 0.130, (0.85, 0.60, 0.10)),),
    "tic_tac": (_box(0.045, 0.017, 0.080, (0.90, 0.95, 0.90)),),
    "food_supplement": (_cyl(0.030, 0.090, (0.30, 0.60, 0.30)),),
    # ---- task props ----
    "socket": (_cyl(0.030, 0.045, (0.92, 0.92, 0.92)),),
    "board": (_box(0.300, 0.020, 0.200, (0.85, 0.85, 0.80)),),
}


def object_parts(name: str) -> tuple[Part, ...]:
    """The parts of catalogue object `name`; a ValueError lists the known names."""
    get_object(name)
    try:
        return SHAPES[name]
    except KeyError:
        raise ValueError(f"object {name!r} has no render geometry; shapes: {', '.join(SHAPES)}") from None


def bounds_m(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corner of the axis-aligned box around object `name`'s parts, object frame."""
    los, his = [], []
    for p in object_parts(name):
        half = half_extent(p)
        c = np.asarray(p.offset_m, float)
        los.append(c - half)
        his.append(c + half)
    return np.min(los, axis=0), np.max(his, axis=0)
