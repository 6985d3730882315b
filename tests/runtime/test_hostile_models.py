"""Hostile model files (issue 17): a game loads models at run time, so ``load`` must refuse
every malformed file with a one-line ``FormatError`` before it allocates what the file claims,
and never raise anything else. Each test mutates the bundled model ``samples/cmu07_walk.npz``;
the limits are documented in docs/model-format.md ("Limits")."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.runtime.hostile_files import (
    SAMPLE,
    array,
    edited,
    header,
    header_npy,
    members,
    npy,
    patch_member,
    refused,
    zip_members,
)
from varimo.runtime import npz_reader
from varimo.runtime.errors import FormatError, VarimoError
from varimo.runtime.model import load


def test_the_bundled_model_still_loads():
    assert load(SAMPLE).fps == 120


# 1. encryption and compression methods, refused from the zip directory


_ALLOWED = r"allowed methods are 0 \(stored\), 8 \(deflate\)"


@pytest.mark.parametrize("patch, match", [
    *((dict(method=m), rf"method {m}; {_ALLOWED}") for m in (1, 6, 9, 12, 14, 99)),
    (dict(flags=0x1), "is encrypted"),
    # class 4 from the directory alone: a declared size over the limit is never read
    (dict(size=2_600_000_000), "declares 2600000000 bytes uncompressed"),
])
def test_directory_entries_are_checked_before_reading(patch, match, tmp_path):
    """Methods other than stored and deflate, the encryption bit and false sizes: refused
    from the zip directory, naming the member."""
    path = zip_members(tmp_path / "d.npz", members(), zipfile.ZIP_STORED)
    patch_member(path, "first/mean.npy", **patch)
    refused(path, rf"first/mean\.npy.*{match}")


# 2. member names and count


def test_a_member_that_is_not_npy_is_refused(tmp_path):
    m = members()
    m["notes.txt"] = b"hello"
    refused(zip_members(tmp_path / "t.npz", m), r"unexpected member 'notes\.txt'")
    m = members()
    m["config_mean.npy"] = b"not an array at all"
    refused(zip_members(tmp_path / "n.npz", m), r"config_mean\.npy.*not a \.npy array")


def test_unexpected_member_names_are_refused(tmp_path):
    m = members()
    m["u0/c0/evil.npy"] = npy(np.zeros(3))
    refused(zip_members(tmp_path / "a.npz", m), "unexpected member 'u0/c0/evil.npy'")
    m = members()
    m["u999/c0/W.npy"] = npy(np.zeros((2, 2)))  # a name the format has, a unit not listed
    refused(zip_members(tmp_path / "b.npz", m), r"unexpected member u999/c0/W\.npy.*do not name it")


def test_many_extra_members_are_refused_before_any_is_read(tmp_path):
    m = members()
    tiny = npy(np.zeros(1))
    m.update({f"u{k}/rho.npy": tiny for k in range(100, 100 + npz_reader.MAX_MEMBERS)})
    refused(zip_members(tmp_path / "many.npz", m, zipfile.ZIP_STORED),
            rf"members; a model file has at most {npz_reader.MAX_MEMBERS}")


def test_path_traversal_names_write_nothing(tmp_path):
    m = members()
    m["../../evil.npy"] = npy(np.zeros(3))
    run = tmp_path / "run"
    run.mkdir()
    refused(zip_members(run / "p.npz", m), "unexpected member")
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["p.npz", "run"]


class _Touch:
    """Unpickling this touches a file: the proof that a pickle was (not) run."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_pickles_are_never_loaded(tmp_path):
    marker = tmp_path / "unpickled"
    buf = io.BytesIO()
    np.save(buf, np.array([_Touch(marker)], dtype=object), allow_pickle=True)
    m = members()
    m["first/mean.npy"] = buf.getvalue()
    refused(zip_members(tmp_path / "pk.npz", m), r"first/mean\.npy.*dtype '\|O'.*never objects")
    assert not marker.exists()


# 3. the header's size and nesting


