"""The runner on the fake cell: outcome, JSON line, failure reasons, snapshots, exit codes of `ksyn run`."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from ksyn_runtime.cli import main
from ksyn_runtime.skills import SKILLS
from ksyn_runtime.tasks.build import build_tree
from ksyn_runtime.tasks.runner import RunResult, run_tree
from ksyn_runtime.tasks.validate import load_task
from ksyn_runtime.testing import FakeCell

ROOT = Path(__file__).resolve().parents[1]
MOUNT_BULB = ROOT / "tasks" / "mount_bulb.yaml"
JSON_KEYS = ["status", "task", "log", "duration_s", "ticks", "failed_node", "reason"]


def run_on_fake(task: Path, scene=("bulb",), **kwargs) -> tuple[RunResult, FakeCell]:
    spec = load_task(task, skills=SKILLS)
    cell = FakeCell(scene=scene)
    return run_tree(build_tree(spec, SKILLS), cell, task=spec.name, **kwargs), cell


@pytest.mark.parametrize("task, label", [("mount_bulb", "bulb"), ("squeeze_lemon", "lemon"),
                                         ("spray_cleanser", "spray")])
def test_paper_task_succeeds_on_the_fake_cell(task, label):
    result, cell = run_on_fake(ROOT / "tasks" / f"{task}.yaml", scene=(label, "cube"))
    assert (result.status, result.failed_node, result.exit_code) == ("SUCCESS", None, 0)
    assert result.ticks == len(cell.snapshots)
    assert result.duration_s == pytest.approx((result.ticks - 1) * 0.02, abs=0.03)
    assert cell.outcome == ("SUCCESS", "done", "")
    manip = cell.synergy.calls[-1][1]
    assert manip["via_points"][0]["t"] == 0.0 and len(manip["via_points"]) == 2
    # approach, lift, carry (and the bulb's lowering and wrist turn; the spray's side approach passes a via point)
    moves = {"mount_bulb": 5, "spray_cleanser": 4}.get(task, 3)
    assert [c[0] for c in cell.arm.calls] == ["move"] * moves


def test_paper_via_points_reach_the_synergy_backend():
    """mount_bulb asks for the paper's rotation through e_m1 -0.19 -> -0.05, e_m2 0.21 -> 0.37."""
    _, cell = run_on_fake(MOUNT_BULB)
    grasp = next(c[1] for c in cell.synergy.calls if c[0] == "plan_grasp" and "end_point" in c[1])
    manip = next(c[1] for c in cell.synergy.calls if c[0] == "plan_manipulation")
    assert grasp["end_point"] == [-0.18, 0.21] and grasp["primitive"] == "tripod"
    assert [v["e"] for v in manip["via_points"]] == [[-0.19, 0.21], [-0.05, 0.37]]
    assert manip["primitive"] == "rotation"


def test_spray_priorities_are_half_each():
    _, cell = run_on_fake(ROOT / "tasks" / "spray_cleanser.yaml", scene=("spray",))
    manip = next(c[1] for c in cell.synergy.calls if c[0] == "plan_manipulation")
    assert [p["weight"] for p in manip["priorities"]] == [0.5, 0.5]
    assert sorted(j for p in manip["priorities"] for j in p["joints"]) == sorted(
        ["thumb_bend", "thumb_rotation", "little", "ring", "index", "middle"])


def test_scene_without_target_fails_and_names_the_node():
    result, cell = run_on_fake(MOUNT_BULB, scene=("cube", "coke_can"))
    assert (result.status, result.exit_code, result.failed_node) == ("FAILURE", 1, "find bulb")
    assert result.reason.startswith("'find bulb' (detect at ")
    assert "lib/pick.yaml:19:9" in result.reason
    assert "no 'bulb' with score >= 0.5 after 3 attempt(s): saw cube 0.90, coke_can 0.90" in result.reason
    assert cell.perception.names() == ["detect"] * 3
    assert cell.outcome == ("FAILURE", result.reason, "find bulb")
    assert cell.snapshots[-1]["status"] == "FAILURE"


