"""`ksyn log info|cat|export|replay|recover FILE`: read a run log, print it, export a channel, play it
back, repair it.

Examples:

    ksyn log info runs/20261213T181500Z_mount_bulb.mcap --json
    ksyn log cat runs/x.mcap --topic '/ksyn/sim/hand/*' --json      # one JSON object a line
    ksyn log export runs/x.mcap --topic /ksyn/sim/hand/state --csv hand.csv
    ksyn log replay runs/x.mcap --rate 2 --listen tcp/127.0.0.1:7447 --topics 'ksyn/sim/sensor/*'
    ksyn log recover runs/x.mcap [-o fixed.mcap] [--json]

Every command reads files of killed runs too (the readable prefix). `replay` re-publishes the
recorded bus samples on their keys with their encodings and the recorded timing (scaled by
`--rate`); every sample comes back exactly except clouds (1 mm depth, JPEG colour) and log-line
stamps (nanoseconds). Samples that move something (`*/command`, `*/stop`) are left out unless
`--topics` names them, so a replay next to a served hand or arm never drives it.

A damaged chunk is skipped, counted and reported (`info`: `corrupt_chunks`); a file without its
closing footer and magic is incomplete. `recover` writes a valid, indexed MCAP file (chunk indexes,
summary, footer, CRCs) from a killed or damaged one of any writer, next to it by default
(`x.recovered.mcap`); the input is never overwritten.
"""

from __future__ import annotations

import argparse
import base64
import csv
import fnmatch
import io
import json
import sys
import time
from pathlib import Path
from typing import Any

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec
from ksyn_runtime.paths import output_file, write_output


def render(info: dict[str, Any]) -> str:
    """The human summary of `ksyn_runtime.recording.summarize`'s result."""
    run = info["metadata"].get("ksyn.run", {})
    lines = [f"file:      {info['file']} ({info['bytes']} bytes)"]
    if info["truncated"]:
        cut = f" ({info['error']})" if info["error"] else ""
        lines.append(f"status:    TRUNCATED: the writer did not finish; recovered the readable prefix{cut}")
    if info.get("corrupt_chunks"):
        lines.append(f"damage:    {info['corrupt_chunks']} of {info['chunks']} chunk(s) corrupt, skipped "
                     f"({info['skipped_bytes']} bytes; first at byte {info['damage'][0]['offset']}: "
                     f"{info['damage'][0]['reason']})")
    elif info.get("damage"):
        lines.append(f"damage:    {len(info['damage'])} unreadable record(s) skipped ({info['skipped_bytes']} bytes)")
    lines.append(f"outcome:   {info['outcome']}" + (f": {info['reason']}" if info["reason"] else "")
                 + (f" [failed node: {info['failed_node']}]" if info["failed_node"] else ""))
    for k in ("task", "cell", "seed", "started_utc"):
        if k in run:
            lines.append(f"{k + ':':<10} {run[k]}")
    lines.append(f"duration:  {info['duration_s']:.3f} s, {info['messages']} messages")
    if info["attachments"]:
        lines.append("attached:  " + ", ".join(f"{a['name']} ({a['bytes']} B)" for a in info["attachments"]))
    width = max((len(c["topic"]) for c in info["channels"]), default=5)
    lines.append("channels:")
    for c in info["channels"]:
        kind = c["schema"] or c["message_encoding"]
        rate = c["count"] / info["duration_s"] if info["duration_s"] > 0 else 0.0
        lines.append(f"  {c['topic']:<{width}}  {c['count']:>7}  {rate:8.1f}/s  {kind}")
    plugins = info["metadata"].get("ksyn.plugins", {})
    if plugins:
        lines.append("plugins:   " + ", ".join(f"{k} {v}" for k, v in sorted(plugins.items())))
    return "\n".join(lines)


def _configure_info(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="an MCAP run log")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _run_info(args: argparse.Namespace) -> int:
    from ksyn_runtime.recording import summarize

    path = Path(args.file)
    if not path.is_file():
        raise UserInputError("no such log file" if not path.exists() else "not a regular file", str(path))
    info = summarize(path)
    print(json.dumps(info, indent=2) if args.json else render(info))
    return 0


