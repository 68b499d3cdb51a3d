"""Point-cloud files: PCD (ascii, binary, binary_compressed, label field) and PLY; clear errors."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import Cloud
from ksyn_runtime.perception.io import (
    lzf_compress_literal,
    lzf_decompress,
    read_cloud,
    read_pcd,
    write_pcd,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def _data(rel: str) -> Path:
    path = DATA / rel
    if not path.is_file():
        pytest.skip(f"shared test data {path} is absent (a fresh clone has no ../shared)")
    return path


@pytest.mark.parametrize("name, n_points, n_finite, organized", [
    ("table_scene_mug_stereo_textured.pcd", 307200, 209280, True),
    ("milk_cartoon_all_small_clorox.pcd", 307200, 241407, True),
    ("bun0.pcd", 397, 397, False),
    ("sac_plane_test.pcd", 3283, 3283, False),
])
def test_pcl_clouds_have_the_published_point_counts(name, n_points, n_finite, organized):
    """PCL's test clouds: points in file order, NaN rows kept, finite counts as the README says."""
    cloud, fields = read_pcd(_data(f"pcl/{name}"))
    assert cloud.points.shape == (n_points, 3) and cloud.points.dtype == np.float32
    assert int(np.isfinite(cloud.points).all(axis=1).sum()) == n_finite
    assert (cloud.width, cloud.height) == ((640, 480) if organized else (0, 0))
    if name.startswith("bun0") or name.startswith("sac"):
        assert set(fields) == {"normal_x", "normal_y", "normal_z", "curvature"}


def test_binary_compressed_rgba_matches_open3d():
    """LZF column-order decoding and rgba unpacking agree with Open3D on a real capture."""
    o3d = pytest.importorskip("open3d")
    path = _data("pcl/table_scene_mug_stereo_textured.pcd")
    cloud, _ = read_pcd(path)
    ref = o3d.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(np.nan_to_num(cloud.points, nan=7.0),
                                  np.nan_to_num(np.asarray(ref.points).astype(np.float32), nan=7.0))
    np.testing.assert_array_equal(cloud.colors, np.rint(np.asarray(ref.colors) * 255).astype(np.uint8))


def test_mosd_label_field_is_kept():
    """mOSD's label field (which Open3D's legacy reader drops) comes back, 0 exactly where NaN."""
    cloud, fields = read_pcd(_data("mosd/test31.pcd"))
    label = fields["label"]
    assert label.dtype == np.uint32 and label.shape == (307200,)
    assert set(np.unique(label).tolist()) == {0, 1, 20, 30, 40}
    invalid = ~np.isfinite(cloud.points).all(axis=1)
    assert np.all(label[invalid] == 0)


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
def test_write_read_round_trip_keeps_order_nan_colour_and_label(tmp_path, data):
    """Every DATA kind round-trips points (NaN rows in place), rgb, an organized shape and labels."""
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(12, 3)).astype(np.float32)
    pts[[2, 7]] = np.nan
    colors = rng.integers(0, 256, size=(12, 3)).astype(np.uint8)
    label = rng.integers(0, 60, size=12).astype(np.uint32)
    path = tmp_path / f"c_{data}.pcd"
    write_pcd(path, Cloud(points=pts, colors=colors, width=4, height=3), {"label": label}, data=data)
    cloud, fields = read_cloud(path)
    np.testing.assert_array_equal(np.isnan(cloud.points), np.isnan(pts))
    np.testing.assert_allclose(np.nan_to_num(cloud.points), np.nan_to_num(pts), rtol=1e-6)
    np.testing.assert_array_equal(cloud.colors, colors)
    np.testing.assert_array_equal(fields["label"], label)
    assert (cloud.width, cloud.height) == (4, 3)


def test_our_binary_compressed_file_reads_in_open3d(tmp_path):
    """The literal-run LZF stream we write is valid LZF for other readers too."""
    o3d = pytest.importorskip("open3d")
    pts = np.random.default_rng(0).uniform(-1, 1, size=(500, 3)).astype(np.float32)
    path = tmp_path / "c.pcd"
    write_pcd(path, Cloud(points=pts), data="binary_compressed")
    np.testing.assert_allclose(np.asarray(o3d.io.read_point_cloud(str(path)).points), pts, rtol=1e-6)


def test_rgb_packed_in_a_float_and_rgba_as_uint32_decode_alike(tmp_path):
    """rgb's float bits and rgba's uint32 are the same 0x00RRGGBB word."""
    word = (200 << 16) | (100 << 8) | 7
    as_float = struct.unpack("<f", struct.pack("<I", word))[0]
    head = "VERSION 0.7\nFIELDS x y z {f}\nSIZE 4 4 4 4\nTYPE F F F {t}\nCOUNT 1 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n"
    a = tmp_path / "rgb.pcd"
    a.write_bytes(head.format(f="rgb", t="F").encode() + struct.pack("<3ff", 1, 2, 3, as_float))
    b = tmp_path / "rgba.pcd"
    b.write_bytes(head.format(f="rgba", t="U").encode() + struct.pack("<3fI", 1, 2, 3, word))
    for path in (a, b):
        assert read_pcd(path)[0].colors.tolist() == [[200, 100, 7]]


@settings(max_examples=50, deadline=None)
@given(st.binary(max_size=300))
def test_lzf_literal_stream_round_trips(data):
    """Any byte string survives literal-run LZF encoding."""
    assert lzf_decompress(lzf_compress_literal(data), len(data)) == data


