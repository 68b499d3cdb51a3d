"""Watchdog benchmark (`ksyn bench watchdog`): time from the death of the commanding process to a still hand.

    ksyn bench watchdog --trials 20 --hand sim --json
    ksyn bench watchdog --trials 20 --hand inspire      # against 'ksyn hand emulate'

A served hand (`ksyn serve hand`, for `inspire` on the PTY of `ksyn hand emulate`) is commanded by
a child process that sends a slow goal and then heartbeats as a running skill does (checked every
20 ms tick, sent every `HEARTBEAT_PERIOD_S`), printing the time of each. While the hand moves, the
child is killed (SIGKILL, at a random phase of its heartbeats); this process watches `hand/state`
and takes the first state whose position equals the previous one (and stays so) as the moment of
stillness. Reported per trial: kill -> still and last command -> still, in ms, and how many trials
were still within the promise (`--promise-ms`, 200). Baseline, measured in the same run: the same
commander sending `hand/stop` instead of dying (stop -> still); `ratio` is the median watchdog
stop over the median explicit stop. Times are `time.monotonic` stamps shared by the processes (one
clock on one machine), not `bench.timing`'s per-call timings: what is measured spans processes. `goal_ended_before_kill` counts trials whose goal had already
ended (a watchdog that tripped while the commander was alive: a false hold).
"""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import Any

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.procs import stop_process

#: The commander: a goal from the current posture towards `target`, then heartbeats (or a stop).
COMMANDER = r"""
import sys, time
import numpy as np
from ksyn_runtime.bus import acquire_session
from ksyn_runtime.bus.clients import HandClient
from ksyn_runtime.messages import HandGoal
from ksyn_runtime.skills.base import HEARTBEAT, HEARTBEAT_PERIOD_S
ep, cell, closure, mode = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4]
from ksyn_runtime.cellconfig import load_cell
from ksyn_runtime.hands.cell import cell_hand_name
from ksyn_runtime.registry import default_registry
registry = default_registry()
spec = registry.hand_spec(cell_hand_name(load_cell(None, [f"hand={sys.argv[5]}"]), registry))
session = acquire_session({}, connect=ep)
from ksyn_runtime.bus.cell import declare_commander
token = declare_commander(session, cell)            # as a run does: the served hand follows it
hand = HandClient(session, cell, 5.0)
deadline = time.monotonic() + 10.0
while hand.state() is None and time.monotonic() < deadline:
    time.sleep(0.01)
p0 = hand.state().position_rad
target = spec.from_closure(np.full(p0.shape, closure))
t = np.linspace(0.0, 3.0, 61)
pos = p0 + (target - p0) * (t / t[-1])[:, None]
hand.follow(HandGoal(goal_id=f"bench-{time.monotonic_ns()}", t_s=t, position_rad=pos,
                     joint_names=spec.joint_names)).result()
print(f"CMD {time.monotonic():.6f}", flush=True)
last = time.monotonic()
start = last
while True:
    time.sleep(0.02)
    now = time.monotonic()
    if mode == "stop" and now - start > 0.6:
        hand.stop()
        print(f"STOP {time.monotonic():.6f}", flush=True)
        time.sleep(1.0)
        break
    if now - last >= HEARTBEAT_PERIOD_S:
        hand.command(HEARTBEAT)
        last = time.monotonic()
        print(f"CMD {last:.6f}", flush=True)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _States:
    """Receipt times and positions of `hand/state` samples (from the zenoh callback)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.samples: list[tuple[float, Any]] = []
        self.status: tuple[str, str] = ("none", "")

    def on_sample(self, sample: Any) -> None:
        from ksyn_runtime import codec

        t = time.monotonic()
        try:
            state = codec.decode(sample.payload.to_bytes())
        except Exception:  # not ours to judge here
            return
        with self.lock:
            self.samples.append((t, state.position_rad.copy()))
            self.status = (state.goal_status, state.fault)
            if len(self.samples) > 5000:
                del self.samples[:2500]

    def since(self, t0: float) -> list[tuple[float, Any]]:
        with self.lock:
            return [s for s in self.samples if s[0] >= t0]


def _still_after(states: _States, t0: float, hold_s: float = 0.3, timeout_s: float = 3.0,
                 eps_rad: float = 1e-4) -> float | None:
    """Receipt time of the first state after `t0` equal to its predecessor and unchanged for `hold_s`."""
    import numpy as np

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        time.sleep(0.05)
        seq = states.since(t0 - 0.1)
        for k in range(1, len(seq)):
            t, pos = seq[k]
            if t < t0 or float(np.max(np.abs(pos - seq[k - 1][1]))) > eps_rad:
                continue
            later = [s for s in seq[k:] if s[0] <= t + hold_s]
            if seq[-1][0] < t + hold_s:
                break                              # not long enough yet: wait for more states
            if all(float(np.max(np.abs(p - pos))) <= eps_rad for _, p in later):
                return t
    return None


def _moving(states: _States, timeout_s: float = 3.0, eps_rad: float = 1e-4) -> bool:
    import numpy as np

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        seq = states.since(time.monotonic() - 0.05)
        if len(seq) >= 2 and float(np.max(np.abs(seq[-1][1] - seq[-2][1]))) > eps_rad:
            return True
        time.sleep(0.01)
    return False


