"""Inject faults into a cell served by five processes and report how each run ended (for the closing note).

    .venv/bin/python scripts/fault_matrix.py [--phases detect,synergy_grasp,manipulate] [--json]

Topology, all on 127.0.0.1: `ksyn serve perception --listen` (the router), `ksyn serve
hand|synergy|sensor|arm --connect`, and `ksyn run tasks/mount_bulb.yaml --connect` with every kind
remote. For each victim (each backend, the runner) and each phase (the skill named in the run's
progress), the victim is SIGKILLed as that skill starts; then the router is restarted mid-run
(killed and started again) and frozen (SIGSTOP, a link that goes silent). Reported per case: the
run's exit code, failed node and reason, seconds from the fault to the run's end (for a killed
runner: to a still hand), and whether the hand was still afterwards.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KSYN = [sys.executable, "-m", "ksyn_runtime"]
KINDS = ("hand", "synergy", "sensor", "arm")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(argv: list[str], ready: str = "READY", timeout_s: float = 300.0) -> subprocess.Popen:
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith(ready):
            return proc
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise RuntimeError(f"{argv[3:6]} never became ready")


class HandWatch:
    """Positions of `hand/state` with receipt times, from a client of the router."""

    def __init__(self, ep: str) -> None:
        import zenoh

        from ksyn_runtime import codec
        from ksyn_runtime.bus.session import make_config

        self.codec = codec
        self.samples: list[tuple[float, list[float]]] = []
        self.lock = threading.Lock()
        self.session = zenoh.open(make_config({}, connect=ep))
        self.sub = self.session.declare_subscriber("ksyn/sim/hand/state", self._on)

    def _on(self, sample) -> None:
        try:
            pos = self.codec.decode(sample.payload.to_bytes()).position_rad.tolist()
        except Exception:
            return
        with self.lock:
            self.samples.append((time.monotonic(), pos))
            del self.samples[:-2000]

    def still_since(self, t0: float, wait_s: float = 1.5) -> float | None:
        """Seconds from `t0` to the first state equal to its predecessor and unchanged after, or None."""
        time.sleep(wait_s)
        with self.lock:
            seq = [s for s in self.samples if s[0] >= t0 - 0.05]
        for k in range(1, len(seq)):
            if seq[k][0] >= t0 and all(max(abs(a - b) for a, b in zip(p, seq[k][1], strict=True)) < 1e-4
                                       for _, p in seq[k - 1:]):
                return seq[k][0] - t0
        return None

    def close(self) -> None:
        self.session.close()


def one_case(victim: str, phase: str, log_dir: Path) -> dict:
    ep = f"tcp/127.0.0.1:{free_port()}"
    procs: dict[str, subprocess.Popen] = {}
    watch = None
    try:
        procs["perception"] = start(KSYN + ["serve", "perception", "--listen", ep])
        for kind in KINDS:
            procs[kind] = start(KSYN + ["serve", kind, "--connect", ep])
        watch = HandWatch(ep)
        run = subprocess.Popen(KSYN + ["run", str(ROOT / "tasks" / "mount_bulb.yaml"), "--connect", ep, "--json",
                                       "--log-dir", str(log_dir), *[f"--set={k}.remote=true" for k in
                                                                    ("perception", *KINDS)]],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 300
        seen: list[str] = []
        while time.monotonic() < deadline:
            line = run.stderr.readline()
            seen.append(line.strip())
            if f"[{phase}]" in line:
                break
            if not line and run.poll() is not None:
                return {"victim": victim, "phase": phase, "error": "run ended before the phase",
                        "stderr": seen[-4:], "stdout": run.stdout.read()[-400:]}
        time.sleep(0.1)
        t_fault = time.monotonic()
        if victim == "runner":
            run.send_signal(signal.SIGKILL)
        elif victim == "router-freeze":
            procs["perception"].send_signal(signal.SIGSTOP)
        elif victim == "router-restart":
            procs["perception"].send_signal(signal.SIGKILL)
            procs["perception"].wait()
            procs["perception"] = subprocess.Popen(KSYN + ["serve", "perception", "--listen", ep], cwd=ROOT,
                                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        else:
            procs[victim].send_signal(signal.SIGKILL)
        out, err = run.communicate(timeout=120)
        t_end = time.monotonic()
        if victim == "router-freeze":
            procs["perception"].send_signal(signal.SIGCONT)
        result = {"victim": victim, "phase": phase, "exit": run.returncode}
        if victim == "runner":
            still = watch.still_since(t_fault)
            result.update({"ended_clean": still is not None, "fault_to_end_s": still, "hand_still": still is not None})
        else:
            lines = out.strip().splitlines()
            if not lines:
                return {"victim": victim, "phase": phase, "exit": run.returncode, "error": err.strip()[-300:]}
            last = json.loads(lines[-1])
            # the hand's state is not seen once the hand or the router (perception) is gone
            unseen = victim in ("hand", "perception", "router-freeze", "router-restart")
            still = None if unseen else watch.still_since(t_end)
            result.update({"failed_node": last["failed_node"], "reason": last["reason"],
                           "fault_to_end_s": round(t_end - t_fault, 3),
                           "ended_clean": run.returncode == 1 and ("vanished" in last["reason"]
                                                                   or "lost the link" in last["reason"]),
                           "hand_still": None if unseen else still is not None})
        return result
    finally:
        if watch is not None:
            watch.close()
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.send_signal(signal.SIGKILL)
                proc.wait()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--phases", default="detect,synergy_grasp,manipulate")
    ap.add_argument("--victims", default="perception,synergy,sensor,arm,hand,runner")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    import tempfile

    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cases = [(v, p) for v in args.victims.split(",") for p in args.phases.split(",")]
        cases += [("router-restart", "synergy_grasp"), ("router-freeze", "synergy_grasp")]
        for victim, phase in cases:
            row = one_case(victim, phase, Path(tmp))
            rows.append(row)
            print(json.dumps(row) if args.json else
                  f"{victim:>15} in {phase:<14} exit {row.get('exit')} after {row.get('fault_to_end_s')} s: "
                  f"{row.get('failed_node', '')}: {row.get('reason', row.get('error', ''))} "
                  f"(hand still: {row.get('hand_still')})", flush=True)
    ok = sum(1 for r in rows if r.get("ended_clean"))
    print(f"{ok} of {len(rows)} faults ended cleanly", flush=True)
    return 0 if ok == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
