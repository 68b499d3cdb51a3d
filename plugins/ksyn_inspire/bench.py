"""`ksyn bench hand`: how close the driver's control cycle comes to what the serial wire allows.

Four loops in one run on one link: the single-request state read alone; the control cycle (state
read + one 6-angle write, what the hand backend does each cycle); the same cycle with the feedback
read one register group at a time (7 requests), as common drivers do: the baseline; and the hand
backend's own loop holding its posture under a goal (`backend_cycle_hz`). The
wire limit is computed from the bytes each loop moves (10 bits a byte) plus one reply latency per
request. The angle written is the angle just read (the backend's goal is the posture it found), so a real
hand holds still.
"""

from __future__ import annotations

import time
from typing import Any

from ksyn_inspire import protocol as p
from ksyn_inspire.registers import FEEDBACK_GROUPS, FEEDBACK_N_BYTES, REGISTERS
from ksyn_runtime.bench.timing import rate_hz


def cycle_bytes(legacy: bool = False, write: bool = True) -> tuple[int, int]:
    """(bytes on the wire, requests) of one loop iteration: state read(s) plus the optional write."""
    reads = ([REGISTERS[g].n_bytes for g in FEEDBACK_GROUPS] if legacy else [FEEDBACK_N_BYTES])
    n = sum(9 + (k + p.OVERHEAD) for k in reads)
    if write:
        n += (12 + p.OVERHEAD) + 9                 # ANGLE_SET x6 request + ACK
    return n, len(reads) + int(write)


def limit_hz(n_bytes: int, n_requests: int, baudrate: int, latency_s: float) -> float:
    """Iterations per second the wire allows: bytes at 10 bits each plus one latency per request."""
    return 1.0 / (p.wire_time_s(n_bytes, baudrate) + n_requests * latency_s)


def _backend_rate(port: str, hand_id: int, baudrate: int, timeout_s: float, seconds: float) -> float:
    """Control-loop cycles per second of the `inspire` hand backend holding its posture under a goal."""
    import numpy as np

    from ksyn_inspire.backend import InspireHand
    from ksyn_runtime.messages import HandCommand, HandGoal

    hand = InspireHand(port=port, hand_id=hand_id, baudrate=baudrate, timeout_s=timeout_s)
    hand.connect()
    try:
        here = hand.state().position_rad
        hand.follow(HandGoal(goal_id="bench", joint_names=hand.joint_names, t_s=np.array([0.0, seconds + 1.0]), position_rad=np.stack([here, here])))
        c0, t0 = hand.cycles, time.perf_counter()
        while (dt := time.perf_counter() - t0) < seconds:
            hand.command(HandCommand(mode="heartbeat"))
            time.sleep(0.05)
        return (hand.cycles - c0) / dt
    finally:
        hand.disconnect()


def bench_hand(*, port: str | None = None, hand_id: int = 1, baudrate: int = 115200, seconds: float = 3.0,
               latency_s: float = 0.002, timeout_s: float = 0.05) -> dict[str, Any]:
    """Measure state, cycle and legacy-cycle rates; with `port=None` against an in-process emulator."""
    from ksyn_inspire.driver import InspireDriver

    emulator = None
    if port is None:
        from ksyn_inspire.emulator import EmulatorConfig, RH56Emulator

        emulator = RH56Emulator(EmulatorConfig(hand_id=hand_id, wire_baud=baudrate, latency_s=latency_s)).start()
        port = emulator.port
    try:
        with InspireDriver(port, hand_id=hand_id, baudrate=baudrate, timeout_s=timeout_s) as hand:
            def cycle() -> None:
                hand.set_angles(hand.read_state().angle)

            def legacy_cycle() -> None:
                hand.set_angles(hand.read_state_legacy().angle)

            part = seconds / 4
            state_hz = rate_hz(hand.read_state, part)
            cycle_hz = rate_hz(cycle, part)
            legacy_hz = rate_hz(legacy_cycle, part)
            retries = hand.retried
        backend_hz = _backend_rate(port, hand_id, baudrate, timeout_s, part)
    finally:
        if emulator is not None:
            emulator.stop()
    state_limit = limit_hz(*cycle_bytes(write=False), baudrate, latency_s)
    wire_limit = limit_hz(*cycle_bytes(), baudrate, latency_s)
    legacy_limit = limit_hz(*cycle_bytes(legacy=True), baudrate, latency_s)
    n_bytes, n_req = cycle_bytes()
    return {
        "state_hz": round(state_hz, 2),
        "cycle_hz": round(cycle_hz, 2),
        "legacy_cycle_hz": round(legacy_hz, 2),
        "wire_limit_hz": round(wire_limit, 2),
        "state_limit_hz": round(state_limit, 2),
        "legacy_limit_hz": round(legacy_limit, 2),
        "ratio_to_limit": round(cycle_hz / wire_limit, 3),
        "ratio_to_legacy": round(cycle_hz / legacy_hz, 3) if legacy_hz > 0 else None,
        "backend_cycle_hz": round(backend_hz, 2),
        "cycle_bytes": n_bytes,
        "cycle_requests": n_req,
        "legacy_cycle_bytes": cycle_bytes(legacy=True)[0],
        "baudrate": baudrate,
        "latency_ms": latency_s * 1e3,
        "retries": retries,
        "port": "in-process emulator" if emulator is not None else port,
        "seconds": seconds,
    }