def test_deeply_nested_header_is_refused(tmp_path):
    m = members()
    h = header()
    text = json.dumps(h)[:-1] + ', "deep": ' + "[" * 1000 + "]" * 1000 + "}"
    m["header.json.npy"] = header_npy(text)
    refused(zip_members(tmp_path / "deep.npz", m),
            r"header\.json nests 1001 levels deep; at most 32")


def test_brackets_inside_strings_do_not_count_as_nesting(tmp_path):
    m = members()
    h = header()
    h["provenance"]["note"] = "[" * 1000 + '\\"{'
    m["header.json.npy"] = header_npy(json.dumps(h))
    assert load(zip_members(tmp_path / "ok.npz", m)).fps == 120


def test_oversized_header_is_refused_from_the_directory(tmp_path):
    m = members()
    m["header.json.npy"] = header_npy(json.dumps(header()) + " " * (4 * 2**20))
    refused(zip_members(tmp_path / "big.npz", m),
            r"header\.json declares \d+ bytes; at most 4194304")


@pytest.mark.parametrize("text", ["Infinity", "NaN", "-Infinity", "1e400", "1" * 30])
def test_non_finite_numbers_and_long_integers_in_the_header_are_refused(text, tmp_path):
    m = members()
    raw = json.dumps(header()).replace('"fps": 120.0', f'"fps": {text}')
    assert text in raw
    m["header.json.npy"] = header_npy(raw)
    refused(zip_members(tmp_path / "inf.npz", m), r"header\.json: ")


# 4. zip bombs and npy headers that declare more than the member holds


def test_a_declared_shape_of_2_40_is_refused_before_allocation(tmp_path):
    m = members()
    good = npy(np.zeros(5))
    fake = good.replace(b"'shape': (5,)", b"'shape': (1099511627776,)")
    assert fake != good
    m["first/mean.npy"] = fake
    refused(zip_members(tmp_path / "shape.npz", m),
            r"first/mean\.npy.*declares shape \(1099511627776,\) of float64")


def test_a_deflate_bomb_is_refused_from_the_directory(tmp_path):
    """A real bomb: two members of 260 MB of deflated zeros each (0.5 MB on disk), each under
    the total limit, together over it."""
    path = tmp_path / "bomb.npz"
    bundled = members()
    head = npy(np.zeros(0))  # any header: the directory's sizes are refused first
    bombs = ("first/cov.npy", "start/cov.npy")
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, data in bundled.items():
            if name not in bombs:
                zf.writestr(name, data)
        chunk = bytes(1 << 20)
        for name in bombs:
            with zf.open(name, "w", force_zip64=True) as fh:
                fh.write(head)
                for _ in range(260):
                    fh.write(chunk)
    assert path.stat().st_size < 5_000_000
    refused(path, r"the members declare \d+ bytes uncompressed in total; a model file holds "
                  r"at most 536870912")


def test_npy_shape_is_checked_against_the_header_before_reading(tmp_path):
    m = members()
    m["config_mean.npy"] = npy(np.zeros(5))
    refused(zip_members(tmp_path / "cm.npz", m), r"config_mean.*shape \(5,\); expected \(133,\)")


@pytest.mark.parametrize("descr", [b"'<c16'", b"'<U3'", b"[('a', '<f8')]", b"'<f16'"])
def test_only_numeric_dtypes_are_read(descr, tmp_path):
    m = members()
    good = npy(np.zeros(2))
    m["first/mean.npy"] = good.replace(b"'<f8'", descr)
    refused(zip_members(tmp_path / "dt.npz", m), r"first/mean\.npy.*dtype")


def test_npy_header_errors_are_one_line(tmp_path):
    m = members()
    good = npy(np.zeros(2))
    m["first/mean.npy"] = good.replace(b"'fortran_order': False", b"'fortran_order': [[\n]]")
    err = refused(zip_members(tmp_path / "hd.npz", m), r"first/mean\.npy")
    assert "\n" not in err.message


# 5. values a later step relies on, range-checked at load

