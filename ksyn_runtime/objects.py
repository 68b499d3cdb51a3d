"""The object set: the paper's 24 training objects (Fig. 3) and 6 test objects (Fig. 8).

One catalogue shared by the simulated cell (camera, hand), the demonstration generator, training
and perception, so that every part agrees on what a "lemon" is: its split, the grasp a human
demonstrator uses for it ("power", "precision" or "tripod"), its size `extent_m` (x, y, z side
lengths of its box, metres, resting on the table), the contact stiffness a simulated hand feels
(`stiffness_n_per_m`: soft lemon, hard can) and its mass. Sizes are typical of the everyday objects
named in the paper (a coke can is 66 mm x 122 mm); the paper gives no dimensions. What an object
looks like (its render geometry) is the simulator's (the sim plugin's object shapes).

Table (name; grasp; split):

    ball, biscuit, bottle, bowl, box, bulb, coke_can, cone, cream, smart_card, cube, disk, duster,
    eraser, glue, highlighter, juice, lemon, mobile, mouse, screwdriver, soap, spray, sticky_notes
    (training, Fig. 3); glass, cup, conditioner, honey, tic_tac, food_supplement (test, Fig. 8);
    socket, board (task props, not part of either set).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObjectModel:
    name: str
    split: str                               # "train", "test" or "prop"
    size_m: tuple[float, float, float]       # x, y, z side lengths of the object's box, metres
    grasp: str                               # "power" | "precision" | "tripod"
    stiffness_n_per_m: float = 800.0
    mass_kg: float = 0.1

    @property
    def extent_m(self) -> np.ndarray:
        """Axis-aligned size (x, y, z), metres."""
        return np.array(self.size_m, dtype=float)

    @property
    def height_m(self) -> float:
        return float(self.size_m[2])

    @property
    def grasp_width_m(self) -> float:
        """The width the hand closes around: the smaller horizontal side of the object."""
        return float(min(self.size_m[0], self.size_m[1]))


_OBJECTS: tuple[ObjectModel, ...] = (
    # ---- training set, Fig. 3 (a)..(x) ----
    ObjectModel("ball", "train", (0.066, 0.066, 0.066), "power", 1500, 0.06),
    ObjectModel("biscuit", "train", (0.15, 0.06, 0.045), "power", 600, 0.15),
    ObjectModel("bottle", "train", (0.068, 0.068, 0.21500000000000002), "power", 1200, 0.5),
    ObjectModel("bowl", "train", (0.14, 0.14, 0.06), "power", 3000, 0.25),
    ObjectModel("box", "train", (0.1, 0.08, 0.07), "power", 900, 0.2),
    ObjectModel("bulb", "train", (0.06, 0.06, 0.08399999999999999), "tripod", 2000, 0.03),
    ObjectModel("coke_can", "train", (0.066, 0.066, 0.122), "power", 2500, 0.35),
    ObjectModel("cone", "train", (0.08, 0.08, 0.1), "power", 700, 0.05),
    ObjectModel("cream", "train", (0.05, 0.05, 0.12), "precision", 500, 0.1),
    ObjectModel("smart_card", "train", (0.086, 0.006, 0.054), "precision", 4000, 0.01),
    ObjectModel("cube", "train", (0.05, 0.05, 0.05), "precision", 2000, 0.1),
    ObjectModel("disk", "train", (0.1, 0.1, 0.018), "precision", 2500, 0.05),
    ObjectModel("duster", "train", (0.13, 0.05, 0.049999999999999996), "power", 400, 0.08),
    ObjectModel("eraser", "train", (0.06, 0.025, 0.015), "precision", 300, 0.02),
    ObjectModel("glue", "train", (0.03, 0.03, 0.095), "precision", 1500, 0.03),
    ObjectModel("highlighter", "train", (0.12, 0.02, 0.02), "precision", 2000, 0.015),
    ObjectModel("juice", "train", (0.065, 0.04, 0.12), "power", 700, 0.25),
    ObjectModel("lemon", "train", (0.072, 0.052, 0.052), "tripod", 400, 0.1),
    ObjectModel("mobile", "train", (0.15, 0.075, 0.01), "precision", 5000, 0.18),
    ObjectModel("mouse", "train", (0.11, 0.06, 0.038), "power", 1500, 0.09),
    ObjectModel("screwdriver", "train", (0.2, 0.024, 0.024), "precision", 3000, 0.06),
    ObjectModel("soap", "train", (0.09, 0.06, 0.03), "power", 1200, 0.12),
    ObjectModel("spray", "train", (0.066, 0.066, 0.235), "tripod", 1000, 0.45),
    ObjectModel("sticky_notes", "train", (0.076, 0.076, 0.022), "precision", 800, 0.05),
    # ---- test set, Fig. 8 (a)..(f) ----
    ObjectModel("glass", "test", (0.072, 0.072, 0.12), "power", 3000, 0.3),
    ObjectModel("cup", "test", (0.082, 0.082, 0.095), "power", 3000, 0.25),
    ObjectModel("conditioner", "test", (0.07, 0.045, 0.18), "power", 900, 0.4),
    ObjectModel("honey", "test", (0.07, 0.07, 0.13), "power", 2000, 0.45),
    ObjectModel("tic_tac", "test", (0.045, 0.017, 0.08), "precision", 2000, 0.02),
    ObjectModel("food_supplement", "test", (0.06, 0.06, 0.09), "precision", 2000, 0.15),
    # ---- task props ----
    ObjectModel("socket", "prop", (0.06, 0.06, 0.045), "power", 5000, 0.2),
    ObjectModel("board", "prop", (0.3, 0.02, 0.2), "power", 8000, 1.0),
)

OBJECTS: dict[str, ObjectModel] = {o.name: o for o in _OBJECTS}
TRAINING_OBJECTS: tuple[str, ...] = tuple(o.name for o in _OBJECTS if o.split == "train")
TEST_OBJECTS: tuple[str, ...] = tuple(o.name for o in _OBJECTS if o.split == "test")


def get_object(name: str) -> ObjectModel:
    """The object called `name`; a ValueError lists the known names."""
    try:
        return OBJECTS[name]
    except KeyError:
        raise ValueError(f"unknown object {name!r}; known: {', '.join(OBJECTS)}") from None
