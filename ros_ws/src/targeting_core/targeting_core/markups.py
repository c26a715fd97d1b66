"""3D Slicer markups files (``.mrk.json``) in and out: planned lines and image fiducials (ROS-free).

Slicer saves points, lines and other markups as JSON (its markups schema v1.0.3; the tests keep a
copy and validate what this module writes against it). This module reads and writes two kinds:

* a **plan**: one ``Line`` markup per trajectory, its ``name`` the trajectory's, control point 0
  the entry and control point 1 the target (:func:`load_lines`, :func:`write_lines`);
* the **fiducials** localised on the images: one ``Fiducial`` markup, each control point's
  ``label`` the fiducial's name (:func:`load_fiducials`, :func:`write_fiducials`).

Coordinates are the ``image`` frame's (DESIGN.md §10): LPS, mm. A markup in RAS is read with x
and y negated (``p_LPS = diag(-1, -1, 1) · p_RAS``); units other than mm (the schema also allows
``um``) are refused, never rescaled silently. A missing ``coordinateSystem``,
``coordinateUnits`` or ``positionStatus`` means LPS, mm and defined, as Slicer reads it; a control
point whose position is not ``defined`` (placed) is refused. Slicer's own writer leaves a
markup's ``name`` out and Slicer then names the markup after its file (``L-HIPP.mrk.json`` →
``L-HIPP``): so does :func:`load_lines`, for a file of one markup. Names follow
:func:`valid_name`.

Imaging FLE (this project's convention, within the schema): a markup's ``measurements`` hold
name, value and units. The fiducial localisation error of the imaging — the RMS magnitude of
one fiducial's 3-D localisation error, mm — is stated in the Fiducial markup as the measurement
``{"name": "fiducial localization error", "value": 0.3, "units": "mm", "enabled": true}``
(:data:`FLE_MEASUREMENT`). A file without it (any file Slicer itself wrote) gives ``fle_mm``
None, and the caller must state the FLE.

Every refusal is a :class:`MarkupsError` on one line naming the file, the markup (``markup 2
'L-HIPP'``, or ``markup 2`` while its name is unknown or bad) and the field.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import re
import stat
from collections.abc import Sequence
from typing import Any

import numpy as np

from targeting_core.share_files import MAX_FILE_BYTES, quote

__all__ = ["MarkupsError", "LineMarkup", "FiducialSet", "SCHEMA_URL", "FLE_MEASUREMENT", "NAME_MAX_CHARS",
           "MIN_LINE_LENGTH_MM", "LINE_COLOR", "valid_name", "load_lines", "load_fiducials", "lines_to_markups",
           "fiducials_to_markups", "write_lines", "write_fiducials"]

SCHEMA_URL = ("https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/"
              "markups-schema-v1.0.3.json#")
"""The ``@schema`` Slicer writes (it reads any ``markups-schema-v1.x.y.json``)."""

FLE_MEASUREMENT = "fiducial localization error"
"""Name of the measurement that states the imaging FLE [mm] of a Fiducial markup."""

NAME_MAX_CHARS = 40
"""Longest trajectory or fiducial name (it is a table column, a log field and a goal's ``name``)."""

MIN_LINE_LENGTH_MM = 0.1
"""A line whose entry and target are closer than this is no line (as ``targeting_core.line``)."""

LINE_COLOR = (0.4, 1.0, 1.0)
"""Slicer's default markup colour (RGB, 0-1)."""

_SCHEMA_PATTERN = re.compile(r"markups-schema-v1\.[0-9]+\.[0-9]+\.json#*$")
_LPS_IDENTITY = [-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0]  # RAS identity, as Slicer writes it in LPS
_SIGNS = {"LPS": np.array([1.0, 1.0, 1.0]), "RAS": np.array([-1.0, -1.0, 1.0])}
_LINE_POINTS = ("entry", "target")


class MarkupsError(ValueError):
    """A markups file or markup that cannot be used; the message names the file, markup and field."""


@dataclasses.dataclass(frozen=True)
class LineMarkup:
    """One planned line: its ``name``, ``entry_mm`` and ``target_mm`` (3,) in LPS mm."""

    name: str
    entry_mm: np.ndarray
    target_mm: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "entry_mm", np.asarray(self.entry_mm, dtype=float))
        object.__setattr__(self, "target_mm", np.asarray(self.target_mm, dtype=float))