def test_snapshot_lists_every_node_with_parent_and_status():
    _, cell = run_on_fake(MOUNT_BULB)
    snap = cell.snapshots[10]
    assert snap["task"] == "mount_bulb" and snap["tick"] == 11 and snap["status"] == "RUNNING"
    names = [n["name"] for n in snap["nodes"]]
    assert names[:4] == ["mount bulb", "open_hand", "pick bulb", "find bulb"]
    assert [n["parent"] for n in snap["nodes"]][:5] == [-1, 0, 0, 2, 2]
    kinds = {n["name"]: n["kind"] for n in snap["nodes"]}
    assert kinds["approach bulb"] == "pre_grasp" and kinds["pick bulb"] == "sequence"
    running = [n["name"] for n in snap["nodes"] if n["status"] == "RUNNING"]
    assert running == ["mount bulb", "pick bulb", "approach bulb"]
    json.dumps(cell.snapshots[-1])


def test_snapshots_carry_the_trees_blackboard_as_short_texts():
    """The detection written by 'find bulb' shows from the next refresh on; each text is bounded."""
    from ksyn_runtime.tasks.runner import BLACKBOARD_EVERY_TICKS, BLACKBOARD_MAX_CHARS

    _, cell = run_on_fake(MOUNT_BULB)
    boards = [s["blackboard"] for s in cell.snapshots]
    assert boards[0] == {}
    first = next(i for i, b in enumerate(boards) if "detection" in b)
    assert boards[first]["detection"].startswith("Detection(label='bulb'")
    assert first < next(i for i, s in enumerate(cell.snapshots)
                        if s["nodes"][3]["status"] == "SUCCESS") + BLACKBOARD_EVERY_TICKS
    assert set(boards[-1]) >= {"detection", "grasp"} and not any(k.startswith("/") for k in boards[-1])
    assert all(len(v) <= BLACKBOARD_MAX_CHARS for b in boards for v in b.values())


def test_progress_lines_on_the_stream():
    stream = io.StringIO()
    run_on_fake(MOUNT_BULB, progress=stream)
    lines = stream.getvalue().splitlines()
    assert lines[0].endswith("> open_hand [open_hand]")
    assert any("+ find bulb: found 'bulb' (score 0.90)" in line for line in lines)
    assert any(line.endswith("+ screw bulb in: rotation done, grip force 2.38 -> 3.57 N") for line in lines)
    assert "+ turn bulb in: reached" in lines[-1]


def test_leaf_events_and_the_outcome_go_to_the_cells_log_for_foxglove():
    """The run log's `foxglove.Log` channel holds each leaf start/end (node `tree`) and the outcome (`runner`)."""

    class LoggingCell(FakeCell):
        def __init__(self, **kw):
            super().__init__(**kw)
            self.lines: list[tuple[str, str, str]] = []

        def log(self, level, message, node="runner"):
            self.lines.append((level, node, message))

    stream = io.StringIO()
    spec = load_task(MOUNT_BULB, skills=SKILLS)
    cell = LoggingCell(scene=("bulb",))
    result = run_tree(build_tree(spec, SKILLS), cell, task=spec.name, progress=stream)
    events = [m for _, node, m in cell.lines if node == "tree"]
    assert events == [line.split("] ", 1)[1] for line in stream.getvalue().splitlines()]
    assert events[:2] == ["> open_hand [open_hand]", "+ open_hand: hand open"] and len(events) == 16   # find bulb and turn bulb in end on their first tick
    assert cell.lines[-1] == ("info", "runner", f"mount_bulb SUCCESS in {result.duration_s:.2f} s "
                                                f"({result.ticks} ticks): done")


