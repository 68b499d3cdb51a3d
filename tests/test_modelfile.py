"""Model files (`ksyn_runtime.modelfile`): one layout for both models, old layouts read, hostile files refused.

Every hostile file must give a `ModelFileError` (one line, naming the file) and `ksyn model info` exit
code 2 with that line on stderr, never a traceback.
"""

from __future__ import annotations

import io
import json
import os
import re
import struct
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ksyn_inspire.spec import JOINT_NAMES as INSPIRE_JOINTS

from ksyn_runtime import modelfile
from ksyn_runtime.cli import main
from ksyn_runtime.errors import ModelFileError
from ksyn_runtime.perception.classifier import Classifier
from ksyn_runtime.synergy import GMR, Primitive, SynergyModel, SynergySubspace


def _synergy_model() -> SynergyModel:
    rng = np.random.default_rng(1)
    Q = np.outer(rng.uniform(0, 1, 60), [1.2, 1.1, 1.0, 0.9, 0.6, 0.3]) + 0.05 * rng.normal(size=(60, 6))
    sub = SynergySubspace.fit(Q, 2, joint_names=INSPIRE_JOINTS)
    t = np.linspace(0, 1, 20)
    e = np.c_[np.linspace(-0.5, 0.8, 20), 0.1 * np.sin(2 * t)]
    m, c = GMR.fit(np.tile(t, 3), np.tile(e, (3, 1)) + 0.02 * rng.normal(size=(60, 2)), 3).predict(t)
    prims = [Primitive(name="tripod", kind="grasp", t=t, mean=m, cov=c),
             Primitive(name="rotation", kind="manipulation", t=t, mean=m[::-1].copy(), cov=c)]
    return SynergyModel(sub, prims, hand="inspire", objects=["lemon"], metadata={"sources": ["unit test"]})


def _classifier() -> Classifier:
    rng = np.random.default_rng(2)
    X = np.concatenate([rng.normal(loc=3 * k, size=(6, 4)) for k in range(3)])
    y = [c for c in ("bulb", "cream", "lemon") for _ in range(6)]
    return Classifier.fit(X, y, cv=3)


@pytest.fixture(scope="module")
def synergy_bytes() -> bytes:
    return _synergy_model().to_bytes()


@pytest.fixture(scope="module")
def classifier() -> Classifier:
    return _classifier()


def _unpack(blob: bytes) -> tuple[dict, dict[str, np.ndarray]]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return json.loads(arrays.pop("metadata").tobytes()), arrays


def _pack(meta, arrays: dict[str, np.ndarray], key: str = "metadata") -> bytes:
    buf = io.BytesIO()
    text = meta if isinstance(meta, str) else json.dumps(meta)
    np.savez(buf, **{key: np.frombuffer(text.encode(), np.uint8)}, **arrays)
    return buf.getvalue()


