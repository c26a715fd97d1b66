"""Writing and reading rosbag2 bags with MCAP storage through rosbags (ROS-free).

* :func:`make_typestore` — rosbags' Jazzy typestore plus the messages of the project's own
  interface package, parsed from the installed ``.msg`` files (found through the ament
  index), so bags carry their full definitions.
* :class:`CrashSafeWriter` — rosbags' ``Writer`` whose MCAP file and ``metadata.yaml`` are
  readable after every :meth:`CrashSafeWriter.flush`: each closed chunk is followed on disk
  by a provisional data-end record and footer (overwritten by the next chunk or by the real
  summary on close), and ``metadata.yaml`` is rewritten with the counts so far. A process
  killed with SIGKILL leaves a bag rosbags reads up to its last flushed chunk.
* :func:`open_bag` — opens a bag (directory or ``.mcap`` file) for reading; a bag cut short
  (no summary, missing or stale metadata, a torn last record) is salvaged up to its last
  complete record and marked as cut short; anything else raises :class:`BagError` with a
  one-line message.
"""

from __future__ import annotations

import dataclasses
import io
import os
import pathlib
import shutil
import struct
import tempfile
from collections.abc import Iterator

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2 import ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML

_YamlDumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
"""libyaml's dumper: metadata.yaml is rewritten at every flush, ruamel's is ~50x slower."""

INTERFACE_PACKAGES = ("targeting_interfaces",)
"""Packages whose ``.msg`` files are added to the typestore."""

STATE_KEY = "recorder_state"
"""custom_data key: ``recording`` while the recorder writes, ``closed`` once it closed the bag."""

MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_CHUNK, _OP_DATA_END = 0x01, 0x02, 0x06, 0x0F


class BagError(Exception):
    """A bag that cannot be written or read; the message is one line for the user."""


# --------------------------------------------------------------------------- typestore

def interface_msg_dirs(packages: tuple[str, ...] = INTERFACE_PACKAGES) -> dict[str, pathlib.Path]:
    """``{package: share/<package>/msg}`` for the installed interface packages."""
    dirs = {}
    for package in packages:
        try:
            share = pathlib.Path(get_package_share_directory(package))
        except PackageNotFoundError:
            share = None
        if share is not None and (share / "msg").is_dir():
            dirs[package] = share / "msg"
    return dirs


