"""Sensor backend `realsense`: organized, coloured point clouds from an Intel RealSense D435.

`connect()` starts a pyrealsense2 pipeline with a depth (z16) and a colour (rgb8) stream of the
same size and rate, and aligns depth to colour (`rs.align`), so each pixel's depth and colour
belong together and the cloud is in the colour camera's optical frame (x right, y down, z forward).
`read()` waits for the next frame set and deprojects every pixel with the colour intrinsics:
`x = (u - ppx) / fx · z`, `y = (v - ppy) / fy · z`, `z = depth · depth_scale` (metres); the
D435's colour stream reports no lens distortion, so the pinhole model is exact. Pixels without
depth (0) and beyond `max_range_m` are NaN, as in the simulated camera.

Parameters: `serial` (pick one camera; default the first found), `width`/`height` (640×480),
`fps` (30), `max_range_m` (3.0). Example cell snippet:

    sensor:
      plugin: realsense
      params: {serial: "123456789012", fps: 15}
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from ksyn_runtime.errors import DeviceNotConnectedError, HardwareError, PluginError
from ksyn_runtime.messages import Cloud

INSTALL_HINT = "pip install 'ksyn[realsense]'"


def import_pyrealsense2():
    """The pyrealsense2 module, or a PluginError that says how to install it."""
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise PluginError(f"sensor realsense needs pyrealsense2, which is not installed ({exc}); "
                          f"install it with: {INSTALL_HINT}", "realsense") from None
    return rs


def deproject(depth_m: np.ndarray, fx: float, fy: float, ppx: float, ppy: float) -> np.ndarray:
    """Points (h·w, 3) in metres of a depth image (h, w) in metres; NaN where the depth is not > 0."""
    h, w = depth_m.shape
    z = np.where(depth_m > 0, depth_m, np.nan).astype(np.float32)
    u = (np.arange(w, dtype=np.float32) - ppx) / fx
    v = (np.arange(h, dtype=np.float32) - ppy) / fy
    return np.stack([z * u[None, :], z * v[:, None], z], axis=-1).reshape(-1, 3)


class RealSenseCamera:
    """A D435 over USB; construction checks that pyrealsense2 is there, `connect()` opens the camera."""

    def __init__(self, serial: str | None = None, width: int = 640, height: int = 480, fps: int = 30,
                 max_range_m: float = 3.0, *, clock: Any = None, cell: Any = None) -> None:
        from ksyn_runtime.clock import WallClock

        self.rs = import_pyrealsense2()
        self.serial = None if serial is None else str(serial)
        self.width, self.height, self.fps = int(width), int(height), int(fps)
        self.max_range_m = float(max_range_m)
        self.clock = clock or WallClock()
        self._pipeline = None
        self._align = None
        self._depth_scale = 0.001
        self._seq = 0
        self._lock = threading.Lock()

    def _pick_device(self) -> str:
        devices = list(self.rs.context().query_devices())
        serials = [d.get_info(self.rs.camera_info.serial_number) for d in devices]
        if not serials:
            raise HardwareError("sensor realsense: no RealSense camera found; check that it is plugged into a "
                                "USB 3 port and that 'rs-enumerate-devices' lists it")
        if self.serial is None:
            return serials[0]
        if self.serial not in serials:
            raise HardwareError(f"sensor realsense: no camera with serial {self.serial}; found: {', '.join(serials)}")
        return self.serial

    def connect(self) -> None:
        if self._pipeline is not None:
            return
        rs = self.rs
        serial = self._pick_device()
        config = rs.config()
        config.enable_device(serial)
        config.enable_stream(rs.stream.depth, self.width, self.height, rs.format.z16, self.fps)
        config.enable_stream(rs.stream.color, self.width, self.height, rs.format.rgb8, self.fps)
        pipeline = rs.pipeline()
        try:
            profile = pipeline.start(config)
        except RuntimeError as exc:
            raise HardwareError(f"sensor realsense: camera {serial} did not start "
                                f"{self.width}x{self.height} at {self.fps} fps: {exc}") from exc
        self._depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        self._align = rs.align(rs.stream.color)
        self._pipeline = pipeline
        self.serial = serial

    def disconnect(self) -> None:
        pipeline, self._pipeline = self._pipeline, None
        if pipeline is not None:
            try:
                pipeline.stop()
            except RuntimeError:
                pass

    def read(self, timeout_s: float = 1.0) -> Cloud | None:
        with self._lock:
            if self._pipeline is None:
                raise DeviceNotConnectedError("sensor realsense: call connect() first")
            try:
                frames = self._pipeline.wait_for_frames(int(max(timeout_s, 0.001) * 1000))
            except RuntimeError:        # pyrealsense2 raises RuntimeError on timeout
                return None
            aligned = self._align.process(frames)
            depth, color = aligned.get_depth_frame(), aligned.get_color_frame()
            if not depth or not color:
                return None
            intr = color.profile.as_video_stream_profile().intrinsics
            depth_m = np.asanyarray(depth.get_data()).astype(np.float32) * self._depth_scale
            depth_m[depth_m > self.max_range_m] = 0.0
            points = deproject(depth_m, intr.fx, intr.fy, intr.ppx, intr.ppy)
            colors = np.asanyarray(color.get_data()).reshape(-1, 3).astype(np.uint8, copy=True)
            h, w = depth_m.shape
            cloud = Cloud(points=points, colors=colors, frame_id="camera", stamp_s=self.clock.now(),
                          width=w, height=h, seq=self._seq)
            self._seq += 1
            return cloud