def _info_exits_2(path, capsys) -> str:
    """`ksyn model info PATH` exits 2 with one line naming the file; returns that line."""
    assert main(["model", "info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ksyn: error: {path}: "), err
    return lines[0]


# ---- one layout, old layouts still read ----------------------------------------------------------
def test_both_models_use_one_layout(synergy_bytes, classifier):
    for blob, fmt in ((synergy_bytes, "ksyn-synergy-model"), (classifier.to_bytes(), "ksyn-perception-svm")):
        meta, arrays = _unpack(blob)
        assert meta["format"] == fmt and meta["format_version"] == 2 and "version" not in meta
        assert all(a.dtype.kind in "biuf" for a in arrays.values())


def test_reads_the_old_synergy_layout(synergy_bytes, tmp_path):
    """Format version 1: `metadata` as a 0-d string array."""
    meta, arrays = _unpack(synergy_bytes)
    meta["format_version"] = 1
    np.savez(tmp_path / "v1.npz", metadata=np.array(json.dumps(meta)), **arrays)
    model = SynergyModel.load(tmp_path / "v1.npz", hand="inspire")
    np.testing.assert_array_equal(model.E, arrays["E"])
    assert list(model.primitives) == ["tripod", "rotation"]


def test_reads_the_old_perception_layout(classifier, tmp_path):
    """Format version 1: `meta_json` with `version` instead of `format_version`."""
    meta, arrays = _unpack(classifier.to_bytes())
    del meta["format_version"]
    meta["version"] = 1
    (tmp_path / "v1.npz").write_bytes(_pack(meta, arrays, key="meta_json"))
    old = Classifier.load(tmp_path / "v1.npz")
    X = np.random.default_rng(3).normal(size=(5, 4)) * 3
    np.testing.assert_allclose(old.predict_proba(X), classifier.predict_proba(X), atol=1e-12)


def test_newer_version_says_how_to_retrain(synergy_bytes, classifier, tmp_path):
    meta, arrays = _unpack(synergy_bytes)
    (tmp_path / "s.npz").write_bytes(_pack({**meta, "format_version": 3}, arrays))
    with pytest.raises(ModelFileError, match=r"format version 3 is newer than this ksyn reads \(2\); "
                                             r"retrain with 'ksyn train synergies"):
        SynergyModel.load(tmp_path / "s.npz")
    meta, arrays = _unpack(classifier.to_bytes())
    (tmp_path / "p.npz").write_bytes(_pack({**meta, "format_version": 9}, arrays))
    with pytest.raises(ModelFileError, match="retrain with 'ksyn train perception'"):
        Classifier.load(tmp_path / "p.npz")


def test_one_model_kind_refuses_the_other(synergy_bytes, classifier, tmp_path):
    (tmp_path / "svm.npz").write_bytes(classifier.to_bytes())
    (tmp_path / "syn.npz").write_bytes(synergy_bytes)
    with pytest.raises(ModelFileError, match="not a ksyn synergy model .format 'ksyn-perception-svm'"):
        SynergyModel.load(tmp_path / "svm.npz")
    with pytest.raises(ModelFileError, match="not a ksyn perception model .format 'ksyn-synergy-model'"):
        Classifier.load(tmp_path / "syn.npz")


def test_model_info_describes_both_kinds(synergy_bytes, classifier, tmp_path, capsys):
    (tmp_path / "svm.npz").write_bytes(classifier.to_bytes())
    (tmp_path / "syn.npz").write_bytes(synergy_bytes)
    assert main(["model", "info", str(tmp_path / "svm.npz")]) == 0
    out = capsys.readouterr().out
    assert "classes     3: bulb, cream, lemon" in out and "4 features" in out
    assert main(["model", "info", str(tmp_path / "svm.npz"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["format"] == "ksyn-perception-svm" and d["n_features"] == 4 and d["classes"] == ["bulb", "cream", "lemon"]
    assert main(["model", "info", str(tmp_path / "syn.npz")]) == 0
    assert "hand        inspire  (6 joints" in capsys.readouterr().out
    assert main(["model", "info", str(tmp_path / "svm.npz"), "--hand", "inspire"]) == 2
    assert "--hand applies to synergy models" in capsys.readouterr().err


# ---- hostile metadata ----------------------------------------------------------------------------
WRONG_FIELDS = [
    ("format_version", "2", "'format_version' must be an integer >= 1"),
    ("format_version", True, "'format_version' must be an integer >= 1"),
    ("hand", 7, "'hand' must be a string, got 7"),
    ("joint_names", 6, "'joint_names' must be a list of unique strings"),
    ("joint_names", [1, 2, 3, 4, 5, 6], "'joint_names' must be a list of unique strings"),
    ("joint_names", ["a"] * 6, "'joint_names' must be a list of unique strings"),
    ("n_components", None, "'n_components' is missing"),
    ("n_components", "2", "'n_components' must be an integer in \\[1, 6\\]"),
    ("n_components", 99, "'n_components' must be an integer in \\[1, 6\\]"),
    ("primitives", [1, 2], "'primitives' must be a list of JSON objects"),
    ("primitives", {"name": "x"}, "'primitives' must be a list of JSON objects"),
    ("primitives", [{"name": 3, "kind": "grasp"}], "metadata.primitives\\[0\\].name must be a string"),
    ("primitives", [{"name": "x", "kind": "wave"}], "kind must be one of"),
    ("objects", "lemon", "'objects' must be a list of strings"),
    ("kmp", [1], "'kmp' must be a JSON object"),
    ("kmp", {"lam": "big"}, "metadata.kmp.lam must be a positive number, got 'big'"),
    ("kmp", {"length_scale": -1}, "metadata.kmp.length_scale must be a positive number"),
    ("geometry", "abc", "'geometry' must be a JSON object"),
    ("geometry", {"joint_names": 1}, "hand geometry: missing keys"),
    ("extra", 5, "'extra' must be a JSON object, got 5"),
]


@pytest.mark.parametrize(("key", "value", "message"), WRONG_FIELDS)
def test_wrong_typed_metadata_is_one_line_and_exit_2(synergy_bytes, tmp_path, capsys, key, value, message):
    meta, arrays = _unpack(synergy_bytes)
    path = tmp_path / "bad.npz"
    path.write_bytes(_pack({**meta, key: value}, arrays))
    with pytest.raises(ModelFileError, match=message) as info:
        SynergyModel.load(path)
    assert info.value.path == str(path) and "\n" not in str(info.value)
    _info_exits_2(path, capsys)


def test_wrong_typed_perception_metadata(classifier, tmp_path):
    meta, arrays = _unpack(classifier.to_bytes())
    for key, value, message in [("classes", "abc", "'classes' must be a list of unique strings"),
                                ("classes", ["a", "a", "b"], "unique strings"),
                                ("gamma", "1", "'gamma' must be a positive number"),
                                ("temperature", -1.0, "'temperature' must be a positive number"),
                                ("unknown_threshold", [0.5], "'unknown_threshold' must be a finite number >= 0.0"),
                                ("novelty_limit", {}, "'novelty_limit' must be a positive number")]:
        path = tmp_path / f"{key}.npz"
        path.write_bytes(_pack({**meta, key: value}, arrays))
        with pytest.raises(ModelFileError, match=message):
            Classifier.load(path)
    path = tmp_path / "null.npz"        # a null optional field means its default
    path.write_bytes(_pack({**meta, "unknown_threshold": None}, arrays))
    assert Classifier.load(path).unknown_threshold == 0.5


JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**20, 10**20) | st.floats() | st.text(max_size=8),
                    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=4),
                    max_leaves=12)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(["format_version", "hand", "joint_names", "n_components", "primitives", "objects",
                            "kmp", "geometry", "extra", "units", "versions"]), value=JSON)
