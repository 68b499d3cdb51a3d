"""The recorder benchmark (`ksyn bench recorder`, a command of the sim plugin): log size and CPU share.

The same sample stream (`cell_stream`: the sim cell's rates, 1 Hz clouds the caller renders, 100 Hz
hand states, 50 Hz arm states and tree snapshots; or `log_stream`: every sample of a recorded run)
is written, in this process, by

* `old`: today's format before foxglove-sdk, every sample's codec bytes on a schemaless
  `ksyn-codec` channel with mcap's Python writer (zstd, 64 KiB chunks, the same flushing). The old
  recorder wrote its JSON views on top of that, so its real size and CPU were higher still;
* `new`: `Recorder` (foxglove-sdk, schema'd channels, views, no duplicate), fed through
  `Recorder.write`, which flushes every 0.25 s of stream time as `old` does.

CPU is the process CPU time (all threads) spent from the first sample to the closed file, divided
by the stream's duration: the share of one core the recorder needs to keep up.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime import codec
from ksyn_runtime.bench.timing import CpuStopwatch
from ksyn_runtime.messages import ArmState, HandState, Pose
from ksyn_runtime.recording import Recorder

Sample = tuple[str, bytes, int]


def cell_stream(seconds: float, frame: Callable[[int], Any], cell: str = "sim") -> list[Sample]:
    """A `seconds`-long stream at the sim cell's default rates, as (key, codec bytes, log time ns).

    `frame(k)` gives the k-th cloud (1 Hz); hand states, arm states and tree snapshots are made here.
    """
    t0 = 1_800_000_000 * 10**9
    out: list[Sample] = []
    names = ("little", "ring", "middle", "index", "thumb_bend", "thumb_rotation")
    for k in range(int(seconds * 1.0)):
        cloud = frame(k)
        cloud.stamp_s, cloud.seq = float(k), k
        out.append((f"ksyn/{cell}/sensor/cloud", codec.encode(cloud), t0 + k * 10**9))
    for k in range(int(seconds * 100)):
        s = k / 100
        q = 1.5 + 1.2 * np.cos(np.full(6, s) + np.arange(6) * 0.1)
        st = HandState(stamp_s=s, position_rad=q, target_rad=q + 0.01, force_n=np.abs(np.sin(q)) * 2,
                       current_a=0.05 + 0.1 * np.abs(np.sin(q)), finger_status=["moving"] * 6, goal_id="grasp-1",
                       goal_status="active", grip_force_n=2.38 + 0.1 * np.sin(s), synergy=np.array([np.sin(s), 0.2]),
                       joint_names=names)
        out.append((f"ksyn/{cell}/hand/state", codec.encode(st), t0 + int(s * 1e9) + 3_000_000))
    for k in range(int(seconds * 50)):
        s = k / 50
        arm = ArmState(stamp_s=s, pose=Pose(position_m=np.array([0.4 + 0.05 * np.sin(s), 0.0, 0.2])),
                       goal_id="carry", goal_status="active")
        out.append((f"ksyn/{cell}/arm/state", codec.encode(arm), t0 + int(s * 1e9) + 7_000_000))
        tree = {"tick": k, "stamp_s": s, "status": "RUNNING", "root": {
            "name": "mount_bulb", "type": "Sequence", "status": "RUNNING", "children": [
                {"name": n, "type": "Skill", "status": "SUCCESS" if i < k % 6 else "INVALID", "feedback": {}}
                for i, n in enumerate(("detect_bulb", "plan_grasp", "reach", "grasp", "carry", "mount"))]},
            "blackboard": {"label": "bulb", "grip_force_n": 2.38}}
        out.append((f"ksyn/{cell}/tree", codec.encode(tree), t0 + int(s * 1e9) + 9_000_000))
    out.sort(key=lambda x: x[2])
    return out


def log_stream(path: str | Path) -> list[Sample]:
    """Every bus sample of a recorded run, re-encoded, with its log time."""
    from ksyn_runtime.recording import iter_bus

    return [(s.key, codec.encode(s.value), s.log_time_ns) for s in iter_bus(path)]


class OldWriter:
    """The pre-SDK log's core: each sample's codec bytes on a schemaless `ksyn-codec` channel."""

    def __init__(self, path: Path, flush_interval_ns: int = 250_000_000) -> None:
        from mcap.writer import CompressionType, Writer

        self._f = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._w = Writer(self._f, chunk_size=64 * 1024, compression=CompressionType.ZSTD)
        self._w.start(profile="", library="ksyn-old")
        self._channels: dict[str, int] = {}
        self._last_flush = 0
        self._every = flush_interval_ns

    def record(self, key: str, data: bytes, t_ns: int) -> None:
        cid = self._channels.get(key)
        if cid is None:
            cid = self._channels[key] = self._w.register_channel(topic=key, message_encoding="ksyn-codec", schema_id=0)
        self._w.add_message(channel_id=cid, log_time=t_ns, publish_time=t_ns, data=data)
        if t_ns - self._last_flush >= self._every:
            self._w.flush()
            self._last_flush = t_ns

    def close(self) -> None:
        self._w.finish()
        self._f.close()


def _measure(make: Callable[[Path], Any], stream: list[Sample], duration_s: float, folder: Path,
             name: str) -> dict[str, float]:
    path = folder / f"{name}.mcap"
    with CpuStopwatch() as sw:
        writer = make(path)
        put = writer.write if isinstance(writer, Recorder) else writer.record     # both write in this thread
        for key, data, t_ns in stream:
            put(key, data, t_ns)
        writer.close()
    cpu, wall = sw.cpu_s, sw.s
    size = path.stat().st_size
    return {"bytes": size, "mb_per_s": size / 1e6 / duration_s, "cpu_s": cpu, "cpu_share": cpu / duration_s,
            "wall_s": wall}


def run(stream: list[Sample], cell: Any = None, rounds: int = 2) -> dict[str, Any]:
    """Both writers on the same stream, `rounds` times interleaved; the medians and their ratios."""
    from ksyn_runtime.cellconfig import load_cell

    if not stream:
        raise ValueError("the stream is empty")
    duration_s = max((stream[-1][2] - stream[0][2]) / 1e9, 1e-3)
    if cell is None:                   # the default sim cell (its recording settings), named as the stream
        import dataclasses

        cell = dataclasses.replace(load_cell(), name=stream[0][0].split("/")[1])
    results: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
    with tempfile.TemporaryDirectory(prefix="ksyn-bench-recorder-") as tmp:
        folder = Path(tmp)
        for r in range(max(1, rounds)):
            for name in (("old", "new") if r % 2 == 0 else ("new", "old")):
                make = OldWriter if name == "old" else (lambda p: Recorder(p, cell))
                results[name].append(_measure(make, stream, duration_s, folder, name))
                os.remove(folder / f"{name}.mcap")

    def med(name: str, k: str) -> float:
        return float(np.median([x[k] for x in results[name]]))

    doc: dict[str, Any] = {"stream_s": round(duration_s, 3), "samples": len(stream),
                           "stream_mb_per_s": round(sum(len(d) for _, d, _ in stream) / 1e6 / duration_s, 3)}
    for name in ("old", "new"):
        doc[name] = {"mb_per_s": round(med(name, "mb_per_s"), 4), "cpu_share": round(med(name, "cpu_share"), 4),
                     "bytes": int(med(name, "bytes"))}
    doc["size_ratio"] = round(doc["new"]["mb_per_s"] / doc["old"]["mb_per_s"], 4)
    doc["cpu_ratio"] = round(med("new", "cpu_s") / max(med("old", "cpu_s"), 1e-9), 3)
    doc["goals"] = {"size_le_1_mb_s": doc["new"]["mb_per_s"] <= 1.0, "cpu_le_5_percent": doc["new"]["cpu_share"] <= 0.05}
    return doc
