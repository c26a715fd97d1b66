"""Unit tests of targeting_core.markups: Slicer Line and Fiducial markups read (LPS/RAS, every
refusal with its message), written (valid against Slicer's schema, read back exactly)."""

import copy
import json
import math
import pathlib

import jsonschema
import numpy as np
import pytest

from targeting_core import markups as mk
from targeting_core.share_files import MAX_FILE_BYTES

SCHEMA = json.loads((pathlib.Path(__file__).parent / "data" / "markups-schema-v1.0.3.json").read_text())
VALIDATOR = jsonschema.Draft7Validator(SCHEMA)

LINES = (mk.LineMarkup("L-HIPP", [12.5, -40.25, 60.0], [3.0, -10.0, 20.0]),
         mk.LineMarkup("R-HIPP", [-60.125, 5.0, 55.5], [-20.0, 1.0, 18.0]))
FIDUCIALS = mk.FiducialSet(("F1", "F2", "F3", "F4"),
                           [[-6.24, -63.27, 68.65], [-71.08, -8.92, 82.01], [69.32, -23.73, 76.72],
                            [-52.79, 54.03, 101.73]], 0.3)


def _write(tmp_path, data, name="plan.mrk.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


def _lines_doc():
    return mk.lines_to_markups(LINES, "two test lines")


def _fiducials_doc():
    return mk.fiducials_to_markups(FIDUCIALS, "four test fiducials")


def _schema_errors(data):
    return [error.message[:120] for error in VALIDATOR.iter_errors(data)]


# ------------------------------------------------------------------------------- what we write


def test_written_lines_validate_against_slicer_schema_and_read_back_exactly(tmp_path):
    path = mk.write_lines(tmp_path / "plan.mrk.json", LINES, "two test lines")
    data = json.loads(path.read_text())
    assert _schema_errors(data) == []
    assert data["@schema"] == mk.SCHEMA_URL
    first = data["markups"][0]
    assert (first["type"], first["name"], first["coordinateSystem"], first["coordinateUnits"]) == \
        ("Line", "L-HIPP", "LPS", "mm")
    assert [p["positionStatus"] for p in first["controlPoints"]] == ["defined", "defined"]
    assert first["measurements"][0]["name"] == "length"
    assert first["measurements"][0]["value"] == pytest.approx(np.linalg.norm(LINES[0].target_mm - LINES[0].entry_mm))
    again = mk.load_lines(path)
    assert [line.name for line in again] == ["L-HIPP", "R-HIPP"]
    for read, written in zip(again, LINES, strict=True):
        assert np.array_equal(read.entry_mm, written.entry_mm) and np.array_equal(read.target_mm, written.target_mm)


def test_written_fiducials_validate_and_read_back_with_their_fle(tmp_path):
    path = mk.write_fiducials(tmp_path / "fiducials.mrk.json", FIDUCIALS, "four test fiducials")
    data = json.loads(path.read_text())
    assert _schema_errors(data) == []
    assert data["markups"][0]["type"] == "Fiducial" and "name" not in data["markups"][0]
    read = mk.load_fiducials(path)
    assert read.names == FIDUCIALS.names and len(read) == 4 and read.path == path
    assert np.array_equal(read.image_mm, FIDUCIALS.image_mm) and read.fle_mm == 0.3


def test_the_schema_check_catches_a_broken_file():
    """The validator the shipped-file tests rely on refuses what Slicer would not read."""
    data = _lines_doc()
    data["markups"][0]["coordinateSystem"] = "IJK"
    del data["@schema"]
    assert len(_schema_errors(data)) == 2


def test_writing_refuses_what_could_not_be_read_back():
    with pytest.raises(mk.MarkupsError, match="markup 2 'L-HIPP': name: duplicate trajectory name"):
        mk.lines_to_markups([LINES[0], LINES[0]])
    with pytest.raises(mk.MarkupsError, match="markup 1 'A': control point 0 \\(entry\\): position contains NaN"):
        mk.lines_to_markups([mk.LineMarkup("A", [math.nan, 0.0, 0.0], [1.0, 2.0, 3.0])])
    with pytest.raises(mk.MarkupsError, match="markup 1: control point 2: label: duplicate fiducial name 'F2'"):
        mk.fiducials_to_markups(mk.FiducialSet(("F1", "F2", "F2"), np.eye(3)))
    with pytest.raises(mk.MarkupsError, match=r"color must be 3 numbers in \[0, 1\], got \(1.0, 2.0, 0.0\)"):
        mk.lines_to_markups(LINES, color=(1.0, 2.0, 0.0))


# ------------------------------------------------------------------------------- what we read


def test_ras_lines_are_read_in_lps(tmp_path):
    data = _lines_doc()
    for markup in data["markups"]:
        markup["coordinateSystem"] = "RAS"
        for point in markup["controlPoints"]:
            point["position"] = [-point["position"][0], -point["position"][1], point["position"][2]]
    for read, written in zip(mk.load_lines(_write(tmp_path, data)), LINES, strict=True):
        np.testing.assert_array_equal(read.entry_mm, written.entry_mm)
        np.testing.assert_array_equal(read.target_mm, written.target_mm)


def test_slicer_defaults_apply_when_fields_are_missing(tmp_path):
    """No coordinateSystem, coordinateUnits, positionStatus: LPS, mm, defined (as Slicer reads)."""
    data = _lines_doc()
    for markup in data["markups"]:
        del markup["coordinateSystem"], markup["coordinateUnits"]
        for point in markup["controlPoints"]:
            del point["positionStatus"]
    assert np.array_equal(mk.load_lines(_write(tmp_path, data))[1].entry_mm, LINES[1].entry_mm)


def test_an_unnamed_line_is_named_after_its_file_as_slicer_does(tmp_path):
    data = _lines_doc()
    data["markups"] = data["markups"][:1]
    del data["markups"][0]["name"]
    assert mk.load_lines(_write(tmp_path, data, "R-AMY.mrk.json"))[0].name == "R-AMY"


def test_units_as_a_ucum_coded_entry_are_read(tmp_path):
    data = _fiducials_doc()
    data["markups"][0]["coordinateUnits"] = ["mm", "UCUM", "millimeter"]
    assert mk.load_fiducials(_write(tmp_path, data)).names == FIDUCIALS.names


def test_fiducials_without_a_stated_fle_give_none(tmp_path):
    data = _fiducials_doc()
    data["markups"][0]["measurements"] = []
    assert mk.load_fiducials(_write(tmp_path, data)).fle_mm is None


def _set(path, value):
    """A change to the two-line document: set (or with KeyError, delete) the item at ``path``."""
    def change(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        if value is KeyError:
            del node[path[-1]]
        else:
            node[path[-1]] = copy.deepcopy(value)
        return data
    return change


def _do(action):
    """A change to the document made by ``action(data)``."""
    def change(data):
        action(data)
        return data
    return change


POINT = ("markups", 0, "controlPoints", 0)
TARGET = ("markups", 0, "controlPoints", 1)


@pytest.mark.parametrize("change, words", [
    (_set(("@schema",), KeyError), "@schema: not a Slicer markups file"),
    (_set(("@schema",), "https://json-schema.org/draft-07/schema"), "@schema: not a Slicer markups file"),
    (_set(("markups",), []), "markups must be a non-empty list"),
    (_set(("markups", 1, "type"), "Fiducial"),
     "markup 2 'R-HIPP': type: a plan holds Line markups only (one per trajectory), got 'Fiducial'"),
    (_set(("markups", 1), "R-HIPP"), "markup 2 must be an object"),
    (_do(lambda d: d["markups"][0]["controlPoints"].pop()),
     "markup 1 'L-HIPP': controlPoints: a Line has 2 control points (entry, target), got 1"),
    (_do(lambda d: d["markups"][0]["controlPoints"].append(d["markups"][0]["controlPoints"][0])),
     "markup 1 'L-HIPP': controlPoints: a Line has 2 control points (entry, target), got 3"),
    (_set(("markups", 0, "controlPoints"), "none"), "markup 1 'L-HIPP': controlPoints must be a list"),
    (_set(("markups", 0, "coordinateSystem"), "IJK"),
     "markup 1 'L-HIPP': coordinateSystem: unknown coordinate system 'IJK' (LPS or RAS)"),
    (_set(("markups", 0, "coordinateUnits"), "um"),
     "markup 1 'L-HIPP': coordinateUnits: 'um' (micrometres) refused: points are read in mm and never rescaled"),
    (_set(("markups", 0, "coordinateUnits"), ["um", "UCUM", "micrometer"]), "coordinateUnits: 'um' (micrometres)"),
    (_set(("markups", 0, "coordinateUnits"), "cm"), "markup 1 'L-HIPP': coordinateUnits: unknown units 'cm'"),
    (_set((*POINT, "position"), [1.0, math.nan, 2.0]),
     "markup 1 'L-HIPP': control point 0 (entry): position contains NaN or infinite values"),
    (_set((*TARGET, "position"), [1.0, math.inf, 2.0]),
     "markup 1 'L-HIPP': control point 1 (target): position contains NaN or infinite values"),
    (_set((*POINT, "position"), [1.0, 10 ** 400, 2.0]), "control point 0 (entry): position contains NaN or infinite"),
    (_set((*POINT, "position"), [1.0, "x", 2.0]), "control point 0 (entry): position must be 3 numbers [mm]"),
    (_set((*POINT, "position"), [1.0, True, 2.0]), "control point 0 (entry): position must be 3 numbers [mm]"),
    (_set((*POINT, "position"), [1.0, 2.0]), "control point 0 (entry): position must be 3 numbers [mm]"),
    (_set((*POINT, "position"), ""), "control point 0 (entry): position must be 3 numbers [mm], got ''"),
    (_set((*TARGET, "positionStatus"), "undefined"),
     "markup 1 'L-HIPP': control point 1 (target): positionStatus: 'undefined', the point is not placed"),
    (_set((*TARGET, "positionStatus"), "preview"), "control point 1 (target): positionStatus: 'preview'"),
    (_set(POINT, 7), "markup 1 'L-HIPP': control point 0 (entry) must be an object"),
    (_set(("markups", 1, "name"), "L-HIPP"), "markup 2 'L-HIPP': name: duplicate trajectory name 'L-HIPP'"),
    (_set(("markups", 1, "name"), " L-HIPP "), "markup 2 'L-HIPP': name: duplicate trajectory name 'L-HIPP'"),
    (_set(("markups", 0, "name"), ""), "markup 1: name must not be empty"),
    (_set(("markups", 0, "name"), "   "), "markup 1: name must not be empty"),
    (_set(("markups", 0, "name"), "L-\nHIPP"), "markup 1: name must be printable characters on one line"),
    (_set(("markups", 0, "name"), "L" * 41), "markup 1: name must be at most 40 characters, got 41"),
    (_set(("markups", 0, "name"), 3), "markup 1: name must be a string, got 3"),
    (_set(("markups", 1, "name"), KeyError), "markup 2: name: missing (Slicer names an unnamed markup after its file"),
    (_set((*TARGET, "position"), [12.5, -40.25, 60.05]),
     "markup 1 'L-HIPP': control point 1 (target): entry = target (closer than 0.1 mm), no line"),
])
def test_bad_lines_are_refused_naming_markup_and_field(tmp_path, change, words):
    path = _write(tmp_path, change(_lines_doc()))
    with pytest.raises(mk.MarkupsError) as raised:
        mk.load_lines(path)
    message = str(raised.value)
    assert message.startswith(f"{path}: ") and words in message and "\n" not in message


@pytest.mark.parametrize("text, words", [
    ("{not json", "is not valid JSON: Expecting property name enclosed in double quotes at line 1, column 2"),
    ("[1, 2]", "not a Slicer markups file (a JSON object with '@schema' and 'markups' expected)"),
    ('{"@schema": "x"}', "not a Slicer markups file"),
    ("[" * 100_000 + "]" * 100_000, "is not valid JSON"),
    (b"\xff\xfe\x00{", "is not valid JSON"),
])
def test_a_file_that_is_not_markups_is_refused(tmp_path, text, words):
    path = tmp_path / "plan.mrk.json"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    with pytest.raises(mk.MarkupsError) as raised:
        mk.load_lines(path)
    assert str(raised.value).startswith(str(path)) and words in str(raised.value) and "\n" not in str(raised.value)


def test_unreadable_files_are_markups_errors(tmp_path):
    with pytest.raises(mk.MarkupsError, match="cannot read markups file .*missing.mrk.json"):
        mk.load_lines(tmp_path / "missing.mrk.json")
    with pytest.raises(mk.MarkupsError, match="cannot read markups file .*: not a regular file"):
        mk.load_fiducials(tmp_path)
    big = tmp_path / "big.mrk.json"
    big.write_bytes(b" " * (MAX_FILE_BYTES + 1))
    with pytest.raises(mk.MarkupsError, match="larger than"):
        mk.load_lines(big)


FIDUCIAL = ("markups", 0, "controlPoints", 1)


@pytest.mark.parametrize("change, words", [
    (_do(lambda d: d["markups"].append(copy.deepcopy(d["markups"][0]))),
     "markups: a fiducial file holds one Fiducial markup, got 2 markups"),
    (_set(("markups", 0, "type"), "Line"), "markup 1: type: a fiducial file holds one Fiducial markup, got 'Line'"),
    (_do(lambda d: d["markups"][0].update(controlPoints=d["markups"][0]["controlPoints"][:2])),
     "markup 1: controlPoints: a registration needs at least 3 fiducials, got 2"),
    (_set((*FIDUCIAL, "label"), "F1"), "markup 1: control point 1: label: duplicate fiducial name 'F1'"),
    (_set((*FIDUCIAL, "label"), ""), "markup 1: control point 1: label must not be empty"),
    (_set((*FIDUCIAL, "label"), KeyError), "markup 1: control point 1: label must be a string, got None"),
    (_set(FIDUCIAL, "F2"), "markup 1: control point 1 must be an object, got 'F2'"),
    (_set((*FIDUCIAL, "position"), [0.0, math.nan, 1.0]), "markup 1: control point 1 'F2': position contains NaN"),
    (_set((*FIDUCIAL, "positionStatus"), "undefined"), "control point 1 'F2': positionStatus: 'undefined'"),
    (_set(("markups", 0, "coordinateSystem"), "XYZ"), "markup 1: coordinateSystem: unknown coordinate system 'XYZ'"),
    (_set(("markups", 0, "coordinateUnits"), "um"), "markup 1: coordinateUnits: 'um' (micrometres) refused"),
    (_set(("markups", 0, "measurements", 0, "value"), -0.3),
     "markup 1: measurements: 'fiducial localization error': value must be a finite number > 0 [mm], got -0.3"),
    (_set(("markups", 0, "measurements", 0, "value"), "0.3"), "'fiducial localization error': value must be"),
    (_set(("markups", 0, "measurements", 0, "value"), KeyError), "'fiducial localization error': value must be"),
    (_set(("markups", 0, "measurements", 0, "units"), "um"),
     "markup 1: measurements: 'fiducial localization error': units must be 'mm', got 'um'"),
    (_do(lambda d: d["markups"][0]["measurements"].append(d["markups"][0]["measurements"][0])),
     "'fiducial localization error': stated 2 times, once expected"),
    (_set(("markups", 0, "measurements"), {}), "markup 1: measurements must be a list"),
])
def test_bad_fiducials_are_refused_naming_markup_and_field(tmp_path, change, words):
    path = _write(tmp_path, change(_fiducials_doc()), "fiducials.mrk.json")
    with pytest.raises(mk.MarkupsError) as raised:
        mk.load_fiducials(path)
    message = str(raised.value)
    assert message.startswith(f"{path}: ") and words in message and "\n" not in message


def test_valid_name_strips_and_refuses():
    assert mk.valid_name("  F1 \t") == "F1"
    for bad, words in ((None, "must be a string"), ("", "must not be empty"), ("a\x00", "must be printable")):
        with pytest.raises(ValueError, match=words):
            mk.valid_name(bad)