def test_any_json_in_any_synergy_field_loads_or_is_refused(synergy_bytes, tmp_path, key, value):
    meta, arrays = _unpack(synergy_bytes)
    path = tmp_path / "h.npz"
    path.write_bytes(_pack({**meta, key: value}, arrays))
    try:
        model = SynergyModel.load(path)
    except ModelFileError as exc:
        assert exc.path == str(path) and "\n" not in str(exc)
    else:
        json.dumps(model.describe())           # what `ksyn model info --json` prints


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(["format_version", "classes", "gamma", "temperature", "unknown_threshold",
                            "novelty_limit", "n_train"]), value=JSON)
def test_any_json_in_any_perception_field_loads_or_is_refused(classifier, tmp_path, key, value):
    meta, arrays = _unpack(classifier.to_bytes())
    path = tmp_path / "h.npz"
    path.write_bytes(_pack({**meta, key: value}, arrays))
    try:
        clf = Classifier.load(path)
    except ModelFileError as exc:
        assert exc.path == str(path)
    else:
        p = clf.predict_proba(np.zeros((1, 4)))
        assert p.shape == (1, 3) and np.isclose(p.sum(), 1.0)


# ---- hostile arrays and containers ---------------------------------------------------------------
def _npy_member(header: dict, payload: bytes = b"") -> bytes:
    """An `.npy` 1.0 member with exactly `header` (no check of its claims)."""
    text = repr(header).encode("latin1")
    pad = 64 - (10 + len(text) + 1) % 64
    text += b" " * pad + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text + payload