def test_max_duration_fails_the_run():
    result, _ = run_on_fake(MOUNT_BULB, max_duration_s=0.5)
    assert result.status == "FAILURE" and result.failed_node == "approach bulb"
    assert result.reason.startswith("task did not finish within 0.5 s of cell time (still running 'approach bulb'")


def test_exception_in_a_skill_is_a_failure_of_that_node():
    spec = load_task(MOUNT_BULB, skills=SKILLS)
    cell = FakeCell(scene=("bulb",))

    def broken(*args, **kwargs):
        raise ConnectionError("bus closed")

    cell.synergy.plan_grasp = broken
    stream = io.StringIO()
    result = run_tree(build_tree(spec, SKILLS), cell, task=spec.name, progress=stream)
    assert (result.status, result.failed_node) == ("FAILURE", "approach bulb")
    assert result.reason == "'approach bulb' (pre_grasp) raised ConnectionError: bus closed"
    assert "Traceback" in stream.getvalue()
    assert cell.hand.names()[-1] == "stop" or cell.arm.names()[-1] == "stop"


def test_result_json_has_the_contract_keys():
    result, _ = run_on_fake(MOUNT_BULB)
    data = json.loads(result.to_json())
    assert list(data) == JSON_KEYS
    assert data["status"] == "SUCCESS" and data["task"] == "mount_bulb" and isinstance(data["ticks"], int)


# -- ksyn run ------------------------------------------------------------------------------------------
@pytest.fixture
def fake_bus(monkeypatch):
    """`ksyn run` with `open_cell` replaced by a FakeCell; records what the runner passed."""
    import ksyn_runtime.bus

    seen: dict = {}

    @contextlib.contextmanager
    def open_cell(cfg, connect=None, log_path=None, attachments=None, metadata=None):
        labels = {"mount_bulb": ("bulb", "socket"), "empty_table": ("cube",)}
        scene = cfg.backends["sensor"].params.get("scene")
        seen.update(cfg=cfg, connect=connect, log_path=log_path, attachments=attachments, metadata=metadata)
        cell = FakeCell(scene=labels.get(scene, ("lemon",)))
        seen["cell"] = cell
        yield cell

    monkeypatch.setattr(ksyn_runtime.bus, "open_cell", open_cell)
    return seen


def test_cli_run_json_success(fake_bus, capsys, tmp_path):
    code = main(["run", str(MOUNT_BULB), "--json", "--quiet", "--log-dir", str(tmp_path), "--seed", "7",
                 "--rate", "4"])
    out = capsys.readouterr()
    assert code == 0 and out.err == ""
    data = json.loads(out.out.strip().splitlines()[-1])
    assert list(data) == JSON_KEYS and data["status"] == "SUCCESS" and data["failed_node"] is None
    assert data["log"].startswith(str(tmp_path)) and data["log"].endswith("_mount_bulb.mcap")
    cfg = fake_bus["cfg"]
    assert cfg.backends["sensor"].params["scene"] == "mount_bulb"      # the task's cell: patch
    assert cfg.backends["sensor"].params["seed"] == 7 and cfg.clock["rate"] == 4.0
    assert fake_bus["metadata"]["seed"] == 7 and fake_bus["metadata"]["task"] == "mount_bulb"
    assert sorted(fake_bus["attachments"]) == sorted(
        f"task/{f}" for f in load_task(MOUNT_BULB, skills=SKILLS).files)


def test_cli_run_failure_exit_1_and_names_the_node(fake_bus, capsys, tmp_path):
    code = main(["run", str(MOUNT_BULB), "--json", "--log-dir", str(tmp_path), "--set", "sensor.scene=empty_table"])
    out = capsys.readouterr()
    assert code == 1
    data = json.loads(out.out.strip().splitlines()[-1])
    assert data["status"] == "FAILURE" and data["failed_node"] == "find bulb"
    assert "no 'bulb'" in data["reason"]
    assert "x find bulb: no 'bulb'" in out.err and "FAILURE mount_bulb" in out.err


