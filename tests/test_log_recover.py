"""Logs that survive a crash in every reader: `ksyn log info` past damage, `ksyn log recover`."""

from __future__ import annotations

import json
import random
import struct
import textwrap
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from test_recording import sigkill_writer

from ksyn_runtime.cli import main as ksyn_main
from ksyn_runtime.recording import summarize
from ksyn_runtime.recording.recover import recover


def _write_mcap(path: Path, n: int = 3000, chunk_size: int = 4096, compression=CompressionType.ZSTD) -> list[bytes]:
    """A complete file written by mcap's own writer (not ksyn's): `n` incompressible messages, small chunks."""
    rng = random.Random(4)
    payloads = [rng.randbytes(200) for _ in range(n)]
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=compression)
        w.start(profile="", library="test")
        sid = w.register_schema("blob", "jsonschema", b"{}")
        cid = w.register_channel("/a", "raw", sid)
        cid2 = w.register_channel("/b", "raw", 0)
        w.add_metadata("ksyn.run", {"task": "synthetic"})
        for i, data in enumerate(payloads):
            w.add_message(cid if i % 3 else cid2, log_time=1_000 + i, data=data, publish_time=1_000 + i, sequence=i)
        w.finish()
    return payloads


def _indexed(path: Path) -> list[bytes]:
    with open(path, "rb") as f:
        return [m.data for _, _, m in make_reader(f).iter_messages(log_time_order=False)]


def _chunks(path: Path) -> list:
    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def test_a_complete_file_is_complete_and_recovers_to_the_same_messages(tmp_path):
    src = tmp_path / "a.mcap"
    payloads = _write_mcap(src)
    info = summarize(src)
    assert info["complete"] and info["messages"] == 3000 and info["corrupt_chunks"] == 0
    res = recover(src)
    assert res["output"] == str(tmp_path / "a.recovered.mcap")
    assert res["messages"] == 3000 and res["corrupt_chunks"] == 0 and res["metadata"] == 1
    assert _indexed(Path(res["output"])) == payloads
    assert summarize(res["output"])["complete"]


def test_a_file_cut_by_one_byte_is_incomplete(tmp_path):
    src = tmp_path / "a.mcap"
    _write_mcap(src, n=300)
    data = src.read_bytes()
    src.write_bytes(data[:-1])
    info = summarize(src)
    assert not info["complete"] and info["truncated"]
    assert "closing magic" in info["error"]
    assert info["messages"] == 300          # every message is still there