@dataclasses.dataclass(frozen=True)
class FiducialSet:
    """Fiducials localised on the images: ``names`` and ``image_mm`` (n, 3) in LPS mm, the imaging
    ``fle_mm`` (RMS 3-D magnitude) when the file states it, and the file read (``path``)."""

    names: tuple[str, ...]
    image_mm: np.ndarray
    fle_mm: float | None = None
    path: pathlib.Path | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "image_mm", np.asarray(self.image_mm, dtype=float).reshape(-1, 3))

    def __len__(self) -> int:
        return len(self.names)


def valid_name(name: Any) -> str:
    """``name`` stripped of surrounding blanks; ValueError (its message says why) unless it is a
    non-empty string of printable characters (no newline, tab or control character) of at most
    :data:`NAME_MAX_CHARS`. The rule for every trajectory and fiducial name."""
    if not isinstance(name, str):
        raise ValueError(f"must be a string, got {quote(name)}")
    stripped = name.strip()
    if not stripped:
        raise ValueError(f"must not be empty, got {quote(name)}")
    if not stripped.isprintable():
        raise ValueError(f"must be printable characters on one line (no newline, tab or control character), "
                         f"got {quote(name)}")
    if len(stripped) > NAME_MAX_CHARS:
        raise ValueError(f"must be at most {NAME_MAX_CHARS} characters, got {len(stripped)}: {quote(name, 60)}")
    return stripped


# ------------------------------------------------------------------------------------ reading


def load_lines(path: str | os.PathLike) -> tuple[LineMarkup, ...]:
    """The Line markups of the file ``path`` in file order, in LPS mm (module docstring).

    Refused (:class:`MarkupsError`): not JSON or not a markups file, a markup that is not a
    Line, a Line without exactly 2 control points, an unknown coordinate system, units other than
    mm, a position that is not 3 finite numbers or not ``defined``, a bad, missing (in a file of
    several markups) or duplicate name, entry = target.
    """
    return _lines_from_markups(_read_json(path), str(path), _stem(path))


def load_fiducials(path: str | os.PathLike) -> FiducialSet:
    """The one Fiducial markup of the file ``path``: names from the control points' labels, LPS
    mm, and the imaging FLE when stated (module docstring).

    Refused (:class:`MarkupsError`): what :func:`load_lines` refuses for points, a file of other
    than one markup or of another type, fewer than 3 fiducials, a bad or duplicate label, a
    malformed FLE measurement (value not a number > 0, units not mm).
    """
    return _fiducials_from_markups(_read_json(path), str(path), pathlib.Path(path))


def _read_json(path: str | os.PathLike) -> Any:
    """The parsed JSON of a regular file of at most ``MAX_FILE_BYTES`` (a FIFO cannot block)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise OSError("not a regular file")
        with os.fdopen(fd, "rb") as file:
            data = file.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise MarkupsError(f"cannot read markups file {path}: {exc}") from exc
    if len(data) > MAX_FILE_BYTES:
        raise MarkupsError(f"cannot read markups file {path}: larger than {MAX_FILE_BYTES} bytes")
    try:
        return json.loads(data)
    except json.JSONDecodeError as exc:
        raise MarkupsError(f"{path} is not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}") from None
    except (ValueError, RecursionError) as exc:  # bad encoding, an integer of > 4300 digits, deep nesting
        raise MarkupsError(f"{path} is not valid JSON: {' '.join(str(exc).split())[:200]}") from None


def _stem(path: str | os.PathLike) -> str:
    """The file name without ``.mrk.json`` / ``.json``: Slicer's name for an unnamed markup."""
    name = pathlib.Path(path).name
    for suffix in (".mrk.json", ".json"):
        if name.lower().endswith(suffix):
            return name[:-len(suffix)]
    return name


def _markups_list(data: Any, where: str) -> list:
    if not isinstance(data, dict) or "markups" not in data:
        raise MarkupsError(f"{where}: not a Slicer markups file (a JSON object with '@schema' and 'markups' "
                           f"expected)")
    schema = data.get("@schema")
    if not isinstance(schema, str) or not _SCHEMA_PATTERN.search(schema.lower()):
        raise MarkupsError(f"{where}: @schema: not a Slicer markups file (expected a URL ending in "
                           f"markups-schema-v1.x.y.json, got {quote(schema)})")
    markups = data["markups"]
    if not isinstance(markups, list) or not markups:
        raise MarkupsError(f"{where}: markups must be a non-empty list, got {quote(markups)}")
    return markups


