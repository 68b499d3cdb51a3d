"""The simulated D435: intrinsics, organized frames, z² depth noise, invalid pixels, scenes."""

from __future__ import annotations

import numpy as np
import pytest
from ksyn_sim.camera import (
    LABEL_TABLE,
    RANGE_M,
    SceneRenderer,
    SimCamera,
    intrinsics,
    render_labelled,
    render_scene,
)
from ksyn_sim.models import object_mesh
from ksyn_sim.scene import DEFAULT_CAM2BASE, cam2base_look_at, load_scene, make_scene, scene_names
from ksyn_sim.shapes import bounds_m

from ksyn_runtime.clock import ManualClock
from ksyn_runtime.errors import DeviceNotConnectedError, UserInputError
from ksyn_runtime.objects import OBJECTS, get_object


def _project(scene: dict, xyz_base: np.ndarray) -> tuple[int, int]:
    T = np.asarray(scene["cam2base"])
    cam = T[:3, :3].T @ (np.asarray(xyz_base) - T[:3, 3])
    uvw = intrinsics() @ cam
    return int(round(uvw[0] / uvw[2])), int(round(uvw[1] / uvw[2]))


def test_d435_intrinsics_and_scaling():
    np.testing.assert_allclose(intrinsics(), [[615.0, 0, 320.0], [0, 615.0, 240.0], [0, 0, 1]])
    np.testing.assert_allclose(intrinsics(320, 240), [[307.5, 0, 160.0], [0, 307.5, 120.0], [0, 0, 1]])


def test_frame_is_organized_and_reprojects_onto_its_pixels():
    cloud = render_scene("bench_5_objects", seed=3)
    assert (cloud.width, cloud.height) == (640, 480)
    assert cloud.points.shape == (640 * 480, 3) and cloud.points.dtype == np.float32
    assert cloud.colors.shape == (640 * 480, 3) and cloud.colors.dtype == np.uint8
    assert cloud.frame_id == "camera"
    finite = np.isfinite(cloud.points).all(axis=1)
    assert 0.5 < finite.mean() < 0.95          # table and objects valid; sky, shadows and edges NaN
    assert np.isnan(cloud.points[~finite]).all()
    idx = np.flatnonzero(finite)
    u, v = idx % 640, idx // 640
    p = cloud.points[idx].astype(np.float64)
    np.testing.assert_allclose(615.0 * p[:, 0] / p[:, 2] + 320.0, u, atol=2e-3)
    np.testing.assert_allclose(615.0 * p[:, 1] / p[:, 2] + 240.0, v, atol=2e-3)


def test_depth_noise_grows_with_z_squared():
    scene = make_scene([])                      # the bare table spans depths 0.56 .. 1.07 m
    r = SceneRenderer(scene)
    z_true = r.static["z"]
    rng = np.random.default_rng(0)
    resid = np.concatenate([r.frame(rng)[0].points[:, 2] - z_true for _ in range(3)])
    zz = np.tile(z_true, 3)
    ok = np.isfinite(resid)
    sigmas = []
    for lo, hi in [(0.60, 0.65), (0.95, 1.00)]:
        sel = ok & (zz >= lo) & (zz < hi)
        sigmas.append((np.std(resid[sel]), np.mean(zz[sel])))
    (s_near, z_near), (s_far, z_far) = sigmas
    assert s_near == pytest.approx(0.0015 * z_near**2, rel=0.05)
    assert s_far == pytest.approx(0.0015 * z_far**2, rel=0.05)
    assert s_far / s_near == pytest.approx((z_far / z_near) ** 2, rel=0.08)


