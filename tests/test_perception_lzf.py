"""LZF decoding of binary_compressed PCD: liblzf (compiled) and the pure-Python decoder agree.

The compiled decoder replaced the pure-Python one (issue 8 §5); these tests hold it to the same
bytes and the same arrays, on real PCL/mOSD captures and on synthetic files with real (liblzf)
compression and every field type, and check that both stop at the size the header declares.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import Cloud
from ksyn_runtime.perception import io
from ksyn_runtime.perception.io import (
    lzf_compress_literal,
    lzf_decompress,
    lzf_decompress_python,
    read_pcd,
    write_pcd,
)

lzf = pytest.importorskip("lzf", reason="python-neo-lzf (a dependency of ksyn) is not installed")

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
REAL = ["mosd/learn0.pcd", "mosd/test31.pcd", "pcl/table_scene_mug_stereo_textured.pcd",
        "pcl/milk_cartoon_all_small_clorox.pcd"]


def _lzf_run(total: int) -> bytes:
    """An LZF stream of `total` zero bytes: one literal, then back references of up to 264 bytes."""
    assert total >= 4
    out = [bytes([0, 0])]
    left = total - 1
    while left:
        n = min(left, 264)
        if left - n in (1, 2):          # leave at least 3 for the last reference
            n -= 3
        out.append(bytes([7 << 5, n - 9, 0]) if n >= 9 else bytes([(n - 2) << 5, 0]))
        left -= n
    return b"".join(out)


def _same_cloud(a, b) -> None:
    (ca, fa), (cb, fb) = a, b
    np.testing.assert_array_equal(ca.points, cb.points)          # NaN rows compare equal in place
    assert ca.points.dtype == cb.points.dtype == np.float32
    if ca.colors is None:
        assert cb.colors is None
    else:
        np.testing.assert_array_equal(ca.colors, cb.colors)
    assert (ca.width, ca.height) == (cb.width, cb.height)
    assert fa.keys() == fb.keys()
    for k in fa:
        assert fa[k].dtype == fb[k].dtype and fa[k].shape == fb[k].shape
        np.testing.assert_array_equal(fa[k], fb[k])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from([b"\0\0\0\0", b"\x7f\xc0\0\0", b"ab", b"xyz", b"\x01"]), min_size=1,
                max_size=400).map(b"".join))
def test_liblzf_streams_decode_alike_in_both_decoders(data):
    """Real LZF streams (liblzf's compressor: back references, overlapping runs) give the same bytes."""
    stream = lzf.compress(data) or lzf_compress_literal(data)
    assert lzf_decompress(stream, len(data), "liblzf") == data
    assert lzf_decompress_python(stream, len(data)) == data


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=1, max_size=64), st.integers(min_value=1, max_value=300))
def test_any_stream_is_accepted_or_refused_alike_by_both_decoders(stream, out_len):
    """Garbage streams: both decoders refuse them, or both give the same bytes of exactly out_len."""
    results = []
    for decoder in ("liblzf", "python"):
        try:
            results.append(lzf_decompress(stream, out_len, decoder))
        except ValueError:
            results.append(None)
    assert results[0] == results[1]
    assert results[0] is None or len(results[0]) == out_len


@pytest.mark.parametrize("decoder", ["liblzf", "python"])
def test_a_stream_that_expands_past_the_header_size_stops_there(decoder):
    """An LZF bomb (1 MB of output from 12 kB) against a header saying 48 bytes: an error, no 1 MB."""
    bomb = _lzf_run(1 << 20)
    assert lzf_decompress(bomb, 1 << 20, decoder) == bytes(1 << 20)
    with pytest.raises(ValueError, match="more than 48 bytes"):
        lzf_decompress(bomb, 48, decoder)
    with pytest.raises(ValueError):
        lzf_decompress(bomb[:-1], 1 << 20, decoder)


@pytest.mark.parametrize("rel", REAL)
def test_real_captures_read_to_the_same_arrays_with_both_decoders(rel):
    """PCL and mOSD captures (640x480 binary_compressed): identical points, colours and labels."""
    path = DATA / rel
    if not path.is_file():
        pytest.skip(f"shared test data {path} is absent (a fresh clone has no ../shared)")
    fast = read_pcd(path)
    _same_cloud(fast, read_pcd(path, lzf_decoder="python"))
    assert fast[0].points.shape == (307200, 3) and (fast[0].width, fast[0].height) == (640, 480)
    if rel.startswith("mosd"):
        assert fast[1]["label"].dtype == np.uint32 and fast[1]["label"].shape == (307200,)


