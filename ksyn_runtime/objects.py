"""The object set: the paper's 24 training objects (Fig. 3) and 6 test objects (Fig. 8).

One table shared by the simulated camera (rendering), the simulated hand (contact), the
demonstration generator and perception training, so that every part of the simulated cell agrees on
what a "lemon" is. Each object is a union of coloured parametric primitives resting on the table;
sizes are metres, colours linear RGB in 0..1. Sizes are typical of the everyday objects named in the
paper (a coke can is 66 mm × 122 mm); the paper gives no dimensions.

Primitive shapes: ``box`` (size = x, y, z side lengths), ``cylinder`` (size = radius, radius, height;
axis z unless ``axis`` says "x"), ``sphere`` (radius, radius, radius), ``ellipsoid`` (semi-axes
x, y, z), ``cone`` (base radius, base radius, height). ``offset_m`` is the primitive's centre
relative to the object's origin, which sits on the table plane below the object's centre.

``grasp`` is the grasp primitive a human demonstrator uses for it ("power", "precision" or
"tripod"); ``stiffness_n_per_m`` the contact stiffness the simulated hand feels (soft lemon, hard
can); ``mass_kg`` its weight.

Table (name: parts; grasp; split)::

    ball, biscuit, bottle, bowl, box, bulb, coke_can, cone, cream, smart_card, cube, disk, duster,
    eraser, glue, highlighter, juice, lemon, mobile, mouse, screwdriver, soap, spray, sticky_notes
    (training, Fig. 3); glass, cup, conditioner, honey, tic_tac, food_supplement (test, Fig. 8);
    socket, board (task props, not part of either set).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Part:
    shape: str                               # box | cylinder | sphere | ellipsoid | cone
    size: tuple[float, float, float]         # metres, see the module docstring
    offset_m: tuple[float, float, float]     # centre relative to the object origin
    color: tuple[float, float, float]        # RGB 0..1
    axis: str = "z"                          # cylinder axis: "z" upright, "x" lying


@dataclass(frozen=True)
class ObjectModel:
    name: str
    split: str                               # "train", "test" or "prop"
    parts: tuple[Part, ...]
    grasp: str                               # "power" | "precision" | "tripod"
    stiffness_n_per_m: float = 800.0
    mass_kg: float = 0.1

    @property
    def extent_m(self) -> np.ndarray:
        """Axis-aligned size (x, y, z) of the union of the parts, metres."""
        lo, hi = self.bounds_m
        return hi - lo

    @property
    def bounds_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corner of the axis-aligned box around the parts, object frame."""
        los, his = [], []
        for p in self.parts:
            half = _half_extent(p)
            c = np.asarray(p.offset_m, float)
            los.append(c - half)
            his.append(c + half)
        return np.min(los, axis=0), np.max(his, axis=0)

    @property
    def height_m(self) -> float:
        return float(self.bounds_m[1][2])

    @property
    def grasp_width_m(self) -> float:
        """The width the hand closes around: the smaller horizontal side of the object."""
        e = self.extent_m
        return float(min(e[0], e[1]))


def _half_extent(p: Part) -> np.ndarray:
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


