"""`ksyn teach`: teleoperate the cell's hand by hand tracking and record demonstrations.

Examples:

    ksyn teach --object bulb --primitive rotation \\
        --source keypoints:../shared/data/human-hand/human_joint_right.npy --out /tmp/demos --json
    ksyn teach --object lemon --primitive tripod --source mediapipe:0 \\
        --set teleop.params.model_file=bundled --out demos/                  # webcam, keys s/e/d/q
    ksyn teach ... --source mediapipe:hand.mp4 --set teleop.params.model_file=hand_landmarker.task
    ksyn teach ... --set hand=inspire --set hand.port=/dev/ttyUSB0          # the real (or emulated) hand
    ksyn teach ... --retargeting dexpilot                                   # DexPilot: pinches close the hand's tips
    ksyn train synergies /tmp/demos/*.csv --out human.ksyn.npz

The hand follows the person's hand live (retargeted, low-pass filtered, clamped at the hand's limits,
speed limited); each demonstration is the hand's measured joints, written as a demonstration CSV,
and the whole session goes to an MCAP log in the output folder. Segmenting: --segment keys (start
s, stop e, discard d, quit q, in the terminal) or --segment whole (one demonstration: the default
when the terminal is not interactive or the source is a file).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import re
import sys
import time
from pathlib import Path

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec

SOURCE_KINDS = ("keypoints", "mediapipe")
#: `ksyn_runtime.teleop.config.METHODS`, spelled out so that building the parser imports no numpy.
METHODS = ("vector", "dexpilot")
_WORD = re.compile(r"^[a-z][a-z0-9_]*$")


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--object", required=True, metavar="LABEL", help="the object demonstrated on (e.g. bulb)")
    p.add_argument("--primitive", required=True, metavar="NAME",
                   help="tripod, precision, power (grasps) or rotation, translation, press (manipulations)")
    p.add_argument("--source", required=True, metavar="KIND:ARG",
                   help="keypoints:PATH (.npy or .csv) or mediapipe:VIDEO_OR_CAMERA (a file or a camera index)")
    p.add_argument("--rate-hz", type=float, default=30.0, metavar="HZ",
                   help="frames per second played from a keypoint file (default 30)")
    p.add_argument("--cell", metavar="CELL.yaml", help="cell file (default: the simulated cell)")
    p.add_argument("--connect", action="append", metavar="EP", help="join a bus at EP (tcp/127.0.0.1:7447)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override the cell, e.g. hand=inspire, hand.port=/dev/ttyUSB0, teleop.params.model_file=F")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the demonstration CSVs and the session log")
    p.add_argument("--retargeting", choices=METHODS, default=None,
                   help="vector (default: wrist-to-tip vectors, dex-retargeting's vector setup) or dexpilot "
                        "(also tip-to-tip vectors, pinch-aware); also teleop.params.retargeting")
    p.add_argument("--segment", choices=("keys", "whole"),
                   help="keys: start/stop/discard in the terminal; whole: one demonstration (default for "
                        "files and non-interactive terminals)")
    p.add_argument("--grasp", choices=("tripod", "precision", "power"),
                   help="the grasp the object is held in (manipulations)")
    p.add_argument("--note", default="", metavar="TEXT", help="operator note kept in each demonstration's header")
    p.add_argument("--max-duration", type=float, default=3600.0, metavar="S",
                   help="stop after this many seconds (default 3600)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    from ksyn_runtime.bus.security import add_bus_arguments

    add_bus_arguments(p)                     # with --security it commands the hand as the `runner` role


def parse_source(text: str, rate_hz: float) -> tuple[str, dict]:
    """`KIND:ARG` -> (teleop plugin, its parameters)."""
    kind, sep, arg = text.partition(":")
    if not sep or not arg or kind not in SOURCE_KINDS:
        raise UserInputError(f"--source must be keypoints:PATH or mediapipe:VIDEO_OR_CAMERA, got {text!r}")
    if kind == "keypoints":
        return kind, {"path": str(Path(arg).expanduser()), "rate_hz": rate_hz}
    return kind, {"video": arg}


def _check_args(args: argparse.Namespace) -> None:
    from ksyn_runtime.synergy.demos import MANIPULATIONS, PRIMITIVES

    if not _WORD.match(args.object):
        raise UserInputError(f"--object must be a lower-case word (letters, digits, _), got {args.object!r}")
    if args.primitive not in PRIMITIVES:
        raise UserInputError(f"--primitive must be one of {', '.join(PRIMITIVES)}, got {args.primitive!r}")
    if not (math.isfinite(args.rate_hz) and 0 < args.rate_hz <= 1000):
        raise UserInputError(f"--rate-hz must be in (0, 1000], got {args.rate_hz:g}")
    if not (math.isfinite(args.max_duration) and 0 < args.max_duration <= 86400):
        raise UserInputError(f"--max-duration must be in (0, 86400] seconds, got {args.max_duration:g}")
    if len(args.note) > 500 or any(c in args.note for c in "\r\n"):
        raise UserInputError("--note must be one line of at most 500 characters")
    if args.grasp is None and args.primitive in MANIPULATIONS:
        from ksyn_runtime.objects import OBJECTS

        obj = OBJECTS.get(args.object)
        args.grasp = getattr(obj, "grasp", None) if obj is not None else None


class _Keys:
    """Single key presses from an interactive terminal (cbreak mode, restored on close)."""

    def __init__(self) -> None:
        import queue
        import termios
        import threading
        import tty

        self._queue: queue.Queue = queue.Queue()
        self._fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self._termios = termios
        threading.Thread(target=self._run, name="ksyn-teach-keys", daemon=True).start()

    def _run(self) -> None:
        while True:
            ch = sys.stdin.read(1)
            if not ch:
                return
            self._queue.put(ch)

    def __call__(self) -> str | None:
        try:
            return self._queue.get_nowait()
        except Exception:
            return None

    def close(self) -> None:
        self._termios.tcsetattr(self._fd, self._termios.TCSADRAIN, self._saved)


def _run(args: argparse.Namespace) -> int:
    from ksyn_runtime.bus.cell import open_cell
    from ksyn_runtime.cellconfig import load_cell
    from ksyn_runtime.clock import WallClock
    from ksyn_runtime.registry import default_registry
    from ksyn_runtime.teleop.hand import OVERRIDABLE, build_teaching, cell_hand_name
    from ksyn_runtime.teleop.session import TeachSettings, run_session

    _check_args(args)
    kind, params = parse_source(args.source, args.rate_hz)
    cell = load_cell(args.cell, overrides=args.set, patch={"teleop": {"plugin": kind, "params": params}})
    from ksyn_runtime.bus.security import apply_bus_flags

    apply_bus_flags(cell, args.security, args.allow_remote)
    registry = default_registry()
    teleop_cfg = cell.backends["teleop"]
    source_params = dict(teleop_cfg.params)
    retarget_overrides = {k: source_params.pop(k) for k in OVERRIDABLE if k in source_params}
    method = source_params.pop("retargeting", "vector")
    if args.retargeting:
        method = args.retargeting
    if method not in METHODS:
        raise UserInputError(f"teleop.params.retargeting must be one of {', '.join(METHODS)}, got {method!r}")
    teaching = build_teaching(cell_hand_name(cell, registry), registry, retarget_overrides, method)
    source = registry.create("teleop", teleop_cfg.plugin, clock=WallClock(), cell=cell.to_dict(), **source_params)
    interactive = sys.stdin.isatty()
    segment = args.segment or ("keys" if interactive and kind == "mediapipe" else "whole")
    if segment == "keys" and not interactive:
        raise UserInputError("--segment keys needs an interactive terminal; use --segment whole")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserInputError(f"cannot create the output folder: {exc}", str(out)) from None
    log_path = out / f"teach-{args.object}-{args.primitive}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    settings = TeachSettings(object=args.object, primitive=args.primitive, out_dir=out, grasp=args.grasp,
                             source_label=f"{kind}:{Path(params.get('path', params.get('video', ''))).name}",
                             note=args.note, segment=segment, max_duration_s=args.max_duration)

    def say(msg: str) -> None:
        print(f"ksyn: {msg}", file=sys.stderr)

    source.connect()
    keys = None
    try:
        meta = {"command": "teach", "object": args.object, "primitive": args.primitive, "source": args.source,
                "hand_spec": teaching.spec.name, "segment": segment}
        with open_cell(cell, connect=args.connect, log_path=log_path, metadata=meta, registry=registry,
                       kinds=("hand",)) as handle:
            if segment == "keys":
                say("keys: s start, e stop (keep), d discard, q quit")
                keys = _Keys()
            result = run_session(handle, teaching, source, settings, keys=keys, say=say,
                                 session_file=log_path.name)
            handle.set_outcome("SUCCESS" if result.demos else "FAILURE",
                               "" if result.demos else "no demonstration recorded")
    finally:
        if keys is not None:
            keys.close()
        with contextlib.suppress(Exception):
            source.disconnect()
    if result.frames == 0 and result.skipped_frames:      # the person's input, not the cell, is at fault
        raise UserInputError(f"--source {args.source}: none of its {result.skipped_frames} keypoint frames could be "
                             f"retargeted ({result.skip_reason}); is it a recording of a hand?")
    summary = {"demos": [str(p) for p in result.demos], "frames": result.frames,
               "hand_rate_hz": round(result.hand_rate_hz, 2),
               "latency_ms_median": round(result.latency_ms_median, 3) if result.latency_ms else None,
               "session": str(log_path), "clamped_frames": result.clamped_frames,
               "speed_limited_frames": result.limited_frames, "retargeting": teaching.config.method,
               "residual_mm_median": round(1e3 * float(_median(result.residual_m)), 2) if result.residual_m else None}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{result.frames} frames retargeted, hand state at {result.hand_rate_hz:.1f} Hz, keypoint-to-command "
              f"latency median {result.latency_ms_median:.2f} ms; {result.clamped_frames} frames clamped at the "
              f"hand's limits, {result.limited_frames} speed limited")
        for p in result.demos:
            print(f"wrote {p}")
        print(f"session log {log_path}")
    return 0 if result.demos else 1


def _median(values: list[float]) -> float:
    import numpy as np

    return float(np.median(values))


COMMANDS = [
    CommandSpec(path=("teach",), help="teleoperate the hand by hand tracking and record demonstrations",
                description=__doc__, configure=_configure, run=_run),
]
