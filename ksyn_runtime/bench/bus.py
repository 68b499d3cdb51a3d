"""Bus benchmark (`ksyn bench bus`): bus costs against baselines run in the same process, as ratios.

- codec: encode + decode of a 640x480 cloud with colours vs copying its two arrays (memcpy);
- query: a detect-sized query round trip on the in-process zenoh session (a queryable answering
  from a worker thread, as the nodes do) vs the same hand-off through a Python queue and thread.
"""

from __future__ import annotations

import queue
import threading
from typing import Any

import numpy as np

from ksyn_runtime.bench.timing import median_s


def run_bus_bench(repeat: int = 50) -> dict[str, Any]:
    """Measure both cases; the result's keys are those `ksyn bench bus --json` prints."""
    from ksyn_runtime import codec
    from ksyn_runtime.bus import acquire_session, release_session
    from ksyn_runtime.bus.clients import query
    from ksyn_runtime.messages import Cloud

    rng = np.random.default_rng(0)
    cloud = Cloud(points=rng.normal(size=(307200, 3)).astype(np.float32),
                  colors=rng.integers(0, 255, (307200, 3), dtype=np.uint8), width=640, height=480)
    t_codec = median_s(lambda: codec.decode(codec.encode(cloud)), repeat)
    t_copy = median_s(lambda: (cloud.points.copy(), cloud.colors.copy()), repeat)

    jobs: queue.Queue = queue.Queue()

    def worker() -> None:
        while (job := jobs.get()) is not None:
            job()

    th = threading.Thread(target=worker, daemon=True)
    th.start()
    request = {"label": "bulb", "timeout_s": 1.0}

    def via_queue() -> None:
        done = threading.Event()
        jobs.put(lambda: (codec.encode(codec.decode(codec.encode(request))), done.set()))
        done.wait()

    session = acquire_session({})
    try:
        ke = "ksyn/bench/perception/detect"

        def answer(q) -> None:
            q.reply(q.key_expr, codec.encode(codec.decode(q.payload.to_bytes())))
            q.drop()

        qa = session.declare_queryable(ke, lambda q: jobs.put(lambda: answer(q)))
        query(session, ke, request, dict, 2.0).result()          # warm up
        t_query = median_s(lambda: query(session, ke, request, dict, 2.0).result(), repeat)
        t_queue = median_s(via_queue, repeat)
        qa.undeclare()
    finally:
        jobs.put(None)
        release_session()
    return {"repeat": repeat,
            "codec_cloud_ms": t_codec * 1e3, "memcpy_cloud_ms": t_copy * 1e3, "codec_ratio": t_codec / t_copy,
            "query_rtt_us": t_query * 1e6, "queue_rtt_us": t_queue * 1e6, "query_ratio": t_query / t_queue}