def _start(cmd: list[str], ready: str, timeout_s: float = 60.0) -> tuple[subprocess.Popen, str]:
    """Start `cmd`, wait for a stdout line starting with `ready`; returns the process and that line."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline() if proc.stdout else ""
        if line.startswith(ready):
            return proc, line.strip()
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise UserInputError(f"bench watchdog: {' '.join(cmd[:4])} did not print {ready!r}")


def _trial(ep: str, states: _States, closure: float, mode: str, rng: random.Random,
           hand: str) -> dict[str, float] | None:
    cmd = [sys.executable, "-c", COMMANDER, ep, "sim", f"{closure:.3f}", mode, hand]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    stamps: list[float] = []
    stop_t: list[float] = []

    def read() -> None:
        for line in proc.stdout or ():
            word, _, value = line.partition(" ")
            if word == "CMD":
                stamps.append(float(value))
            elif word == "STOP":
                stop_t.append(float(value))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 30.0
        while not stamps and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.01)
        if not stamps or not _moving(states):
            return None
        if mode == "stop":
            while not stop_t and time.monotonic() < deadline:
                time.sleep(0.005)
            if not stop_t:
                return None
            t_still = _still_after(states, stop_t[0])
            return None if t_still is None else {"stop_to_still_ms": 1e3 * (t_still - stop_t[0])}
        time.sleep(0.2 + 0.3 * rng.random())         # a random phase of the heartbeats
        t_kill = time.monotonic()
        status_at_kill = states.status
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        reader.join(timeout=1.0)
        last = max(s for s in stamps if s <= t_kill)
        t_still = _still_after(states, t_kill)
        if t_still is None:
            return None
        return {"kill_to_still_ms": 1e3 * (t_still - t_kill), "last_command_to_still_ms": 1e3 * (t_still - last),
                "ended_before_kill": float(status_at_kill[0] != "active")}   # a false trip: counted
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def run_watchdog_bench(trials: int = 20, hand: str = "sim", promise_ms: float = 200.0) -> dict[str, Any]:
    """Kill the commander `trials` times while `hand` ("sim" or "inspire") moves; the figures as a dict."""
    from ksyn_runtime.bus import acquire_session, release_session

    if not 1 <= trials <= 200:
        raise UserInputError(f"--trials must be in [1, 200], got {trials}")
    if not 0 < promise_ms <= 10000:
        raise UserInputError(f"--promise-ms must be in (0, 10000], got {promise_ms:g}")
    if hand not in ("sim", "inspire"):
        raise UserInputError(f"--hand must be sim or inspire, got {hand!r}")
    ksyn = [sys.executable, "-c", "import sys; from ksyn_runtime.cli import main; sys.exit(main(sys.argv[1:]))"]
    ep = f"tcp/127.0.0.1:{_free_port()}"
    procs: list[subprocess.Popen] = []
    states = _States()
    rng = random.Random(0)
    try:
        serve = ksyn + ["serve", "hand", "--listen", ep]
        if hand == "inspire":
            emu, line = _start(ksyn + ["hand", "emulate"], "PTY")
            procs.append(emu)
            serve += ["--plugin", "inspire", "--set", f"hand.port={line.split()[1]}"]
        else:
            serve += ["--plugin", "sim"]
        server, _ = _start(serve, "READY")
        procs.append(server)
        session = acquire_session({}, connect=ep)
        sub = session.declare_subscriber("ksyn/sim/hand/state", states.on_sample)
        kills: list[dict[str, float]] = []
        stops: list[dict[str, float]] = []
        failed = 0
        for n in range(trials):
            closure = 0.7 if n % 2 == 0 else 0.1        # close, then open again: always a long way to go
            result = _trial(ep, states, closure, "kill", rng, hand)
            if result is None:
                failed += 1
            else:
                kills.append(result)
            if n % 4 == 0:                               # the baseline, interleaved
                base = _trial(ep, states, 1.0 - closure, "stop", rng, hand)
                if base is not None:
                    stops.append(base)
        sub.undeclare()
        release_session()
    finally:
        for proc in reversed(procs):
            stop_process(proc, signal.SIGINT, timeout_s=5.0)
    k = sorted(r["kill_to_still_ms"] for r in kills)
    c = sorted(r["last_command_to_still_ms"] for r in kills)
    s = sorted(r["stop_to_still_ms"] for r in stops)

    return {"hand": hand, "trials": trials, "timed": len(kills), "untimed": failed,
            "promise_ms": promise_ms,
            "within_promise": sum(1 for v in c if v <= promise_ms),
            "goal_ended_before_kill": int(sum(r["ended_before_kill"] for r in kills)),
            "kill_to_still_ms": _spread(k), "last_command_to_still_ms": _spread(c),
            "baseline_stop_to_still_ms": {"n": len(s), **_spread(s)},
            "ratio": (_median(k) / _median(s)) if k and s and _median(s) else None}


def _median(v: list[float]) -> float | None:
    return v[len(v) // 2] if v else None


def _spread(v: list[float]) -> dict[str, float | None]:
    return {"min": v[0] if v else None, "median": _median(v), "max": v[-1] if v else None}


def format_report(out: dict[str, Any]) -> str:
    """The figures of `run_watchdog_bench` as two lines of text."""
    def ms(d: dict) -> str:
        return "/".join("-" if d[x] is None else f"{d[x]:.0f}" for x in ("min", "median", "max"))

    base = out["baseline_stop_to_still_ms"]
    ratio = "-" if out["ratio"] is None else f"{out['ratio']:.1f}"
    return (f"watchdog ({out['hand']}): {out['within_promise']} of {out['trials']} trials still within "
            f"{out['promise_ms']:g} ms of the last command ({out['untimed']} untimed, "
            f"{out['goal_ended_before_kill']} false holds)\n"
            f"  kill -> still {ms(out['kill_to_still_ms'])} ms, last command -> still "
            f"{ms(out['last_command_to_still_ms'])} ms (min/median/max); explicit stop -> still "
            f"{ms(base)} ms: ratio {ratio}")