_OBJECTS: tuple[ObjectModel, ...] = (
    # ---- training set, Fig. 3 (a)..(x) ----
    ObjectModel("ball", "train", (_sph(0.033, (0.80, 0.90, 0.20)),), "power", 1500, 0.06),
    ObjectModel("biscuit", "train", (_box(0.150, 0.060, 0.045, (0.75, 0.55, 0.30)),), "power", 600, 0.15),
    ObjectModel("bottle", "train", (_cyl(0.034, 0.190, (0.20, 0.50, 0.90)),
                                    _cyl(0.015, 0.025, (0.95, 0.95, 0.95), z0=0.190)), "power", 1200, 0.5),
    ObjectModel("bowl", "train", (_cyl(0.070, 0.060, (0.90, 0.88, 0.80)),), "power", 3000, 0.25),
    ObjectModel("box", "train", (_box(0.100, 0.080, 0.070, (0.70, 0.55, 0.35)),), "power", 900, 0.2),
    ObjectModel("bulb", "train", (_cyl(0.014, 0.028, (0.60, 0.60, 0.62)),
                                  _sph(0.030, (0.97, 0.96, 0.88), z0=0.024)), "tripod", 2000, 0.03),
    ObjectModel("coke_can", "train", (_cyl(0.033, 0.122, (0.80, 0.05, 0.05)),), "power", 2500, 0.35),
    ObjectModel("cone", "train", (Part("cone", (0.040, 0.040, 0.100), (0.0, 0.0, 0.050),
                                       (1.00, 0.50, 0.05)),), "power", 700, 0.05),
    ObjectModel("cream", "train", (_cyl(0.025, 0.120, (0.85, 0.88, 1.00)),), "precision", 500, 0.1),
    ObjectModel("smart_card", "train", (_box(0.086, 0.006, 0.054, (0.15, 0.35, 0.75)),), "precision", 4000, 0.01),
    ObjectModel("cube", "train", (_box(0.050, 0.050, 0.050, (0.20, 0.70, 0.30)),), "precision", 2000, 0.1),
    ObjectModel("disk", "train", (_cyl(0.050, 0.018, (0.25, 0.30, 0.85)),), "precision", 2500, 0.05),
    ObjectModel("duster", "train", (_box(0.130, 0.050, 0.040, (0.30, 0.40, 0.90)),
                                    _box(0.130, 0.050, 0.010, (0.30, 0.30, 0.30), z0=0.040)), "power", 400, 0.08),
    ObjectModel("eraser", "train", (_box(0.060, 0.025, 0.015, (0.90, 0.35, 0.55)),), "precision", 300, 0.02),
    ObjectModel("glue", "train", (_cyl(0.015, 0.095, (0.95, 0.85, 0.20)),), "precision", 1500, 0.03),
    ObjectModel("highlighter", "train", (_cyl(0.010, 0.120, (0.85, 1.00, 0.10), axis="x"),), "precision", 2000, 0.015),
    ObjectModel("juice", "train", (_box(0.065, 0.040, 0.120, (1.00, 0.60, 0.10)),), "power", 700, 0.25),
    ObjectModel("lemon", "train", (_ell(0.036, 0.026, 0.026, (0.95, 0.90, 0.15)),), "tripod", 400, 0.1),
    ObjectModel("mobile", "train", (_box(0.150, 0.075, 0.010, (0.08, 0.08, 0.10)),), "precision", 5000, 0.18),
    ObjectModel("mouse", "train", (_ell(0.055, 0.030, 0.019, (0.45, 0.45, 0.50)),), "power", 1500, 0.09),
    ObjectModel("screwdriver", "train", (_cyl(0.012, 0.100, (0.80, 0.10, 0.10), axis="x"),
                                         Part("cylinder", (0.003, 0.003, 0.100), (0.100, 0.0, 0.012),
                                              (0.70, 0.70, 0.72), axis="x")), "precision", 3000, 0.06),
    ObjectModel("soap", "train", (_box(0.090, 0.060, 0.030, (0.60, 0.90, 0.60)),), "power", 1200, 0.12),
    ObjectModel("spray", "train", (_cyl(0.033, 0.180, (0.95, 0.95, 0.95)),
                                   _box(0.045, 0.030, 0.055, (0.10, 0.40, 0.85), z0=0.180)), "tripod", 1000, 0.45),
    ObjectModel("sticky_notes", "train", (_box(0.076, 0.076, 0.022, (1.00, 0.92, 0.35)),), "precision", 800, 0.05),
    # ---- test set, Fig. 8 (a)..(f) ----
    ObjectModel("glass", "test", (_cyl(0.036, 0.120, (0.75, 0.85, 0.95)),), "power", 3000, 0.3),
    ObjectModel("cup", "test", (_cyl(0.041, 0.095, (0.95, 0.95, 0.93)),), "power", 3000, 0.25),
    ObjectModel("conditioner", "test", (_box(0.070, 0.045, 0.180, (0.60, 0.30, 0.70)),), "power", 900, 0.4),
    ObjectModel("honey", "test", (_cyl(0.035, 0.130, (0.85, 0.60, 0.10)),), "power", 2000, 0.45),
    ObjectModel("tic_tac", "test", (_box(0.045, 0.017, 0.080, (0.90, 0.95, 0.90)),), "precision", 2000, 0.02),
    ObjectModel("food_supplement", "test", (_cyl(0.030, 0.090, (0.30, 0.60, 0.30)),), "precision", 2000, 0.15),
    # ---- task props ----
    ObjectModel("socket", "prop", (_cyl(0.030, 0.045, (0.92, 0.92, 0.92)),), "power", 5000, 0.2),
    ObjectModel("board", "prop", (_box(0.300, 0.020, 0.200, (0.85, 0.85, 0.80)),), "power", 8000, 1.0),
)

OBJECTS: dict[str, ObjectModel] = {o.name: o for o in _OBJECTS}
TRAINING_OBJECTS: tuple[str, ...] = tuple(o.name for o in _OBJECTS if o.split == "train")
TEST_OBJECTS: tuple[str, ...] = tuple(o.name for o in _OBJECTS if o.split == "test")


def get_object(name: str) -> ObjectModel:
    """The object called ``name``; a ValueError lists the known names."""
    try:
        return OBJECTS[name]
    except KeyError:
        raise ValueError(f"unknown object {name!r}; known: {', '.join(OBJECTS)}") from None