def _label(where: str, index: int, item: Any) -> str:
    """``FILE: markup N 'NAME'``, or ``FILE: markup N`` while the name is missing or bad."""
    try:
        return f"{where}: markup {index} {valid_name(item['name'])!r}"
    except (ValueError, TypeError, KeyError):
        return f"{where}: markup {index}"


def _check_markup(item: Any, label: str, kind: str, rule: str) -> dict:
    if not isinstance(item, dict):
        raise MarkupsError(f"{label} must be an object, got {quote(item)}")
    if item.get("type") != kind:
        raise MarkupsError(f"{label}: type: {rule}, got {quote(item.get('type'))}")
    return item


def _lps_signs(item: dict, label: str) -> np.ndarray:
    """The signs turning the markup's positions into LPS (RAS: x and y negated)."""
    system = item.get("coordinateSystem", "LPS")
    if not isinstance(system, str) or system not in _SIGNS:
        raise MarkupsError(f"{label}: coordinateSystem: unknown coordinate system {quote(system)} (LPS or RAS)")
    units = item.get("coordinateUnits", "mm")
    code = _unit_code(units)
    if code == "um":
        raise MarkupsError(f"{label}: coordinateUnits: 'um' (micrometres) refused: points are read in mm and never "
                           f"rescaled silently; save the markups in mm")
    if code != "mm":
        raise MarkupsError(f"{label}: coordinateUnits: unknown units {quote(units)} (mm expected)")
    return _SIGNS[system]


def _unit_code(units: Any) -> Any:
    """The unit of a plain string or of a UCUM coded entry ``[code, "UCUM", meaning]``."""
    if isinstance(units, list) and len(units) == 3 and units[1] == "UCUM":
        return units[0]
    return units


def _control_points(item: dict, label: str) -> list:
    points = item.get("controlPoints", [])
    if not isinstance(points, list):
        raise MarkupsError(f"{label}: controlPoints must be a list, got {quote(points)}")
    return points


