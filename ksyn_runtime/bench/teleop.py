"""`ksyn bench teleop`: retargeting throughput and keypoint-to-command latency, against a baseline.

Throughput: frames per second of the sequential vector retargeting (analytic Jacobians, nlopt
SLSQP) over a keypoint sequence, against the same problem solved the textbook way in the same
process (scipy's SLSQP with finite-difference gradients, same loss, bounds and warm start); the
ratio is the headline, with the issue's goal of 200 frames/s beside it. Latency: per frame, the
whole path from 21 raw keypoints to the encoded hand command (wrist frame, retargeting, joint map,
clamp, speed limit, codec), median and 95th percentile against the 20 ms goal. The PCA of the
retargeted joint sequence (variance of the first components) is reported as well, and how well the
robot's thumb-index tip distance follows the person's (Spearman rank correlation over the frames,
on the optimiser's solutions and after the low-pass filter; the issue's goal is 0.8). The CLI runs it
for each retargeting method the hand publishes (`vector`, `dexpilot`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ksyn_runtime import codec
from ksyn_runtime.bench.timing import Stopwatch, gc_paused
from ksyn_runtime.teleop.hand import Teaching, position_command
from ksyn_runtime.teleop.stream import SpeedLimiter
from ksyn_runtime.teleop.wrist import to_wrist_frame

GOAL_FPS = 200.0
GOAL_LATENCY_MS = 20.0
GOAL_SPEARMAN = 0.8


def synthetic_keypoints(teaching: Teaching, n: int, seed: int = 0) -> np.ndarray:
    """Keypoints (n, 21, 3) whose wrist-to-tip vectors the robot can make (for a clone without data):
    a smooth random joint path, its fingertip vectors divided by the scaling, the index and middle
    knuckles where a right hand's are in the MANO wrist frame (so the wrist frame estimated from them
    is the identity), the other points at the wrist."""
    r = teaching.retargeter
    rng = np.random.default_rng(seed)
    u = np.clip(0.5 + np.cumsum(rng.normal(0, 0.05, (n, len(r.lower))), axis=0), 0, 1)
    out = np.zeros((n, 21, 3))
    for k in range(n):
        v = r.robot_vectors(r.lower + u[k] * (r.upper - r.lower)) / teaching.config.scaling
        out[k, r.human_task[r.tips]] = v[r.tips]
        out[k, 5] = [0.0, 0.025, 0.088]
        out[k, 9] = [0.0, 0.0, 0.092]
    return out


def _baseline(teaching: Teaching, vectors: np.ndarray) -> float:
    """Seconds per frame of the same retargeting with scipy SLSQP and finite-difference gradients."""
    from scipy.optimize import minimize

    r, cfg = teaching.retargeter, teaching.config
    bounds = list(zip(r.lower - 1e-3, r.upper + 1e-3, strict=True))
    r.reset()
    last = (r.lower + r.upper) / 2
    no_grad = np.zeros(0)
    with gc_paused(), Stopwatch() as sw:
        for v in vectors:
            target, weights, _ = r.frame_targets(v)
            prev = last.copy()
            value = r._objective(target, prev, [0], weights)

            def loss(x: np.ndarray, value=value, prev=prev) -> float:
                return value(x, no_grad) + cfg.norm_delta * float(np.sum((x - prev) ** 2))

            last = minimize(loss, np.clip(prev, r.lower, r.upper), method="SLSQP", bounds=bounds,
                            options={"ftol": 1e-6, "maxiter": 100}).x
    r.reset()
    return sw.s / len(vectors)


def pinch_links(teaching: Teaching) -> tuple[str, str]:
    """The robot links of the thumb and index tips: the task links of the wrist-to-tip vectors whose
    human keypoints are the thumb tip (4) and the index tip (8)."""
    cfg = teaching.config
    by_human = {cfg.human_indices[1][i]: cfg.task_links[i] for i in cfg.tip_vectors}
    if 4 not in by_human or 8 not in by_human:
        raise ValueError(f"retargeting {cfg.hand!r} has no wrist-to-tip vectors of the thumb and index tips")
    return by_human[4], by_human[8]


def pinch_correlation(teaching: Teaching, keypoints: np.ndarray, q_target: np.ndarray,
                      q_filtered: np.ndarray) -> tuple[float, float]:
    """Spearman rank correlation of the person's thumb-index tip distance with the robot's, over the
    frames: at the optimiser's solutions `q_target` (T, n target joints) and at the filtered joints
    `q_filtered` (T, every URDF joint)."""
    from scipy.stats import spearmanr

    r = teaching.retargeter
    ids = r.kin.frame_ids(list(pinch_links(teaching)))
    person = np.linalg.norm(keypoints[:, 4] - keypoints[:, 8], axis=1)

    def robot(qs: np.ndarray) -> np.ndarray:
        return np.array([np.linalg.norm(np.subtract(*r.kin.positions(q, ids))) for q in qs])

    raw = robot(np.array([r.full_q(x) for x in q_target]))
    low = robot(q_filtered)
    return float(spearmanr(person, raw).statistic), float(spearmanr(person, low).statistic)


def run(teaching: Teaching, keypoints: np.ndarray, baseline_frames: int = 60, rounds: int = 3) -> dict[str, Any]:
    """The benchmark on `keypoints` (T, 21, 3); see the module docstring for what is measured."""
    r, jm = teaching.retargeter, teaching.joint_map
    frames = [to_wrist_frame(k, teaching.config.side) for k in keypoints]
    vectors = np.array([r.human_vectors(k) for k in frames])
    per_frame = []
    thetas = residual = None
    for _ in range(rounds):
        r.reset()
        with gc_paused(), Stopwatch() as sw:
            results = [r.retarget(v) for v in vectors]
        per_frame.append(sw.s / len(vectors))
        residual = np.array([res.residual_m.mean() for res in results])
        thetas = np.array([jm(res.q)[0] for res in results])
    rho_raw, rho_low = pinch_correlation(teaching, keypoints, np.array([res.q_target for res in results]),
                                         np.array([res.q for res in results]))
    ours = float(np.median(per_frame))
    base = _baseline(teaching, vectors[:baseline_frames])
    r.reset()
    limiter = SpeedLimiter(teaching.spec.max_speed_rad_s)
    latency = []
    with gc_paused():
        for k in keypoints:
            t0 = time.perf_counter()
            res = r.retarget_keypoints(k)
            theta, _ = jm(res.q)
            theta, _ = limiter(theta, 1 / 30)
            codec.encode(position_command(teaching.spec, theta))
            latency.append((time.perf_counter() - t0) * 1e3)
    centred = thetas - thetas.mean(axis=0)
    var = np.linalg.svd(centred, compute_uv=False) ** 2
    evr = (var / var.sum()).tolist() if var.sum() > 0 else []
    fps = 1.0 / ours
    return {"retargeting": teaching.config.method, "frames": len(keypoints), "fps": round(fps, 1),
            "baseline_fps": round(1.0 / base, 1),
            "ratio": round(base / ours, 2), "goal_fps": GOAL_FPS, "fps_over_goal": round(fps / GOAL_FPS, 2),
            "latency_ms_median": round(float(np.median(latency)), 3),
            "latency_ms_p95": round(float(np.percentile(latency, 95)), 3), "goal_latency_ms": GOAL_LATENCY_MS,
            "residual_mm_median": round(1e3 * float(np.median(residual)), 2),
            "residual_mm_max": round(1e3 * float(residual.max()), 2),
            "pca_explained_variance_ratio": [round(v, 4) for v in evr],
            "spearman_thumb_index": round(rho_raw, 4), "spearman_thumb_index_low_passed": round(rho_low, 4),
            "goal_spearman": GOAL_SPEARMAN,
            "baseline": "scipy SLSQP, finite-difference gradients, same loss and bounds"}