@pytest.mark.parametrize("fps", ["1e30", "1e-320", "0", "-120", "0.5", "1001"])
def test_fps_must_be_a_plausible_frame_rate(fps, tmp_path):
    text = json.dumps(header()).replace('"fps": 120.0', f'"fps": {fps}')
    refused(edited(tmp_path / "fps.npz", text), r"header field header\.fps must be a number "
                                                 r"in \[1, 1000\]")


@pytest.mark.parametrize("mpu", ["0", "-0.01", "1e300"])
def test_meters_per_unit_must_be_positive_and_plausible(mpu, tmp_path):
    text = json.dumps(header()).replace('"meters_per_unit": 0.01', f'"meters_per_unit": {mpu}')
    assert mpu in text
    refused(edited(tmp_path / "mpu.npz", text), r"skeleton\.meters_per_unit must be a number")


@pytest.mark.parametrize("value", [1e308, -1e308, np.inf, np.nan])
def test_predictor_arrays_must_be_finite_and_bounded(value, tmp_path):
    w = array("u0/c0/W").copy()
    w[0, 0] = value
    refused(edited(tmp_path / "w.npz", u0__c0__W=w), r"u0/c0.*W.*(NaN or infinite|outside)")


def test_scales_must_be_positive(tmp_path):
    xs = array("u3/c0/x_scale").copy()
    xs[1] = 0.0
    refused(edited(tmp_path / "xs.npz", u3__c0__x_scale=xs), r"u3/c0/x_scale.*outside")
    ls = -array("u3/c0/lengthscales")
    refused(edited(tmp_path / "ls.npz", u3__c0__lengthscales=ls), r"u3/c0/lengthscales")


def test_skeleton_offsets_must_be_plausible_lengths(tmp_path):
    off = array("skeleton/offsets").copy()
    off[5, 1] = 1e308
    refused(edited(tmp_path / "off.npz", skeleton__offsets=off),
            r"skeleton/offsets.*outside \[-100, 100\]")
    ends = array("skeleton/end_site_offsets") * 1e3
    refused(edited(tmp_path / "end.npz", skeleton__end_site_offsets=ends),
            r"skeleton/end_site_offsets")


def test_joint_lists_and_foot_thresholds_are_checked(tmp_path):
    h = header()
    h["feet"]["joints"] = [38, 430]
    refused(edited(tmp_path / "feet.npz", json.dumps(h)), r"feet\.joints must list joint")
    h = header()
    h["units"][2]["ancestors"] = ["hip"]
    refused(edited(tmp_path / "anc.npz", json.dumps(h)), r"units\[2\]\.ancestors")
    h = header()
    h["feet"]["contact_speed"] = -1
    refused(edited(tmp_path / "cs.npz", json.dumps(h)), r"feet\.contact_speed")
    for key, bad in (("root_grip", 1.5), ("root_grip", -0.1), ("stride_gain", 0.1)):
        h = header()
        h["feet"][key] = bad
        refused(edited(tmp_path / f"{key}.npz", json.dumps(h)), rf"feet\.{key} must be in")
    h = header()  # files from before the grip was measured: the root follows the feet fully
    h["feet"].pop("root_grip", None)
    h["feet"]["stride_gain"] = 1.2
    m = load(edited(tmp_path / "old.npz", json.dumps(h)))
    assert m.root_grip == 1.0 and m.stride_gain == 1.2
    h = header()
    h["units"][3]["unit"] = h["units"][2]["unit"]
    refused(edited(tmp_path / "dup.npz", json.dumps(h)), r"repeats a unit|unexpected member")


# 6. varimo info prints what it can when informational fields are malformed


def _lml_nan(h):
    h["summary"][0]["lml"] = "nan"


@pytest.mark.parametrize("edit, says", [
    (lambda h: h.update(summary=[5]), "1 summary row(s) malformed"),
    (lambda h: h.update(summary="x"), "summary: malformed in the file"),
    (_lml_nan, "1 summary row(s) malformed"),
    (lambda h: h.update(provenance="x"), "provenance: malformed in the file"),
    (lambda h: h["provenance"].update(options=[1], takes=7), "provenance: malformed"),
    (lambda h: h.update(held_dofs=3), "held_dofs: malformed in the file"),
    (lambda h: h["features"].update(root_outputs=5), "features: malformed in the file"),
])
def test_info_reports_malformed_informational_fields(edit, says, tmp_path, capsys):
    from varimo.cli import main

    h = header()
    edit(h)
    path = edited(tmp_path / "info.npz", json.dumps(h))
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert says in out
    assert "feet: lAnkle" in out or "feet: " in out  # the lines after it are still printed
    assert "skeleton: 43 joints" in out


