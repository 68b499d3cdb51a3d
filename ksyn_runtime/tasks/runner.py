"""Run a task: tick its tree at a fixed period on the cell's clock until it succeeds or fails.

`run_tree` is the loop (any cell-shaped object: the bus cell, or `ksyn_runtime.testing.FakeCell` in tests);
`run_task` is what `ksyn run` does around it: check the task, load the cell with its overrides,
open it on the bus with an MCAP log, run, and report a `RunResult`:

    result = run_task("tasks/mount_bulb.yaml", overrides=["hand.port=/dev/ttyUSB0"])
    result.status, result.failed_node, result.reason

Each tick publishes a tree snapshot (`cell.publish_tree`); live progress goes to a stream (stderr)
as one line per skill that starts or ends. A failed run names the deepest failed node and its
`feedback_message`, which every ksyn skill fills with the reason.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import re
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

from py_trees.behaviour import Behaviour
from py_trees.common import Status

from ksyn_runtime.errors import KsynError, UserInputError
from ksyn_runtime.tasks.build import BuiltTree, build_tree
from ksyn_runtime.tasks.spec import TaskSpec

#: Tick period on the cell's clock (s).
DEFAULT_PERIOD_S = 0.02
#: A task that neither succeeds nor fails within this much cell time fails.
DEFAULT_MAX_DURATION_S = 600.0


@dataclass
class RunResult:
    """The outcome of one run; `to_json()` is the last line `ksyn run --json` prints."""

    status: str                     # "SUCCESS" | "FAILURE"
    task: str
    log: str | None
    duration_s: float               # cell-clock seconds from the first tick to the end
    ticks: int
    failed_node: str | None
    reason: str

    def to_json(self) -> str:
        return json.dumps(asdict(self), separators=(", ", ": "))

    @property
    def exit_code(self) -> int:
        return 0 if self.status == "SUCCESS" else 1


def _kind_of(tree: BuiltTree, b: Behaviour) -> str:
    spec = tree.spec_of(b)
    if spec is None:
        return type(b).__name__
    return spec.skill if spec.kind == "skill" else spec.kind


def preorder(root: Behaviour) -> list[Behaviour]:
    """Every behaviour, parents before children (py_trees' `iterate` yields children first)."""
    out = [root]
    for child in root.children:
        out.extend(preorder(child))
    return out


def raising_node(tree: BuiltTree, exc: BaseException) -> Behaviour:
    """The deepest behaviour of `tree` whose method is on the traceback of `exc` (else the tip)."""
    ids = {b.id for b in tree.root.iterate()}
    found = None
    tb = exc.__traceback__
    while tb is not None:
        owner = tb.tb_frame.f_locals.get("self")
        if isinstance(owner, Behaviour) and owner.id in ids:
            found = owner
        tb = tb.tb_next
    return found or tree.root.tip() or tree.root


#: Bounds of the blackboard part of a snapshot: entries, and characters of each entry's summary.
BLACKBOARD_MAX_KEYS = 64
BLACKBOARD_MAX_CHARS = 200
#: The blackboard summary is refreshed every this many ticks (and on the last one), reused in between.
BLACKBOARD_EVERY_TICKS = 5


def summarize_value(value: Any, limit: int = BLACKBOARD_MAX_CHARS) -> str:
    """A short one-line text of a blackboard value (arrays by shape and first entries), at most `limit` chars."""
    import numpy as np

    if isinstance(value, np.ndarray):
        head = np.array2string(value.reshape(-1)[:6], precision=3, separator=", ")
        text = f"array{tuple(value.shape)} {head}"
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        parts = []
        for f in dataclasses.fields(value)[:8]:
            v = getattr(value, f.name)
            parts.append(f"{f.name}={summarize_value(v, 40) if isinstance(v, np.ndarray) else repr(v)[:40]}")
        text = f"{type(value).__name__}({', '.join(parts)})"
    else:
        text = repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


class Snapshots:
    """Builds the per-tick tree snapshot: one entry per node, in depth-first order.

    `{"task", "tick", "t_s", "status", "nodes": [{"name", "kind", "parent", "status", "feedback"}],
    "blackboard": {key: summary}}` where `parent` is the index of the parent node (-1 for the root)
    and the blackboard holds the tree's own keys (namespace stripped) as short texts, at most
    `BLACKBOARD_MAX_KEYS` of them, refreshed every `BLACKBOARD_EVERY_TICKS` ticks and when the tree
    ends; a summary is recomputed only when its key holds a new object.
    """

    def __init__(self, tree: BuiltTree, task: str) -> None:
        self.task = task
        self.behaviours = preorder(tree.root)
        index = {b.id: i for i, b in enumerate(self.behaviours)}
        self.static = [(b.name, _kind_of(tree, b), index[b.parent.id] if b.parent is not None and
                        b.parent.id in index else -1) for b in self.behaviours]
        self.namespace = tree.namespace.rstrip("/") + "/"
        self._summaries: dict[str, tuple[int, str]] = {}
        self._board: dict[str, str] = {}
        self._board_tick = -BLACKBOARD_EVERY_TICKS
        self._last_status = Status.INVALID

    def blackboard(self) -> dict[str, str]:
        """The tree's blackboard entries as short texts (bounded; cached per stored object)."""
        from py_trees.blackboard import Blackboard

        out: dict[str, str] = {}
        ns = self.namespace
        for k, v in list(Blackboard.storage.items()):
            if not k.startswith(ns):
                continue
            if len(out) >= BLACKBOARD_MAX_KEYS:
                break
            name = k[len(ns):]
            cached = self._summaries.get(name)
            if cached is None or cached[0] != id(v):
                cached = self._summaries[name] = (id(v), summarize_value(v))
            out[name] = cached[1]
        return out

    def take(self, tick: int, t_s: float, status: Status) -> dict[str, Any]:
        ended = status is not Status.RUNNING and self._last_status is Status.RUNNING
        self._last_status = status
        if ended or not 0 <= tick - self._board_tick < BLACKBOARD_EVERY_TICKS:
            self._board, self._board_tick = self.blackboard(), tick
        return {"task": self.task, "tick": tick, "t_s": round(t_s, 4), "status": status.name,
                "nodes": [{"name": n, "kind": k, "parent": p, "status": b.status.name,
                           "feedback": b.feedback_message}
                          for (n, k, p), b in zip(self.static, self.behaviours, strict=True)],
                "blackboard": self._board}


class Progress:
    """Live progress: a line when a leaf (skill) starts, succeeds or fails.

    `publish(level, message, node=...)` (the cell's `log`, on `ksyn/<cell>/log`) also gets each of
    these events, with node `tree`, so the run log's `foxglove.Log` channel holds them.

    On a terminal it also keeps one live status line (the running skill's feedback), redrawn at most
    `LIVE_PERIOD_S` of wall time apart; a log file gets the event lines only.
    """

    LIVE_PERIOD_S = 0.2

    def __init__(self, tree: BuiltTree, stream: TextIO | None,
                 publish: Callable[..., None] | None = None) -> None:
        self.stream = stream
        self.publish = publish
        self.tree = tree
        self.leaves = [b for b in preorder(tree.root) if not b.children]
        self.last = {b.id: Status.INVALID for b in self.leaves}
        isatty = getattr(stream, "isatty", None)
        self.live = bool(isatty and isatty())
        self.live_shown = ""
        self.live_at = 0.0

    def update(self, t_s: float) -> None:
        if self.stream is None and self.publish is None:
            return
        for b in self.leaves:
            if b.status is self.last[b.id]:
                continue
            self.last[b.id] = b.status
            if b.status is Status.RUNNING:
                self.event(t_s, ">", f"{b.name} [{_kind_of(self.tree, b)}]")
            elif b.status is Status.SUCCESS:
                self.event(t_s, "+", f"{b.name}: {b.feedback_message}")
            elif b.status is Status.FAILURE:
                self.event(t_s, "x", f"{b.name}: {b.feedback_message}")
        if self.stream is not None and self.live and self.tree.root.status is Status.RUNNING and \
                time.monotonic() - self.live_at >= self.LIVE_PERIOD_S:
            tip = self.tree.root.tip()
            text = f"[{t_s:8.2f} s]   {tip.name}: {tip.feedback_message}" if tip is not None else ""
            if text != self.live_shown:
                self.live_at = time.monotonic()
                self.live_shown = text
                self.stream.write("\r\033[K" + text[:120])
                self.stream.flush()

    def event(self, t_s: float, mark: str, text: str) -> None:
        """One leaf event: a progress line and a log line on the bus."""
        if self.publish is not None:
            try:
                self.publish("error" if mark == "x" else "info", f"{mark} {text}", node="tree")
            except Exception:  # the session is closing; the progress line still shows it
                pass
        if self.stream is not None:
            self.line(t_s, mark, text)

    def line(self, t_s: float, mark: str, text: str) -> None:
        clear = "\r\033[K" if self.live and self.live_shown else ""
        self.live_shown = ""
        print(f"{clear}[{t_s:8.2f} s] {mark} {text}", file=self.stream, flush=True)

    def close(self) -> None:
        """End the live line so the next output starts on a fresh line."""
        if self.live and self.live_shown:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self.live_shown = ""


def failed_node(tree: BuiltTree) -> tuple[Behaviour, str]:
    """The deepest failed node of a failed tree and the reason it gives (its feedback, located).

    Follows FAILURE downwards (the last failed child of a selector, the failed child of a sequence);
    a node whose children did not fail (a timeout, a skill) is the one that failed.
    """
    node = tree.root
    while True:
        failed = [c for c in node.children if c.status is Status.FAILURE]
        if not failed:
            break
        node = failed[-1]
    spec = tree.spec_of(node)
    what = _kind_of(tree, node)
    where = f" at {spec.where}" if spec is not None else ""
    why = node.feedback_message or "failed"
    if node.children and node.children[0].feedback_message and node.children[0].status is not Status.FAILURE:
        child = node.children[0]
        tip = child.tip() or child
        why += f" (while {tip.name!r}: {tip.feedback_message})" if tip.feedback_message else ""
    return node, f"{node.name!r} ({what}{where}): {why}"


def run_tree(tree: BuiltTree, cell: Any, *, task: str, log: str | None = None,
             period_s: float = DEFAULT_PERIOD_S, max_duration_s: float = DEFAULT_MAX_DURATION_S,
             progress: TextIO | None = None) -> RunResult:
    """Tick `tree` on `cell` every `period_s` of the cell clock until it ends; set the outcome.

    Halting (Ctrl-C, an exception) stops the tree first, so every running skill stops its motion.
    An exception inside a skill is a FAILURE of that node (its traceback goes to `progress`
    unless it is a ksyn error, whose message says it all). A cell with `bus_fault()` is asked
    before each tick; a reason ends the run as a FAILURE of the running skill.
    """
    clock = cell.clock
    tree.setup(cell, clock)
    snaps = Snapshots(tree, task)
    publish = getattr(cell, "log", None)
    live = Progress(tree, progress, publish if callable(publish) else None)
    t0 = clock.now()
    ticks = 0
    root = tree.root
    status, node_name, reason = "FAILURE", None, ""
    bus_fault = getattr(cell, "bus_fault", None)       # a served backend gone, the router link lost
    try:
        while True:
            t_tick = clock.now()
            why = bus_fault() if bus_fault is not None else None
            if why:
                node_name, reason = (root.tip() or root).name, why
                break
            try:
                root.tick_once()
            except KeyboardInterrupt:
                raise
            except Exception as exc:
                running = raising_node(tree, exc)
                node_name = running.name
                reason = f"{running.name!r} ({_kind_of(tree, running)}) raised {type(exc).__name__}: {exc}"
                if progress is not None and not isinstance(exc, KsynError):
                    traceback.print_exc(file=progress)
                break
            ticks += 1
            t = clock.now() - t0
            cell.publish_tree(snaps.take(ticks, t, root.status))
            live.update(t)
            if root.status is Status.SUCCESS:
                status, reason = "SUCCESS", root.feedback_message or "done"
                break
            if root.status is Status.FAILURE:
                node, reason = failed_node(tree)
                node_name = node.name
                break
            if t > max_duration_s:
                tip = root.tip() or root
                node_name = tip.name
                reason = (f"task did not finish within {max_duration_s:g} s of cell time "
                          f"(still running {tip.name!r}: {tip.feedback_message})")
                break
            clock.sleep(period_s - (clock.now() - t_tick))
    except KeyboardInterrupt:
        cell.set_outcome("FAILURE", "interrupted", (root.tip() or root).name)
        tree.shutdown()
        live.close()
        raise
    tree.shutdown()
    live.close()
    duration = clock.now() - t0
    cell.set_outcome(status, reason, node_name or "")
    if live.publish is not None:
        with contextlib.suppress(Exception):
            live.publish("info" if status == "SUCCESS" else "error",
                         f"{task} {status} in {duration:.2f} s ({ticks} ticks): {reason}", node="runner")
    return RunResult(status, task, log, round(duration, 4), ticks, node_name, reason)


def default_log_path(log_dir: Path | str, task: str) -> Path:
    """`<log_dir>/<UTC time>_<task>.mcap`, inside `log_dir` whatever the task calls itself.

    The task's name is a file name here: anything but letters, digits, `_`, `-` and `.` becomes `_`
    and it is cut to 80 characters, so `task: ../../x` or a 10,000-character name stays one file of
    the log folder.
    """
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", task)[:80].lstrip(".") or "task"
    return Path(log_dir) / f"{stamp}_{name}.mcap"


def _noting_patch(exc: UserInputError, task: TaskSpec) -> UserInputError:
    """`exc`, saying that the task's `cell:` settings were applied (they may be the cause)."""
    if not task.cell_patch:
        return exc
    return UserInputError(f"{exc.message} (cell with the settings of {task.file}: "
                          f"cell: {json.dumps(task.cell_patch)})", exc.path, exc.line, exc.col)


def prepare_cell(task: TaskSpec, cell_path: str | Path | None, overrides: list[str], seed: int | None,
                 rate: float | None, allow_dirs: list[str | Path] | tuple[str | Path, ...] = ()) -> Any:
    """The cell config for `task`: its `cell:` patch, then `--set` overrides, seed and rate.

    Files the cell's settings name (a scene) may come from the task's folder, the cell's, the shipped
    library and `allow_dirs`.
    """
    from ksyn_runtime.cellconfig import load_cell
    from ksyn_runtime.tasks.validate import task_roots

    try:
        cfg = load_cell(cell_path, list(overrides), task.cell_patch or None)
    except UserInputError as exc:
        raise _noting_patch(exc, task) from None
    for root in task_roots(task.file, allow_dirs):
        if str(root) not in cfg.allow_dirs:
            cfg.allow_dirs.append(str(root))
    if rate is not None:
        if not (math.isfinite(rate) and 0 < rate <= 1000):
            raise UserInputError(f"--rate must be a finite number in (0, 1000], got {rate:g}")
        if cfg.clock.get("type") != "sim":
            raise UserInputError(f"--rate {rate:g} needs a simulated clock; cell {cfg.name!r} runs on "
                                 f"{cfg.clock.get('type', 'wall')} time", cfg.path)
        cfg.clock["rate"] = float(rate)
    if seed is not None:
        for kind in ("sensor", "hand"):             # the simulated backends that draw noise
            backend = cfg.backends.get(kind)
            if backend is not None and backend.plugin == "sim":
                backend.params["seed"] = int(seed)
    return cfg


def run_task(task_path: str | Path, *, cell_path: str | Path | None = None, overrides: list[str] = (),
             params: dict[str, Any] | None = None, connect: str | None = None,
             log_dir: str | Path = "runs", log_path: str | Path | None = None, seed: int | None = None,
             rate: float | None = None, period_s: float = DEFAULT_PERIOD_S,
             max_duration_s: float = DEFAULT_MAX_DURATION_S, progress: TextIO | None = sys.stderr,
             open_cell: Any = None, allow_dirs: list[str | Path] | tuple[str | Path, ...] = (),
             monitor: str | None = None, allow_remote_http: bool = False, live_port: int | None = None,
             security: str | None = None, allow_remote: bool = False) -> RunResult:
    """Check `task_path`, open the cell, run the tree with an MCAP log; `UserInputError` on bad input.

    `allow_dirs` (`--allow-dir`) are folders besides the task's own and the shipped library that
    includes and scenes may come from. `monitor` (`HOST:PORT`, loopback unless `allow_remote_http`)
    serves the live tree page for this run, listening before the cell opens so a browser can wait
    for it; `live_port` starts Foxglove's WebSocket server on the log's channels (127.0.0.1).
    `security` (a folder of `ksyn security init`) and `allow_remote` are `--security`/`--allow-remote`.
    """
    from ksyn_runtime.errors import ValidationErrors
    from ksyn_runtime.registry import default_registry
    from ksyn_runtime.tasks.semantics import cell_limits, check_against_cell, check_backends
    from ksyn_runtime.tasks.validate import load_task

    for name, value, hi in (("period", period_s, 1.0), ("max_duration_s", max_duration_s, 86400.0)):
        if not (isinstance(value, int | float) and math.isfinite(value) and 0 < value <= hi):
            raise UserInputError(f"{name} must be a finite number of seconds in (0, {hi:g}], got {value!r}")
    registry = default_registry()
    task = load_task(task_path, params, registry.skills(), allow_dirs)
    cfg = prepare_cell(task, cell_path, list(overrides), seed, rate, allow_dirs)
    if security or allow_remote:
        from ksyn_runtime.bus.security import apply_bus_flags

        apply_bus_flags(cfg, security, allow_remote)
    errors = check_against_cell(task, cell_limits(cfg), registry.skills())   # before anything moves
    errors += check_backends(cfg, registry)
    if errors:
        raise ValidationErrors(errors)
    tree = build_tree(task, registry.skills())
    from ksyn_runtime.recording.writer import log_file

    log = log_file(Path(log_path) if log_path is not None else default_log_path(log_dir, task.name))
    attachments = {}
    for f in task.files:
        try:
            attachments[f"task/{f}"] = Path(f).read_bytes()
        except OSError:
            continue
    metadata = {"task": task.name, "task_file": str(task_path), "seed": "" if seed is None else seed,
                "rate": cfg.clock.get("rate", 1.0), "params": json.dumps(task.params, default=str),
                "period_s": period_s}
    if open_cell is None:
        from ksyn_runtime.bus import open_cell
    monitor_address = None
    if monitor is not None:
        from ksyn_runtime.monitor import parse_address

        monitor_address = parse_address(monitor, allow_remote_http, "--monitor")
    if live_port is not None and not 0 <= live_port <= 65535:
        raise UserInputError(f"--live-port {live_port}: expected a port 0..65535")
    if progress is not None:      # backends may load (or first train) their models: say what is slow
        kinds = ", ".join(f"{k} {b.plugin}" for k, b in cfg.backends.items())
        print(f"ksyn: opening cell {cfg.name!r} ({kinds})", file=progress, flush=True)
    with contextlib.ExitStack() as stack:
        feed = None
        if monitor_address is not None:
            from ksyn_runtime.monitor import BusFeed, MonitorServer, MonitorState

            state = MonitorState("live", f"ksyn run {task.name}")
            server = MonitorServer(*monitor_address, state=state).start()
            stack.callback(server.stop)
            feed = BusFeed(state, cfg.name)
            if progress is not None:
                print(f"ksyn: monitor at {server.url}", file=progress, flush=True)
        try:
            cell = stack.enter_context(open_cell(cfg, connect=connect, log_path=log, attachments=attachments,
                                                 metadata=metadata))
        except UserInputError as exc:
            raise _noting_patch(exc, task) from None
        except Exception as exc:  # a backend that cannot start fails the run, it is no user mistake
            if progress is not None and not isinstance(exc, KsynError):
                traceback.print_exc(file=progress)
            return RunResult("FAILURE", task.name, None, 0.0, 0, None,
                             f"cell {cfg.name!r} could not be opened: {type(exc).__name__}: {exc}")
        if feed is not None:
            feed.attach(cell.session)
            stack.callback(feed.close)
        if live_port is not None:
            from ksyn_runtime.monitor.live import attach_live

            live = attach_live(cell.recorder, live_port)
            if progress is not None:
                print(f"ksyn: Foxglove live view at ws://127.0.0.1:{getattr(live, 'port', live_port)}",
                      file=progress, flush=True)
        if progress is not None:
            print(f"ksyn: running {task.name} on cell {cfg.name!r} (log {log})", file=progress, flush=True)
        result = run_tree(tree, cell, task=task.name, log=str(log), period_s=period_s,
                          max_duration_s=max_duration_s, progress=progress)
        if feed is not None:        # the page shows how the run ended before the server goes
            feed.wait_tick(result.ticks)
            server.wait_sent()
        return result
