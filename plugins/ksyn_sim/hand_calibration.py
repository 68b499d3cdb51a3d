"""Calibration of the simulated hand's contact model against the paper's force bands (Sec. IV).

The paper reports the grip force of its three tasks: about 2.38 N after the tripod grasp, rising
during manipulation to about 3.57 N (bulb, rotation through e_m1 −0.19 → −0.05, e_m2 0.21 → 0.37),
4.16 N (lemon, translation 0.13 → 0.26, 0.33 → 0.47) and 4.76 N (spray, press −0.1 → 0.14,
0.39 → 0.48). It gives no stiffness or compliance. `ksyn_sim.hand` produces the grasp force from
its current threshold and the rise from Eq. 4 (soft synergies: the plan's Δq_ref = E Δe about the
grasp, turned into fingertip force through C_h, the contact lever and the object's stiffness).

What is tuned, and how: with C_h fixed (the INSPIRE spec's `compliance_rad_per_nm`), the contact stiffness of
each task object is the one free number per band; `fit_task_stiffness` solves for it (bisection)
so that the static Eq. 4 prediction `predicted_rise_n` hits the paper's rise on the synergy
matrix of the trained model (`calibration_synergies`). The results are stored in
`ksyn_sim.hand.TASK_CONTACT_STIFFNESS_N_PER_M`; the test drives the full dynamic hand through the
three tasks and checks the bands. Run `python -m ksyn_sim.hand_calibration` to print the fit for
the current model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ksyn_sim.hand import DEFAULT_SPEC, ContactObject, resolve_spec


@dataclass(frozen=True)
class PaperTask:
    """One of the paper's manipulation tasks: object, primitive, synergy via-points, grip forces (N)."""

    label: str
    primitive: str
    start: tuple[float, float]
    end: tuple[float, float]
    grip_start_n: float
    grip_end_n: float

    @property
    def delta_e(self) -> np.ndarray:
        return np.subtract(self.end, self.start)


PAPER_TASKS: dict[str, PaperTask] = {
    "bulb": PaperTask("bulb", "rotation", (-0.19, 0.21), (-0.05, 0.37), 2.38, 3.57),
    "lemon": PaperTask("lemon", "translation", (0.13, 0.33), (0.26, 0.47), 2.38, 4.16),
    "spray": PaperTask("spray", "press", (-0.10, 0.39), (0.14, 0.48), 2.38, 4.76),
}


def calibration_synergies() -> np.ndarray:
    """The trained model's synergy matrix E (6, 2), oriented so that increasing e closes the hand.

    The default synergy model of the simulated cell (`ksyn_sim.provide.default_synergy_model`).
    """
    from ksyn_sim.provide import default_synergy_model

    spec = resolve_spec(DEFAULT_SPEC)
    return spec.closing_oriented(np.asarray(default_synergy_model(hand=spec.name).subspace.E, float))


def predicted_rise_n(E: np.ndarray, task: PaperTask, stiffness_n_per_m: float | None = None,
                     compliance_rad_per_nm: np.ndarray | None = None) -> float:
    """Eq. 4's mean grip-force rise (N) over the engaged digits for `task` on synergy matrix `E`.

    Each engaged digit presses by its share of −E Δe (closing only) times its contact gain.
    """
    spec = resolve_spec(DEFAULT_SPEC)
    obj = ContactObject.from_goal(task.label, None, spec)
    assert obj is not None
    if stiffness_n_per_m is not None:
        obj.stiffness_n_per_m = float(stiffness_n_per_m)
    c_h = spec.compliance_rad_per_nm if compliance_rad_per_nm is None else np.asarray(compliance_rad_per_nm, float)
    press = np.maximum(-(np.asarray(E, float) @ task.delta_e), 0.0)
    gain = obj.gain_n_per_rad(c_h, spec)
    return float(np.mean((gain * press)[obj.engaged]))


def fit_task_stiffness(E: np.ndarray, compliance_rad_per_nm: np.ndarray | None = None) -> dict[str, float]:
    """The contact stiffness (N/m) per task object for which `predicted_rise_n` hits the paper's rise.

    Raises ValueError when a rise is out of reach for any stiffness (C_h too large, or E Δe opens
    the grasp: check the synergies' orientation).
    """
    out = {}
    for name, task in PAPER_TASKS.items():
        target = task.grip_end_n - task.grip_start_n
        lo, hi = 1.0, 1e7

        def rise(k: float, task: PaperTask = task) -> float:
            return predicted_rise_n(E, task, k, compliance_rad_per_nm)

        if not rise(lo) <= target <= rise(hi):
            raise ValueError(f"{name}: a rise of {target:.2f} N is out of reach ({rise(lo):.2f}..{rise(hi):.2f} N "
                             "for any stiffness) with this C_h and E Δe")
        for _ in range(80):
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if rise(mid) < target else (lo, mid)
        out[name] = round(math.sqrt(lo * hi), 1)
    return out


def main() -> None:
    """Print the fit for the current model and C_h."""
    np.set_printoptions(precision=4, suppress=True)
    E = calibration_synergies()
    print("E (closing-oriented):\n", E)
    for name, task in PAPER_TASKS.items():
        print(f"{name}: E·Δe = {E @ task.delta_e}")
    fit = fit_task_stiffness(E)
    print("fitted contact stiffness (N/m):", fit)
    for name, task in PAPER_TASKS.items():
        print(f"{name}: predicted rise {predicted_rise_n(E, task, fit[name]):.3f} N "
              f"(paper {task.grip_end_n - task.grip_start_n:.2f} N)")


if __name__ == "__main__":
    main()
