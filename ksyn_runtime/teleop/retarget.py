"""Vector retargeting (AnyTeleop / dex-retargeting): robot joints whose link vectors match a person's.

For human vectors v_i (e.g. wrist to each fingertip, in the MANO wrist frame) and robot vectors
r_i(q) between the configured links, one frame solves

    min_q  mean_i huber_delta(|| r_i(q) - scaling * v_i ||)          lower <= q <= upper

by SLSQP (nlopt `LD_SLSQP`, absolute tolerance 1e-6 on the loss), with the analytic gradient from
the frames' Jacobians plus 2 * norm_delta * (q - q_last): a pull towards the last solution that
keeps a sequence smooth and picks one of several equal solutions. As in dex-retargeting the pull
enters the gradient and not the reported loss (the method's published behaviour, kept so that the
same keypoints give the same joints). Bounds are the URDF limits widened by 1e-3 rad; the first
frame starts at the middle of the limits, each next one at the last solution (clipped into the
limits). Mimic joints follow their source joint in the kinematics and in the gradient. The solution
then passes a first-order low-pass filter y += alpha (q - y) (the filter starts at the first value);
the warm start stays the unfiltered solution. Inputs are rounded to float32 as dex-retargeting's are.

DexPilot (`method: dexpilot`, dex-retargeting's `DexPilotOptimizer`): the same solver on the
vectors between fingertips and from the wrist to each tip, with a per-frame target and weight:

    min_q  sum_i w_i huber_delta(|| r_i(q) - t_i ||) / n_vectors

where t_i = scaling * v_i, except for a pinching pair (see `VectorRetargetConfig`): there t_i is
the person's direction v_i / (|v_i| + 1e-6) times eta1 (thumb pairs) or eta2 (finger pairs), so
the robot's tips close when the person's nearly touch, whatever the scaling. The pinch state has
hysteresis (on below `project_dist`, off above `escape_dist`) and is kept from frame to frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ksyn_runtime.teleop.config import VectorRetargetConfig
from ksyn_runtime.teleop.kinematics import HandKinematics
from ksyn_runtime.teleop.wrist import check_keypoints, to_wrist_frame

#: Bounds widened by this much (radians), as dex-retargeting's `set_joint_limit` does.
BOUND_EPS_RAD = 1e-3
FTOL_ABS = 1e-6
#: At most this many objective evaluations per frame (a bound on the time one frame may take).
MAX_EVAL = 400


@dataclass(frozen=True)
class RetargetResult:
    """One retargeted frame: every URDF joint (`q`, filtered, pinocchio order), the optimiser's own
    unfiltered solution of the target joints (`q_target`), the residual in metres of each wrist-to-tip
    vector at that solution (`residual_m`: || r_i - scaling v_i ||; every vector of a `vector` setup,
    the wrist vectors of a `dexpilot` one) and the number of objective evaluations."""

    q: np.ndarray
    q_target: np.ndarray
    residual_m: np.ndarray
    evaluations: int


class LowPassFilter:
    """y_k = y_{k-1} + alpha (x_k - y_{k-1}); the first sample passes unchanged."""

    def __init__(self, alpha: float) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"low-pass alpha must be in (0, 1], got {alpha!r}")
        self.alpha = float(alpha)
        self.y: np.ndarray | None = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        self.y = x.copy() if self.y is None else self.y + self.alpha * (x - self.y)
        return self.y.copy()

    def reset(self) -> None:
        self.y = None


def huber(d: np.ndarray, delta: float) -> np.ndarray:
    """Huber (smooth L1) loss of non-negative distances `d`: d^2 / (2 delta) below delta, d - delta/2 above."""
    return np.where(d < delta, 0.5 * d * d / delta, d - 0.5 * delta)


class VectorRetargeter:
    """Sequential vector retargeting of one hand (see the module docstring).

    `kinematics` is the robot's `HandKinematics`, `config` the hand's `VectorRetargetConfig`.
    `retarget(vectors)` takes the person's vectors (n_vectors, 3) in the robot's base axes;
    `retarget_keypoints(keypoints)` takes 21 raw keypoints in any frame and estimates the wrist frame
    first. State: the last solution (warm start and pull) and the filter; `reset()` forgets both.
    """

    def __init__(self, kinematics: HandKinematics, config: VectorRetargetConfig) -> None:
        import nlopt

        self.kin = kinematics
        self.config = config
        self._nlopt = nlopt
        kin = kinematics
        self.target_idx = np.array([kin.joint_index(j) for j in config.target_joints], dtype=int)
        mimic = [m for m in kin.mimic if m.joint in kin.joint_names]
        for m in mimic:
            if m.joint in config.target_joints:
                raise ValueError(f"retargeting {config.hand!r}: {m.joint!r} is a mimic joint of the URDF and "
                                 f"cannot be a target joint")
            if m.source not in config.target_joints:
                raise ValueError(f"retargeting {config.hand!r}: mimic joint {m.joint!r} follows {m.source!r}, "
                                 f"which is not a target joint")
        self.mimic_idx = np.array([kin.joint_index(m.joint) for m in mimic], dtype=int)
        self.mimic_src = np.array([config.target_joints.index(m.source) for m in mimic], dtype=int)
        self.mimic_mul = np.array([m.multiplier for m in mimic], dtype=float)
        self.mimic_off = np.array([m.offset for m in mimic], dtype=float)
        links = list(dict.fromkeys((*config.origin_links, *config.task_links)))
        self.frame_ids = kin.frame_ids(links)
        self.origin = np.array([links.index(n) for n in config.origin_links], dtype=int)
        self.task = np.array([links.index(n) for n in config.task_links], dtype=int)
        self.n_links = len(links)
        self.human_origin = np.array(config.human_indices[0], dtype=int)
        self.human_task = np.array(config.human_indices[1], dtype=int)
        self.lower = kin.lower[self.target_idx]
        self.upper = kin.upper[self.target_idx]
        n = len(self.target_idx)
        self._opt = nlopt.opt(nlopt.LD_SLSQP, n)
        self._opt.set_lower_bounds((self.lower - BOUND_EPS_RAD).tolist())
        self._opt.set_upper_bounds((self.upper + BOUND_EPS_RAD).tolist())
        self._opt.set_ftol_abs(FTOL_ABS)
        self._opt.set_maxeval(MAX_EVAL)
        self.filter = LowPassFilter(config.low_pass_alpha)
        self.tips = np.array(config.tip_vectors, dtype=int)
        self.dexpilot = config.method == "dexpilot"
        if self.dexpilot:
            nf = config.n_fingers
            self.n_pairs = nf * (nf - 1) // 2
            self.n_thumb = nf - 1
            pairs = [(j, i) for i in range(nf - 2) for j in range(i + 1, nf - 1)]
            self.s2_origin = np.array([j for j, _ in pairs], dtype=int)
            self.s2_task = np.array([i for _, i in pairs], dtype=int)
            self.pinch_dist = np.array([config.eta1] * self.n_thumb + [config.eta2] * len(pairs))
            self.pinch_weight = np.array([200.0] * self.n_thumb + [400.0] * len(pairs), dtype=np.float32)
            self.wrist_weight = np.float32(self.n_pairs + nf)
        self.reset()

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Every URDF joint, in the order of `RetargetResult.q`."""
        return self.kin.joint_names

    def reset(self) -> None:
        """Forget the last solution and the filter (the next frame starts from the middle of the limits)."""
        self.last = ((self.lower + self.upper) / 2).astype(np.float32)
        self.filter.reset()
        if self.dexpilot:
            self.pinching = np.zeros(self.n_pairs, dtype=bool)

    def full_q(self, x: np.ndarray) -> np.ndarray:
        """Every URDF joint from the target joints `x`: mimic joints coupled, the others at 0."""
        q = np.zeros(self.kin.dof)
        q[self.target_idx] = x
        if self.mimic_idx.size:
            q[self.mimic_idx] = x[self.mimic_src] * self.mimic_mul + self.mimic_off
        return q

    def human_vectors(self, keypoints: np.ndarray) -> np.ndarray:
        """The person's vectors (n_vectors, 3) from keypoints (21, 3) already in the wrist frame."""
        kp = check_keypoints(keypoints)
        return kp[self.human_task] - kp[self.human_origin]

    def robot_vectors(self, x: np.ndarray) -> np.ndarray:
        """The robot's vectors (n_vectors, 3) at target joints `x`."""
        pos = self.kin.positions(self.full_q(np.asarray(x, dtype=float)), self.frame_ids)
        return pos[self.task] - pos[self.origin]

    def frame_targets(self, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """This frame's targets t_i, weights w_i (None: all equal, the `vector` method) and the scaled
        person's vectors, from the person's vectors (n_vectors, 3); updates DexPilot's pinch state."""
        v32 = np.asarray(vectors, dtype=float).astype(np.float32)
        scaled = v32 * np.float32(self.config.scaling)
        if not self.dexpilot:
            return scaled.astype(float), None, scaled.astype(float)
        n_pairs, n_thumb, cfg = self.n_pairs, self.n_thumb, self.config
        dist = np.linalg.norm(v32[:n_pairs], axis=1)
        pinch = self.pinching
        pinch[:n_thumb][dist[:n_thumb] < cfg.project_dist] = True
        pinch[:n_thumb][dist[:n_thumb] > cfg.escape_dist] = False
        pinch[n_thumb:] = pinch[:n_thumb][self.s2_origin] & pinch[:n_thumb][self.s2_task] & (dist[n_thumb:] <= 0.03)
        weights = np.concatenate([np.where(pinch, self.pinch_weight, np.float32(1.0)),
                                  np.full(len(self.task) - n_pairs, self.wrist_weight, dtype=np.float32)])
        direction = v32[:n_pairs] / (dist[:, None] + np.float32(1e-6))
        near = np.where(pinch[:, None], direction * self.pinch_dist[:, None], scaled[:n_pairs])
        target = np.concatenate([near, scaled[n_pairs:]]).astype(np.float32).astype(float)
        return target, weights.astype(float), scaled.astype(float)

    def _objective(self, target: np.ndarray, last: np.ndarray, counter: list[int], weights: np.ndarray | None = None):
        """The loss and its gradient for nlopt: mean_i huber(|| r_i - t_i ||) (the vector method), or with
        `weights` sum_i w_i huber(|| r_i - t_i ||) / n_vectors (DexPilot's), plus the change penalty.

        The two are kept as dex-retargeting computes them (a mean, or a weighted sum), so each matches
        its own reference to the last bit rather than through a weight of one.
        """
        delta, norm_delta, n_vec = self.config.huber_delta, self.config.norm_delta, len(self.task)
        origin, task, n_links = self.origin, self.task, self.n_links
        mimic_idx, mimic_src, mimic_mul, target_idx = self.mimic_idx, self.mimic_src, self.mimic_mul, self.target_idx
        kin, frame_ids, full_q = self.kin, self.frame_ids, self.full_q

        def objective(x: np.ndarray, grad: np.ndarray) -> float:
            counter[0] += 1
            pos, jac = kin.positions_and_jacobians(full_q(x), frame_ids)
            diff = pos[task] - pos[origin] - target
            d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
            if weights is None:
                value = float(huber(d, delta).mean())
            else:
                value = float((huber(d, delta) * weights / n_vec).sum())
            if grad.size > 0:
                dl_dd = np.where(d < delta, d / delta, 1.0)
                dl_dd = dl_dd / n_vec if weights is None else dl_dd * weights / n_vec
                g_vec = (dl_dd / np.maximum(d, 1e-300))[:, None] * diff
                g_pos = np.zeros((n_links, 3))
                np.add.at(g_pos, task, g_vec)
                np.subtract.at(g_pos, origin, g_vec)
                g_q = np.einsum("li,lij->j", g_pos, jac)
                g_x = g_q[target_idx]
                if mimic_idx.size:
                    np.add.at(g_x, mimic_src, g_q[mimic_idx] * mimic_mul)
                grad[:] = g_x + 2.0 * norm_delta * (x - last)
            return value

        return objective

    def retarget(self, vectors: np.ndarray) -> RetargetResult:
        """Solve one frame for the person's vectors (n_vectors, 3), metres; updates the warm start."""
        v = np.asarray(vectors, dtype=float)
        if v.shape != (len(self.task), 3) or not np.all(np.isfinite(v)):
            raise ValueError(f"retargeting needs {len(self.task)} finite 3-vectors, got shape {v.shape}")
        target, weights, scaled = self.frame_targets(v)
        last = np.clip(self.last, self.lower, self.upper).astype(np.float32).astype(float)
        counter = [0]
        self._opt.set_min_objective(self._objective(target, last, counter, weights))
        nlopt = self._nlopt
        try:
            x = np.asarray(self._opt.optimize(last.tolist()), dtype=float)
        except (RuntimeError, ValueError, nlopt.RoundoffLimited, nlopt.ForcedStop):
            x = last
        x32 = x.astype(np.float32)
        self.last = x32
        xs = x32.astype(float)
        tips = self.tips
        residual = np.linalg.norm(self.robot_vectors(xs)[tips] - scaled[tips], axis=1)
        return RetargetResult(q=self.filter(self.full_q(xs)), q_target=xs, residual_m=residual,
                              evaluations=counter[0])

    def retarget_keypoints(self, keypoints: np.ndarray, in_wrist_frame: bool = False) -> RetargetResult:
        """Solve one frame from 21 keypoints (21, 3): wrist frame estimated unless `in_wrist_frame`."""
        kp = check_keypoints(keypoints)
        if not in_wrist_frame:
            kp = to_wrist_frame(kp, self.config.side)
        return self.retarget(self.human_vectors(kp))