# 8. property: any mutation of the header's values or the arrays' bytes loads or is refused

_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                 max_size=4),
    max_leaves=8)


def _paths(node, here=()) -> list[tuple]:
    """Every key path of the header (to objects, lists and leaves alike)."""
    out = [here] if here else []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(
        node, list) else ()
    for k, v in items:
        out += _paths(v, here + (k,))
    return out


_HEAD = header()
_ALL = _paths(_HEAD)
#: the paths the load reads (the informational fields would otherwise be most of the draws)
_CORE = [p for p in _ALL if p[0] not in ("summary", "provenance", "held_dofs")]
_ARRAYS = sorted(n for n in members() if n != "header.json.npy")

_header_edit = st.tuples(st.just("header"), st.sampled_from(_CORE) | st.sampled_from(_ALL),
                         _JSON)
_byte_edit = st.tuples(st.just("bytes"), st.sampled_from(_ARRAYS),
                       st.tuples(st.integers(0, 2**20), st.binary(min_size=1, max_size=8)))
_value_edit = st.tuples(st.just("value"), st.sampled_from(_ARRAYS),
                        st.tuples(st.integers(0, 2**20), st.floats(allow_nan=True,
                                                                    allow_infinity=True)))


def _mutated(edits) -> dict[str, bytes]:
    h = json.loads(json.dumps(_HEAD))
    m = dict(_MEMBERS)
    # value edits read the member as an array, so they come before byte edits may break it
    for kind, where, what in sorted(edits, key=lambda e: e[0] == "bytes"):
        if kind == "header":
            node = h
            for k in where[:-1]:
                node = node[k]
            if isinstance(node, (dict, list)):
                node[where[-1]] = what
        elif kind == "bytes":
            at, data = what
            raw = bytearray(m[where])
            at %= len(raw)
            raw[at:at + len(data)] = data
            m[where] = bytes(raw)
        else:
            a = np.load(io.BytesIO(m[where]))
            if a.size and a.dtype.kind == "f":
                a = a.copy()
                a.flat[what[0] % a.size] = what[1]
                m[where] = npy(a)
    m["header.json.npy"] = header_npy(json.dumps(h, allow_nan=True))
    return m


_MEMBERS = members()


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.lists(_header_edit | _byte_edit | _value_edit, min_size=1, max_size=3))
def test_mutated_models_load_or_raise_format_error(tmp_path, edits):
    path = zip_members(tmp_path / "mutated.npz", _mutated(edits), zipfile.ZIP_STORED)
    try:
        model = load(path)
    except FormatError as exc:
        assert "\n" not in str(exc)
        return
    try:
        v = model.sample(1, 5, seed=0)
    except VarimoError:
        return
    assert np.all(np.isfinite(v.root_translation)) and np.all(np.isfinite(v.rotations))


def test_version_1_files_still_load_as_the_papers_model(tiny_model, tmp_path):
    """A version-1 file (no ``dynamics`` field) passes the new member and header checks and
    samples exactly what the same model as version 2 samples."""
    src = tiny_model("paper")
    with zipfile.ZipFile(src) as zf:
        m = {n: zf.read(n) for n in zf.namelist()}
    h = json.loads(np.load(io.BytesIO(m["header.json.npy"])).tobytes())
    h["version"] = 1
    del h["dynamics"]
    m["header.json.npy"] = header_npy(json.dumps(h))
    old = load(zip_members(tmp_path / "v1.npz", m))
    assert old.dynamics == "paper"
    a, b = old.sample(1, 8, seed=2), load(src).sample(1, 8, seed=2)
    assert np.array_equal(a.rotations, b.rotations)
    assert np.array_equal(a.root_translation, b.root_translation)