def test_a_corrupt_middle_chunk_is_skipped_and_counted(tmp_path, capsys):
    src = tmp_path / "a.mcap"
    payloads = _write_mcap(src)
    chunks = _chunks(src)
    assert len(chunks) > 20
    victim = chunks[len(chunks) // 3]
    with open(src, "r+b") as f:            # overwrite bytes in the middle of the chunk's compressed data
        f.seek(victim.chunk_start_offset + victim.chunk_length // 2)
        f.write(b"\xff" * 64)
    n_lost = victim.message_end_time - victim.message_start_time + 1   # log_time = 1000 + i, one per message
    info = summarize(src)
    assert info["corrupt_chunks"] == 1 and info["chunks"] == len(chunks)
    assert info["messages"] == 3000 - n_lost and not info["complete"]
    assert info["damage"][0]["offset"] == victim.chunk_start_offset
    res = recover(src, tmp_path / "fixed.mcap")
    assert res["corrupt_chunks"] == 1 and res["messages"] == 3000 - n_lost
    kept = set(range(victim.message_start_time - 1000, victim.message_end_time - 1000 + 1))
    assert _indexed(tmp_path / "fixed.mcap") == [p for i, p in enumerate(payloads) if i not in kept]
    assert ksyn_main(["log", "info", str(src)]) == 0
    assert "1 of" in capsys.readouterr().out


def test_a_damaged_record_length_is_skipped_by_finding_the_next_chunk(tmp_path):
    src = tmp_path / "a.mcap"
    payloads = _write_mcap(src)
    chunks = _chunks(src)
    victim = chunks[5]
    with open(src, "r+b") as f:            # the chunk's opcode and length become garbage
        f.seek(victim.chunk_start_offset)
        f.write(b"\x77" + b"\xee" * 8)
    res = recover(src, tmp_path / "fixed.mcap")
    n_lost = victim.message_end_time - victim.message_start_time + 1
    assert res["messages"] == 3000 - n_lost
    assert res["damage"][0]["offset"] == victim.chunk_start_offset
    assert len(_indexed(tmp_path / "fixed.mcap")) == len(payloads) - n_lost


def test_recover_never_overwrites_its_input_and_refuses_bad_files(tmp_path, capsys):
    src = tmp_path / "a.mcap"
    _write_mcap(src, n=10)
    before = src.read_bytes()
    assert ksyn_main(["log", "recover", str(src), "-o", str(src)]) == 2
    assert "overwrite the input" in capsys.readouterr().err
    assert src.read_bytes() == before
    (tmp_path / "x.mcap").write_bytes(b"hello")
    assert ksyn_main(["log", "recover", str(tmp_path / "x.mcap")]) == 2
    assert ksyn_main(["log", "recover", str(tmp_path / "none.mcap")]) == 2
    assert ksyn_main(["log", "recover", str(tmp_path)]) == 2
    assert ksyn_main(["log", "recover", str(src), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)["output"]
    assert ksyn_main(["log", "recover", str(src), "--json"]) == 0     # a second default name, not over the first
    second = json.loads(capsys.readouterr().out)["output"]
    assert first != second and Path(first).is_file() and Path(second).is_file()


CHILD = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {tests!r})
    import bus_fakes
    from ksyn_runtime import codec
    from ksyn_runtime.cellconfig import parse_cell
    from ksyn_runtime.recording import Recorder

    rec = Recorder({path!r}, parse_cell(bus_fakes.fake_cell_yaml()), attachments={{"task.yaml": b"x: 1"}},
                   metadata={{"ksyn.run": {{"task": "killed"}}}})
    rec.start()
    n = 0
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        rec.record("ksyn/t/tree", codec.encode({{"tick": n, "pad": "x" * 200}})); n += 1; time.sleep(0.0005)
    assert rec.flush()
    print("FLUSHED", n, flush=True)
    while True:
        rec.record("ksyn/t/tree", codec.encode({{"tick": n, "pad": "x" * 200}})); n += 1; time.sleep(0.0005)
""")


@pytest.mark.slow
def test_sigkilled_recording_recovers_for_mcaps_indexed_reader(tmp_path, capsys):
    """Kill -9 mid-run, recover, then mcap's indexed reader reads every recovered message."""
    path = tmp_path / "killed.mcap"
    flushed = sigkill_writer(CHILD, path, lambda proc: time.sleep(0.4))
    with open(path, "rb") as f, pytest.raises((McapError, EOFError, ValueError, struct.error)):  # the problem: no summary, no footer
        list(make_reader(f).iter_messages())
    info = summarize(path)
    assert not info["complete"] and info["messages"] >= flushed
    assert ksyn_main(["log", "recover", str(path), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["messages"] == info["messages"] and res["attachments"] == 1 and res["metadata"] >= 1
    with open(res["output"], "rb") as f:
        reader = make_reader(f)
        msgs = list(reader.iter_messages())
        assert reader.get_summary().statistics.message_count == res["messages"]
    assert len(msgs) == res["messages"]
    assert summarize(res["output"])["complete"]


_SMALL = {}


def _small_file() -> bytes:
    if "data" not in _SMALL:
        import io

        buf = io.BytesIO()
        w = Writer(buf, chunk_size=512, compression=CompressionType.ZSTD)
        w.start(profile="", library="test")
        cid = w.register_channel("/a", "raw", w.register_schema("s", "jsonschema", b"{}"))
        for i in range(200):
            w.add_message(cid, log_time=i, data=random.Random(i).randbytes(40), publish_time=i)
        w.finish()
        _SMALL["data"] = buf.getvalue()
    return _SMALL["data"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=6), cut=st.floats(0.05, 1.0))
def test_any_damage_is_read_past_and_recovers_to_a_file_mcaps_reader_accepts(tmp_path, flips, cut):
    data = bytearray(_small_file())
    for where, value in flips:
        data[8 + int(where * (len(data) - 9))] = value
    data = data[:max(8, int(cut * len(data)))]
    src = tmp_path / "damaged.mcap"
    src.write_bytes(bytes(data))
    info = summarize(src)
    assert 0 <= info["messages"] <= 200
    out = tmp_path / "fixed.mcap"
    res = recover(src, out)
    assert res["messages"] == info["messages"] and res["orphan_messages"] <= res["messages"]
    assert len(_indexed(out)) == res["messages"]
    assert summarize(out)["complete"]


def test_messages_whose_channel_record_was_lost_are_kept_on_a_placeholder_channel(tmp_path):
    src = tmp_path / "a.mcap"
    payloads = _write_mcap(src, n=600)
    chunks = _chunks(src)
    first = chunks[0]                      # the Python writer puts the channel records in the first chunk
    data = bytearray(src.read_bytes()[:chunks[-1].chunk_start_offset + chunks[-1].chunk_length])   # killed: no summary
    data[first.chunk_start_offset + first.chunk_length // 2] ^= 0xFF
    src.write_bytes(bytes(data))
    res = recover(src, tmp_path / "fixed.mcap")
    n_lost = first.message_end_time - first.message_start_time + 1
    assert res["corrupt_chunks"] == 1 and res["lost_channels"] == 2
    assert res["messages"] == res["orphan_messages"] == 600 - n_lost
    with open(tmp_path / "fixed.mcap", "rb") as f:
        got = [(c.topic, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert {t for t, _ in got} == {"/ksyn/recovered/channel_1", "/ksyn/recovered/channel_2"}
    assert [d for _, d in got] == payloads[n_lost:]


@pytest.mark.parametrize("options", [
    {"compression": CompressionType.NONE}, {"compression": CompressionType.LZ4},
    {"compression": CompressionType.ZSTD, "enable_crcs": False}, {"use_chunking": False},
], ids=["uncompressed", "lz4", "no-crcs", "unchunked"])
def test_files_of_other_writer_settings_read_and_recover(tmp_path, options):
    src = tmp_path / "a.mcap"
    rng = random.Random(1)
    payloads = [rng.randbytes(100) for _ in range(500)]
    with open(src, "wb") as f:
        w = Writer(f, chunk_size=2048, **options)
        w.start(profile="x", library="other")
        cid = w.register_channel("/c", "raw", 0)
        for i, p in enumerate(payloads):
            w.add_message(cid, log_time=i, data=p, publish_time=i)
        w.finish()
    data = src.read_bytes()
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(data[:int(len(data) * 0.6)])
    for path in (src, killed):
        info = summarize(path)
        assert info["complete"] == (path == src) and info["corrupt_chunks"] == 0
        res = recover(path, tmp_path / f"{path.stem}.fixed.mcap")
        got = _indexed(Path(res["output"]))
        assert len(got) > 100 and got == payloads[:len(got)] and res["messages"] == len(got) == info["messages"]
    assert summarize(src)["messages"] == 500


def _bomb_chunk(zeros: int, compression: str) -> bytes:
    """A chunk record holding `zeros` zero bytes (records of opcode 0x00), compressed to a few KB."""
    if compression == "zstd":
        import io

        import zstandard

        out = io.BytesIO()
        with zstandard.ZstdCompressor().stream_writer(out, closefd=False, size=zeros) as w:
            block = bytes(1 << 22)
            for start in range(0, zeros, len(block)):
                w.write(block[:min(len(block), zeros - start)])
        comp = out.getvalue()
    else:
        import lz4.frame

        comp = lz4.frame.compress(bytes(zeros))
    name = compression.encode()
    body = struct.pack("<QQQI", 0, 0, zeros, 0) + struct.pack("<I", len(name)) + name \
        + struct.pack("<Q", len(comp)) + comp
    return bytes([0x06]) + struct.pack("<Q", len(body)) + body


@pytest.mark.parametrize("zeros, compression", [(200 << 20, "zstd"), (8 << 20, "zstd"), (200 << 20, "lz4")])
def test_a_decompression_bomb_chunk_is_damage_not_gigabytes_and_minutes(tmp_path, zeros, compression):
    """A 33 KB file whose chunk inflates to 1 GB of opcode-0 records took `log info` over 60 s and 1.1 GB."""
    import tracemalloc

    payloads = _write_mcap(tmp_path / "good.mcap", n=30)
    good = (tmp_path / "good.mcap").read_bytes()
    head = 8 + 9 + struct.unpack_from("<Q", good, 9)[0]                 # magic and header record
    path = tmp_path / "bomb.mcap"
    path.write_bytes(good[:head] + _bomb_chunk(zeros, compression) + good[head:])
    tracemalloc.start()
    try:
        info = summarize(path)
        grown_mb = tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()
    assert info["corrupt_chunks"] == 1 and info["messages"] == len(payloads)
    assert grown_mb < 150, f"reading the bomb took {grown_mb:.0f} MB more"
