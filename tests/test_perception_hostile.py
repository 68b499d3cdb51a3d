"""Hostile point-cloud files (issue 9 §3): `ksyn detect` exits 2 with one line naming the file.

Never a traceback, never a hang, never a huge allocation: COUNT 2 or a huge COUNT on a field, POINTS
far beyond the data, an LZF bomb, PLY headers with a bare `property` line or without x/y/z, garbage
vertex rows (which Open3D would read as uninitialised memory), FIFOs and devices.
"""

from __future__ import annotations

import json
import os
import struct

import pytest

from ksyn_runtime.cli import main
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.perception.io import MAX_CLOUD_BYTES, read_pcd

HEAD = "VERSION 0.7\nFIELDS {f}\nSIZE {s}\nTYPE {t}\nCOUNT {c}\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {d}\n"
XYZ = {"f": "x y z", "s": "4 4 4", "t": "F F F", "c": "1 1 1"}
PLY = "ply\nformat {fmt} 1.0\nelement vertex {n}\n{props}end_header\n"
PROPS = "property float x\nproperty float y\nproperty float z\n"


def _pcd(body: bytes = b"\0" * 64, n: int = 2, d: str = "binary", **kw: str) -> bytes:
    return HEAD.format(**{**XYZ, **kw}, n=n, d=d).encode() + body


def _lzf_zeros(total: int) -> bytes:
    """An LZF stream of `total` >= 8 zero bytes (3 bytes per 264: the largest ratio LZF has).

    One literal zero, then back references to the byte before: full ones of 264 bytes and a last
    one of 3..266 bytes, split in two when it is over 264.
    """
    full, tail = divmod(total - 1, 264)
    if tail < 3:
        full, tail = full - 1, tail + 264
    last = [tail] if tail <= 264 else [tail - 132, 132]
    ref = b"".join(bytes([7 << 5, n - 9, 0]) if n >= 9 else bytes([(n - 2) << 5, 0]) for n in last)
    return bytes([0, 0]) + bytes([7 << 5, 255, 0]) * full + ref


def _bomb(points: int) -> bytes:
    stream = _lzf_zeros(points * 16)
    return _pcd(struct.pack("<II", len(stream), (points * 16) & 0xFFFFFFFF) + stream, n=points,
                d="binary_compressed", f="x y z rgb", s="4 4 4 4", t="F F F F", c="1 1 1 1")


