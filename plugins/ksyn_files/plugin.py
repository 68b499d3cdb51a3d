"""Sensors that replay recorded point clouds: `file` (a PCD/PLY file or a folder of them).

Registered under the entry point `files` of group `ksyn`. Example cell snippet:

    sensor:
      plugin: file
      params: {path: ../shared/data/mosd, rate_hz: 5}
"""

from __future__ import annotations

from ksyn_runtime import hookimpl
from ksyn_runtime.hookspecs import BackendSpec, lazy


@hookimpl
def ksyn_backends():
    return [
        BackendSpec(kind="sensor", name="file", factory=lazy("ksyn_files.sensor:FileSensor"),
                    description="replays a PCD/PLY file or a folder of them, looping"),
    ]