def _position(point: Any, where: str, signs: np.ndarray) -> np.ndarray:
    """The control point's defined position in LPS mm."""
    if not isinstance(point, dict):
        raise MarkupsError(f"{where} must be an object, got {quote(point)}")
    status = point.get("positionStatus", "defined")
    if status != "defined":
        raise MarkupsError(f"{where}: positionStatus: {quote(status)}, the point is not placed (only 'defined' "
                           f"points are read)")
    value = point.get("position")
    if not (isinstance(value, list) and len(value) == 3
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise MarkupsError(f"{where}: position must be 3 numbers [mm], got {quote(value)}")
    position = [_finite_number(v) for v in value]
    if None in position:
        raise MarkupsError(f"{where}: position contains NaN or infinite values: {quote(value)}")
    return np.array(position) * signs


def _finite_number(value: Any) -> float | None:
    """The finite float of a JSON number, else None (not a number, a bool, NaN, ±inf, or an integer
    beyond float's range: JSON integers are unbounded)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _lines_from_markups(data: Any, where: str, stem: str | None) -> tuple[LineMarkup, ...]:
    markups = _markups_list(data, where)
    lines: list[LineMarkup] = []
    for index, item in enumerate(markups, start=1):
        lines.append(_line(item, where, index, stem if len(markups) == 1 else None, {line.name for line in lines}))
    return tuple(lines)


def _line(item: Any, where: str, index: int, stem: str | None, taken: set[str]) -> LineMarkup:
    """The ``index``-th markup as a line; ``stem`` names it when it has no name (a one-markup file)."""
    label = _label(where, index, item)
    _check_markup(item, label, "Line", "a plan holds Line markups only (one per trajectory)")
    if "name" not in item and stem is None:
        raise MarkupsError(f"{label}: name: missing (Slicer names an unnamed markup after its file, so only a "
                           f"file of one markup may leave it out)")
    try:
        name = valid_name(item.get("name", stem))
    except ValueError as exc:
        raise MarkupsError(f"{label}: name {exc}") from None
    label = f"{where}: markup {index} {name!r}"
    if name in taken:
        raise MarkupsError(f"{label}: name: duplicate trajectory name {quote(name)} (names are compared without "
                           f"surrounding blanks)")
    signs = _lps_signs(item, label)
    points = _control_points(item, label)
    if len(points) != 2:
        raise MarkupsError(f"{label}: controlPoints: a Line has 2 control points (entry, target), got {len(points)}")
    entry, target = (_position(point, f"{label}: control point {i} ({_LINE_POINTS[i]})", signs)
                     for i, point in enumerate(points))
    if np.linalg.norm(target - entry) < MIN_LINE_LENGTH_MM:
        raise MarkupsError(f"{label}: control point 1 (target): entry = target (closer than {MIN_LINE_LENGTH_MM:g} "
                           f"mm), no line")
    return LineMarkup(name, entry, target)


def _fiducials_from_markups(data: Any, where: str, path: pathlib.Path | None) -> FiducialSet:
    markups = _markups_list(data, where)
    rule = "a fiducial file holds one Fiducial markup"
    if len(markups) != 1:
        raise MarkupsError(f"{where}: markups: {rule}, got {len(markups)} markups")
    label = _label(where, 1, markups[0])
    item = _check_markup(markups[0], label, "Fiducial", rule)
    signs = _lps_signs(item, label)
    points = _control_points(item, label)
    if len(points) < 3:
        raise MarkupsError(f"{label}: controlPoints: a registration needs at least 3 fiducials, got {len(points)}")
    names: list[str] = []
    positions = []
    for index, point in enumerate(points):
        at = f"{label}: control point {index}"
        if not isinstance(point, dict):
            raise MarkupsError(f"{at} must be an object, got {quote(point)}")
        try:
            name = valid_name(point.get("label"))
        except ValueError as exc:
            raise MarkupsError(f"{at}: label {exc}") from None
        if name in names:
            raise MarkupsError(f"{at}: label: duplicate fiducial name {quote(name)}")
        names.append(name)
        positions.append(_position(point, f"{at} {name!r}", signs))
    return FiducialSet(tuple(names), np.array(positions), _fle_mm(item, label), path)


def _fle_mm(item: dict, label: str) -> float | None:
    """The imaging FLE the markup states in its measurements, else None."""
    measurements = item.get("measurements", [])
    if not isinstance(measurements, list):
        raise MarkupsError(f"{label}: measurements must be a list, got {quote(measurements)}")
    found = [m for m in measurements if isinstance(m, dict) and m.get("name") == FLE_MEASUREMENT]
    if not found:
        return None
    where = f"{label}: measurements: {FLE_MEASUREMENT!r}"
    if len(found) > 1:
        raise MarkupsError(f"{where}: stated {len(found)} times, once expected")
    value, units = found[0].get("value"), found[0].get("units")
    fle_mm = _finite_number(value)
    if fle_mm is None or fle_mm <= 0.0:
        raise MarkupsError(f"{where}: value must be a finite number > 0 [mm], got {quote(value)}")
    if _unit_code(units) != "mm":
        raise MarkupsError(f"{where}: units must be 'mm', got {quote(units)}")
    return fle_mm


# ------------------------------------------------------------------------------------ writing


def lines_to_markups(lines: Sequence[LineMarkup], description: str | None = None,
                     color: Sequence[float] = LINE_COLOR) -> dict:
    """The markups document (a JSON-ready dict) of ``lines``: one Line markup each, in LPS mm, as
    Slicer writes it (with its ``length`` measurement), ``description`` in each markup (Slicer
    ignores it). Refused (:class:`MarkupsError`) unless :func:`load_lines` would read it back."""
    rgb = _color(color)
    data = {"@schema": SCHEMA_URL,
            "markups": [_markup("Line", line.name, [_control_point(i, f"{line.name}-{role}", point, role)
                                                    for i, (role, point) in
                                                    enumerate(zip(_LINE_POINTS, (line.entry_mm, line.target_mm),
                                                                  strict=True))],
                                [{"name": "length", "enabled": True,
                                  "value": _length_mm(line), "units": "mm", "printFormat": "%-#4.4gmm"}],
                                _display(rgb, lines=True), description)
                        for line in lines]}
    _lines_from_markups(data, "<lines to write>", None)
    return data


def fiducials_to_markups(fiducials: FiducialSet, description: str | None = None,
                         color: Sequence[float] = LINE_COLOR) -> dict:
    """The markups document of ``fiducials``: one Fiducial markup (no name: Slicer names it after
    its file), LPS mm, the FLE as :data:`FLE_MEASUREMENT` when known. Refused
    (:class:`MarkupsError`) unless :func:`load_fiducials` would read it back."""
    rgb = _color(color)
    measurements = [] if fiducials.fle_mm is None else [
        {"name": FLE_MEASUREMENT, "enabled": True, "value": float(fiducials.fle_mm), "units": "mm",
         "description": "RMS magnitude of one fiducial's 3-D localisation error on the images",
         "printFormat": "%-#4.4gmm"}]
    points = [_control_point(i, name, point) for i, (name, point) in
              enumerate(zip(fiducials.names, fiducials.image_mm, strict=True))]
    data = {"@schema": SCHEMA_URL, "markups": [_markup("Fiducial", None, points, measurements,
                                                       _display(rgb, lines=False), description)]}
    _fiducials_from_markups(data, "<fiducials to write>", None)
    return data


def write_lines(path: str | os.PathLike, lines: Sequence[LineMarkup], description: str | None = None,
                color: Sequence[float] = LINE_COLOR) -> pathlib.Path:
    """Write :func:`lines_to_markups` to ``path`` (``.mrk.json``, which Slicer opens); return it."""
    return _write(path, lines_to_markups(lines, description, color))


def write_fiducials(path: str | os.PathLike, fiducials: FiducialSet, description: str | None = None) -> pathlib.Path:
    """Write :func:`fiducials_to_markups` to ``path``; return it."""
    return _write(path, fiducials_to_markups(fiducials, description))


def _write(path: str | os.PathLike, data: dict) -> pathlib.Path:
    path = pathlib.Path(path)
    path.write_text(_dumps(data) + "\n", encoding="utf-8")
    return path


def _dumps(value: Any, indent: str = "") -> str:
    """JSON indented by 4 like Slicer's files, a list of numbers or strings on one line."""
    inner = indent + "    "
    if isinstance(value, dict) and value:
        items = (f"{inner}{json.dumps(key)}: {_dumps(item, inner)}" for key, item in value.items())
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    if isinstance(value, list) and value and any(isinstance(item, (dict, list)) for item in value):
        return "[\n" + ",\n".join(inner + _dumps(item, inner) for item in value) + "\n" + indent + "]"
    return json.dumps(value, allow_nan=False)


def _color(color: Sequence[float]) -> list[float]:
    try:
        rgb = [float(c) for c in color]
    except (TypeError, ValueError):
        raise MarkupsError(f"color must be 3 numbers in [0, 1], got {quote(color)}") from None
    if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
        raise MarkupsError(f"color must be 3 numbers in [0, 1], got {quote(color)}")
    return rgb


def _length_mm(line: LineMarkup) -> float:
    length = float(np.linalg.norm(line.target_mm - line.entry_mm))
    return length if math.isfinite(length) else 0.0  # a NaN point is refused by the read-back


def _control_point(index: int, label: str, position_mm: np.ndarray, description: str = "") -> dict:
    return {"id": str(index + 1), "label": label, "description": description, "associatedNodeID": "",
            "position": [float(v) for v in position_mm], "orientation": list(_LPS_IDENTITY),
            "selected": True, "locked": False, "visibility": True, "positionStatus": "defined"}


def _markup(kind: str, name: str | None, points: list, measurements: list, display: dict,
            description: str | None) -> dict:
    """One markup with Slicer's fields in Slicer's order; ``name`` and ``description`` when given."""
    markup: dict[str, Any] = {"type": kind}
    if name is not None:
        markup["name"] = name
    markup.update({"coordinateSystem": "LPS", "coordinateUnits": "mm", "locked": False,
                   "fixedNumberOfControlPoints": False, "labelFormat": "%N-%d",
                   "lastUsedControlPointNumber": len(points), "controlPoints": points,
                   "measurements": measurements, "display": display})
    if description:
        markup["description"] = description
    return markup


def _display(color: list[float], lines: bool) -> dict:
    """Slicer's default display properties; a line shows its name and length, points their labels."""
    return {"visibility": True, "opacity": 1.0, "color": color, "selectedColor": [1.0, 0.5, 0.5],
            "activeColor": [0.4, 1.0, 0.0], "propertiesLabelVisibility": lines, "pointLabelsVisibility": not lines,
            "textScale": 3.0, "glyphType": "Sphere3D", "glyphScale": 1.0 if lines else 3.0, "glyphSize": 5.0,
            "useGlyphScale": True, "sliceProjection": False, "sliceProjectionUseFiducialColor": True,
            "sliceProjectionOutlinedBehindSlicePlane": False, "sliceProjectionColor": [1.0, 1.0, 1.0],
            "sliceProjectionOpacity": 0.6, "lineThickness": 0.2, "lineColorFadingStart": 1.0,
            "lineColorFadingEnd": 10.0, "lineColorFadingSaturation": 1.0, "lineColorFadingHueOffset": 0.0,
            "handlesInteractive": False, "snapMode": "toVisibleSurface"}