def _zip(tmp_path, name: str, members: dict[str, bytes]):
    path = tmp_path / name
    with zipfile.ZipFile(path, "w") as zf:
        for member, data in members.items():
            zf.writestr(member, data)
    return path


def test_hostile_arrays(synergy_bytes, tmp_path, capsys):
    meta, arrays = _unpack(synergy_bytes)
    cases = {
        "missing_E.npz": ({k: v for k, v in arrays.items() if k != "E"}, "missing array 'E'"),
        "text_E.npz": ({**arrays, "E": np.array([["a", "b"]] * 6)}, "array 'E' has dtype <U1, expected numbers"),
        "bool_E.npz": ({**arrays, "E": np.ones((6, 2), bool)}, "array 'E' has dtype bool, expected float"),
        "complex_E.npz": ({**arrays, "E": np.ones((6, 2), complex)}, "array 'E' has dtype complex128"),
        "struct_q0.npz": ({**arrays, "q0": np.zeros(6, dtype=[("a", "f8")])}, "array 'q0' has dtype"),
        "nan_q0.npz": ({**arrays, "q0": np.full(6, np.nan)}, "array 'q0' holds NaN"),
        "flat_E.npz": ({**arrays, "E": arrays["E"].ravel()}, "array 'E' has 1 dimensions"),
        "short_t.npz": ({**arrays, "p0_t": arrays["p0_t"][:5]}, "primitive 'tripod': arrays of shapes"),
        "object.npz": ({**arrays, "p1_cov": np.array([{"x": 1}], dtype=object)}, "pickled Python objects"),
    }
    for name, (arrs, message) in cases.items():
        path = tmp_path / name
        path.write_bytes(_pack(meta, arrs))
        with pytest.raises(ModelFileError, match=message):
            SynergyModel.load(path)
        assert re.search(message, _info_exits_2(path, capsys))


def test_huge_and_lying_arrays_are_refused_before_allocation(synergy_bytes, tmp_path, capsys):
    meta, _ = _unpack(synergy_bytes)
    meta_member = _npy_member({"descr": "|u1", "fortran_order": False, "shape": (len(json.dumps(meta)),)},
                              json.dumps(meta).encode())
    huge = _zip(tmp_path, "huge.npz", {"metadata.npy": meta_member, "E.npy": _npy_member(
        {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})})
    with pytest.raises(ModelFileError, match=r"array 'E' of shape \(1000000000000,\) \(8000000000000 bytes\) "
                                             r"is larger than a model file may hold"):
        SynergyModel.load(huge)
    _info_exits_2(huge, capsys)
    # a header claiming 1000 floats with 8 bytes behind it: a clear "damaged" error
    short = _zip(tmp_path, "short.npz", {"metadata.npy": meta_member, "E.npy": _npy_member(
        {"descr": "<f8", "fortran_order": False, "shape": (1000,)}, b"\0" * 8)})
    with pytest.raises(ModelFileError, match="damaged .npz"):
        SynergyModel.load(short)
    _info_exits_2(short, capsys)
    negative = _zip(tmp_path, "neg.npz", {"metadata.npy": meta_member, "E.npy": _npy_member(
        {"descr": "<f8", "fortran_order": False, "shape": (-1,)})})
    with pytest.raises(ModelFileError):
        SynergyModel.load(negative)
    # the sum of arrays is bounded too
    small = modelfile.Limits(array_bytes=1000)
    ok = tmp_path / "ok.npz"
    ok.write_bytes(synergy_bytes)
    with pytest.raises(ModelFileError, match="larger than a model file may hold|add up to more"):
        modelfile.read(ok, "ksyn-synergy-model", 2, limits=small)
    with pytest.raises(ModelFileError, match="archive has .* members, more than"):
        modelfile.read(ok, "ksyn-synergy-model", 2, limits=modelfile.Limits(members=3))
    with pytest.raises(ModelFileError, match="file of .* bytes is larger than"):
        modelfile.read(ok, "ksyn-synergy-model", 2, limits=modelfile.Limits(file_bytes=100))