def test_cli_run_bad_input_exit_2(fake_bus, capsys, tmp_path):
    bad = ROOT / "tests" / "data" / "broken_tasks" / "many_errors.yaml"
    assert main(["run", str(bad), "--json"]) == 2
    err = capsys.readouterr().err
    assert err.count("many_errors.yaml:") == 5 and "cell" not in fake_bus
    assert main(["run", str(MOUNT_BULB), "--set", "hand.rate_hz=fast"]) == 2
    assert "rate_hz" in capsys.readouterr().err
    assert main(["run", str(MOUNT_BULB), "--param", "label=5"]) == 2
    assert "expected a string, got an integer 5" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "missing.yaml")]) == 2
    assert "file not found" in capsys.readouterr().err


def test_cli_run_without_json_prints_a_summary(fake_bus, capsys, tmp_path):
    assert main(["run", str(MOUNT_BULB), "--quiet", "--log-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("SUCCESS mount_bulb in ")


def test_cli_run_backend_that_cannot_start_is_a_failure(monkeypatch, capsys, tmp_path):
    """A backend raising in connect() fails the run (exit 1, JSON line), it is not a user mistake."""
    import ksyn_runtime.bus

    @contextlib.contextmanager
    def open_cell(cfg, **kwargs):
        raise ConnectionError("sim camera: scene renderer crashed")
        yield  # pragma: no cover

    monkeypatch.setattr(ksyn_runtime.bus, "open_cell", open_cell)
    assert main(["run", str(MOUNT_BULB), "--json", "--quiet", "--log-dir", str(tmp_path)]) == 1
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert data["status"] == "FAILURE" and data["ticks"] == 0 and data["failed_node"] is None
    assert data["reason"] == "cell 'sim' could not be opened: ConnectionError: sim camera: scene renderer crashed"


# -- on the simulated cell (every backend real, in one process) ---------------------------------------
#: The paper's manipulation via-points (Sec. IV): first and last synergy values of each task.
PAPER_VIA = {"mount_bulb": ((-0.19, 0.21), (-0.05, 0.37)), "squeeze_lemon": ((0.13, 0.33), (0.26, 0.47)),
             "spray_cleanser": ((-0.10, 0.39), (0.14, 0.48))}
#: The grip force the paper reports at the end of each manipulation (it starts at 2.38 N).
PAPER_FORCE_N = {"mount_bulb": 3.57, "squeeze_lemon": 4.16, "spray_cleanser": 4.76}


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(PAPER_VIA))
def test_paper_task_succeeds_on_the_simulated_cell(task, capsys, tmp_path):
    """The whole chain on the simulated cell, logged to MCAP: the plan passes the paper's via-points."""
    from ksyn_runtime.recording import iter_samples, summarize

    path = ROOT / "tasks" / f"{task}.yaml"
    code = main(["run", str(path), "--rate", "8", "--json", "--quiet", "--log-dir", str(tmp_path)])
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0, data["reason"]
    assert data["status"] == "SUCCESS" and data["failed_node"] is None
    summary = summarize(data["log"])
    assert summary["outcome"] == "SUCCESS" and summary["complete"]
    snaps = [s for _, s in iter_samples(data["log"], "ksyn/sim/tree")]
    assert len(snaps) == data["ticks"] and snaps[-1]["status"] == "SUCCESS"
    names = [a["name"] for a in summary["attachments"]]
    assert "cell.yaml" in names and any(n.endswith("tasks/lib/pick.yaml") for n in names)
    plan = [m for _, m in iter_samples(data["log"], "ksyn/sim/synergy/trajectory")][-1]
    first, last = PAPER_VIA[task]
    assert plan.t[0] == 0.0 and plan.t[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(plan.mean[0], first, atol=0.01)
    np.testing.assert_allclose(plan.mean[-1], last, atol=0.01)
    states = [s for _, s in iter_samples(data["log"], "ksyn/sim/hand/state")]
    grasp = [s for s in states if s.goal_status == "contact"]
    assert grasp and grasp[0].grip_force_n == pytest.approx(2.38, abs=0.1)     # the paper's grasp force
    # During manipulation the grip force rises from the grasp force into the paper's band, as the
    # soft-synergy compliance (Eq. 4) turns the plan's Δe against the held object into force.
    forces = np.array([s.grip_force_n for s in states if s.goal_id.startswith("manipulate")])
    assert forces.size >= 10      # ~25 states at 100 Hz in 2 s of sim time at --rate 8; fewer on a loaded machine
    assert forces[0] == pytest.approx(2.38, abs=0.15)
    assert forces[-1] == pytest.approx(PAPER_FORCE_N[task], abs=0.25)
    assert forces.min() >= 2.38 - 0.3 and forces.max() <= PAPER_FORCE_N[task] + 0.5
    assert forces[-1] - forces[0] > 0.8 * (PAPER_FORCE_N[task] - 2.38)


@pytest.mark.slow
def test_scene_without_the_target_fails_on_the_simulated_cell(capsys, tmp_path):
    code = main(["run", str(MOUNT_BULB), "--rate", "8", "--json", "--quiet", "--log-dir", str(tmp_path),
                 "--set", "sensor.scene=empty_table"])
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 1 and data["status"] == "FAILURE" and data["failed_node"] == "find bulb"
    assert "no 'bulb' with score >= 0.5 after 3 attempt(s)" in data["reason"]


def test_timeout_failure_names_the_decorator_and_what_was_running(tmp_path):
    """A timeout around the grasp halts it (the hand stops) and the reason says what was running."""
    path = tmp_path / "t.yaml"
    path.write_text(
        "root:\n"
        "  sequence:\n"
        "    memory: true\n"
        "    children:\n"
        "      - detect: {label: bulb}\n"
        "      - name: grasp in time\n"
        "        timeout:\n"
        "          seconds: 0.5\n"
        "          child: {synergy_grasp: {primitive: tripod, duration_s: 2.0}}\n")
    result, cell = run_on_fake(path)
    assert (result.status, result.failed_node) == ("FAILURE", "grasp in time")
    assert result.reason.startswith(f"'grasp in time' (timeout at {path}:7:9): timed out after 0.5 s "
                                    "(while 'synergy_grasp tripod': closing (grip force 0.00 N))")
    assert cell.hand.names()[-1] == "stop" and cell.hand.status == "aborted"
    assert result.duration_s == pytest.approx(0.52, abs=0.021)


def test_live_line_on_a_terminal(monkeypatch):
    """On a terminal the running skill's feedback is redrawn in place; event lines clear it first."""
    from ksyn_runtime.tasks.runner import Progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setattr(Progress, "LIVE_PERIOD_S", 0.0)          # redraw at every change
    stream = Tty()
    run_on_fake(MOUNT_BULB, progress=stream)
    text = stream.getvalue()
    assert text.startswith("[    0.00 s] > open_hand [open_hand]\n")   # nothing live to clear yet
    assert "\r\x1b[K[    1.36 s]   grasp bulb: closing (grip force 0.00 N)\r\x1b[K[    1.38 s]" in text
    assert "\r\x1b[K[    2.86 s] + grasp bulb: grasped, grip force 2.38 N\n" in text
    assert text.endswith("\n")
    stream = io.StringIO()                                          # not a terminal: events only
    run_on_fake(MOUNT_BULB, progress=stream)
    assert "\r" not in stream.getvalue()


def test_cell_errors_mention_the_tasks_cell_settings(fake_bus, capsys, tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text("cell: {sensor: {rate_hz: fast}}\nroot: {wait: {seconds: 0.1}}\n")
    assert main(["run", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "rate_hz" in err and f"(cell with the settings of {path}: cell: " in err
