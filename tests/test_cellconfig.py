"""Cell files: the sim cell, --set overrides, task patches, Eq. 6 transforms, errors with line numbers."""

from __future__ import annotations

import numpy as np
import pytest

from ksyn_runtime.cellconfig import (
    load_cell,
    parse_cell,
    rotation_from_rpy,
    transform_from_yaml,
)
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.paths import default_cell

BASE = """\
name: c1
clock: {type: sim, rate: 4}
sensor: {plugin: sim, params: {scene: mount_bulb}}
perception: {plugin: ksyn}
synergy: {plugin: kernelized}
hand:
  plugin: sim
  params: {watchdog_s: 0.2}
arm: {plugin: sim}
transforms:
  cam2marker: {xyz: [0.1, 0.2, 0.3], rpy: [0, 0, 1.5707963267948966]}
  marker2base: [[1, 0, 0, 0.5], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
"""


def test_default_sim_cell_loads_with_the_agreed_backends():
    cell = load_cell()
    assert cell.path == str(default_cell())
    assert {k: b.plugin for k, b in cell.backends.items()} == {
        "sensor": "sim", "perception": "ksyn", "synergy": "kernelized", "hand": "sim", "arm": "sim"}
    assert cell.backends["sensor"].params == {"scene": "mount_bulb"}
    assert cell.backends["hand"].rate_hz >= 50
    assert cell.zenoh["listen"] == [] and cell.zenoh["connect"] == []
    assert cell.zenoh["multicast_scouting"] is False and cell.zenoh["gossip_scouting"] is False


def test_sim_cell_transforms_match_the_sim_scenes_camera():
    """cam2base of the sim cell (Eq. 6 chain) equals the camera pose the sim scenes render from."""
    scene = pytest.importorskip("ksyn_sim.scene")
    np.testing.assert_allclose(load_cell().cam2base, scene.DEFAULT_CAM2BASE, atol=1e-7)


def test_transforms_compose_as_eq6():
    """P_b = T_m^b T_c^m P_c: a camera point goes through the marker to the base."""
    cell = parse_cell(BASE)
    p_cam = np.array([1.0, 0.0, 0.0, 1.0])
    # cam2marker: yaw 90° then +[0.1, 0.2, 0.3] -> (0.1, 1.2, 0.3); marker2base: +0.5 in x
    np.testing.assert_allclose(cell.cam2base @ p_cam, [0.6, 1.2, 0.3, 1.0], atol=1e-12)
    d = cell.to_dict()
    np.testing.assert_allclose(d["transforms"]["cam2base"], cell.cam2base)
    assert d["hand"] == {"plugin": "sim", "params": {"watchdog_s": 0.2}, "rate_hz": 100.0, "remote": False}


def test_rpy_is_fixed_axis_roll_pitch_yaw():
    r, p, y = 0.3, -0.2, 1.1
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    np.testing.assert_allclose(rotation_from_rpy([r, p, y]), Rz @ Ry @ Rx, atol=1e-12)
    assert np.array_equal(transform_from_yaml(None), np.eye(4))


def test_set_overrides_plugin_param_and_settings():
    cell = parse_cell(BASE, overrides=["hand=inspire", "hand.port=/dev/ttyUSB0", "hand.baud=115200",
                                       "sensor.scene=squeeze_lemon", "clock.rate=10", "hand.rate_hz=200",
                                       "arm.params.limits=[1, 2]", "name=cell2", "zenoh.listen=[tcp/127.0.0.1:7447]"])
    hand = cell.backends["hand"]
    assert (hand.plugin, hand.params, hand.rate_hz) == ("inspire", {"port": "/dev/ttyUSB0", "baud": 115200}, 200.0)
    assert cell.backends["sensor"].params == {"scene": "squeeze_lemon"}
    assert cell.backends["arm"].params == {"limits": [1, 2]}
    assert cell.clock == {"type": "sim", "rate": 10.0}
    assert cell.name == "cell2" and cell.zenoh["listen"] == ["tcp/127.0.0.1:7447"]
    assert cell.overrides[0] == "hand=inspire"


