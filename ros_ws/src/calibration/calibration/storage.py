"""Calibration samples and results as YAML (no ROS).

A file holds the calibration (X = tcp_T_tool, Y = drf_T_base, method, residuals, uncertainty,
time, and the noise model it was weighted with) and the raw samples, so that a calibration
can be recomputed with another method later.
Poses are stored as ``{position: [x, y, z] m, orientation: [x, y, z, w]}``. From format 2 on,
``samples_written`` (the number of samples) is the document's last key: a file cut short
lacks it or disagrees with it.

:func:`load` checks every field's type and shape before converting it, so a file that is not
UTF-8, not YAML, nested absurdly deep, truncated or holding a wrong value is refused with a
one-line :class:`StorageError` naming the file and the field, and never converts more than
the fields it expects (a small file of nested aliases must not expand). Every file's work is
bounded before it is converted: its size (``MAX_FILE_BYTES``), its YAML nodes once the aliases
are expanded (``MAX_NODES``, counted from the parser's events) and its sample count
(:data:`calibration.solvers.MAX_SAMPLES`, what one compute request solves).
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import pathlib

import numpy as np
import yaml

from calibration.errors import CalibrationError
from calibration.noise import NOISE_BLOCKS, NoiseModel
from calibration.solvers import MAX_SAMPLES
from targeting_core import se3

__all__ = ["Sample", "StoredCalibration", "StorageError", "save", "load", "FORMAT_VERSION", "MAX_FILE_BYTES",
           "MAX_NODES"]

FORMAT_VERSION = 2
"""Format 2 adds the closing ``samples_written``; format 1 files (without it) still load."""

MAX_FILE_BYTES = 4 * 2**20
"""Files larger than this are refused unread: a saved sample takes about 1.2 kB, so
MAX_SAMPLES of them take 1.2 MB; this leaves room for comments and longer numbers."""

MAX_NODES = 200 * MAX_SAMPLES
"""Most YAML nodes (scalars and collections, aliases expanded) a file may hold: a saved sample
has about 70, so this is three times MAX_SAMPLES of them."""

MAX_DEPTH = 32
"""Deepest nesting of YAML collections accepted (a calibration file nests 4 deep)."""

MAX_TRANSLATION_M = 100.0
"""Largest translation component of a stored pose [m]: every frame of the cell is in one room."""

MAX_COUNT = 2**32 - 1
"""Largest count or index in a file (the messages carry them as uint32)."""

MAX_TIME_S = 253402300799.0
"""Latest UNIX time a file may hold (9999-12-31: the last one ``datetime`` can represent)."""

_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class StorageError(ValueError):
    """The file cannot be written, read or understood; says why."""


@dataclasses.dataclass
class Sample:
    """One averaged calibration sample (A_i, B_i) and what it was averaged from."""

    drf_T_tool: np.ndarray
    base_T_tcp: np.ndarray
    loc_T_drf: np.ndarray | None = None
    loc_T_tool: np.ndarray | None = None
    stamp: float = 0.0                  # time of the window's middle [s]
    frames: int = 0
    drf_spread_mm: float = float("nan")
    tool_spread_mm: float = float("nan")
    tool_rotation_spread_deg: float = float("nan")

    def to_dict(self) -> dict:
        data = {"drf_T_tool": se3.pose_to_dict(self.drf_T_tool), "base_T_tcp": se3.pose_to_dict(self.base_T_tcp),
                "stamp": float(self.stamp), "frames": int(self.frames),
                "drf_spread_mm": _float(self.drf_spread_mm), "tool_spread_mm": _float(self.tool_spread_mm),
                "tool_rotation_spread_deg": _float(self.tool_rotation_spread_deg)}
        if self.loc_T_drf is not None:
            data["loc_T_drf"] = se3.pose_to_dict(self.loc_T_drf)
        if self.loc_T_tool is not None:
            data["loc_T_tool"] = se3.pose_to_dict(self.loc_T_tool)
        return data

    @classmethod
    def from_dict(cls, data, where: str = "sample") -> Sample:
        """From :meth:`to_dict`'s mapping; :class:`StorageError` names the field that is wrong."""
        f = _Fields(data, where)
        return cls(drf_T_tool=f.pose("drf_T_tool"), base_T_tcp=f.pose("base_T_tcp"),
                   loc_T_drf=f.pose("loc_T_drf", optional=True), loc_T_tool=f.pose("loc_T_tool", optional=True),
                   stamp=f.number("stamp", 0.0), frames=f.integer("frames", 0),
                   drf_spread_mm=f.magnitude("drf_spread_mm"), tool_spread_mm=f.magnitude("tool_spread_mm"),
                   tool_rotation_spread_deg=f.magnitude("tool_rotation_spread_deg"))