def msg_types_from_dir(package: str, msg_dir: pathlib.Path) -> dict:
    """rosbags type definitions of every ``.msg`` file in ``msg_dir``."""
    types: dict = {}
    for path in sorted(msg_dir.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{package}/msg/{path.stem}"))
    return types


def make_typestore(packages: tuple[str, ...] = INTERFACE_PACKAGES, required: bool = True):
    """rosbags' ROS 2 Jazzy typestore with the messages of ``packages`` registered.

    Raises BagError when ``required`` and a package's ``.msg`` files are not found."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    dirs = interface_msg_dirs(packages)
    missing = [p for p in packages if p not in dirs]
    if missing and required:
        raise BagError(f"message definitions of {', '.join(missing)} not found "
                       "(is ros_ws built and sourced? run 'make setup')")
    types: dict = {}
    for package, msg_dir in dirs.items():
        types.update(msg_types_from_dir(package, msg_dir))
    typestore.register(types)
    return typestore


def ensure_type(typestore, msgtype: str) -> None:
    """Register ``msgtype`` (and its package's other messages) if the typestore lacks it.

    Raises BagError when its package's ``.msg`` files cannot be found."""
    if msgtype in typestore.fielddefs:
        return
    package = msgtype.split("/")[0]
    dirs = interface_msg_dirs((package,))
    if package not in dirs:
        raise BagError(f"no message definition for {msgtype} (package {package} not found)")
    typestore.register(msg_types_from_dir(package, dirs[package]))
    if msgtype not in typestore.fielddefs:
        raise BagError(f"no message definition for {msgtype} in package {package}")


# --------------------------------------------------------------------------- writing

_PROVISIONAL_END = (
    bytes([_OP_DATA_END]) + struct.pack("<QI", 4, 0)          # DataEnd, no CRC
    + bytes([_OP_FOOTER]) + struct.pack("<QQQI", 20, 0, 0, 0)  # Footer without a summary
    + MCAP_MAGIC
)


class _FlushingMcapWriter(McapWriter):
    """rosbags' MCAP storage writer that leaves the file readable after every chunk."""

    chunk_size = 256 * 1024
    """Close a chunk once it holds this many bytes (rosbags' own limit is 1 MiB)."""

    def write(self, connection, timestamp, data) -> None:
        super().write(connection, timestamp, data)
        if self.chunk.bio.tell() > self.chunk_size:
            self.close_chunk()

    def close_chunk(self) -> None:
        super().close_chunk()
        resume = self.bio.tell()
        self.bio.write(_PROVISIONAL_END)
        self.bio.flush()
        self.bio.seek(resume)

    def add_msgtype(self, connection) -> None:
        self._outside_chunk(super().add_msgtype, connection)

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        self._outside_chunk(super().add_connection, connection, offered_qos_profiles)

    def _outside_chunk(self, add, *args) -> None:
        """Write a schema or channel record straight into the data section (not into the
        pending chunk), so it is on disk at once and no chunk holds only definitions."""
        pending, self.chunk.bio = self.chunk.bio, io.BytesIO()
        try:
            add(*args)
            record = self.chunk.bio.getvalue()
        finally:
            self.chunk.bio = pending
        self.bio.write(record)
        resume = self.bio.tell()
        self.bio.write(_PROVISIONAL_END)
        self.bio.flush()
        self.bio.seek(resume)

    def has_pending(self) -> bool:
        """True when the open chunk holds records not yet on disk."""
        return self.chunk.bio.tell() > 0


class CrashSafeWriter(Writer):
    """A rosbag2 (version 9, MCAP) writer that can be flushed to a readable state.

    Use: ``open()``, ``add_connection(...)`` for every topic, ``write(...)``, ``flush()``
    periodically, ``close()``. Custom data set before ``open`` goes into every
    ``metadata.yaml`` written, with :data:`STATE_KEY` telling whether the bag was closed."""

    STORAGE_PLUGINS = {StoragePlugin.MCAP: _FlushingMcapWriter}

    def __init__(self, path: pathlib.Path | str, compression: str = "zstd",
                 chunk_size: int = 256 * 1024) -> None:
        try:
            super().__init__(path, version=9, storage_plugin=StoragePlugin.MCAP)
        except WriterError as exc:
            raise BagError(str(exc)) from None
        if compression not in ("zstd", "none"):
            raise BagError(f"compression {compression!r}: use 'zstd' or 'none'")
        if compression == "zstd":
            self.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._chunk_size = int(chunk_size)
        self.set_custom_data(STATE_KEY, "recording")

    def open(self) -> None:
        try:
            super().open()
        except WriterError as exc:
            raise BagError(str(exc)) from None
        self.storage.chunk_size = self._chunk_size
        self.write_metadata()

    def flush(self) -> None:
        """Put every message written so far on disk as a readable bag."""
        if self.storage is None:
            return
        if self.storage.has_pending():
            self.storage.close_chunk()
        self.write_metadata()

    def close(self) -> None:
        if self.storage is None:
            return
        self.set_custom_data(STATE_KEY, "closed")
        super().close()

    def message_count(self) -> int:
        return sum(self.counts.values())

    def write_metadata(self) -> None:
        """Write ``metadata.yaml`` for the messages written so far (atomically)."""
        count = self.message_count()
        start = self.min_timestamp if count else 0
        duration = max(0, self.max_timestamp - self.min_timestamp) if count else 0
        name = f"{self.path.name}.mcap"
        info = {
            "version": self.version,
            "storage_identifier": "mcap",
            "relative_file_paths": [name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": conn.topic,
                        "type": conn.msgtype,
                        "serialization_format": conn.ext.serialization_format,
                        "offered_qos_profiles": dump_qos_v9(conn.ext.offered_qos_profiles),
                        "type_description_hash": conn.digest,
                    },
                    "message_count": self.counts[conn.id],
                }
                for conn in self.connections if isinstance(conn.ext, ConnectionExtRosbag2)
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": dict(self.custom_data),
            "ros_distro": "rosbags",
        }
        text = yaml.dump({"rosbag2_bagfile_information": info}, Dumper=_YamlDumper,
                         default_flow_style=False, sort_keys=False)
        tmp = self.metapath.with_suffix(".yaml.tmp")
        tmp.write_text(text, "utf8")
        tmp.replace(self.metapath)


# --------------------------------------------------------------------------- reading

@dataclasses.dataclass
class Message:
    """One recorded message: topic, type, record time (ns) and the deserialized message."""

    topic: str
    msgtype: str
    timestamp_ns: int
    msg: object


class OpenBag:
    """A bag opened for reading with :func:`open_bag` (use as a context manager)."""

    def __init__(self, path: pathlib.Path, storage: pathlib.Path, cut_short: str,
                 custom_data: dict[str, str], tmpdir: tempfile.TemporaryDirectory | None) -> None:
        self.path = path
        self._storage = storage
        self._tmpdir = tmpdir
        self.cut_short_reason = cut_short
        self.custom_data = custom_data
        self._reader = AnyReader([storage], default_typestore=make_typestore(required=False))
        try:
            self._reader.open()
        except (AnyReaderError, ReaderError, OSError, ValueError, KeyError, struct.error) as exc:
            self.close()
            raise BagError(f"{path}: not a readable bag ({_one_line(exc)})") from None

    @property
    def cut_short(self) -> bool:
        return bool(self.cut_short_reason)

    @property
    def start_ns(self) -> int:
        """Time of the first message (ns), 0 for an empty bag."""
        return self._reader.start_time if self._reader.message_count else 0

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message [s]."""
        if not self._reader.message_count:
            return 0.0
        return max(0, self._reader.end_time - 1 - self._reader.start_time) * 1e-9

    @property
    def connections(self):
        return self._reader.connections

    def topics(self) -> dict[str, str]:
        return {c.topic: c.msgtype for c in self._reader.connections}

    def qos(self) -> dict[str, list]:
        return {c.topic: list(c.ext.offered_qos_profiles) for c in self._reader.connections
                if isinstance(c.ext, ConnectionExtRosbag2)}

    def raw_messages(self, topics: list[str] | None = None) -> Iterator[tuple[object, int, bytes]]:
        """``(connection, timestamp_ns, cdr_bytes)`` in time order. A bag that turns out to be
        damaged part-way is read up to the damage and marked as cut short."""
        conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
        if not conns:
            return
        try:
            yield from self._reader.messages(connections=conns)
        except (ReaderError, AnyReaderError, struct.error, ValueError, EOFError) as exc:
            self.cut_short_reason = self.cut_short_reason or f"damaged part-way: {_one_line(exc)}"

    def messages(self, topics: list[str] | None = None) -> Iterator[Message]:
        """Deserialized messages in time order; undecodable messages end the read (cut short)."""
        for conn, timestamp, raw in self.raw_messages(topics):
            try:
                msg = self._reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # noqa: BLE001 - any decoding failure means a damaged record
                self.cut_short_reason = self.cut_short_reason or (
                    f"undecodable {conn.topic} message: {_one_line(exc)}")
                return
            yield Message(conn.topic, conn.msgtype, timestamp, msg)

    def close(self) -> None:
        try:
            if getattr(self._reader, "isopen", False):
                self._reader.close()
        finally:
            if self._tmpdir is not None:
                self._tmpdir.cleanup()
                self._tmpdir = None

    def __enter__(self) -> OpenBag:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) < 200 else text[:197] + "..."


def _read_metadata(bag_dir: pathlib.Path) -> dict | None:
    path = bag_dir / "metadata.yaml"
    if not path.is_file():
        return None
    try:
        data = YAML(typ="safe").load(path.read_text())
        return data["rosbag2_bagfile_information"]
    except Exception:  # noqa: BLE001 - unreadable metadata is treated as missing
        return None


def last_flushed_ns(bag: pathlib.Path) -> int:
    """Bag time of the last message on disk in ``bag`` (directory or ``.mcap``), cut short or
    not: the latest end time of its complete chunks (0: none, or no bag). Read from the chunk
    headers, not metadata.yaml, which lags a chunk closed by size or a kill mid-flush."""
    try:
        mcap, _ = _mcap_of(pathlib.Path(bag))
        valid_end = scan_mcap(mcap).valid_end
        latest = 0
        with open(mcap, "rb") as handle:
            pos = 8
            while pos + 9 + 16 <= valid_end:
                handle.seek(pos)
                header = handle.read(9 + 16)
                op, length = header[0], struct.unpack_from("<Q", header, 1)[0]
                if op == _OP_CHUNK:
                    latest = max(latest, struct.unpack_from("<Q", header, 9 + 8)[0])
                pos += 9 + length
        return latest
    except (BagError, OSError):
        return 0


@dataclasses.dataclass
class _Scan:
    valid_end: int          # offset just past the last complete record before any damage
    summary_start: int      # footer's summary offset, 0 if none, -1 if no footer
    complete: bool          # file ends with a valid footer + magic
    reason: str


def scan_mcap(path: pathlib.Path) -> _Scan:
    """Walk an MCAP file's records; find where the valid data ends. Raises BagError when the
    file is not MCAP at all."""
    size = path.stat().st_size
    with open(path, "rb") as handle:
        head = handle.read(8)
        if head != MCAP_MAGIC:
            raise BagError(f"{path}: not an MCAP file")
        complete = False
        summary_start = -1
        if size >= 8 + 9 + 37:
            handle.seek(size - 37)
            tail = handle.read(37)
            if tail[-8:] == MCAP_MAGIC and tail[0] == _OP_FOOTER:
                complete = True
                summary_start = struct.unpack_from("<Q", tail, 9)[0]
        pos = 8
        handle.seek(pos)
        first = True
        reason = ""
        while pos < size:
            header = handle.read(9)
            if len(header) < 9:
                reason = f"torn record at byte {pos}"
                break
            op, length = header[0], struct.unpack_from("<Q", header, 1)[0]
            if first and op != _OP_HEADER:
                raise BagError(f"{path}: MCAP file without a header record")
            first = False
            if op == _OP_DATA_END or op == _OP_FOOTER:
                break
            if pos + 9 + length > size:
                reason = f"torn record at byte {pos} (file ends {pos + 9 + length - size} bytes early)"
                break
            handle.seek(length, 1)
            pos += 9 + length
        if first:
            raise BagError(f"{path}: MCAP file without a header record")
    return _Scan(pos, summary_start, complete, reason)


def _salvage(mcap_path: pathlib.Path, valid_end: int, dest: pathlib.Path) -> None:
    """Copy the complete records of ``mcap_path`` and end them with a summary-less footer."""
    with open(mcap_path, "rb") as src, open(dest, "wb") as dst:
        remaining = valid_end
        while remaining > 0:
            block = src.read(min(remaining, 1 << 20))
            if not block:
                break
            dst.write(block)
            remaining -= len(block)
        dst.write(_PROVISIONAL_END)


def _mcap_of(path: pathlib.Path) -> tuple[pathlib.Path, dict | None]:
    """The MCAP file of a bag directory or an ``.mcap`` path, and the directory's metadata
    (None without a readable ``metadata.yaml``). BagError for what is not one bag."""
    if path.is_file():
        return path, None
    if not path.is_dir():
        raise BagError(f"{path}: not a file or directory")
    metadata = _read_metadata(path)
    mcaps = sorted(path.glob("*.mcap"))
    if metadata is not None:
        if metadata.get("storage_identifier") != "mcap":
            raise BagError(f"{path}: storage {metadata.get('storage_identifier')!r} is not "
                           "supported (MCAP bags only)")
        named = [path / pathlib.PurePath(p).name for p in metadata.get("relative_file_paths", [])]
        mcaps = [p for p in named if p.is_file()] or mcaps
    if not mcaps:
        raise BagError(f"{path}: not a bag (no metadata.yaml and no .mcap file)"
                       if metadata is None else f"{path}: the bag's .mcap file is missing")
    if len(mcaps) > 1:
        raise BagError(f"{path}: bags split over several files are not supported")
    return mcaps[0], metadata


def _cut_short_reasons(scan: _Scan, custom: dict, without_metadata: bool) -> list[str]:
    """Why a bag is not as a closing recorder leaves it (empty: it is)."""
    reasons = [scan.reason] if scan.reason else []
    if not scan.complete:
        reasons.append("the MCAP file has no footer")
    elif scan.summary_start == 0:
        reasons.append("the recorder did not close the bag (no MCAP summary)")
    if custom.get(STATE_KEY) == "recording" and not reasons:
        reasons.append("metadata says the recorder was still recording")
    if without_metadata:
        reasons.append("no metadata.yaml")
    return reasons


def open_bag(path: str | os.PathLike) -> OpenBag:
    """Open a rosbag2 directory or an ``.mcap`` file for reading.

    A bag whose recorder did not close it (no MCAP summary, metadata saying ``recording``,
    a torn last record) is read up to its last complete record and reported as cut short
    (``OpenBag.cut_short_reason``). Raises BagError (one line) for anything else."""
    path = pathlib.Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    mcap_path, metadata = _mcap_of(path)
    try:
        scan = scan_mcap(mcap_path)
    except OSError as exc:
        raise BagError(f"{mcap_path}: cannot read ({exc.strerror})") from None
    custom = dict((metadata or {}).get("custom_data") or {})
    cut_short = "; ".join(_cut_short_reasons(scan, custom, path.is_dir() and metadata is None))
    if not cut_short:
        return OpenBag(path, path if path.is_dir() else mcap_path, "", custom, None)
    tmpdir = tempfile.TemporaryDirectory(prefix="targeting_bag_salvage_")
    salvaged = pathlib.Path(tmpdir.name) / "salvaged.mcap"
    try:
        _salvage(mcap_path, scan.valid_end, salvaged)
    except OSError as exc:
        tmpdir.cleanup()
        raise BagError(f"{mcap_path}: cannot read ({exc.strerror})") from None
    return OpenBag(path, salvaged, cut_short, custom, tmpdir)


def copy_truncated(bag_dir: pathlib.Path, dest_dir: pathlib.Path, keep_fraction: float) -> pathlib.Path:
    """A copy of a bag whose MCAP file is cut after ``keep_fraction`` of its bytes, as a crash
    mid-write leaves it (used by tests and to check salvage)."""
    dest_dir.mkdir(parents=True, exist_ok=False)
    for item in bag_dir.iterdir():
        if item.suffix == ".mcap":
            data = item.read_bytes()
            (dest_dir / item.name).write_bytes(data[: int(len(data) * keep_fraction)])
        elif item.is_file():
            shutil.copy2(item, dest_dir / item.name)
    return dest_dir
