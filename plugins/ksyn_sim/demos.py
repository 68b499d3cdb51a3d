"""Simulated teleoperation: demonstrations from a documented model of a human demonstrator.

**This is a simulator, not human data.** The paper trains on joint configurations recorded while a
person teleoperates the INSPIRE hand on 24 everyday objects (Fig. 3) and tests on 6 more (Fig. 8).
Lacking those recordings, this module produces demonstrations of the same shape from a model of the
demonstrator, so that training, the runtime and the comparison of Fig. 7 can run anywhere. Every
file it writes says so in its `# source:` line. What the model assumes:

Any hand (a published `HandSpec`, default `inspire`): the demonstrator's postures come from the
spec's closure kinematics, grasp fingers, thumb opposition and finger groups.

Posture (`HandSpec`). A grasp ends at `spec.grasp_posture(ŵ, grasp)` for the
object's grasp width ŵ (the smaller horizontal side of its box): the engaged digits closed a fixed
squeeze past the contact posture (where the real hand stops on its current threshold), the others
tucked, the thumb rotated for the grasp type. The person
misjudges the size by a relative error `size_error` (ŵ = w (1 + ε)) and holds the hand with a
personal bias per demonstration: a closure offset with standard deviation `posture_noise`,
correlated between neighbouring closing joints of one finger group (ρ = `finger_coupling` per
step, as the human hand's tendons couple them), and an offset of `thumb_noise_rad` on every
non-closing joint (e.g. the thumb rotation).

Motion. A grasp goes from a relaxed open hand to that posture along a minimum-jerk profile
10s³ − 15s⁴ + 6s⁵. A manipulation starts from the grasp the object is held in (tripod for the
objects grasped so, precision otherwise: in-hand motions use the fingertips), holds it for the first
15 % of the demonstration, moves along a minimum-jerk profile to the manipulated posture and holds
that for the last 15 %. Fingertip travel is turned into joint motion through each digit's lever
(`spec.lever_m`, metres per radian at the contact posture). The grasp's engaged digits on the
+x side of the grasp axis (`spec.contact_direction`) are the "fingers", those on the -x side
the "thumb" (for the INSPIRE: index and middle in a tripod against the thumb bend):

- `rotation` (screwing a bulb): the object turns by `rotation_rad`; the fingers roll it by
  closing, the thumb by opening, each by a fingertip travel of φ·ŵ/2, and the thumb side's
  non-closing joints (the thumb rotation) follow with `thumb_roll_rad` per 5 cm of width;
- `translation` (squeezing a lemon): the fingers stretch out by `translation_m` of fingertip
  travel while the thumb bends in by half of it;
- `press` (a spray's nozzle): the fingers press in by `press_m`; the others hold.

Timing. The duration is the nominal one times a log-normal factor (σ = `duration_sigma`); the
phase is warped monotonically, s = u + a·sin(2πu)/(2π) with |a| ≤ `warp_max` < 1; each digit
starts late by a random share of the motion (up to `finger_lag`). Sampling at `rate_hz`.

Noise. The recorded angles carry tremor and glove noise: an AR(1) process (time constant
`tremor_tau_s`, stationary standard deviation `tremor_rad`). Every angle is clamped to the
joint limits.

Which demonstrations (`plan_for`): for every object its own grasp (`ObjectModel.grasp`), a
precision grasp (if that is not already its own), and the three manipulations.
Randomness comes only from `numpy.random.default_rng((seed, object, primitive, k))`, so one
demonstration does not depend on which others are generated.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ksyn_runtime.hands.spec import HandSpec
from ksyn_runtime.objects import OBJECTS, get_object
from ksyn_runtime.progress import report_count
from ksyn_runtime.synergy.demos import GRASPS, MANIPULATIONS, PRIMITIVES, Demonstration, write_demo
from ksyn_sim.hand import DEFAULT_SPEC, resolve_spec

SOURCE = "simulated teleoperation (ksyn_sim.demos), not human data"


@dataclass(frozen=True, kw_only=True)
class Demonstrator:
    """Parameters of the simulated human demonstrator (see the module docstring)."""

    rate_hz: float = 100.0                # sampling rate of the recording
    grasp_duration_s: float = 1.6         # nominal duration of a grasp
    manipulation_duration_s: float = 2.4  # nominal duration of a manipulation
    duration_sigma: float = 0.12          # log-normal spread of the duration
    warp_max: float = 0.35                # largest phase-warp amplitude a (< 1 keeps time monotonic)
    finger_lag: float = 0.08              # largest late start of one digit, share of the motion
    size_error: float = 0.04              # relative error of the size the person aims for
    posture_noise: float = 0.025          # std of the personal closure bias (0..1 closure)
    finger_coupling: float = 0.7          # correlation of the bias between neighbouring fingers
    thumb_noise_rad: float = 0.03         # std of the thumb-rotation bias
    open_closure: tuple[float, float] = (0.02, 0.10)   # relaxed open hand, closure range
    rotation_rad: float = 0.6             # object rotation per rotation stroke
    thumb_roll_rad: float = 0.10          # thumb-rotation change per 5 cm of width (rotation)
    translation_m: float = 0.015          # fingertip travel of a translation
    press_m: float = 0.006                # fingertip travel of a press
    tremor_rad: float = 0.003             # stationary std of the recorded noise
    tremor_tau_s: float = 0.05            # time constant of the recorded noise

    def __post_init__(self) -> None:
        if not 0 <= self.warp_max < 1:
            raise ValueError(f"warp_max must be in [0, 1) to keep time increasing, got {self.warp_max}")
        if self.rate_hz <= 0 or self.grasp_duration_s <= 0 or self.manipulation_duration_s <= 0:
            raise ValueError("rate and durations must be > 0")


DEFAULT_DEMONSTRATOR = Demonstrator()


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 10s³ − 15s⁴ + 6s⁵ of a phase clipped to [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s ** 2)


def held_grasp(obj_grasp: str) -> str:
    """The grasp an object is held in for in-hand manipulation: tripod stays, all else precision."""
    return "tripod" if obj_grasp == "tripod" else "precision"


def plan_for(name: str) -> list[str]:
    """The primitives demonstrated on object `name`: its grasp, precision, three manipulations."""
    own = get_object(name).grasp
    grasps = [own] + (["precision"] if own != "precision" else [])
    return grasps + list(MANIPULATIONS)


def demonstrate(name: str, primitive: str, rng: np.random.Generator,
                demonstrator: Demonstrator = DEFAULT_DEMONSTRATOR,
                spec: str | HandSpec = DEFAULT_SPEC) -> Demonstration:
    """One simulated demonstration of `primitive` on object `name` with hand `spec`."""
    if primitive not in PRIMITIVES:
        raise ValueError(f"unknown primitive {primitive!r}; known: {', '.join(PRIMITIVES)}")
    spec = resolve_spec(spec)
    n_joints = spec.n_joints
    fixed = ~spec.closing_mask                       # joints that do not close (thumb rotation)
    d = demonstrator
    obj = get_object(name)
    width = obj.grasp_width_m * (1 + d.size_error * rng.standard_normal())
    width = float(np.clip(width, 0.0, spec.max_width_m))
    bias = _personal_bias(rng, d, spec)
    if primitive in GRASPS:
        grasp = primitive
        duration = d.grasp_duration_s
    else:
        grasp = held_grasp(obj.grasp)
        duration = d.manipulation_duration_s
    if grasp not in spec.grasp_fingers:
        raise ValueError(f"hand {spec.name!r} has no {grasp!r} grasp (object {name!r}); its grasps: "
                         f"{', '.join(spec.grasp_types)}")
    contact = spec.contact_posture(width, grasp)
    held = spec.grasp_posture(width, grasp) + bias

    duration *= float(np.exp(d.duration_sigma * rng.standard_normal()))
    n = max(int(round(duration * d.rate_hz)) + 1, 3)
    t = np.arange(n) / d.rate_hz
    u = t / t[-1]
    a = rng.uniform(-d.warp_max, d.warp_max)
    phase = u + a * np.sin(2 * np.pi * u) / (2 * np.pi)
    lag = rng.uniform(0.0, d.finger_lag, size=n_joints)

    if primitive in GRASPS:
        start = spec.from_closure(rng.uniform(*d.open_closure, size=n_joints)) + 0.3 * bias
        start[fixed] = spec.open_posture_rad[fixed] + 0.3 * bias[fixed]
        end = held
    else:
        start = held
        end = held + _manipulation_delta(primitive, grasp, width, contact, d, spec)
        phase = (phase - 0.15) / 0.7            # hold the grasp, move, hold the result
    profile = min_jerk((phase[:, None] - lag) / (1 - lag))
    theta = start + (end - start) * profile
    theta += _tremor(rng, n, d, n_joints)
    theta, _ = spec.clamp(theta)
    meta = {"source": SOURCE, "split": obj.split, "width_m": f"{obj.grasp_width_m:.4f}"}
    return Demonstration(t=t, theta=theta, object=name, primitive=primitive, hand=spec.name,
                         joint_names=spec.joint_names, grasp=None if primitive in GRASPS else grasp, meta=meta)


def generate_demos(objects: Iterable[str] | None = None, per_object: int = 5, seed: int = 0,
                   demonstrator: Demonstrator = DEFAULT_DEMONSTRATOR,
                   primitives: Sequence[str] | None = None,
                   progress: Callable[[str], None] | None = None,
                   spec: str | HandSpec = DEFAULT_SPEC) -> list[Demonstration]:
    """`per_object` demonstrations of every planned primitive (`plan_for`) on every object.

    `objects` defaults to the 24 training and 6 test objects; `primitives`, if given, keeps only
    those of the plan; `spec` is the hand (a published hand's name or a `HandSpec`).
    `meta["seed"]` and `meta["index"]` record how to regenerate each one.
    """
    if per_object < 1:
        raise ValueError(f"per_object must be >= 1, got {per_object}")
    spec = resolve_spec(spec)
    names = list(objects) if objects is not None else [n for n, o in OBJECTS.items() if o.split != "prop"]
    order = {n: i for i, n in enumerate(OBJECTS)}
    out: list[Demonstration] = []
    for done, name in enumerate(names, 1):
        get_object(name)
        plan = [p for p in plan_for(name) if primitives is None or p in primitives]
        report_count(progress, done, len(names), "demonstrated objects")
        for primitive in plan:
            for k in range(per_object):
                rng = np.random.default_rng((seed, order[name], PRIMITIVES.index(primitive), k))
                demo = demonstrate(name, primitive, rng, demonstrator, spec)
                demo.meta.update(seed=str(seed), index=str(k))
                out.append(demo)
    return out


def demo_filename(demo: Demonstration) -> str:
    """`<split>/<object>_<primitive>_<index>.csv`: train and test objects in separate folders."""
    split = demo.meta.get("split", "other")
    return f"{split}/{demo.object}_{demo.primitive}_{int(demo.meta.get('index', 0)):02d}.csv"


def write_demos(out_dir: str | Path, demos: Iterable[Demonstration]) -> list[Path]:
    """Write each demonstration under `out_dir` (`demo_filename`); returns the paths."""
    out_dir = Path(out_dir)
    return [write_demo(out_dir / demo_filename(d), d) for d in demos]


def bias_chains(spec: HandSpec) -> list[np.ndarray]:
    """Index arrays of the closing joints whose bias is correlated: per finger group, in spec order.

    Closing joints in no group form one chain each. Non-closing joints are not in any chain.
    """
    closing = spec.closing_mask
    chains, seen = [], set()
    for joints in spec.finger_groups.values():
        idx = [spec.joint_index(j) for j in joints if closing[spec.joint_index(j)] and spec.joint_index(j) not in seen]
        if idx:
            chains.append(np.array(idx))
            seen.update(idx)
    chains += [np.array([i]) for i in np.flatnonzero(closing) if i not in seen]
    return chains


def _personal_bias(rng: np.random.Generator, d: Demonstrator, spec: HandSpec) -> np.ndarray:
    """Per-demonstration posture bias, radians: correlated closure offsets, offsets of the other joints."""
    closure = np.zeros(spec.n_joints)
    for idx in bias_chains(spec):
        k = np.arange(idx.size)
        corr = d.finger_coupling ** np.abs(k[:, None] - k[None, :])
        closure[idx] = d.posture_noise * (np.linalg.cholesky(corr) @ rng.standard_normal(idx.size))
    bias = closure * spec.closure_direction * spec.range_rad
    for i in np.flatnonzero(~spec.closing_mask):
        bias[i] = d.thumb_noise_rad * rng.standard_normal()
    return bias


def _manipulation_delta(primitive: str, grasp: str, width: float, contact: np.ndarray,
                        d: Demonstrator, spec: HandSpec) -> np.ndarray:
    """Joint change (radians) from the held grasp to the manipulated posture."""
    lever = np.maximum(spec.lever_m(contact) * spec.range_rad, 1e-3)   # m per unit closure
    closure = np.zeros(spec.n_joints)
    side = np.asarray(spec.contact_direction)[:, 0]
    engaged = spec.engaged_mask(grasp)
    fingers = np.flatnonzero(engaged & (side >= 0))
    thumb = np.flatnonzero(engaged & (side < 0))
    delta = np.zeros(spec.n_joints)
    if primitive == "rotation":
        travel = d.rotation_rad * width / 2
        closure[fingers] = travel / lever[fingers]
        closure[thumb] = -travel / lever[thumb]
        delta[~spec.closing_mask & (side < 0)] = -d.thumb_roll_rad * width / 0.05
    elif primitive == "translation":
        closure[fingers] = -d.translation_m / lever[fingers]
        closure[thumb] = 0.5 * d.translation_m / lever[thumb]
    elif primitive == "press":
        closure[fingers] = d.press_m / lever[fingers]
    else:
        raise ValueError(f"not a manipulation: {primitive!r}")
    closure = np.clip(closure, -0.3, 0.3)
    return delta + closure * spec.closure_direction * spec.range_rad


def _tremor(rng: np.random.Generator, n: int, d: Demonstrator, n_joints: int) -> np.ndarray:
    """AR(1) recording noise, shape (n, n_joints), stationary standard deviation `tremor_rad`."""
    alpha = float(np.exp(-1.0 / (d.rate_hz * d.tremor_tau_s)))
    w = rng.standard_normal((n, n_joints)) * d.tremor_rad * np.sqrt(1 - alpha ** 2)
    x = np.empty_like(w)
    x[0] = rng.standard_normal(n_joints) * d.tremor_rad
    for i in range(1, n):
        x[i] = alpha * x[i - 1] + w[i]
    return x
