"""The teaching loop (an edge: bus, clocks, files): keypoints in, hand commands out, demos recorded.

Each frame from the `teleop` source is published on `ksyn/<cell>/teleop/keypoints` (so the session
log holds it), retargeted, mapped onto the hand's joints, clamped at the hand's limits, speed
limited and sent as a position command on `hand/command`. The hand's own state stream
(`hand/state`, at the hand's rate) is collected meanwhile: a demonstration is the hand's *measured*
joint positions between a start and a stop (or over the whole session), written as the documented
demonstration CSV with its provenance in the header. When frames stop coming the loop sends
nothing, so the hand's watchdog holds it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime import codec
from ksyn_runtime.bus.keys import key
from ksyn_runtime.messages import HandKeypoints, HandState
from ksyn_runtime.synergy.demos import Demonstration, write_demo
from ksyn_runtime.teleop.hand import Teaching, position_command
from ksyn_runtime.teleop.segment import KEYS, Segmenter
from ksyn_runtime.teleop.stream import SpeedLimiter

log = logging.getLogger("ksyn.teach")

#: Bounds on one session.
MAX_STATES = 2_000_000
MAX_FRAMES = 1_000_000
#: After the last frame, keep recording the hand this long so it reaches the last target.
SETTLE_S = 0.3
#: How long to wait for the hand's first state before the first command.
FIRST_STATE_S = 2.0


@dataclass
class TeachSettings:
    """What is taught and how the session runs (see `ksyn teach --help`)."""

    object: str
    primitive: str
    out_dir: Path
    source_label: str
    grasp: str | None = None
    note: str = ""
    segment: str = "whole"            # "whole" or "keys"
    max_duration_s: float = 3600.0
    speed_fraction: float = 1.0


@dataclass
class TeachResult:
    """What a session did: demo files, frames, the hand's state rate and the latencies."""

    demos: list[Path]
    frames: int
    hand_rate_hz: float
    latency_ms: list[float]
    residual_m: list[float]
    clamped_frames: int
    limited_frames: int
    missed_reads: int
    skipped_frames: int = 0              # frames the retargeting could not use (degenerate keypoints)
    skip_reason: str = ""                # why the last of them was skipped
    targets: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    target_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    target_dt: np.ndarray = field(default_factory=lambda: np.zeros(0))
    states: list[tuple[float, float, np.ndarray]] = field(default_factory=list)

    @property
    def latency_ms_median(self) -> float:
        return float(np.median(self.latency_ms)) if self.latency_ms else float("nan")


class _StateLog:
    """Every `hand/state` sample: (wall receive time, hand stamp, position in the spec's order)."""

    def __init__(self, session: Any, cell: str, joint_names: tuple[str, ...]) -> None:
        self.joint_names = joint_names
        self.samples: list[tuple[float, float, np.ndarray]] = []
        self.dropped = 0
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key(cell, "hand", "state"), self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        now = time.monotonic()
        try:
            state = codec.decode(sample.payload.to_bytes())
        except codec.CodecError:
            return
        if not isinstance(state, HandState):
            return
        pos = np.asarray(state.position_rad, dtype=float)
        names = tuple(getattr(state, "joint_names", self.joint_names))
        if names != self.joint_names:
            try:
                pos = pos[[names.index(n) for n in self.joint_names]]
            except ValueError:
                return
        with self._lock:
            if len(self.samples) >= MAX_STATES:
                self.dropped += 1
                return
            self.samples.append((now, float(state.stamp_s), pos))

    def snapshot(self) -> list[tuple[float, float, np.ndarray]]:
        with self._lock:
            return list(self.samples)

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # the session went first
            pass


def hand_rate_hz(samples: list[tuple[float, float, np.ndarray]]) -> float:
    """States per second over the samples' wall receive times (0 with fewer than two)."""
    if len(samples) < 2 or samples[-1][0] <= samples[0][0]:
        return 0.0
    return (len(samples) - 1) / (samples[-1][0] - samples[0][0])


def demo_from_states(samples: list[tuple[float, float, np.ndarray]], t0: float, t1: float, teaching: Teaching,
                     settings: TeachSettings, meta: dict[str, str]) -> Demonstration | None:
    """The demonstration of the states received in [t0, t1] (wall time), or None with fewer than two."""
    rows = [(stamp, pos) for (tw, stamp, pos) in samples if t0 <= tw <= t1]
    t_list: list[float] = []
    theta: list[np.ndarray] = []
    for stamp, pos in rows:
        if t_list and stamp <= t_list[-1]:
            continue
        t_list.append(stamp)
        theta.append(pos)
    if len(t_list) < 2:
        return None
    t = np.asarray(t_list) - t_list[0]
    return Demonstration(t=t, theta=np.stack(theta), object=settings.object, primitive=settings.primitive,
                         hand=teaching.spec.name, joint_names=tuple(teaching.spec.joint_names),
                         grasp=settings.grasp, meta=dict(meta))


def demo_path(out_dir: Path, settings: TeachSettings, stamp: str, k: int) -> Path:
    """A fresh file name for demonstration `k` of a session."""
    base = f"{settings.object}_{settings.primitive}_{stamp}_{k:02d}"
    path = out_dir / f"{base}.csv"
    n = 1
    while path.exists():
        path = out_dir / f"{base}-{n}.csv"
        n += 1
    return path