def _configure_recover(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="an MCAP file, e.g. the log of a killed run")
    parser.add_argument("-o", "--output", metavar="OUT",
                        help="where to write (default FILE's name with .recovered.mcap, beside it)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _run_recover(args: argparse.Namespace) -> int:
    from ksyn_runtime.recording.recover import recover

    res = recover(args.file, args.output)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    state = "complete" if res["input_complete"] else f"incomplete ({res['input_error']})" \
        if res["input_error"] else "damaged"
    print(f"{res['input']}: {state}")
    print(f"recovered {res['messages']} messages on {res['channels']} channels, {res['metadata']} metadata, "
          f"{res['attachments']} attachments -> {res['output']} ({res['bytes']} bytes)")
    if res["corrupt_chunks"] or res["damage"]:
        print(f"skipped {res['corrupt_chunks']} corrupt chunk(s) of {res['chunks']} ({res['skipped_bytes']} bytes)")
    if res["orphan_messages"]:
        print(f"kept {res['orphan_messages']} messages of {res['lost_channels']} channel(s) whose record was lost "
              "with a damaged chunk on /ksyn/recovered/channel_<id>")
    return 0


def _log_file(name: str) -> Path:
    path = Path(name)
    if not path.is_file():
        raise UserInputError("no such log file", str(path))
    return path


def topic_matcher(pattern: str | None) -> Any:
    """A predicate on topics for a glob; `ksyn/...` globs also match the `/ksyn/...` channel topics."""
    if not pattern:
        return None
    if len(pattern) > 500:
        raise UserInputError("--topic glob longer than 500 characters")
    pats = [pattern] + ([("/" + pattern)] if not pattern.startswith("/") else [])
    return lambda topic: any(fnmatch.fnmatchcase(topic, p) for p in pats)


def message_json(msg: Any, value: Any) -> Any:
    """A decoded message as JSON: JSON channels as stored, protobuf ones by protobuf's JSON mapping."""
    if msg.message_encoding == "json":
        return value
    if msg.message_encoding == "protobuf" and hasattr(value, "DESCRIPTOR"):
        from google.protobuf.json_format import MessageToDict

        return MessageToDict(value, preserving_proto_field_name=True)
    return {"bytes_base64": base64.b64encode(bytes(value)).decode("ascii")}


def _configure_cat(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="an MCAP run log")
    parser.add_argument("--topic", metavar="GLOB", help="only channels whose topic matches, e.g. '/ksyn/sim/hand/*'")
    parser.add_argument("--json", action="store_true",
                        help='one JSON object a line: {"topic", "log_time_ns", "schema", "message"}')


def _run_cat(args: argparse.Namespace) -> int:
    from ksyn_runtime.recording import iter_decoded

    path = _log_file(args.file)
    n = 0
    for msg, value in iter_decoded(path, match=topic_matcher(args.topic)):
        doc = message_json(msg, value)
        if args.json:
            print(json.dumps({"topic": msg.topic, "log_time_ns": msg.log_time_ns, "schema": msg.schema_name,
                              "message": doc}, separators=(",", ":")))
        else:
            text = json.dumps(doc, separators=(",", ":"))
            print(f"{msg.log_time_ns / 1e9:.6f} {msg.topic} [{msg.schema_name}] "
                  f"{text[:160] + ('...' if len(text) > 160 else '')}")
        n += 1
    if n == 0 and args.topic:
        print(f"ksyn: no message on a topic matching {args.topic!r} (see 'ksyn log info {args.file}')",
              file=sys.stderr)
    return 0


def flatten(value: Any, prefix: str = "", out: dict[str, Any] | None = None) -> dict[str, Any]:
    """`{"a.b.0": x}` columns of a JSON tree (ksyn's `$msg` and `$types` bookkeeping left out)."""
    out = {} if out is None else out
    if isinstance(value, dict):
        for k, v in value.items():
            if k in ("$msg", "$types", "$arrays"):
                continue
            flatten(v, f"{prefix}.{k}" if prefix else str(k), out)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            flatten(v, f"{prefix}.{i}" if prefix else str(i), out)
    else:
        out[prefix or "value"] = value
    return out


MAX_CSV_COLUMNS = 10_000


def _configure_export(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="an MCAP run log")
    parser.add_argument("--topic", metavar="T", required=True, help="the channel, e.g. /ksyn/sim/hand/state")
    parser.add_argument("--csv", metavar="OUT", required=True, help="the CSV file to write ('-' for stdout)")
    parser.add_argument("--json", action="store_true", help="print one JSON object of what was written")


def _run_export(args: argparse.Namespace) -> int:
    from ksyn_runtime.recording import iter_decoded, summarize

    path = _log_file(args.file)
    if args.json and args.csv == "-":
        raise UserInputError("--json with --csv -: the CSV goes to stdout; write it to a file to get the JSON")
    if args.csv != "-":
        output_file(args.csv, "--csv", [path])
    topics = {c["topic"] for c in summarize(path)["channels"]}
    topic = args.topic if args.topic in topics else "/" + args.topic if "/" + args.topic in topics else None
    if topic is None:
        raise UserInputError(f"no channel {args.topic!r} in the log; channels: {', '.join(sorted(topics))}",
                             str(path))
    rows: list[dict[str, Any]] = []
    columns: dict[str, None] = {"log_time_s": None}
    for msg, value in iter_decoded(path, [topic]):
        row = {"log_time_s": f"{msg.log_time_ns / 1e9:.9f}", **flatten(message_json(msg, value))}
        for k in row:
            columns.setdefault(k, None)
        if len(columns) > MAX_CSV_COLUMNS:
            raise UserInputError(f"{topic}: more than {MAX_CSV_COLUMNS} columns; use 'ksyn log cat --json'")
        rows.append(row)
    out = io.StringIO(newline="")
    writer = csv.DictWriter(out, fieldnames=list(columns), restval="")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
    if args.csv == "-":
        sys.stdout.write(out.getvalue())
    else:
        write_output(args.csv, out.getvalue().encode(), "CSV file")
    if args.json:
        print(json.dumps({"status": "OK", "out": args.csv, "topic": topic, "rows": len(rows),
                          "columns": len(columns)}))
    elif args.csv != "-":
        print(f"{args.csv}: {len(rows)} rows x {len(columns)} columns from {topic}")
    return 0


def _configure_replay(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="an MCAP run log")
    parser.add_argument("--rate", type=float, default=1.0, metavar="R",
                        help="playback speed, 0.01..1000 (default 1: the recorded timing)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--listen", metavar="EP", help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447")
    group.add_argument("--connect", metavar="EP", help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--topics", metavar="GLOB", help="only bus keys matching, e.g. 'ksyn/sim/hand/*'")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of what was published")
    from ksyn_runtime.bus.security import ROLES, add_bus_arguments

    add_bus_arguments(parser)
    parser.add_argument("--role", default="monitor", choices=ROLES,
                        help="with --security: whose certificate (default monitor: as a client its samples "
                             "reach nobody; listening, it serves them to viewers that connect)")


def _log_span_s(path: Path) -> float | None:
    """Seconds from the log's first to its last message, from its summary (None for a cut file)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            stats = make_reader(f).get_summary().statistics
        return (stats.message_end_time - stats.message_start_time) / 1e9
    except Exception:  # no summary (a killed run's log): replay without a known length
        return None


REPLAY_WHAT = "replayed (s of the log)"

def replay(path: Path, session: Any, rate: float = 1.0, match: Any = None,
           sleep: Any = time.sleep, clock: Any = time.monotonic, progress: Any = None) -> dict[str, int]:
    """Publish the log's bus samples on `session` with the recorded spacing / `rate`; counts per key.

    `progress` (see `ksyn_runtime.progress`) hears how many seconds of the log are done.
    """
    from ksyn_runtime import codec
    from ksyn_runtime.bus import wire
    from ksyn_runtime.progress import report_count
    from ksyn_runtime.recording import iter_bus

    pubs: dict[str, Any] = {}
    counts: dict[str, int] = {}
    encodings = _recorded_encodings(path)
    t0_log = t0_wall = None
    span = _log_span_s(path) if progress is not None else None
    total = max(1, int(span)) if span else 0
    shown_s = 0
    try:
        for s in iter_bus(path, match=match):
            if t0_log is None:
                t0_log, t0_wall = s.log_time_ns, clock()
            wait = t0_wall + (s.log_time_ns - t0_log) / 1e9 / rate - clock()
            if wait > 0:
                sleep(wait)
            pub = pubs.get(s.key)
            if pub is None:
                pub = pubs[s.key] = session.declare_publisher(s.key)
            wire.put_bytes(pub, codec.encode(s.value), encodings.get(s.key) or codec.encoding_name(s.value))
            counts[s.key] = counts.get(s.key, 0) + 1
            done_s = min(total - 1, int((s.log_time_ns - t0_log) / 1e9))   # whole seconds; 100 % at the end
            if total and done_s > shown_s:
                shown_s = done_s
                report_count(progress, done_s, total, REPLAY_WHAT)
        if total:
            report_count(progress, total, total, REPLAY_WHAT)
    finally:
        for pub in pubs.values():
            pub.undeclare()
    return counts


def _recorded_encodings(path: Path) -> dict[str, str]:
    from ksyn_runtime.recording.reader import _records, _Scan

    scan = _Scan()
    for rec in _records(path, scan):
        if type(rec).__name__ == "Message":
            break
    return {ch["metadata"]["ksyn.key"]: ch["metadata"]["ksyn.encoding"] for ch in scan.channels.values()
            if "ksyn.encoding" in ch.get("metadata", {}) and "ksyn.field" not in ch["metadata"]}


MOVING_KEYS = ("/command", "/stop")        # bus inputs that move a hand or an arm


def replay_matcher(pattern: str | None) -> Any:
    """Which keys a replay publishes: those matching `pattern` (all by default), commands only when named."""
    match = topic_matcher(pattern)

    def wanted(key: str) -> bool:
        if match is not None and not (match(key) or match("/" + key)):
            return False
        if key.endswith(MOVING_KEYS):
            return pattern is not None and any(part in pattern for part in MOVING_KEYS)
        return True
    return wanted


def _run_replay(args: argparse.Namespace) -> int:
    from ksyn_runtime.bus.session import acquire_session, release_session

    path = _log_file(args.file)
    if not 0.01 <= args.rate <= 1000:
        raise UserInputError(f"--rate {args.rate}: expected 0.01..1000")
    key_match = replay_matcher(args.topics)
    from ksyn_runtime.bus.security import resolve

    security = resolve(args.security, None, args.role)
    settings = {"allow_remote_hosts": bool(args.allow_remote)}
    session = acquire_session(settings, listen=args.listen, connect=args.connect, security=security)
    try:
        t0 = time.monotonic()
        from ksyn_runtime.progress import reporter

        counts = replay(path, session, args.rate, key_match, progress=reporter(sys.stderr, quiet=args.json))
    finally:
        release_session()
    doc = {"file": str(path), "samples": sum(counts.values()), "keys": counts,
           "wall_s": round(time.monotonic() - t0, 3)}
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"{path}: replayed {doc['samples']} samples on {len(counts)} keys in {doc['wall_s']:.1f} s")
    return 0


def _configure_layout(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cell", default="sim", metavar="NAME", help="the cell's name (default sim)")
    parser.add_argument("--out", required=True, metavar="FILE", help="the layout JSON to write ('-' for stdout)")
    parser.add_argument("--hand", metavar="SPEC", help="the published hand whose joints label the plots "
                                                       "(default: the default cell's hand)")
    parser.add_argument("--json", action="store_true", help="print one JSON object of what was written")


def _run_layout(args: argparse.Namespace) -> int:
    import re

    from ksyn_runtime.recording.layout import layout_for

    if not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", args.cell):
        raise UserInputError(f"--cell {args.cell!r}: a cell name is 1..64 letters, digits, '_' or '-'")
    if args.json and args.out == "-":
        raise UserInputError("--json with --out -: the layout itself is JSON on stdout; drop --json")
    joints = None
    if args.hand is not None:
        from ksyn_runtime.registry import default_registry

        joints = tuple(default_registry().hand_spec(args.hand).joint_names)
    text = json.dumps(layout_for(args.cell, joints), indent=2) + "\n"
    if args.out == "-":
        sys.stdout.write(text)
    else:
        write_output(output_file(args.out, "--out"), text.encode(), "layout")
        if args.json:
            print(json.dumps({"status": "OK", "out": args.out, "cell": args.cell}))
            return 0
        print(f"{args.out}: Foxglove layout for cell {args.cell!r} (Layouts > Import from file)")
    return 0


COMMANDS = [
    CommandSpec(path=("log", "info"), help="summarise a run log (channels, counts, duration, outcome)",
                description=__doc__, configure=_configure_info, run=_run_info),
    CommandSpec(path=("log", "cat"), help="print a run log's messages, decoded (--json: one object a line)",
                description=__doc__, configure=_configure_cat, run=_run_cat),
    CommandSpec(path=("log", "export"), help="write one channel of a run log as CSV",
                description=__doc__, configure=_configure_export, run=_run_export),
    CommandSpec(path=("log", "replay"), help="re-publish a run log's bus samples with the recorded timing",
                description=__doc__, configure=_configure_replay, run=_run_replay),
    CommandSpec(path=("log", "layout"), help="write the Foxglove layout (3D, plots, log, tree) for a cell",
                description=__doc__, configure=_configure_layout, run=_run_layout,
                examples=("ksyn log layout --cell mujoco --out cell-mujoco.json",
                          "ksyn log layout --cell sim --out -")),
    CommandSpec(path=("log", "recover"), help="rewrite a killed or damaged log as a valid, indexed MCAP file",
                description=__doc__, configure=_configure_recover, run=_run_recover),
]