def _synthetic(tmp_path: Path, n: int = 2000, seed: int = 0) -> tuple[Path, np.ndarray, dict[str, np.ndarray]]:
    """A binary_compressed PCD, compressed by liblzf, with F4/F8/U1/U2/I4/U4 fields, COUNT 3 and padding."""
    rng = np.random.default_rng(seed)
    pts = np.round(rng.normal(size=(n, 3)), 2).astype("<f4")        # repeated values: compressible
    pts[rng.random(n) < 0.3] = np.nan
    cols = {
        "x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2],
        "rgb": (rng.integers(0, 4, size=n).astype("<u4") * 0x101010).view("<f4"),
        "label": rng.integers(0, 5, size=n).astype("<u4"),
        "curvature": np.round(rng.random(n), 1).astype("<f8"),
        "ring": rng.integers(0, 3, size=n).astype("<u2"),
        "intensity": rng.integers(0, 9, size=n).astype("u1"),
        "t": rng.integers(-3, 3, size=n).astype("<i4"),
        "_": np.zeros((n, 2), dtype="u1"),
        "descriptor": rng.integers(0, 2, size=(n, 3)).astype("<f4"),
    }
    kinds = {"f": "F", "u": "U", "i": "I"}
    arrays = [v.reshape(n, -1) for v in cols.values()]
    header = "\n".join([
        "VERSION 0.7", "FIELDS " + " ".join(cols), "SIZE " + " ".join(str(a.dtype.itemsize) for a in arrays),
        "TYPE " + " ".join(kinds[a.dtype.kind] for a in arrays), "COUNT " + " ".join(str(a.shape[1]) for a in arrays),
        f"WIDTH {n // 40}", "HEIGHT 40", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}", "DATA binary_compressed", ""])
    plain = b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)
    stream = lzf.compress(plain)
    assert stream is not None and len(stream) < len(plain) / 2
    path = tmp_path / f"synthetic_{seed}.pcd"
    path.write_bytes(header.encode() + struct.pack("<II", len(stream), len(plain)) + stream)
    return path, pts, cols


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_synthetic_files_with_every_field_type_read_alike_and_as_written(tmp_path, seed):
    """Both decoders give the written arrays back: points, rgb, label, f8, u2, u1, i4, COUNT 3."""
    path, pts, cols = _synthetic(tmp_path, seed=seed)
    fast = read_pcd(path, strict=False)
    _same_cloud(fast, read_pcd(path, strict=False, lzf_decoder="python"))
    cloud, fields = fast
    np.testing.assert_array_equal(cloud.points, pts)
    assert (cloud.width, cloud.height) == (50, 40)
    word = cols["rgb"].view("<u4")
    np.testing.assert_array_equal(cloud.colors, np.stack([(word >> 16) & 255, (word >> 8) & 255, word & 255], 1))
    assert set(fields) == {"label", "curvature", "ring", "intensity", "t", "descriptor"}
    for name in fields:
        assert fields[name].dtype == cols[name].dtype
        np.testing.assert_array_equal(fields[name], cols[name])
    assert fields["descriptor"].shape == (2000, 3) and fields["label"].flags.writeable


def test_write_pcd_compresses_with_liblzf_and_open3d_reads_it(tmp_path):
    """binary_compressed files we write are really compressed now, and still valid LZF for Open3D."""
    o3d = pytest.importorskip("open3d")
    pts = np.round(np.random.default_rng(4).uniform(-1, 1, size=(3000, 3)), 2).astype(np.float32)
    path = tmp_path / "c.pcd"
    write_pcd(path, Cloud(points=pts), data="binary_compressed")
    assert path.stat().st_size < 0.8 * pts.nbytes
    np.testing.assert_allclose(np.asarray(o3d.io.read_point_cloud(str(path)).points), pts, rtol=1e-6)
    np.testing.assert_array_equal(read_pcd(path)[0].points, pts)


def test_without_liblzf_the_pure_python_decoder_reads_the_same(tmp_path, monkeypatch, caplog):
    """The fallback when python-neo-lzf is missing: same arrays, and one warning that it is slow."""
    path, _, _ = _synthetic(tmp_path)
    expected = read_pcd(path, strict=False)
    monkeypatch.setattr(io, "_liblzf", None)
    monkeypatch.setattr(io, "LZF_DECODER", "python")
    monkeypatch.setattr(io, "_warned_python_lzf", False)
    with caplog.at_level("WARNING", logger="ksyn.perception"):
        _same_cloud(read_pcd(path, strict=False), expected)
        read_pcd(path, strict=False)
    assert sum("pure Python" in r.message for r in caplog.records) == 1
    with pytest.raises(ImportError, match="python-neo-lzf"):
        lzf_decompress(b"\0a", 1, "liblzf")


@pytest.mark.parametrize("decoder", ["auto", "python"])
def test_corrupt_stream_in_a_file_is_the_same_user_error_for_both_decoders(tmp_path, decoder):
    path, _, _ = _synthetic(tmp_path)
    raw = bytearray(path.read_bytes())
    raw[-40:] = b"\xff" * 40                                # back references before the start, or too long
    path.write_bytes(bytes(raw))
    with pytest.raises(UserInputError, match="corrupt LZF data") as info:
        read_pcd(path, strict=False, lzf_decoder=decoder)
    assert str(path) in str(info.value)