@dataclasses.dataclass
class StoredCalibration:
    """The calibration part of a file (``None`` in :func:`load` when the file has only samples)."""

    tcp_T_tool: np.ndarray
    drf_T_base: np.ndarray
    method: str
    sample_count: int
    rejected_samples: list[int]
    translation_rms_mm: float
    rotation_rms_deg: float
    translation_residuals_mm: list[float]
    rotation_residuals_deg: list[float]
    tcp_T_tool_translation_std_mm: float = float("nan")
    tcp_T_tool_rotation_std_deg: float = float("nan")
    drf_T_base_translation_std_mm: float = float("nan")
    drf_T_base_rotation_std_deg: float = float("nan")
    condition_score: float = float("nan")
    computed_at: float = 0.0           # UNIX time [s]
    noise: NoiseModel | None = None    # the model the solution was weighted with (None: unknown)
    noise_estimated: bool = False      # ``noise`` was estimated from the residuals ("refined")
    noise_scale: float = float("nan")  # sqrt(chi2 / dof) under the configured model
    noise_scales: dict[str, float] = dataclasses.field(default_factory=dict)
    """Per block of NOISE_BLOCKS: the estimated over the configured 1-sigma (inf, NaN allowed)."""

    @classmethod
    def from_result(cls, result, computed_at: float) -> StoredCalibration:
        """From a :class:`calibration.solvers.CalibrationResult`."""
        return cls(tcp_T_tool=result.tcp_T_tool, drf_T_base=result.drf_T_base, method=result.method,
                   sample_count=len(result.used_samples), rejected_samples=list(result.rejected_samples),
                   translation_rms_mm=result.translation_rms_mm, rotation_rms_deg=result.rotation_rms_deg,
                   translation_residuals_mm=[float(v) for v in result.translation_residuals_mm],
                   rotation_residuals_deg=[float(v) for v in result.rotation_residuals_deg],
                   tcp_T_tool_translation_std_mm=result.tcp_T_tool_translation_std_mm,
                   tcp_T_tool_rotation_std_deg=result.tcp_T_tool_rotation_std_deg,
                   drf_T_base_translation_std_mm=result.drf_T_base_translation_std_mm,
                   drf_T_base_rotation_std_deg=result.drf_T_base_rotation_std_deg,
                   condition_score=result.condition_score, computed_at=computed_at,
                   noise=result.noise, noise_estimated=bool(result.noise_estimated),
                   noise_scale=float(result.noise_scale),
                   noise_scales={name: float(v) for name, v in result.noise_scales.items()})

    def noise_dict(self) -> dict | None:
        """The noise model part of the file (None without a model)."""
        if self.noise is None:
            return None
        values = {field.name: getattr(self.noise, field.name) for field in dataclasses.fields(NoiseModel)}
        model = {name: None if value is None else float(value) for name, value in values.items()}
        return {**model, "estimated": bool(self.noise_estimated), "noise_scale": _float(self.noise_scale),
                "block_scales": {name: _float(self.noise_scales.get(name, math.nan)) for name in NOISE_BLOCKS}}


def _float(value) -> float | None:
    value = float(value)
    return None if math.isnan(value) else value


def _describe(value) -> str:
    """A short description of a value from the file, never expanding a container."""
    if isinstance(value, list):
        return f"a list of {len(value)} items"
    if isinstance(value, dict):
        return f"a mapping of {len(value)} keys"
    if isinstance(value, bool):
        return f"the boolean {value}"
    text = repr(value)
    text = text if len(text) <= 40 else text[:37] + "..."
    return f"the string {text}" if isinstance(value, str) else text


_MISSING = object()


