"""Sensors: the file sensor replays a folder in a loop; realsense says what is missing."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from ksyn_runtime.clock import ManualClock
from ksyn_runtime.errors import DeviceNotConnectedError, HardwareError, PluginError, UserInputError
from ksyn_runtime.messages import Cloud
from ksyn_runtime.perception.io import write_pcd
from ksyn_runtime.registry import get_plugin_manager


def _cloud(n: int, offset: float) -> Cloud:
    pts = np.arange(n * 3, dtype=np.float32).reshape(n, 3) * 0.01 + offset
    return Cloud(points=pts, colors=np.full((n, 3), 7, np.uint8))


@pytest.fixture
def folder(tmp_path):
    for name, n in (("b.pcd", 20), ("a.pcd", 10), ("c.pcd", 30)):
        write_pcd(tmp_path / name, _cloud(n, float(n)))
    (tmp_path / "notes.txt").write_text("not a cloud")
    return tmp_path


def _file_sensor(**params):
    from ksyn_files import plugin

    registry = get_plugin_manager(extra_plugins=[("files", plugin)], autoload=False)
    return registry.create("sensor", "file", **params)


def test_file_sensor_loops_a_folder_in_name_order(folder):
    clock = ManualClock()
    sensor = _file_sensor(path=str(folder), rate_hz=4, clock=clock)
    with pytest.raises(DeviceNotConnectedError, match="connect"):
        sensor.read()
    sensor.connect()
    frames = [sensor.read() for _ in range(7)]
    assert [len(f.points) for f in frames] == [10, 20, 30, 10, 20, 30, 10]
    assert [f.seq for f in frames] == list(range(7))
    np.testing.assert_allclose(np.diff([f.stamp_s for f in frames]), 0.25)
    np.testing.assert_allclose(frames[3].points, frames[0].points)
    frames[3].points[:] = 0                           # a consumer's change does not leak into the loop
    assert sensor.read().points.any() and sensor.read().points.any() and sensor.read().points[0, 0] == 10.0
    assert sensor.read(timeout_s=0.0) is None         # not due yet at 4 Hz
    sensor.disconnect()


def test_file_sensor_without_loop_stops_after_the_last_file(folder):
    sensor = _file_sensor(path=str(folder / "b.pcd"), loop=False, clock=ManualClock())
    sensor.connect()
    first = sensor.read()
    assert len(first.points) == 20 and first.colors[0].tolist() == [7, 7, 7]
    assert sensor.read() is None and sensor.read() is None


def test_file_sensor_bad_paths_name_the_problem(tmp_path):
    with pytest.raises(UserInputError, match="no such file or folder"):
        _file_sensor(path=str(tmp_path / "missing"))
    with pytest.raises(UserInputError, match="holds no .pcd or .ply file"):
        _file_sensor(path=str(tmp_path))
    (tmp_path / "x.xyz").write_text("1 2 3\n")
    with pytest.raises(UserInputError, match="unknown point-cloud format '.xyz'"):
        _file_sensor(path=str(tmp_path / "x.xyz"))
    with pytest.raises(UserInputError, match="rate_hz must be a positive number"):
        _file_sensor(path=str(tmp_path / "x.xyz"), rate_hz=0)


def test_file_sensor_corrupt_file_fails_at_connect_with_its_name(folder):
    bad = folder / "d.pcd"
    good = (folder / "a.pcd").read_bytes()
    bad.write_bytes(good[: len(good) - 50])           # truncated data
    sensor = _file_sensor(path=str(folder))
    with pytest.raises(UserInputError) as info:
        sensor.connect()
    assert "d.pcd" in str(info.value)


def test_realsense_missing_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)     # import fails as if not installed
    from ksyn_realsense import plugin

    registry = get_plugin_manager(extra_plugins=[("realsense", plugin)], autoload=False)
    with pytest.raises(PluginError, match=r"pyrealsense2, which is not installed.*pip install 'ksyn\[realsense\]'"):
        registry.create("sensor", "realsense")


def _fake_rs(serials: list[str]) -> types.ModuleType:
    rs = types.ModuleType("pyrealsense2")

    class Device:
        def __init__(self, serial):
            self.serial = serial

        def get_info(self, _what):
            return self.serial

    class Context:
        def query_devices(self):
            return [Device(s) for s in serials]

    rs.context = Context
    rs.camera_info = types.SimpleNamespace(serial_number="serial_number")
    return rs


def test_realsense_without_a_camera_says_so(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", _fake_rs([]))
    from ksyn_realsense.camera import RealSenseCamera

    cam = RealSenseCamera()                            # construction touches no hardware
    with pytest.raises(HardwareError, match="no RealSense camera found.*rs-enumerate-devices"):
        cam.connect()
    with pytest.raises(DeviceNotConnectedError):
        cam.read()
    cam.disconnect()                                   # safe when never connected
    monkeypatch.setitem(sys.modules, "pyrealsense2", _fake_rs(["111", "222"]))
    with pytest.raises(HardwareError, match="no camera with serial 333; found: 111, 222"):
        RealSenseCamera(serial="333").connect()


def test_realsense_deprojection_matches_the_pinhole():
    from ksyn_realsense.camera import deproject

    depth = np.zeros((4, 6), np.float32)
    depth[2, 5] = 0.8
    pts = deproject(depth, fx=600.0, fy=610.0, ppx=3.0, ppy=1.5)
    assert pts.shape == (24, 3) and np.isnan(pts[0]).all()
    np.testing.assert_allclose(pts[2 * 6 + 5], [(5 - 3.0) / 600 * 0.8, (2 - 1.5) / 610 * 0.8, 0.8], rtol=1e-6)