def test_same_plugin_override_keeps_params_other_plugin_drops_them():
    assert parse_cell(BASE, ["hand=sim"]).backends["hand"].params == {"watchdog_s": 0.2}
    assert parse_cell(BASE, ["hand=inspire"]).backends["hand"].params == {}


def test_task_patch_sets_params_and_command_line_wins():
    cell = parse_cell(BASE, overrides=["sensor.seed=3"],
                      patch={"sensor": {"scene": "spray_cleanser", "seed": 1}, "hand": {"params": {"seed": 2}}})
    assert cell.backends["sensor"].params == {"scene": "spray_cleanser", "seed": 3}
    assert cell.backends["hand"].params == {"watchdog_s": 0.2, "seed": 2}


@pytest.mark.parametrize("override, match", [
    ("hand", "expected KEY=VALUE"),
    ("gripper=x", "unknown key 'gripper'"),
    ("hand=", "expected a plugin name"),
    ("hand.port=[unclosed", "not valid YAML"),
    ("hand.params=3", "name a parameter"),
    ("clock.type=fast", "must be 'sim' or 'wall'"),
    ("hand.rate_hz=10", ">= 50"),
    ("zenoh.listen=5", "list of endpoints"),
])
def test_bad_overrides_name_the_argument(override, match):
    with pytest.raises(UserInputError, match=match) as err:
        parse_cell(BASE, [override])
    if "KEY=VALUE" in match or "unknown key" in match or "YAML" in match:
        assert f"--set {override}" in str(err.value)


@pytest.mark.parametrize("edit, line, col, match", [
    (("arm: {plugin: sim}\n", ""), 1, 1, "missing section 'arm'"),
    (("  params: {watchdog_s: 0.2}\n", "  parms: {watchdog_s: 0.2}\n"), 8, 3, "unknown key 'parms'"),
    (("name: c1\n", "name: c/1\n"), 1, 1, "'name' must be"),
    (("clock: {type: sim, rate: 4}\n", "clock: {type: sim, rate: -4}\n"), 2, 20, "'rate' must be"),
    (("[0, 0, 0, 1]]\n", "[0, 0, 0, 2]]\n"), 12, 3, "last row must be"),
    (("rpy: [0, 0, 1.5707963267948966]", "rpy: [0, 0]"), 11, 38, "expected 3 finite numbers"),
    (("perception: {plugin: ksyn}\n", "perception: {plugin: 3}\n"), 4, 14, "'plugin' must name"),
    (("arm: {plugin: sim}\n", "arm: {plugin: sim, remote: maybe}\n"), 9, 20, "'remote' must be true or false"),
    (("name: c1\n", "name: c1\nrobot: ur5\n"), 2, 1, "unknown key 'robot'"),
    (("hand:\n", "hand:\n  plugin: sim\n"), 8, 3, "duplicate key 'plugin'"),
])
def test_errors_point_at_file_line_and_column(edit, line, col, match):
    """Each mistake names the file and the line:column of the offending key (a missing section: the top)."""
    text = BASE.replace(*edit)
    assert text != BASE
    with pytest.raises(UserInputError, match=match) as err:
        parse_cell(text, path="cells/x.yaml")
    assert err.value.path == "cells/x.yaml"
    assert (err.value.line, err.value.col) == (line, col)


def test_yaml_syntax_error_and_missing_file(tmp_path):
    with pytest.raises(UserInputError, match="YAML syntax error") as err:
        parse_cell("name: [\n", path="bad.yaml")
    assert err.value.line == 2
    with pytest.raises(UserInputError, match="cell file not found"):
        load_cell(tmp_path / "nope.yaml")
    with pytest.raises(UserInputError, match="must be a mapping"):
        parse_cell("- a\n- b\n")


def test_to_yaml_round_trips_through_the_loader():
    cell = parse_cell(BASE, ["hand=inspire", "hand.port=/dev/ttyUSB0"])
    again = parse_cell(cell.to_yaml())
    assert again.backends == cell.backends
    np.testing.assert_allclose(again.cam2base, cell.cam2base, atol=1e-8)