CASES = {
    "count2_x.pcd": (_pcd(b"\0" * 32, c="2 1 1"), "field 'x' has COUNT 2"),
    "count2_label.pcd": (_pcd(b"\0" * 40, f="x y z label", s="4 4 4 4", t="F F F U", c="1 1 1 2"),
                         "field 'label' has COUNT 2"),
    "count_huge.pcd": (_pcd(c="1 1 1000000000000"), "COUNT 1000000000000"),
    "count0.pcd": (_pcd(c="1 0 1"), "field 'y' has COUNT 0"),
    "points_huge.pcd": (_pcd(n=10**12), "POINTS 1000000000000 of 12 bytes"),
    "points_huge_compressed.pcd": (_pcd(struct.pack("<II", 4, 0) + b"\0" * 4, n=10**9, d="binary_compressed"),
                                   "POINTS 1000000000 of 12 bytes is 12000000000 bytes of point data"),
    # 1.3 GB of point data in a 14.7 MB file: refused from the header, nothing decoded.
    "lzf_bomb.pcd": (_bomb(81_000_000), "POINTS 81000000 of 16 bytes is 1296000000 bytes"),
    # A header saying 48 bytes over a stream of 64 kB: decoding stops at 48.
    "lzf_overflow.pcd": (_pcd(struct.pack("<II", len(_lzf_zeros(1 << 16)), 48) + _lzf_zeros(1 << 16), n=4,
                              d="binary_compressed"), "decompresses to more than 48 bytes"),
    "bare_property.ply": (PLY.format(fmt="ascii", n=1, props="property\nproperty float y\n").encode() + b"1 2\n",
                          "bad PLY property line 'property'"),
    "no_xyz.ply": (PLY.format(fmt="ascii", n=2, props="property float a\nproperty float b\n").encode()
                   + b"1 2\n3 4\n", "has no x, y, z property"),
    "no_z_binary.ply": (PLY.format(fmt="binary_little_endian", n=1, props="property float x\nproperty float y\n")
                        .encode() + b"\0" * 8, "has no z property"),
    "garbage_rows.ply": (PLY.format(fmt="ascii", n=2, props=PROPS).encode() + b"1 2 3\na b c\n",
                         "not a number on a vertex line"),
    "short_row.ply": (PLY.format(fmt="ascii", n=2, props=PROPS).encode() + b"1 2 3\n4 5\n",
                      "2 values on a vertex line"),
    "huge_vertex.ply": (PLY.format(fmt="binary_little_endian", n=10**11, props=PROPS).encode(), "truncated"),
    "negative_vertex.ply": (PLY.format(fmt="ascii", n=-1, props=PROPS).encode(), "bad PLY element line"),
    "bad_type.ply": (PLY.format(fmt="ascii", n=1, props=PROPS.replace("float x", "flaot x")).encode() + b"1 2 3\n",
                     "bad PLY property line 'property flaot x'"),
    "bad_format.ply": (PLY.format(fmt="binary_middle_endian", n=1, props=PROPS).encode(), "bad PLY format line"),
    "long_header_line.pcd": (b"VERSION 0.7\nFIELDS " + b"x " * 100_000 + b"\n", "header line over 65536 bytes"),
    "face_first.ply": (PLY.format(fmt="binary_little_endian", n=3, props=PROPS).replace(
        "element vertex", "element face 1\nproperty list uchar int vertex_indices\nelement vertex").encode()
        + b"\3" + b"\0" * 12 + b"\0" * 10, "unsupported PLY layout"),
    "vertex_list.ply": (PLY.format(fmt="binary_little_endian", n=3, props=PROPS + "property list uchar float e\n")
                        .encode() + b"\0" * 5, "unsupported PLY layout"),
    "no_end_header.ply": (b"ply\nformat ascii 1.0\n" + b"comment padding\n" * 5000, "no end_header line"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_hostile_cloud_file_is_one_line_exit_2(tmp_path, capsys, name):
    data, match = CASES[name]
    path = tmp_path / name
    path.write_bytes(data)
    code = main(["detect", str(path), "--json"])
    out, err = capsys.readouterr()
    assert code == 2
    doc = json.loads(out)                                  # --json: the error as one JSON line too
    assert doc["status"] == "ERROR" and doc["exit"] == 2 and doc["error"].startswith(str(path))
    assert match in doc["error"]
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ksyn: error: {path}"), err
    assert match in lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("make", ["fifo", "folder", "device"])
def test_non_regular_files_are_refused_without_blocking(tmp_path, capsys, make):
    """A FIFO would block a plain open() forever; a device never ends; a folder is not a cloud."""
    path = tmp_path / "cloud.pcd"
    if make == "fifo":
        os.mkfifo(path)
    elif make == "folder":
        path.mkdir()
    else:
        if not os.path.exists("/dev/zero"):
            pytest.skip("no /dev/zero")
        path.symlink_to("/dev/zero")
    assert main(["detect", str(path)]) == 2
    err = capsys.readouterr().err
    expected = {"fifo": "is a FIFO", "folder": "is a folder", "device": "is a device"}[make]
    assert expected in err and "Traceback" not in err


def test_a_bomb_under_the_limit_decodes_only_what_the_header_declares(tmp_path):
    """The size check is on the header's POINTS: a smaller limit refuses a file the default accepts."""
    path = tmp_path / "b.pcd"
    path.write_bytes(_bomb(200_000))                       # 3.2 MB of zeros from 36 kB
    cloud, _ = read_pcd(path)
    assert cloud.points.shape == (200_000, 3) and not cloud.points.any()
    with pytest.raises(UserInputError, match="the limit is 1000000 bytes"):
        read_pcd(path, max_bytes=1_000_000)
    assert 200_000 * 16 < MAX_CLOUD_BYTES


def test_oversized_file_is_refused_before_reading(tmp_path, capsys):
    path = tmp_path / "big.pcd"
    with open(path, "wb") as f:
        f.write(_pcd(b"", n=1))
        f.truncate(MAX_CLOUD_BYTES + 1)                     # sparse: no disk used
    assert main(["detect", str(path)]) == 2
    assert f"is {MAX_CLOUD_BYTES + 1} bytes; the limit is {MAX_CLOUD_BYTES} bytes" in capsys.readouterr().err