def test_hostile_containers(synergy_bytes, tmp_path, capsys):
    meta, arrays = _unpack(synergy_bytes)
    (tmp_path / "text.npz").write_text("hello")
    (tmp_path / "empty.npz").write_bytes(b"")
    (tmp_path / "cut.npz").write_bytes(synergy_bytes[: len(synergy_bytes) // 2])
    (tmp_path / "dir.npz").mkdir()
    os.mkfifo(tmp_path / "fifo.npz")          # opening it would block for ever
    (tmp_path / "nometa.npz").write_bytes(_pack(meta, arrays, key="other"))
    (tmp_path / "notjson.npz").write_bytes(_pack("{not json", arrays))
    (tmp_path / "deep.npz").write_bytes(_pack("[" * 100_000 + "]" * 100_000, arrays))
    (tmp_path / "list.npz").write_bytes(_pack("[1, 2]", arrays))
    buf = io.BytesIO()
    np.savez(buf, metadata=np.frombuffer(b"\xff\xfe{}", np.uint8), **arrays)
    (tmp_path / "latin.npz").write_bytes(buf.getvalue())
    _zip(tmp_path, "member.npz", {"metadata.npy": b"x", "readme.txt": b"hi"})
    expected = {
        "text.npz": "not a ksyn synergy model file \\(not an .npz archive\\)",
        "empty.npz": "not an .npz archive", "cut.npz": "damaged .npz",
        "dir.npz": "is a directory", "fifo.npz": "not a regular file",
        "nometa.npz": "no 'metadata' entry", "notjson.npz": "metadata is not valid JSON",
        "deep.npz": "metadata is not valid JSON", "list.npz": "metadata must be a JSON object, got list",
        "latin.npz": "metadata is not UTF-8", "member.npz": "archive member 'readme.txt' is not a .npy array",
        "missing.npz": "no such synergy model file",
    }
    for name, message in expected.items():
        path = tmp_path / name
        with pytest.raises(ModelFileError, match=message):
            SynergyModel.load(path)
        assert re.search(message, _info_exits_2(path, capsys))
        with pytest.raises(ModelFileError):
            Classifier.load(path)


def test_writing_refuses_what_reading_would(tmp_path):
    with pytest.raises(ValueError, match="only numeric arrays"):
        modelfile.to_bytes("x", 1, {}, {"a": np.array(["text"])})
    with pytest.raises(ValueError, match="reserved"):
        modelfile.to_bytes("x", 1, {}, {"metadata": np.zeros(2)})


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_damaged_bytes_load_or_are_refused(data):
    """Random byte overwrites and truncations of a real file: a model or a ModelFileError, nothing else."""
    import tempfile

    blob = bytearray(_SYNERGY_PLAIN if data.draw(st.booleans()) else _SYNERGY_COMPRESSED)
    for _ in range(data.draw(st.integers(1, 8))):
        blob[data.draw(st.integers(0, len(blob) - 1))] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        blob = blob[: data.draw(st.integers(0, len(blob)))]
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "m.npz")
        with open(path, "wb") as f:
            f.write(blob)
        try:
            SynergyModel.load(path)
        except ModelFileError as exc:
            assert exc.path == path and "\n" not in str(exc)


def _plain_copy(blob: bytes) -> bytes:
    """The same model stored uncompressed, so byte damage reaches the numbers and the JSON too."""
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


_SYNERGY_COMPRESSED = _synergy_model().to_bytes()
_SYNERGY_PLAIN = _plain_copy(_SYNERGY_COMPRESSED)