class _Fields:
    """Typed reads of one mapping of the file; every error names ``where.key``."""

    def __init__(self, data, where: str) -> None:
        if not isinstance(data, dict):
            raise StorageError(f"{where} must be a mapping, got {_describe(data)}")
        self.data, self.where = data, where

    def _get(self, key: str, default):
        value = self.data.get(key)
        if value is None:
            if default is _MISSING:
                raise StorageError(f"{self.where}.{key} is missing")
            return default
        return value

    def number(self, key: str, default=_MISSING) -> float:
        return _number(self._get(key, default), f"{self.where}.{key}")

    def magnitude(self, key: str) -> float:
        """A non-negative number, or NaN where the file has none (null or absent)."""
        value = self._get(key, math.nan)
        number = _number(value, f"{self.where}.{key}", allow_nan=True)
        if number < 0:
            raise StorageError(f"{self.where}.{key} must be >= 0, got {number}")
        return number

    def integer(self, key: str, default=_MISSING) -> int:
        return _integer(self._get(key, default), f"{self.where}.{key}")

    def string(self, key: str, default=_MISSING) -> str:
        value = self._get(key, default)
        if not isinstance(value, str):
            raise StorageError(f"{self.where}.{key} must be a string, got {_describe(value)}")
        return value

    def items(self, key: str) -> list:
        value = self._get(key, [])
        if not isinstance(value, list):
            raise StorageError(f"{self.where}.{key} must be a list, got {_describe(value)}")
        return value

    def numbers(self, key: str) -> list[float]:
        return [_number(v, f"{self.where}.{key}[{i}]") for i, v in enumerate(self.items(key))]

    def integers(self, key: str) -> list[int]:
        return [_integer(v, f"{self.where}.{key}[{i}]") for i, v in enumerate(self.items(key))]

    def pose(self, key: str, optional: bool = False) -> np.ndarray | None:
        value = self._get(key, None if optional else _MISSING)
        if value is None:
            return None
        where = f"{self.where}.{key}"
        if not isinstance(value, dict):
            raise StorageError(f"{where} must be a pose {{position: [x, y, z], orientation: [x, y, z, w]}}, "
                               f"got {_describe(value)}")
        pose = _Fields(value, where)
        components = {}
        for name, length in (("position", 3), ("orientation", 4)):
            items = pose._get(name, _MISSING)
            if not (isinstance(items, list) and len(items) == length):
                raise StorageError(f"{where}.{name} must be {length} numbers, got {_describe(items)}")
            components[name] = [_number(v, f"{where}.{name}[{i}]", allow_nan=True) for i, v in enumerate(items)]
        try:
            a_T_b = se3.pose_from_dict(components)
        except se3.PoseError as exc:
            raise StorageError(f"{where}: {exc}") from None
        if np.max(np.abs(a_T_b[:3, 3])) > MAX_TRANSLATION_M:
            raise StorageError(f"{where}.position {components['position']} m is beyond "
                               f"{MAX_TRANSLATION_M:g} m: not a pose in the cell")
        return a_T_b

    def boolean(self, key: str, default=_MISSING) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise StorageError(f"{self.where}.{key} must be true or false, got {_describe(value)}")
        return value

    def scale(self, key: str) -> float:
        """A ratio >= 0: inf allowed, NaN where the file has none."""
        value = self._get(key, math.nan)
        if isinstance(value, float) and value == math.inf:
            return value
        return self.magnitude(key)

    def time(self, key: str) -> float:
        """A UNIX time [s] between 1970 and 9999 (0 when absent)."""
        value = self.number(key, 0.0)
        if not 0.0 <= value <= MAX_TIME_S:
            raise StorageError(f"{self.where}.{key} must be a UNIX time in [0, {MAX_TIME_S:.0f}] s, got {value}")
        return value


