"""Demonstration CSV format, its strict loader and the simulated teleoperation generator."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ksyn_inspire.spec import SPEC as hm
from ksyn_sim.demos import demonstrate, generate_demos, plan_for, write_demos

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.objects import TEST_OBJECTS, TRAINING_OBJECTS, get_object
from ksyn_runtime.synergy.demos import (
    Demonstration,
    find_demo_files,
    format_demo,
    load_demo,
    load_demos,
    parse_demo,
)

HEADER = "t,little,ring,middle,index,thumb_bend,thumb_rotation"
ROW0 = "0.00,2.5,2.5,2.5,2.5,0.8,2.8"
ROW1 = "0.01,2.4,2.4,2.4,2.4,0.7,2.7"


def _csv(*lines: str, meta=("# hand: inspire", "# object: lemon", "# primitive: tripod")) -> str:
    return "\n".join(["# ksyn demonstration v1", *meta, *lines]) + "\n"


def test_parse_minimal_file():
    """A two-row file parses into time, angles, object and primitive."""
    demo = parse_demo(_csv(HEADER, ROW0, ROW1), "x.csv")
    assert demo.object == "lemon" and demo.primitive == "tripod" and demo.kind == "grasp"
    np.testing.assert_allclose(demo.t, [0.0, 0.01])
    np.testing.assert_allclose(demo.theta[1], [2.4, 2.4, 2.4, 2.4, 0.7, 2.7])
    assert demo.hand == "inspire"


def test_columns_in_any_order_are_reordered():
    """Joint columns may come in any order; the loader returns the hand's order."""
    text = _csv("t,thumb_rotation,thumb_bend,index,middle,ring,little", "0,2.8,0.8,2.1,2.2,2.3,2.4",
                "1,2.7,0.7,2.0,2.1,2.2,2.3")
    demo = parse_demo(text)
    np.testing.assert_allclose(demo.theta[0], [2.4, 2.3, 2.2, 2.1, 0.8, 2.8])


@pytest.mark.parametrize("text, line, col, message", [
    (_csv("t,little,ring,middle,pinky,thumb_bend,thumb_rotation", ROW0, ROW1), 5, 22, "unknown joint 'pinky'"),
    (_csv(HEADER, ROW0, "0.00,2.4,2.4,2.4,2.4,0.7,2.7"), 7, 1, "time must increase strictly"),
    (_csv(HEADER, ROW0, "0.01,2.4,nan,2.4,2.4,0.7,2.7"), 7, 10, "finite"),
    (_csv(HEADER, ROW0, "0.01,2.4,abc,2.4,2.4,0.7,2.7"), 7, 10, "not a number: 'abc'"),
    (_csv(HEADER, ROW0, "0.01,2.4,2.4,2.4,0.7,2.7"), 7, 1, "expected 7 values"),
    (_csv(HEADER, ROW0), 6, None, "at least 2 rows"),
    (_csv(HEADER, ROW0, "0.01,2.4,2.4,2.4,2.4,0.7,9.0"), 7, None, "thumb_rotation = 9.0000 rad is outside"),
    (_csv(HEADER, ROW0, ROW1, meta=("# hand: inspire", "# object: lemon",)), 4, None, "missing '# primitive"),
    (_csv(HEADER, ROW0, ROW1, meta=("# object: lemon", "# primitive: tripod")), 4, None, "missing '# hand"),
    (_csv(HEADER, ROW0, ROW1, meta=("# hand: inspire", "# object: lemon", "# primitive: wiggle")), 4, None,
     "unknown primitive 'wiggle'"),
    (_csv(HEADER, ROW0, ROW1, meta=("# object: lemon", "# primitive: tripod", "# hand: shadow")), 4, None,
     "no hand spec named 'shadow'; published: "),
    (_csv(HEADER, ROW0, ROW1, meta=("# object: lemon", "# object: cup", "# primitive: tripod")), 3, 3,
     "'object' given twice"),
    (_csv(HEADER, "# late comment", ROW0, ROW1), 6, 1, "comment lines must come before the header"),
    (_csv("t,little,ring,middle,index,thumb_bend", ROW0, ROW1), 5, None, "missing joint column(s): thumb_rotation"),
    ("# ksyn demonstration v2\n# object: a\n# primitive: tripod\n" + HEADER + "\n", 1, 3, "unsupported format"),
])
def test_bad_files_name_line_and_column(text, line, col, message):
    """Each broken rule is reported with the file, the line, the column and what is wrong."""
    with pytest.raises(UserInputError) as info:
        parse_demo(text, "bad.csv")
    err = info.value
    assert message in err.message
    assert (err.path, err.line, err.col) == ("bad.csv", line, col)
    assert str(err).startswith(f"bad.csv:{line}")


def test_loader_errors_are_value_errors(tmp_path):
    """UserInputError is a ValueError, so library callers can catch either."""
    path = tmp_path / "d.csv"
    path.write_text(_csv(HEADER, ROW0, ROW0))
    with pytest.raises(ValueError, match=r"d\.csv:7:1: time must increase"):
        load_demo(path)
    with pytest.raises(UserInputError, match="no such file"):
        load_demo(tmp_path / "missing.csv")


