"""`ksyn bench kmp`, `tree`, `bus`, `teleop` and `pcd`: the core's benchmarks.

Examples:
    ksyn bench kmp [--json] [--check]     # KMP query/adaptation vs a naive implementation
    ksyn bench tree [--json]              # task tree tick cost vs a bare py_trees tree
    ksyn bench bus [--repeat N] [--json]  # codec and query round trips vs in-process baselines
    ksyn bench teleop [--keypoints F]     # retargeting frames/s vs finite-difference SLSQP, latency, pinch rank
                                          # correlation; for each method (vector, dexpilot)
    ksyn bench watchdog [--hand sim|inspire] [--trials 20] [--json]   # commander killed -> hand still
    ksyn bench pcd [FILE...] [--json]     # PCD reading, liblzf vs the pure-Python LZF decoder

The measuring lives in `ksyn_runtime.bench` (one module per benchmark, one timing helper); this
module only parses and prints. Benchmarks that need a plugin are registered by that plugin.
"""

from __future__ import annotations

import argparse
import json

from ksyn_runtime.cli.flags import count
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec


# ---- bench kmp -----------------------------------------------------------------------------------
def _configure_kmp(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--repeats", type=int, default=20, help="runs per figure (median taken; default 20)")
    parser.add_argument("--blas-threads", type=count(0, 256), default=1,
                        help="BLAS threads while measuring (default 1; 0 = library default)")
    parser.add_argument("--check", action="store_true", help="exit 1 if any budget is missed")


def _run_kmp(args: argparse.Namespace) -> int:
    if args.repeats < 1:
        raise UserInputError(f"--repeats must be >= 1, got {args.repeats}")
    if args.repeats > 10_000:
        raise UserInputError(f"--repeats must be <= 10000, got {args.repeats}")
    if args.blas_threads < 0:
        raise UserInputError(f"--blas-threads must be >= 0, got {args.blas_threads}")
    from ksyn_runtime.bench.kmp import format_report, run_kmp_bench

    result = run_kmp_bench(repeats=args.repeats, blas_threads=args.blas_threads or None)
    print(json.dumps(result, indent=2) if args.json else format_report(result))
    return 1 if args.check and not result["all_ok"] else 0


# ---- bench tree ----------------------------------------------------------------------------------
def _configure_tree(p: argparse.ArgumentParser) -> None:
    from ksyn_runtime.bench.tree import DEFAULT_TASK

    p.add_argument("--task", default=str(DEFAULT_TASK), help="task file or shipped task name (default mount_bulb)")
    p.add_argument("--cycles", type=count(1, 1000), default=1, help="task cycles per round (default 1)")
    p.add_argument("--rounds", type=count(1, 10_000), default=40, help="rounds, alternating the two trees (default 40)")
    p.add_argument("--json", action="store_true", help="print one JSON line")


def _run_tree(args: argparse.Namespace) -> int:
    from ksyn_runtime.bench.tree import GOAL_RATIO, bench
    from ksyn_runtime.paths import resolve_task

    if args.cycles < 1 or args.rounds < 1:
        raise UserInputError("--cycles and --rounds must be >= 1")
    r = bench(resolve_task(args.task), args.cycles, args.rounds)
    if args.json:
        print(json.dumps(r))
    else:
        print(f"{r['task']}: {r['nodes']} nodes, {r['ticks_per_cycle']} ticks per task cycle, "
              f"{r['ticks']} ticks per tree")
        print(f"  ksyn tree (fake instant clients): {r['ksyn_tick_us']:8.2f} us/tick")
        print(f"  bare py_trees tree, same shape:   {r['bare_tick_us']:8.2f} us/tick")
        print(f"  ratio of medians {r['ratio']:.2f} (goal <= {GOAL_RATIO}): {'ok' if r['ok'] else 'OVER GOAL'}; "
              f"ratio of best rounds {r['min_ratio']:.2f}")
        print(f"  runner per tick (snapshot + progress, not in the ratio): {r['runner_snapshot_us']:.2f} us")
    return 0


# ---- bench bus -----------------------------------------------------------------------------------
def _configure_bus(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeat", type=int, default=50, metavar="N", help="repetitions (default 50)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _run_bus(args: argparse.Namespace) -> int:
    from ksyn_runtime.bench.bus import run_bus_bench

    if args.repeat < 3:
        raise UserInputError(f"--repeat must be >= 3, got {args.repeat}")
    if args.repeat > 100_000:
        raise UserInputError(f"--repeat must be <= 100000, got {args.repeat}")
    out = run_bus_bench(args.repeat)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"codec: 640x480 cloud encode+decode {out['codec_cloud_ms']:.2f} ms vs memcpy "
              f"{out['memcpy_cloud_ms']:.2f} ms: ratio {out['codec_ratio']:.2f}")
        print(f"query: zenoh round trip {out['query_rtt_us']:.0f} us vs queue+thread "
              f"{out['queue_rtt_us']:.0f} us: ratio {out['query_ratio']:.2f}")
    return 0


# ---- bench teleop --------------------------------------------------------------------------------
def _configure_teleop(p: argparse.ArgumentParser) -> None:
    p.add_argument("--keypoints", metavar="PATH", help="keypoint file (.npy or .csv); default: a synthetic sequence")
    p.add_argument("--hand", default="inspire", help="hand spec to retarget onto (default inspire)")
    p.add_argument("--frames", type=int, default=600, metavar="N", help="synthetic frames without --keypoints")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _run_teleop(args: argparse.Namespace) -> int:
    from ksyn_runtime.bench import teleop as bench
    from ksyn_runtime.registry import default_registry
    from ksyn_runtime.teleop.hand import build_teaching

    if not 10 <= args.frames <= 100_000:
        raise UserInputError(f"--frames must be in 10..100000, got {args.frames}")
    registry = default_registry()
    teaching = build_teaching(args.hand, registry)
    if args.keypoints:
        from ksyn_runtime.teleop.keyfile import load_keypoints

        keypoints = load_keypoints(args.keypoints)[0]
    else:
        keypoints = bench.synthetic_keypoints(teaching, args.frames)
    result = bench.run(teaching, keypoints)
    result["input"] = args.keypoints or f"synthetic ({args.frames} frames)"
    methods = {"vector": result}
    for method in sorted(set(registry.retarget_configs().get(args.hand, {})) - {"vector"}):
        methods[method] = bench.run(build_teaching(args.hand, registry, method=method), keypoints)
    result["methods"] = {m: r for m, r in methods.items() if m != "vector"}
    if args.json:
        print(json.dumps(result))
        return 0
    for method, r in methods.items():
        print(f"[{method}]")
        print(f"retargeting  {r['fps']:.0f} frames/s ({r['fps_over_goal']:.2f}x the 200 frames/s goal), "
              f"{r['ratio']:.1f}x the baseline ({r['baseline']}: {r['baseline_fps']:.0f} frames/s)")
        print(f"latency      keypoints -> command median {r['latency_ms_median']:.2f} ms, p95 "
              f"{r['latency_ms_p95']:.2f} ms (goal <= 20 ms)")
        print(f"residual     median {r['residual_mm_median']:.1f} mm, max {r['residual_mm_max']:.1f} mm a "
              f"wrist-to-tip vector")
        print(f"pinch        Spearman of the thumb-index tip distance, person vs robot: "
              f"{r['spearman_thumb_index']:.3f} (low-passed {r['spearman_thumb_index_low_passed']:.3f}; goal >= 0.8)")
        evr = r["pca_explained_variance_ratio"]
        print("pca          " + ", ".join(f"{100 * v:.1f} %" for v in evr[:3]) + " of the variance (first components)")
    return 0


# ---- bench watchdog -----------------------------------------------------------------------------
def _configure_watchdog(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trials", type=int, default=20, help="kills to time (default 20, at most 200)")
    p.add_argument("--hand", choices=("sim", "inspire"), default="sim",
                   help="sim, or inspire against 'ksyn hand emulate' (default sim)")
    p.add_argument("--promise-ms", type=float, default=200.0, help="the stillness promise (default 200)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _run_watchdog(args: argparse.Namespace) -> int:
    from ksyn_runtime.bench.watchdog import format_report, run_watchdog_bench

    out = run_watchdog_bench(args.trials, args.hand, args.promise_ms)
    print(json.dumps(out) if args.json else format_report(out))
    return 0 if out["within_promise"] == args.trials else 1


# ---- bench pcd -----------------------------------------------------------------------------------
def _configure_pcd(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="*", metavar="FILE",
                        help="PCD files (default: a synthetic 640x480 binary_compressed frame)")
    parser.add_argument("--repeat", type=int, default=15, help="timed reads per file (median; default 15)")
    parser.add_argument("--baseline-repeat", type=int, default=3,
                        help="timed reads with the pure-Python decoder (default 3)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--check", action="store_true", help="exit 1 if a 640x480 frame misses the 30 ms goal")


def _run_pcd(args: argparse.Namespace) -> int:
    for flag, value in (("--repeat", args.repeat), ("--baseline-repeat", args.baseline_repeat)):
        if not 1 <= value <= 1000:
            raise UserInputError(f"{flag} must be in 1..1000, got {value}")
    from ksyn_runtime.bench.pcd import format_report, run_pcd_bench

    result = run_pcd_bench(args.files, args.repeat, args.baseline_repeat)
    print(json.dumps(result) if args.json else format_report(result))
    return 1 if args.check and result["within_goal"] is False else 0


COMMANDS = [
    CommandSpec(path=("bench", "teleop"), help="retargeting throughput and keypoint-to-command latency",
                description="Retargeting frames per second against a finite-difference SLSQP baseline run in the "
                            "same process, and the keypoint-to-command latency, against the issue's goals.",
                configure=_configure_teleop, run=_run_teleop,
                examples=("ksyn bench teleop --json",
                          "ksyn bench teleop --keypoints ../shared/data/human-hand/human_joint_right.npy")),
    CommandSpec(path=("bench", "kmp"), help="KMP query/adaptation speed vs a naive implementation",
                configure=_configure_kmp, run=_run_kmp,
                description="One KMP mean query, a 3 s trajectory at 1 kHz and a via-point adaptation, each timed "
                            "against a naive implementation in the same process (the ratio is reported).",
                examples=("ksyn bench kmp --json", "ksyn bench kmp --check      # exit 1 if a budget is missed")),
    CommandSpec(path=("bench", "tree"), help="task tree tick cost vs a bare py_trees tree",
                configure=_configure_tree, run=_run_tree,
                description="The cost of one tick of a task's tree (skills on test doubles) against a bare "
                            "py_trees tree of the same shape, rounds alternating.",
                examples=("ksyn bench tree --json", "ksyn bench tree --task squeeze_lemon --rounds 20")),
    CommandSpec(path=("bench", "bus"), help="codec and query round-trip costs vs in-process baselines",
                configure=_configure_bus, run=_run_bus,
                description="Encoding and decoding a 640x480 cloud with the bus codec against a memory copy, and a "
                            "zenoh query's round trip against an in-process call.",
                examples=("ksyn bench bus --json", "ksyn bench bus --repeat 200")),
    CommandSpec(path=("bench", "watchdog"), help="commander killed -> hand still, on a served sim or INSPIRE hand",
                configure=_configure_watchdog, run=_run_watchdog,
                description="A served hand (sim, or INSPIRE on 'ksyn hand emulate') is driven by a child process\n"
                            "that sends a goal and heartbeats like a skill; the child is killed while the hand\n"
                            "moves, and the time to a still hand/state is taken. Baseline: an explicit stop.\n\n"
                            "  ksyn bench watchdog --trials 20 --hand inspire --json"),
    CommandSpec(path=("bench", "pcd"), help="PCD reading speed: liblzf vs the pure-Python LZF decoder",
                configure=_configure_pcd, run=_run_pcd,
                description="Reading PCD files with the compiled LZF decoder against the pure-Python one (goal: a "
                            "640x480 binary_compressed frame in <= 30 ms).",
                examples=("ksyn bench pcd --json", "ksyn bench pcd ../shared/data/mosd/learn0.pcd --check")),
]
