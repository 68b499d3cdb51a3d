"""PCD reading speed (`ksyn bench pcd`): liblzf against the pure-Python LZF decoder, same run.

For each file (default: a synthetic 640x480 organized `binary_compressed` frame written to a
temporary folder, like a depth camera's: a table plane with boxes on it, depth quantized to 1 mm,
a third of the pixels NaN, colour and a label field) the figure is the median wall time of
`read_pcd` with the compiled decoder, and the baseline is the same call with the pure-Python
decoder, interleaved in rounds (`ksyn_runtime.bench.timing.interleaved`) so that load from other
processes hits both alike. Both results
are compared array by array (`same_arrays`). Goal (issue 8): a 640x480 frame in <= 30 ms.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime.bench.timing import interleaved
from ksyn_runtime.messages import Cloud
from ksyn_runtime.perception.io import LZF_DECODER, read_pcd, write_pcd

GOAL_MS = 30.0


def synthetic_frame(width: int = 640, height: int = 480, seed: int = 0) -> tuple[Cloud, dict[str, np.ndarray]]:
    """A camera-like organized cloud: table plane, three boxes, NaN holes, rgb and label."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    fx = fy = 525.0
    depth = 0.9 + 0.4 * (v / height)                        # a plane seen at an angle
    label = np.zeros((height, width), dtype=np.uint32)
    for k, (u0, v0, w, h, d) in enumerate([(150, 200, 80, 90, 0.08), (330, 240, 60, 120, 0.12),
                                           (470, 180, 90, 70, 0.05)], start=1):
        box = (u >= u0) & (u < u0 + w) & (v >= v0) & (v < v0 + h)
        depth = np.where(box, depth - d, depth)
        label[box] = k
    depth = np.round(depth + rng.normal(scale=0.001, size=depth.shape), 3)   # 1 mm steps
    invalid = (rng.random(depth.shape) < 0.05) | (v < height // 4)          # sensor holes, far wall
    x = (u - width / 2) * depth / fx
    y = (v - height / 2) * depth / fy
    points = np.stack([x, y, depth], axis=-1).reshape(-1, 3).astype(np.float32)
    points[invalid.reshape(-1)] = np.nan
    label = np.where(invalid, 0, label).reshape(-1)
    colors = np.clip(np.stack([60 + 40 * label, 90 + 0 * label, 120 + 20 * label], axis=-1), 0, 255)
    colors = colors.reshape(-1, 3).astype(np.uint8)
    return Cloud(points=points, colors=colors, width=width, height=height), {"label": label}


def _same(a: tuple[Cloud, dict[str, np.ndarray]], b: tuple[Cloud, dict[str, np.ndarray]]) -> bool:
    (ca, fa), (cb, fb) = a, b
    same_colors = (ca.colors is None and cb.colors is None) or (
        ca.colors is not None and cb.colors is not None and np.array_equal(ca.colors, cb.colors))
    return (np.array_equal(ca.points, cb.points, equal_nan=True) and same_colors
            and (ca.width, ca.height) == (cb.width, cb.height) and fa.keys() == fb.keys()
            and all(np.array_equal(fa[k], fb[k]) and fa[k].dtype == fb[k].dtype for k in fa))


def bench_file(path: str | Path, repeat: int = 15, baseline_repeat: int = 3) -> dict[str, Any]:
    """Median ms of `read_pcd(path)` with liblzf and with the pure-Python decoder (the baseline)."""
    run = interleaved(lambda: read_pcd(path), lambda: read_pcd(path, lzf_decoder="python"),
                      repeat, baseline_repeat, warmup=1)
    fast, slow = run.a_results[-1], run.b_result
    read_ms = statistics.median(run.a_s) * 1e3
    baseline_ms = statistics.median(run.b_s) * 1e3
    with open(path, "rb") as f:             # read_pcd has checked it is a regular file
        head = f.read(2048)
    data = next((ln.split()[1].decode() for ln in head.splitlines() if ln.startswith(b"DATA ")), "?")
    cloud = fast[0]
    return {"file": str(path), "points": int(len(cloud.points)), "shape": [cloud.width, cloud.height],
            "data": data, "read_ms": round(read_ms, 3), "baseline_ms": round(baseline_ms, 3),
            "speedup": round(baseline_ms / read_ms, 1) if read_ms > 0 else None,
            "same_arrays": _same(fast, slow)}


def run_pcd_bench(files: list[str] | None = None, repeat: int = 15, baseline_repeat: int = 3) -> dict[str, Any]:
    """The bench over `files`, or over the synthetic 640x480 `binary_compressed` frame."""
    results = []
    with tempfile.TemporaryDirectory(prefix="ksyn-bench-pcd-") as tmp:
        if not files:
            path = Path(tmp) / "synthetic_640x480.pcd"
            cloud, fields = synthetic_frame()
            write_pcd(path, cloud, fields, data="binary_compressed")
            files = [str(path)]
        for f in files:
            results.append(bench_file(f, repeat, baseline_repeat))
    frames = [r for r in results if r["shape"] == [640, 480] and r["data"] == "binary_compressed"]
    return {"decoder": LZF_DECODER, "goal_ms": GOAL_MS, "files": results,
            "within_goal": all(r["read_ms"] <= GOAL_MS for r in frames) if frames else None}


def format_report(result: dict[str, Any]) -> str:
    """The bench as text lines."""
    lines = [f"LZF decoder: {result['decoder']}; goal: a 640x480 binary_compressed frame in "
             f"<= {result['goal_ms']:g} ms"]
    for r in result["files"]:
        lines.append(f"  {Path(r['file']).name}: {r['points']} points ({r['data']}), read {r['read_ms']:.1f} ms, "
                     f"pure-Python LZF {r['baseline_ms']:.1f} ms ({r['speedup']}x), same arrays: "
                     f"{'yes' if r['same_arrays'] else 'NO'}")
    if result["within_goal"] is not None:
        lines.append(f"within goal: {'yes' if result['within_goal'] else 'no'}")
    return "\n".join(lines)