def _number(value, where: str, allow_nan: bool = False) -> float:
    """A finite real number from the file (NaN too if ``allow_nan``: the caller checks it)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise StorageError(f"{where} must be a number, got {_describe(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise StorageError(f"{where} is out of range ({len(str(value))} digits)") from None
    if math.isinf(number) or (math.isnan(number) and not allow_nan):
        raise StorageError(f"{where} must be finite, got {number}")
    return number


def _integer(value, where: str) -> int:
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise StorageError(f"{where} must be a whole number, got {_describe(value)}")
    if value < 0:
        raise StorageError(f"{where} must be >= 0, got {value}")
    if value > MAX_COUNT:
        text = str(value) if value < 10**20 else f"a number of {len(str(value))} digits"
        raise StorageError(f"{where} must be at most {MAX_COUNT}, got {text}")
    return value


def save(path: str | pathlib.Path, calibration: StoredCalibration | None, samples: list[Sample]) -> pathlib.Path:
    """Write the YAML file (parent folders created); returns the absolute path."""
    path = pathlib.Path(path).expanduser().resolve()
    doc: dict = {"format_version": FORMAT_VERSION,
                 "convention": "drf_T_tool_i = drf_T_base @ base_T_tcp_i @ tcp_T_tool; metres",
                 "saved_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    if calibration is not None:
        c = calibration
        doc["calibration"] = {
            "method": c.method, "tcp_T_tool": se3.pose_to_dict(c.tcp_T_tool),
            "drf_T_base": se3.pose_to_dict(c.drf_T_base), "sample_count": int(c.sample_count),
            "rejected_samples": [int(i) for i in c.rejected_samples],
            "translation_rms_mm": _float(c.translation_rms_mm), "rotation_rms_deg": _float(c.rotation_rms_deg),
            "translation_residuals_mm": [float(v) for v in c.translation_residuals_mm],
            "rotation_residuals_deg": [float(v) for v in c.rotation_residuals_deg],
            "tcp_T_tool_translation_std_mm": _float(c.tcp_T_tool_translation_std_mm),
            "tcp_T_tool_rotation_std_deg": _float(c.tcp_T_tool_rotation_std_deg),
            "drf_T_base_translation_std_mm": _float(c.drf_T_base_translation_std_mm),
            "drf_T_base_rotation_std_deg": _float(c.drf_T_base_rotation_std_deg),
            "condition_score": _float(c.condition_score), "computed_at": float(c.computed_at),
            "computed_at_iso": datetime.datetime.fromtimestamp(c.computed_at, datetime.timezone.utc)
            .isoformat(timespec="seconds"),
            "noise_model": c.noise_dict()}
    doc["samples"] = [s.to_dict() for s in samples]
    doc["samples_written"] = len(samples)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(yaml.safe_dump(doc, sort_keys=False))
        tmp.replace(path)
    except OSError as exc:
        raise StorageError(f"cannot write {path}: {exc}") from exc
    return path


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _read_text(path: pathlib.Path) -> str:
    """The UTF-8 text of ``path`` (at most MAX_FILE_BYTES); StorageError (without the file's
    name) says why not."""
    if not path.is_file():
        raise StorageError("cannot read: not a regular file" if path.exists() else "cannot read: no such file")
    try:
        with path.open("rb") as handle:
            data = handle.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise StorageError(f"cannot read: {exc.strerror or exc}") from exc
    if len(data) > MAX_FILE_BYTES:
        raise StorageError(f"larger than {MAX_FILE_BYTES} bytes: not a calibration file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise StorageError(f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})") from None


class _Shape:
    """The nesting depth and the expanded size of a YAML document, from its parser events: the
    parser keeps a stack where the composer recurses, and an alias counts as the whole node it
    names, so neither deep nesting nor an alias bomb gets composed."""

    def __init__(self) -> None:
        self.depth, self.nodes, self.aliases = 0, 0, 0
        self.sizes: dict[str, int] = {}        # anchor -> expanded nodes of the node it names
        self.open: list[tuple[str | None, int]] = []

    def add(self, event) -> None:
        if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            self.depth += 1
            if self.depth > MAX_DEPTH:
                raise StorageError(f"not a calibration file: nested too deeply (over {MAX_DEPTH} levels)")
            self.open.append((event.anchor, self.nodes))
            self._count(1)
        elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            self.depth -= 1
            anchor, before = self.open.pop()
            if anchor is not None:
                self.sizes[anchor] = self.nodes - before
        elif isinstance(event, yaml.ScalarEvent):
            if event.anchor is not None:
                self.sizes[event.anchor] = 1
            self._count(1)
        elif isinstance(event, yaml.AliasEvent):
            self.aliases += 1
            self._count(self.sizes.get(event.anchor, 1))

    def _count(self, nodes: int) -> None:
        self.nodes += nodes
        if self.nodes > MAX_NODES:
            raise StorageError(f"not a calibration file: its {self.aliases} aliases expand it past {MAX_NODES} "
                               "YAML nodes" if self.aliases else
                               f"not a calibration file: more than {MAX_NODES} YAML nodes")


def _check_shape(text: str) -> None:
    """Refuse YAML nested deeper than MAX_DEPTH or larger than MAX_NODES once expanded."""
    shape = _Shape()
    for event in yaml.parse(text, Loader=_LOADER):
        shape.add(event)


def _read_document(path: pathlib.Path):
    """The parsed YAML of ``path``; StorageError (without the file's name) says why not."""
    text = _read_text(path)
    try:
        _check_shape(text)
        return yaml.load(text, Loader=_LOADER)  # noqa: S506 - a safe loader
    except yaml.YAMLError as exc:
        if "maximum nesting depth" in str(exc):  # libyaml's own limit, met while scanning ahead
            raise StorageError(f"not a calibration file: nested too deeply ({_one_line(exc)})") from None
        raise StorageError(f"not valid YAML: {_one_line(exc)}") from None
    except RecursionError:
        raise StorageError("not a calibration file: nested too deeply") from None


def _check_complete(f: _Fields, samples: list) -> None:
    """Refuse a version this code does not know, and a format-2 file cut short."""
    version = f.data.get("format_version", 1)
    if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
        raise StorageError(f"format_version {_describe(version)} is not one this version reads "
                           f"(1..{FORMAT_VERSION})")
    if version < 2:
        return
    if "samples_written" not in f.data:
        raise StorageError(f"truncated: {len(samples)} samples and no closing samples_written")
    written = f.integer("samples_written")
    if written != len(samples):
        raise StorageError(f"truncated or edited: {len(samples)} samples, samples_written says {written}")


def _noise(c: _Fields) -> tuple[NoiseModel | None, bool, float, dict[str, float]]:
    """``(noise, noise_estimated, noise_scale, noise_scales)`` of ``calibration.noise_model``
    (absent in files of earlier versions: no model, NaN scales)."""
    if c.data.get("noise_model") is None:
        return None, False, math.nan, {}
    f = _Fields(c.data["noise_model"], f"{c.where}.noise_model")
    entries = {}
    for field in dataclasses.fields(NoiseModel):
        optional = field.name.startswith("base_drf_")
        entries[field.name] = None if optional and f.data.get(field.name) is None else f.number(field.name)
    try:
        model = NoiseModel(**entries)
    except CalibrationError as exc:
        raise StorageError(f"{f.where}: {exc}") from None
    scales = _Fields(f.data.get("block_scales") or {}, f"{f.where}.block_scales")
    return (model, f.boolean("estimated", False), f.magnitude("noise_scale"),
            {name: scales.scale(name) for name in NOISE_BLOCKS})


def _calibration(c: _Fields, sample_total: int) -> StoredCalibration:
    translation_residuals_mm = c.numbers("translation_residuals_mm")
    rotation_residuals_deg = c.numbers("rotation_residuals_deg")
    if len(translation_residuals_mm) != len(rotation_residuals_deg):
        raise StorageError(f"{c.where} has {len(translation_residuals_mm)} translation and "
                           f"{len(rotation_residuals_deg)} rotation residuals: one of each per sample")
    noise, noise_estimated, noise_scale, noise_scales = _noise(c)
    return StoredCalibration(
        noise=noise, noise_estimated=noise_estimated, noise_scale=noise_scale, noise_scales=noise_scales,
        tcp_T_tool=c.pose("tcp_T_tool"), drf_T_base=c.pose("drf_T_base"), method=c.string("method", ""),
        sample_count=c.integer("sample_count", sample_total), rejected_samples=c.integers("rejected_samples"),
        translation_rms_mm=c.magnitude("translation_rms_mm"), rotation_rms_deg=c.magnitude("rotation_rms_deg"),
        translation_residuals_mm=translation_residuals_mm, rotation_residuals_deg=rotation_residuals_deg,
        tcp_T_tool_translation_std_mm=c.magnitude("tcp_T_tool_translation_std_mm"),
        tcp_T_tool_rotation_std_deg=c.magnitude("tcp_T_tool_rotation_std_deg"),
        drf_T_base_translation_std_mm=c.magnitude("drf_T_base_translation_std_mm"),
        drf_T_base_rotation_std_deg=c.magnitude("drf_T_base_rotation_std_deg"),
        condition_score=c.magnitude("condition_score"), computed_at=c.time("computed_at"))


def load(path: str | pathlib.Path) -> tuple[StoredCalibration | None, list[Sample]]:
    """Read a file written by :func:`save`; raises :class:`StorageError` with a one-line reason
    naming the file and what is wrong."""
    path = pathlib.Path(path).expanduser()
    try:
        doc = _read_document(path)
        if not isinstance(doc, dict) or ("calibration" not in doc and "samples" not in doc):
            raise StorageError("not a calibration file (no 'calibration' or 'samples' section)")
        f = _Fields(doc, "file")
        items = f.items("samples")
        if len(items) > MAX_SAMPLES:
            raise StorageError(f"{len(items)} samples: a calibration takes at most {MAX_SAMPLES}")
        samples = [Sample.from_dict(s, f"samples[{i}]") for i, s in enumerate(items)]
        _check_complete(f, samples)
        c = doc.get("calibration")
        calibration = None if c is None else _calibration(_Fields(c, "calibration"), len(samples))
    except StorageError as exc:
        raise StorageError(f"{path}: {exc}") from exc.__cause__
    except RecursionError:
        raise StorageError(f"{path}: not a calibration file: nested too deeply") from None
    return calibration, samples