def run_session(cell: Any, teaching: Teaching, source: Any, settings: TeachSettings,
                keys: Callable[[], str | None] | None = None, say: Callable[[str], None] | None = None,
                session_file: str = "") -> TeachResult:
    """Drive `cell`'s hand from `source` until the source ends (or `q`), then write the demonstrations.

    `keys()` returns the next pressed key or None (interactive segmenting, `settings.segment ==
    "keys"`); `say` prints a line for the operator.
    """
    say = say or (lambda msg: log.info("%s", msg))
    spec = teaching.spec
    retargeter, joint_map = teaching.retargeter, teaching.joint_map
    retargeter.reset()
    limiter = SpeedLimiter(spec.max_speed_rad_s, settings.speed_fraction)
    states = _StateLog(cell.session, cell.name, tuple(spec.joint_names))
    kp_pub = cell.session.declare_publisher(key(cell.name, "teleop", "keypoints"))
    segmenter = Segmenter()
    latency: list[float] = []
    residual: list[float] = []
    targets: list[np.ndarray] = []
    target_t: list[float] = []
    target_dt: list[float] = []
    clamped = limited = missed = frames = skipped = 0
    skip_reason = ""
    first = None
    last_stamp: float | None = None
    started = time.monotonic()
    while not states.snapshot() and time.monotonic() - started < FIRST_STATE_S:
        time.sleep(0.01)
    current = states.snapshot()
    lower, upper = np.asarray(spec.lower_rad, dtype=float), np.asarray(spec.upper_rad, dtype=float)
    if current:            # the speed limit starts from where the hand is, not from the first frame
        # (clamped: a physics hand may rest a hair beyond a limit, and the first steps would follow it)
        limiter.last = np.clip(current[-1][2], lower, upper)
    else:
        say(f"no hand state within {FIRST_STATE_S:g} s: the speed limit starts from the first frame")
    quit_requested = False
    told: set[str] = set()
    try:
        try:
            while not source.finished and frames < MAX_FRAMES and not quit_requested:
                if time.monotonic() - started > settings.max_duration_s:
                    say(f"session longer than {settings.max_duration_s:g} s: stopping")
                    break
                if keys is not None:
                    while (k := keys()) is not None:
                        action = KEYS.get(k.lower())
                        if action == "quit":
                            quit_requested = True
                        elif action is not None:
                            say(segmenter.event(action, time.monotonic()))
                frame = source.read(timeout_s=0.5)
                if frame is None:
                    missed += 1
                    continue
                t_in = time.perf_counter()
                if not isinstance(frame, HandKeypoints):
                    raise TypeError(f"teleop source returned {type(frame).__name__}, not HandKeypoints")
                try:
                    result = retargeter.retarget_keypoints(frame.points)
                except ValueError as exc:        # a degenerate detection (collinear knuckles): skip it
                    missed += 1
                    skipped += 1
                    skip_reason = str(exc)
                    log.debug("frame %d skipped: %s", frame.seq, exc)
                    continue
                theta, was_clamped = joint_map(result.q)
                dt = 0.0 if last_stamp is None else max(frame.stamp_s - last_stamp, 0.0)
                last_stamp = frame.stamp_s
                theta, was_limited = limiter(theta, dt)
                theta = np.clip(theta, lower, upper)
                cell.hand.command(position_command(spec, theta))
                latency.append((time.perf_counter() - t_in) * 1e3)
                kp_pub.put(codec.encode(frame))
                now = time.monotonic()
                first = now if first is None else first
                frames += 1
                clamped += bool(was_clamped.any())
                newly = [n for n, c in zip(spec.joint_names, was_clamped, strict=True) if c and n not in told]
                if newly:
                    told.update(newly)
                    say(f"frame {frame.seq}: the person asks for more than the hand's range: {', '.join(newly)} "
                        f"clamped at its limits")
                limited += bool(was_limited)
                residual.append(float(result.residual_m.mean()))
                targets.append(theta)
                target_t.append(now)
                target_dt.append(dt)
        except KeyboardInterrupt:  # Ctrl-C ends the session like q: what was recorded is kept
            say("interrupted: writing what was recorded")
        if first is not None:
            time.sleep(SETTLE_S)
        end = time.monotonic()
    finally:
        try:
            kp_pub.undeclare()
        except Exception:  # the session went first
            pass
        samples = states.snapshot()
        states.close()
    if settings.segment == "whole":
        segments = segmenter.whole(first, end) if first is not None else []
    else:
        segments = segmenter.finish(end)
    meta = {"source": "human teleoperation (ksyn teach)", "teleop": settings.source_label,
            "retargeting": f"{teaching.config.method} retargeting, scaling {teaching.config.scaling:g}, "
                           f"low-pass {teaching.config.low_pass_alpha:g}",
            "operator": settings.note or "-", "session": session_file or "-",
            "recorded_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    stamp = time.strftime("%Y%m%d-%H%M%S")
    settings.out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for k, (t0, t1) in enumerate(segments, start=1):
        demo = demo_from_states(samples, t0, t1, teaching, settings, {**meta, "session_frames": str(frames)})
        if demo is None:
            say(f"demonstration {k}: fewer than two hand states, not written")
            continue
        written.append(write_demo(demo_path(settings.out_dir, settings, stamp, k), demo))
    in_session = [s for s in samples if first is not None and first <= s[0] <= end]
    return TeachResult(demos=written, frames=frames, hand_rate_hz=hand_rate_hz(in_session), latency_ms=latency,
                       residual_m=residual, clamped_frames=clamped, limited_frames=limited, missed_reads=missed,
                       skipped_frames=skipped, skip_reason=skip_reason,
                       targets=np.array(targets), target_times=np.array(target_t), target_dt=np.array(target_dt),
                       states=samples)
