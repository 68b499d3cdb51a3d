"""The Intel RealSense D435 as a ksyn sensor (`realsense`), through pyrealsense2.

Registered under the entry point `realsense` of group `ksyn`. pyrealsense2 is an optional
extra (`pip install 'ksyn[realsense]'`); it is imported only when the backend is built, so a
machine without it lists the backend and gets a clear message when a cell selects it.
"""

from __future__ import annotations

from ksyn_runtime import hookimpl
from ksyn_runtime.hookspecs import BackendSpec, lazy


@hookimpl
def ksyn_backends():
    return [
        BackendSpec(kind="sensor", name="realsense", factory=lazy("ksyn_realsense.camera:RealSenseCamera"),
                    description="Intel RealSense D435 RGB-D camera via pyrealsense2 (extra [realsense])"),
    ]
