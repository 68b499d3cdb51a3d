"""`ksyn hand ...` and `ksyn bench hand`: talk to a real or emulated INSPIRE RH56 hand.

Examples:

    ksyn hand emulate --latency-ms 2            # prints "PTY /dev/pts/N", serves until Ctrl-C
    ksyn hand emulate --object bulb             # ... with a virtual bulb between the tripod's digits
    ksyn hand status --port /dev/pts/N --json
    ksyn hand set --port /dev/pts/N --angle -1,-1,-1,500,-1,-1 --speed 500
    ksyn hand scan --port /dev/ttyUSB0 --ids 1-10
    ksyn hand clear-error --port /dev/ttyUSB0
    ksyn bench hand --seconds 3 --json          # against an in-process emulator

Every value is checked before the port is opened: a value out of range exits 2 and writes nothing.
Changing the ID or baud rate, SAVE and RESET_PARA need `--yes`. Heavy imports stay inside `run`.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from typing import Any

from ksyn_inspire.spec import JOINT_NAMES
from ksyn_runtime.cli.flags import count, number
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec

#: Longest reply deadline or latency a flag may ask for (ms): a serial reply comes in milliseconds.
MAX_TIMEOUT_MS = 10_000.0


# -- shared argument helpers ------------------------------------------------------------------
def _add_link(parser: argparse.ArgumentParser, port_required: bool = True) -> None:
    parser.add_argument("--port", required=port_required,
                        help="serial device, e.g. /dev/ttyUSB0, or the PTY printed by 'ksyn hand emulate'")
    parser.add_argument("--id", type=count(1, 254), default=1, dest="hand_id", help="hand ID on the bus (default 1)")
    parser.add_argument("--baud", type=count(1, 10_000_000), default=115200, help="line rate in bit/s (default 115200)")
    parser.add_argument("--timeout-ms", type=number(0, MAX_TIMEOUT_MS, lo_open=True, unit="ms"), default=50.0,
                        help=f"reply deadline per attempt, (0, {MAX_TIMEOUT_MS:g}] ms (default 50)")
    parser.add_argument("--modbus", action="store_true",
                        help="speak Modbus RTU (RH56DFTP, Modbus-only units) instead of the EB 90 protocol")


def _driver(args: argparse.Namespace, **overrides: Any):
    from ksyn_inspire.driver import InspireDriver
    from ksyn_inspire.modbus import ModbusRtuDriver

    kw = {"port": args.port, "hand_id": args.hand_id, "baudrate": args.baud, "timeout_s": args.timeout_ms / 1e3}
    kw.update(overrides)
    try:
        return (ModbusRtuDriver if getattr(args, "modbus", False) else InspireDriver)(**kw)
    except ValueError as exc:
        raise UserInputError(str(exc)) from None


def _six(option: str, text: str | None, register: str) -> list[int] | None:
    """`a,b,c,d,e,f` (or one value for all six) as checked ints of `register`; None if absent."""
    if text is None:
        return None
    from ksyn_inspire.protocol import check_values
    from ksyn_inspire.registers import REGISTERS

    parts = [s.strip() for s in text.split(",")]
    try:
        values = [int(s) for s in parts]
    except ValueError:
        raise UserInputError(f"{option}: {text!r} is not a list of integers (a,b,c,d,e,f; -1 keeps a channel)") \
            from None
    if len(values) == 1:
        values = values * 6
    if len(values) != 6:
        raise UserInputError(f"{option}: expected 6 values (little, ring, middle, index, thumb bend, thumb "
                             f"rotation) or one for all, got {len(values)}")
    try:
        return check_values(REGISTERS[register], values)
    except ValueError as exc:
        raise UserInputError(f"{option}: {exc}") from None


def _id_range(text: str) -> list[int]:
    """`1-10` or `1,3,5` (or a mix) as a list of IDs 1..254."""
    ids: list[int] = []
    shown = text if len(text) <= 40 else text[:37] + "..."
    if len(text) > 2000:
        raise UserInputError(f"--ids: {shown!r} is too long")
    for part in text.split(","):
        lo_text, _, hi_text = part.strip().partition("-")
        try:
            lo, hi = int(lo_text), int(hi_text or lo_text)
        except ValueError:
            raise UserInputError(f"--ids: {shown!r} is not an ID range like 1-10 or 1,2,5") from None
        if not (1 <= lo <= 254 and 1 <= hi <= 254):      # checked before the range is built
            raise UserInputError(f"--ids: IDs must be 1..254, got {part.strip()!r}")
        if hi < lo:
            raise UserInputError(f"--ids: range {part.strip()!r} ends before it starts")
        ids.extend(i for i in range(lo, hi + 1) if i not in ids)
    if not ids:
        raise UserInputError(f"--ids: no IDs in {shown!r}")
    return ids


# -- ksyn hand emulate ------------------------------------------------------------------------
def _configure_emulate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", type=count(1, 254), default=1, dest="hand_id", help="the emulated hand's ID (default 1)")
    p.add_argument("--wire-baud", type=count(0, 10_000_000), default=115200,
                   help="paced line rate, bit/s (default 115200)")
    p.add_argument("--latency-ms", type=number(0, MAX_TIMEOUT_MS, unit="ms"), default=2.0,
                   help="reply latency after a request (default 2)")
    p.add_argument("--echo", action="store_true", help="echo every request first, like an adapter with RE enabled")
    p.add_argument("--modbus", action="store_true", help="answer Modbus RTU only (EB 90 frames get no reply)")
    p.add_argument("--contact", default=None, metavar="ANGLES",
                   help="vendor angle at which each finger meets a virtual object: one value or six, "
                        "-1 = no object for that finger (default: no object)")
    p.add_argument("--object", default=None, metavar="LABEL",
                   help="place a virtual object from the object table (e.g. bulb) where its grasp's digits "
                        "touch it; overrides --contact")
    p.add_argument("--extra-ids", default="", help="more hands on the same bus, e.g. 2,3")
    p.add_argument("--json", action="store_true", help="print the PTY line and the final count as JSON lines")
    _accept_negative_lists(p)


def _run_emulate(args: argparse.Namespace) -> int:
    import signal
    import threading

    from ksyn_inspire.emulator import EmulatorConfig, RH56Emulator, contact_angles_for

    contact: tuple[int | None, ...] = (None,) * 6
    if args.object is not None:
        try:
            contact = contact_angles_for(args.object)
        except ValueError as exc:
            raise UserInputError(f"--object: {exc}") from None
    elif args.contact is not None:
        values = _six("--contact", args.contact, "ANGLE_SET")
        assert values is not None
        contact = tuple(None if v == -1 else v for v in values)
    extra = _id_range(args.extra_ids) if args.extra_ids else []
    try:
        config = EmulatorConfig(hand_id=args.hand_id, wire_baud=args.wire_baud, latency_s=args.latency_ms / 1e3,
                                echo=args.echo, contact_angle=contact,
                                protocol="modbus" if args.modbus else "rh56")
    except ValueError as exc:
        raise UserInputError(str(exc)) from None
    emu = RH56Emulator(config, extra_hand_ids=extra)
    stop = threading.Event()

    def _stop(signum: int, frame: Any) -> None:
        stop.set()

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        print(json.dumps({"status": "READY", "pty": emu.port, "hand_id": args.hand_id}) if args.json
              else f"PTY {emu.port}", flush=True)
        where = ", ".join(f"{JOINT_NAMES[i]} at {a}" for i, a in enumerate(contact) if a is not None)
        print(f"emulating INSPIRE RH56 hand {args.hand_id} ({'Modbus RTU' if args.modbus else 'EB 90 protocol'}) "
              f"at {args.wire_baud} baud, latency {args.latency_ms:g} ms"
              f"{', echo on' if args.echo else ''}; virtual object: {where or 'none'}; Ctrl-C to stop",
              file=sys.stderr, flush=True)
        emu.serve_forever(stop)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        emu.stop()
    print(f"served {emu.requests} requests", file=sys.stderr)
    if args.json:
        print(json.dumps({"status": "OK", "requests": emu.requests}), flush=True)
    return 0


# -- ksyn hand status -------------------------------------------------------------------------
def _configure_status(p: argparse.ArgumentParser) -> None:
    _add_link(p)
    p.add_argument("--json", action="store_true", help="one JSON object, vendor units")


def _run_status(args: argparse.Namespace) -> int:
    from ksyn_inspire.registers import decode_error, decode_status

    with _driver(args) as hand:
        fb = hand.read_state()
    data = {"angle": fb.angle, "force": fb.force, "current": fb.current, "status": fb.status,
            "error": fb.error, "temperature": fb.temperature}
    if args.json:
        print(json.dumps(data))
        return 0
    print(f"INSPIRE hand {args.hand_id} on {args.port}")
    print(f"{'actuator':<15}{'angle':>6}{'force g':>9}{'mA':>6}{'degC':>6}  status / errors")
    for i, name in enumerate(JOINT_NAMES):
        errors = ", ".join(decode_error(fb.error[i])) or "no errors"
        print(f"{name:<15}{fb.angle[i]:>6}{fb.force[i]:>9}{fb.current[i]:>6}{fb.temperature[i]:>6}  "
              f"{decode_status(fb.status[i])} / {errors}")
    return 0


# -- ksyn hand set ----------------------------------------------------------------------------
def _accept_negative_lists(parser: argparse.ArgumentParser) -> None:
    """Let `--angle -1,-1,-1,500,-1,-1` parse: argparse takes a value starting with '-' for an option
    unless it looks like a negative number, and its test for that is this (instance) pattern."""
    parser._negative_number_matcher = re.compile(r"^-\d+(,-?\d+)*$|^-\d*\.\d+$")


def _configure_set(p: argparse.ArgumentParser) -> None:
    _add_link(p)
    _accept_negative_lists(p)
    p.add_argument("--angle", help="ANGLE_SET a,b,c,d,e,f in 0..1000 (1000 = open), -1 keeps a channel")
    p.add_argument("--speed", help="SPEED_SET a,b,c,d,e,f in 0..1000, -1 keeps a channel")
    p.add_argument("--force", help="FORCE_SET a,b,c,d,e,f in grams 0..1000, -1 keeps a channel")
    p.add_argument("--new-id", type=int, help="give the hand a new bus ID 1..254 (needs --yes; --save keeps it)")
    p.add_argument("--new-baud", type=int, help="store a new line rate (needs --yes; applies after --save and "
                                                "a power cycle)")
    p.add_argument("--save", action="store_true", help="SAVE the parameters to flash (needs --yes)")
    p.add_argument("--reset-params", action="store_true", help="RESET_PARA: factory parameters (needs --yes)")
    p.add_argument("--yes", action="store_true", help="confirm writing ID, baud, SAVE or RESET_PARA")
    p.add_argument("--json", action="store_true", help="one JSON object")


def _run_set(args: argparse.Namespace) -> int:
    from ksyn_inspire.registers import BAUD_CODES

    speed = _six("--speed", args.speed, "SPEED_SET")
    force = _six("--force", args.force, "FORCE_SET")
    angle = _six("--angle", args.angle, "ANGLE_SET")
    guarded = [name for name, on in (("--new-id", args.new_id is not None), ("--new-baud", args.new_baud is not None),
                                     ("--save", args.save), ("--reset-params", args.reset_params)) if on]
    if guarded and args.modbus:
        raise UserInputError(f"{', '.join(guarded)}: not available over Modbus here; use the EB 90 protocol")
    if guarded and not args.yes:
        raise UserInputError(f"{', '.join(guarded)} change(s) the hand's identity or flash; add --yes to confirm")
    if args.new_id is not None and not 1 <= args.new_id <= 254:
        raise UserInputError(f"--new-id: IDs are 1..254, got {args.new_id}")
    if args.new_baud is not None and args.new_baud not in BAUD_CODES.values():
        raise UserInputError(f"--new-baud: {args.new_baud} is not a rate the hand supports: "
                             f"{', '.join(str(b) for b in sorted(BAUD_CODES.values()))}")
    if speed is None and force is None and angle is None and not guarded:
        raise UserInputError("nothing to set: give --angle, --speed, --force, --new-id, --new-baud, --save "
                             "or --reset-params")
    with _driver(args) as hand:
        done = []
        for name, values, setter in (("speed", speed, hand.set_speeds), ("force", force, hand.set_forces),
                                     ("angle", angle, hand.set_angles)):
            if values is not None:
                setter(values)
                done.append(f"{name} {','.join(map(str, values))}")
        if args.reset_params:
            hand.reset_parameters(confirm=True)
            done.append("factory parameters restored")
        if args.new_baud is not None:
            hand.set_baud(args.new_baud, confirm=True)
            done.append(f"baud {args.new_baud} stored (applies after save and a power cycle)")
        if args.new_id is not None:
            hand.set_hand_id(args.new_id, confirm=True)
            done.append(f"ID {args.hand_id} -> {args.new_id}")
        if args.save:
            if args.new_id is not None:
                hand.config.hand_id = args.new_id
            ok = hand.save(confirm=True)
            done.append("saved to flash" if ok else "SAVE FAILED (the hand reported an error)")
            if not ok:
                print(f"hand {args.hand_id}: " + "; ".join(done), file=sys.stderr)
                if args.json:
                    print(json.dumps({"status": "FAILURE", "hand_id": args.hand_id, "done": done}))
                return 1
    if args.json:
        print(json.dumps({"status": "OK", "hand_id": args.hand_id, "port": args.port, "done": done}))
    else:
        print(f"hand {args.hand_id} on {args.port}: " + "; ".join(done))
    return 0


# -- ksyn hand scan, clear-error --------------------------------------------------------------
def _configure_scan(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", required=True, help="serial device or PTY")
    p.add_argument("--ids", default="1-10", help="IDs to try: 1-10 (default), or 1,2,5")
    p.add_argument("--baud", type=count(1, 10_000_000), default=115200, help="line rate in bit/s (default 115200)")
    p.add_argument("--timeout-ms", type=number(0, MAX_TIMEOUT_MS, lo_open=True, unit="ms"), default=20.0,
                   help=f"deadline per attempt, 2 per ID, (0, {MAX_TIMEOUT_MS:g}] ms (default 20)")
    p.add_argument("--json", action="store_true", help="one JSON object")


def _run_scan(args: argparse.Namespace) -> int:
    from ksyn_inspire.driver import InspireDriver

    ids = _id_range(args.ids)
    found = []
    first = _driver(argparse.Namespace(port=args.port, hand_id=ids[0], baud=args.baud, timeout_ms=args.timeout_ms))
    with first:                                  # keeps the port open while each ID is tried
        for hid in ids:
            with InspireDriver(args.port, hand_id=hid, baudrate=args.baud, retries=1) as probe:
                if probe.ping(timeout_s=args.timeout_ms / 1e3, retries=1):
                    found.append(hid)
                    if not args.json:
                        print(f"hand {hid} answers on {args.port}")
    if args.json:
        print(json.dumps({"status": "OK" if found else "FAILURE", "port": args.port, "ids": found}))
    if not found:
        print(f"no hand answered on {args.port} (IDs {args.ids}, {args.timeout_ms:g} ms each); check wiring, "
              f"baud ({args.baud}) and power", file=sys.stderr)
        return 1
    return 0


def _configure_clear(p: argparse.ArgumentParser) -> None:
    from ksyn_runtime.bus.security import add_bus_arguments

    _add_link(p, port_required=False)
    p.add_argument("--connect", metavar="EP",
                   help="clear the fault of the hand served at this zenoh endpoint ('ksyn serve hand'), "
                        "instead of a port")
    p.add_argument("--cell", metavar="FILE", help="with --connect: cell file (its name keys the bus)")
    p.add_argument("--role", default="operator", choices=("operator", "runner"),
                   help="with --connect and --security: whose certificate (default operator)")
    add_bus_arguments(p)
    p.add_argument("--json", action="store_true", help="one JSON object")


def _run_clear(args: argparse.Namespace) -> int:
    from ksyn_inspire.registers import decode_error

    if bool(args.port) == bool(args.connect):
        raise UserInputError("hand clear-error needs exactly one of --port DEV (a hand on a serial port) "
                             "or --connect EP (a hand served on the bus)")
    if args.connect:
        from ksyn_runtime.bus.security import apply_bus_flags
        from ksyn_runtime.bus.tools import clear_hand_error
        from ksyn_runtime.cellconfig import load_cell

        cell = apply_bus_flags(load_cell(args.cell), args.security, args.allow_remote)
        left = clear_hand_error(cell, args.connect, role=args.role)
        if args.json:
            print(json.dumps({"status": "FAILURE" if left else "OK", "connect": args.connect, "errors_left": left}))
            return 1 if left else 0
        if left:
            print(f"hand at {args.connect}: errors cleared; still present: {left}")
            return 1
        print(f"hand at {args.connect}: errors cleared, none left")
        return 0
    with _driver(args) as hand:
        hand.clear_error()
        fb = hand.read_state()
    left = [f"{JOINT_NAMES[i]}: {', '.join(decode_error(e))}" for i, e in enumerate(fb.error) if e]
    if args.json:
        print(json.dumps({"status": "FAILURE" if left else "OK", "hand_id": args.hand_id, "errors_left": left}))
        return 1 if left else 0
    if left:
        print(f"hand {args.hand_id}: errors cleared; still present (over-temperature clears itself once cool): "
              + "; ".join(left))
        return 1
    print(f"hand {args.hand_id} on {args.port}: errors cleared, none left")
    return 0


# -- ksyn bench hand --------------------------------------------------------------------------
def _configure_bench(p: argparse.ArgumentParser) -> None:
    _add_link(p, port_required=False)
    p.add_argument("--seconds", type=number(0, 600, lo_open=True, unit="s"), default=3.0,
                   help="total measuring time, split over the 4 loops")
    p.add_argument("--latency-ms", type=number(0, MAX_TIMEOUT_MS, unit="ms"), default=2.0,
                   help="the hand's reply latency, for the wire-limit figure (and the in-process emulator's)")
    p.add_argument("--json", action="store_true", help="one JSON object")


def _run_bench(args: argparse.Namespace) -> int:
    from ksyn_inspire.bench import bench_hand

    if args.modbus:
        raise UserInputError("ksyn bench hand measures the EB 90 protocol; --modbus is not supported here")

    if not args.seconds > 0:
        raise UserInputError(f"--seconds must be > 0, got {args.seconds}")
    result = bench_hand(port=args.port, hand_id=args.hand_id, baudrate=args.baud, seconds=args.seconds,
                        latency_s=args.latency_ms / 1e3, timeout_s=args.timeout_ms / 1e3)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"INSPIRE hand link on {result['port']} at {result['baudrate']} baud "
              f"(latency {result['latency_ms']:g} ms assumed)")
        print(f"  state read (1 request, 90 bytes)   {result['state_hz']:7.1f} Hz   limit {result['state_limit_hz']:.1f}")
        print(f"  cycle (state read + 6-angle write) {result['cycle_hz']:7.1f} Hz   limit {result['wire_limit_hz']:.1f}"
              f"   {100 * result['ratio_to_limit']:.0f} % of the wire limit")
        print(f"  legacy cycle (7 reads + write)     {result['legacy_cycle_hz']:7.1f} Hz   limit "
              f"{result['legacy_limit_hz']:.1f}   ours is {result['ratio_to_legacy']:.2f}x")
        print(f"  hand backend loop (holding a goal)  {result['backend_cycle_hz']:7.1f} Hz")
        print(f"  retries {result['retries']}")
    return 0


COMMANDS: list[CommandSpec] = [
    CommandSpec(path=("hand", "emulate"), help="serve an emulated RH56 hand on a pseudo-terminal",
                group_help={"hand": "tools for a real or emulated INSPIRE hand"},
                configure=_configure_emulate, run=_run_emulate,
                description="Opens a pseudo-terminal, prints 'PTY <path>' as its first line and answers the RH56 "
                            "protocol at wire speed until SIGINT/SIGTERM.",
                examples=("ksyn hand emulate                       # then --port <the PTY it prints>",
                          "ksyn hand emulate --object bulb --json")),
    CommandSpec(path=("hand", "status"), help="read the hand's whole feedback (one request)",
                configure=_configure_status, run=_run_status,
                examples=("ksyn hand status --port /dev/ttyUSB0", "ksyn hand status --port /dev/pts/3 --id 2 --json")),
    CommandSpec(path=("hand", "set"), help="write angles, speeds, force thresholds (-1 keeps a channel)",
                configure=_configure_set, run=_run_set,
                examples=("ksyn hand set --port /dev/ttyUSB0 --angle 1000      # open every finger",
                          "ksyn hand set --port /dev/ttyUSB0 --speed 500,500,500,500,500,-1")),
    CommandSpec(path=("hand", "scan"), help="which hand IDs answer on a port", configure=_configure_scan,
                run=_run_scan, examples=("ksyn hand scan --port /dev/ttyUSB0", "ksyn hand scan --port /dev/ttyUSB0 --ids 1,2,5 --json")),
    CommandSpec(path=("hand", "clear-error"), help="clear the hand's clearable errors", configure=_configure_clear,
                run=_run_clear,
                examples=("ksyn hand clear-error --port /dev/ttyUSB0",
                          "ksyn hand clear-error --connect tcp/127.0.0.1:7447        # a hand 'ksyn serve' serves")),
    CommandSpec(path=("bench", "hand"), help="hand link rate: single-request state + command vs the 7-request "
                                             "baseline and the wire limit",
                configure=_configure_bench, run=_run_bench,
                examples=("ksyn bench hand --json                  # against the in-process emulator",
                          "ksyn bench hand --port /dev/ttyUSB0 --seconds 10")),
]