def test_lzf_back_reference_may_overlap_its_output():
    """A back reference shorter than its length repeats a pattern (liblzf's run encoding)."""
    stream = bytes([1]) + b"ab" + bytes([(4 << 5) | 0, 1])   # literal "ab", then copy 6 from 2 back
    assert lzf_decompress(stream, 8) == b"abababab"
    long_ref = bytes([0]) + b"z" + bytes([7 << 5, 3, 0])     # length 7 + 3 + 2 = 12 from 1 back
    assert lzf_decompress(long_ref, 13) == b"z" * 13


def _pcd(tmp_path: Path, header: str, body: bytes = b"", name: str = "bad.pcd") -> Path:
    path = tmp_path / name
    path.write_bytes(header.encode() + body)
    return path


HEAD = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {d}\n"


@pytest.mark.parametrize("header, body, match", [
    (HEAD.format(n=10, d="binary"), b"\0" * 50, "truncated: binary data has 50 bytes"),
    (HEAD.format(n=2, d="ascii"), b"1 2 3\n", "truncated: 1 data lines, POINTS says 2"),
    (HEAD.format(n=2, d="ascii"), b"1 2 3\n4 5\n", "2 values on a data line, expected 3"),
    (HEAD.format(n=1, d="ascii"), b"1 x 3\n", "not a number in field 'y'"),
    (HEAD.format(n=4, d="binary_compressed"), struct.pack("<II", 100, 48) + b"\0" * 10,
     "truncated: 10 of 100 compressed bytes"),
    (HEAD.format(n=4, d="binary_compressed"), struct.pack("<II", 3, 48) + bytes([40, 9, 9]),
     "corrupt LZF data"),
    (HEAD.format(n=4, d="binary_compressed"), struct.pack("<II", 3, 47) + b"abc",
     "uncompressed size 47 != 4 points x 12 bytes"),
    (HEAD.format(n=1, d="binary").replace("x y z", "x y z bogus").replace("4 4 4", "4 4 4 4")
     .replace("F F F", "F F F F").replace("1 1 1", "1 1 1 1"), b"\0" * 16, "unknown field\\(s\\) bogus"),
    (HEAD.format(n=1, d="binary").replace("TYPE F F F", "TYPE F F Q"), b"\0" * 12, "unknown TYPE Q"),
    (HEAD.format(n=1, d="binary").replace("SIZE 4 4 4", "SIZE 4 4"), b"\0" * 12, "3 FIELDS .* but 2 SIZE"),
    (HEAD.format(n=3, d="binary").replace("WIDTH 3", "WIDTH 2"), b"\0" * 36, "WIDTH 2 x HEIGHT 1 != POINTS 3"),
    (HEAD.format(n=1, d="lzma"), b"", "unknown DATA 'lzma'"),
    (HEAD.format(n=1, d="binary").replace("FIELDS x y z", "FIELDS x y label"), b"\0" * 12,
     "no z field"),
    ("hello world\n", b"", "not a PCD header line"),
    ("VERSION 0.7\nFIELDS x y z\n", b"", "the header ends before its DATA line"),
])
def test_broken_pcd_files_raise_a_user_error_naming_the_file(tmp_path, header, body, match):
    """Truncated, corrupt or unknown content: UserInputError with the file's name and the problem."""
    path = _pcd(tmp_path, header, body)
    with pytest.raises(UserInputError, match=match) as info:
        read_pcd(path)
    assert str(path) in str(info.value)


def test_unknown_fields_are_kept_when_not_strict(tmp_path):
    """strict=False returns an unknown field among the extra fields."""
    head = HEAD.format(n=1, d="ascii").replace("x y z", "x y z bogus").replace("4 4 4", "4 4 4 4") \
        .replace("F F F", "F F F F").replace("1 1 1", "1 1 1 1")
    _, fields = read_pcd(_pcd(tmp_path, head, b"1 2 3 9.5\n"), strict=False)
    assert fields["bogus"].tolist() == [9.5]


def test_missing_file_and_unknown_suffix_are_user_errors(tmp_path):
    """A missing file or a .xyz file: a UserInputError, never a traceback."""
    with pytest.raises(UserInputError, match="point-cloud file not found"):
        read_cloud(tmp_path / "nope.pcd")
    with pytest.raises(UserInputError, match="unknown point-cloud format '.xyz'"):
        read_cloud(tmp_path / "a.xyz")
    bad = tmp_path / "a.ply"
    bad.write_text("not a ply")
    with pytest.raises(UserInputError, match="not a PLY file"):
        read_cloud(bad)


def test_ply_round_trip_through_open3d(tmp_path):
    """PLY points and colours come back through Open3D's tensor reader."""
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(50, 3))
    cols = rng.integers(0, 256, size=(50, 3)) / 255.0
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd.colors = o3d.utility.Vector3dVector(cols)
    path = tmp_path / "c.ply"
    o3d.io.write_point_cloud(str(path), pcd)
    cloud, _ = read_cloud(path)
    np.testing.assert_allclose(cloud.points, pts.astype(np.float32), rtol=1e-6)
    np.testing.assert_array_equal(cloud.colors, np.rint(cols * 255).astype(np.uint8))


@pytest.mark.parametrize("ascii_format", [False, True])
def test_truncated_ply_is_a_user_error(tmp_path, ascii_format):
    """Open3D pads a short PLY with zeros; the reader checks the size against the header."""
    o3d = pytest.importorskip("open3d")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.random.default_rng(2).normal(size=(40, 3))))
    path = tmp_path / "c.ply"
    o3d.io.write_point_cloud(str(path), pcd, write_ascii=ascii_format)
    raw = path.read_bytes()
    cut = tmp_path / "cut.ply"
    cut.write_bytes(raw[:len(raw) - 100])
    with pytest.raises(UserInputError, match="truncated") as info:
        read_cloud(cut)
    assert str(cut) in str(info.value)
    assert read_cloud(path)[0].points.shape == (40, 3)