def test_nothing_beyond_the_d435_range():
    far = make_scene([{"name": "cube", "x": 0.45, "y": 0.0}],
                     cam2base=cam2base_look_at(np.array([0.45, 0.01, 3.3]), np.array([0.45, 0.0, 0.0])))
    cloud, labels = render_labelled(far, width=160, height=120)
    assert not np.isfinite(cloud.points).any()          # the table is 3.3 m away, the cube top 3.25 m
    assert (labels == -1).all()
    # looking straight down from 2.98 m at a wide table: noise pushes some depths past 3 m
    edge = make_scene([], table={"size_m": (4.0, 4.0)},
                      cam2base=cam2base_look_at(np.array([0.45, 0.01, 2.98]), np.array([0.45, 0.0, 0.0])))
    z = render_scene(edge, width=160, height=120).points[:, 2]
    assert 0.9 < np.isfinite(z).mean() < 0.995 and np.nanmax(z) <= RANGE_M[1]


def test_object_visible_where_expected():
    scene = load_scene("bench_5_objects")
    can = next(o for o in scene["objects"] if o["name"] == "coke_can")
    index = scene["objects"].index(can) + 1
    h = get_object("coke_can").height_m
    u, v = _project(scene, np.array([can["x"], can["y"], 0.75 * h]))
    cloud, labels = render_labelled(scene, seed=1)
    lab = labels.reshape(480, 640)
    patch = lab[v - 3:v + 4, u - 3:u + 4]
    assert (patch == index).mean() > 0.9
    rgb = cloud.colors.reshape(480, 640, 3)[v - 3:v + 4, u - 3:u + 4].reshape(-1, 3).astype(int)
    assert (rgb[:, 0] > 2 * rgb[:, 1]).all() and (rgb[:, 0] > 2 * rgb[:, 2]).all()   # a red can
    # its points lie on the can's surface: 33 mm from its axis (base frame)
    pts = cloud.points.reshape(480, 640, 3)[v - 3:v + 4, u - 3:u + 4].reshape(-1, 3).astype(np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    base = pts @ scene["cam2base"][:3, :3].T + scene["cam2base"][:3, 3]
    radial = np.hypot(base[:, 0] - can["x"], base[:, 1] - can["y"])
    np.testing.assert_allclose(radial, 0.033, atol=0.006)


def test_depth_edges_and_stereo_shadows_are_invalid():
    scene = load_scene("bench_5_objects")
    r = SceneRenderer(scene)
    cloud, labels = r.frame(np.random.default_rng(0))
    hit = r.static["labels"].reshape(480, 640)
    valid = np.isfinite(cloud.points[:, 2]).reshape(480, 640)
    # table pixels right next to an object (object 1 = coke can) are often invalid, elsewhere never
    obj = hit == 1
    ring = np.zeros_like(obj)
    ring[:, 1:] |= obj[:, :-1]
    ring[:, :-1] |= obj[:, 1:]
    ring &= hit == LABEL_TABLE
    assert (~valid[ring]).mean() > 0.5
    far_from_objects = hit[300:, :] == LABEL_TABLE
    assert valid[300:, :][far_from_objects].mean() > 0.99


def test_sim_camera_paces_frames_and_adds_fresh_noise():
    cam = SimCamera(scene="mount_bulb", rate_hz=10, seed=4, width=160, height=120, clock=ManualClock())
    with pytest.raises(DeviceNotConnectedError, match="connect"):
        cam.read()
    cam.connect()
    a, b = cam.read(), cam.read()
    assert (a.seq, b.seq) == (0, 1)
    assert b.stamp_s - a.stamp_s == pytest.approx(0.1, abs=1e-6)
    both = np.isfinite(a.points[:, 2]) & np.isfinite(b.points[:, 2])
    assert both.mean() > 0.5
    assert not np.array_equal(a.points[both], b.points[both])
    assert np.abs(a.points[both, 2] - b.points[both, 2]).max() < 0.02
    assert cam.read(timeout_s=0.0) is None        # the next frame is not due yet
    cam.disconnect()


def test_shipped_scenes_hold_their_task_objects():
    assert {"mount_bulb", "squeeze_lemon", "spray_cleanser", "empty_table", "bench_5_objects"} <= set(scene_names())
    names = {n: [o["name"] for o in load_scene(n)["objects"]] for n in scene_names()}
    assert {"bulb", "socket"} <= set(names["mount_bulb"]) and len(names["mount_bulb"]) >= 3
    assert {"lemon", "glass"} <= set(names["squeeze_lemon"])
    assert {"spray", "board"} <= set(names["spray_cleanser"])
    assert not {"bulb", "lemon", "spray"} & set(names["empty_table"]) and names["empty_table"]
    assert len(names["bench_5_objects"]) == 5
    np.testing.assert_allclose(load_scene("mount_bulb")["cam2base"], DEFAULT_CAM2BASE, atol=1e-12)


@pytest.mark.parametrize("text, message, line", [
    ("camera: {position_m: [1, 0, 0.5], look_at_m: [0, 0, 0]}\ntable: {size_m: [1, 1]}\n"
     "objects:\n  - name: lamp\n    position_m: [0, 0]\n", "unknown object 'lamp'", 4),
    ("camera: {position_m: [1, 0, 0.5], look_at_m: [0, 0, 0]}\ntable: {size_m: [1, 1]}\n"
     "objects:\n  - name: cube\n    position_m: [2.0, 0]\n", "off the table", 5),
    ("camera: {position_m: [1, 0, 0.5], look_at_m: [0, 0, 0]}\ntable: {size_m: [1, -1]}\n",
     "table.size_m must be positive", 2),
    ("camera: {position_m: [1, 0], look_at_m: [0, 0, 0]}\ntable: {size_m: [1, 1]}\n",
     "camera.position_m must be a list of 3 numbers", 1),
    ("camera: {position_m: [1, 0, 0.5], look_at_m: [0, 0, 0], fov: 3}\ntable: {size_m: [1, 1]}\n",
     "camera: unknown key 'fov'", 1),
    ("camera: {position_m: [1, 0, 0.5], look_at_m: [0, 0, 0]}\n", "missing key 'table'", 1),
    ("camera: [1, 2\n", "not valid YAML", 2),
])
def test_bad_scene_files_name_file_and_line(tmp_path, text, message, line):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(UserInputError, match=message) as info:
        load_scene(path)
    assert info.value.path == str(path) and info.value.line == line


def test_unknown_scene_name_lists_the_shipped_ones():
    with pytest.raises(UserInputError, match="unknown scene 'kitchen'; shipped scenes: bench_5_objects"):
        load_scene("kitchen")


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_meshes_fill_the_object_table_bounds(name):
    mesh = object_mesh(name)
    lo, hi = bounds_m(name)
    np.testing.assert_allclose(mesh.get_min_bound(), lo, atol=2e-4)
    np.testing.assert_allclose(mesh.get_max_bound(), hi, atol=2e-4)
    assert mesh.has_vertex_colors()
    turned = object_mesh(name, x=0.5, y=-0.1, yaw_rad=np.pi / 2, z0=0.7)
    np.testing.assert_allclose(turned.get_min_bound()[2], 0.7 + lo[2], atol=2e-4)
    np.testing.assert_allclose(np.asarray(turned.get_axis_aligned_bounding_box().get_extent())[[1, 0, 2]],
                               hi - lo, atol=2e-4)


def test_sim_camera_from_the_registry_checks_its_scene():
    from ksyn_sim import plugin

    from ksyn_runtime.registry import get_plugin_manager

    registry = get_plugin_manager(extra_plugins=[("sim", plugin)], autoload=False)
    cam = registry.create("sensor", "sim", scene="squeeze_lemon", clock=ManualClock(), cell={})
    assert [o["name"] for o in cam.scene["objects"]][:2] == ["lemon", "glass"]
    np.testing.assert_allclose(cam.cam2base, DEFAULT_CAM2BASE)
    with pytest.raises(UserInputError, match="unknown scene 'kitchen'"):
        registry.create("sensor", "sim", scene="kitchen")
    with pytest.raises(UserInputError, match="rate_hz must be a positive number"):
        registry.create("sensor", "sim", scene="squeeze_lemon", rate_hz=0)