def test_find_demo_files(tmp_path):
    """Folders are searched recursively; an empty folder or a missing path is an error."""
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "a" / "b" / "x.csv").write_text(_csv(HEADER, ROW0, ROW1))
    (tmp_path / "a" / "y.csv").write_text(_csv(HEADER, ROW0, ROW1))
    assert [p.name for p in find_demo_files([tmp_path / "a"])] == ["x.csv", "y.csv"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserInputError, match="holds no"):
        find_demo_files([tmp_path / "empty"])
    with pytest.raises(UserInputError, match="no such file or folder"):
        find_demo_files([tmp_path / "nope"])


def test_format_round_trip_to_a_micro_radian():
    """format_demo -> parse_demo reproduces the demonstration to the printed precision."""
    demo = demonstrate("bulb", "rotation", np.random.default_rng(3))
    back = parse_demo(format_demo(demo))
    np.testing.assert_allclose(back.theta, demo.theta, atol=1e-6)
    np.testing.assert_allclose(back.t, demo.t, atol=1e-6)
    assert (back.object, back.primitive, back.grasp) == ("bulb", "rotation", "tripod")
    assert "not human data" in back.meta["source"]


def test_generator_covers_both_splits(tmp_path):
    """Every training and test object gets its grasp, a precision grasp and three manipulations."""
    demos = generate_demos(per_object=1, seed=1)
    objects = {d.object for d in demos}
    assert objects == set(TRAINING_OBJECTS) | set(TEST_OBJECTS)
    for name in ("lemon", "cup", "tic_tac"):
        got = sorted(d.primitive for d in demos if d.object == name)
        assert got == sorted(plan_for(name))
        assert get_object(name).grasp in got and {"precision", "rotation", "translation", "press"} <= set(got)
    paths = write_demos(tmp_path, [d for d in demos if d.object in ("lemon", "cup")])
    assert {p.parent.name for p in paths} == {"train", "test"}
    loaded = load_demos([tmp_path])
    assert len(loaded) == len(paths)


def test_generator_is_deterministic_per_demo():
    """One demonstration depends on (seed, object, primitive, index) only."""
    a = generate_demos(["lemon", "cup"], per_object=2, seed=5)
    b = generate_demos(["cup"], per_object=2, seed=5)
    cups = [d for d in a if d.object == "cup"]
    for x, y in zip(cups, b, strict=True):
        np.testing.assert_array_equal(x.theta, y.theta)
    c = generate_demos(["cup"], per_object=2, seed=6)
    assert not np.allclose(c[0].theta[-1], b[0].theta[-1])


def test_grasp_ends_near_grasp_posture():
    """A grasp ends within the demonstrator's noise of the spec's grasp_posture, inside limits."""
    rng = np.random.default_rng(0)
    ends = np.array([demonstrate("cup", "precision", rng).theta[-1] for _ in range(40)])
    width = get_object("cup").grasp_width_m
    target = hm.grasp_posture(width, "precision")
    assert np.all(ends >= hm.lower_rad - 1e-12) and np.all(ends <= hm.upper_rad + 1e-12)
    engaged = hm.engaged_mask("precision")
    err = np.abs(ends.mean(axis=0) - target)[engaged]
    assert np.all(err < 0.1), err
    # starts open: every closing joint closes over the demonstration
    demo = demonstrate("cup", "power", rng)
    assert np.all(demo.theta[-1, :5] < demo.theta[0, :5] - 0.1)


def test_rotation_scales_with_object_size():
    """Rotating a wider object moves the index further (fingertip travel φ·w/2)."""
    def index_travel(name):
        rng = np.random.default_rng(11)
        return np.mean([abs(np.ptp(demonstrate(name, "rotation", rng).theta[:, 3])) for _ in range(10)])

    assert index_travel("cup") > 1.5 * index_travel("tic_tac")


def test_time_is_warped_but_increasing():
    """Durations vary between demonstrations while time stays strictly increasing."""
    demos = generate_demos(["bulb"], per_object=6, seed=2, primitives=["tripod"])
    durations = {round(d.duration_s, 2) for d in demos}
    assert len(durations) > 2
    assert all(np.all(np.diff(d.t) > 0) for d in demos)
    assert isinstance(demos[0], Demonstration)


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 30), st.integers(0, 2 ** 31), st.sampled_from(["power", "rotation", "press"]))
def test_any_valid_demo_round_trips(n, seed, primitive):
    """Any demonstration inside the joint limits with increasing time survives format -> parse."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.001, 0.1, n))
    theta = rng.uniform(hm.lower_rad, hm.upper_rad, (n, 6))
    demo = Demonstration(t=t, theta=theta, object="cup", primitive=primitive, hand="inspire", joint_names=hm.joint_names,
                         grasp=None if primitive == "power" else "precision", meta={"note": "x"})
    back = parse_demo(format_demo(demo))
    np.testing.assert_allclose(back.theta, theta, atol=1e-6)
    np.testing.assert_allclose(back.t, t, atol=1e-6)
    assert (back.primitive, back.grasp, back.meta) == (primitive, demo.grasp, {"note": "x"})
