"""A package's YAML files: finding one in the package's ``config`` directory (source tree or the
install's ``share/<package>``) and loading it as a mapping, with errors naming the file (no ROS).

Every caller passes its own exception type (``LineError``, ``PlanError``, ``SceneError``: one per
domain) and what its file is called in messages (``"tool file"``, ``"plan"``, ``"scene file"``).

A file is a user's input, so loading is bounded: only a regular file (a FIFO cannot block), at
most :data:`MAX_FILE_BYTES`, nested at most :data:`MAX_DEPTH` deep, and at most
:data:`MAX_NODES` values once every alias is expanded (a few hundred bytes of anchors and aliases
can stand for millions of values: an "alias bomb"). Every message is one line; :func:`quote`
keeps a value quoted in a caller's message short.
"""

from __future__ import annotations

import os
import pathlib
import reprlib
import stat

import yaml

__all__ = ["share_file", "load_yaml_mapping", "quote", "MAX_FILE_BYTES", "MAX_NODES", "MAX_DEPTH",
           "QUOTE_CHARS"]

MAX_FILE_BYTES = 1 << 20
"""Largest YAML file read (1 MiB; the package's own files are a few KB)."""
MAX_NODES = 100_000
"""Most YAML values (scalars, lists, mappings) a file may hold with its aliases expanded."""
MAX_DEPTH = 64
"""Deepest nesting of lists and mappings (PyYAML composes recursively)."""
QUOTE_CHARS = 200
"""Longest text :func:`quote` returns."""

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))

_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother, _REPR.maxlong = 3, 80, 80, 40
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 8


def quote(value: object, limit: int = QUOTE_CHARS) -> str:
    """``repr(value)`` on one line and at most ``limit`` characters, without building the full
    repr of a large or deeply shared value (long lists and strings are elided with ``...``)."""
    text = _REPR.repr(value).replace("\n", " ")
    return text if len(text) <= limit else text[:limit - 3] + "..."


def share_file(package: str, relative: str | os.PathLike, module_file: str | os.PathLike,
               error: type[Exception], what: str) -> pathlib.Path:
    """The file ``relative`` (e.g. ``config/scene.yaml``) of ``package``: in the source tree
    (also what a symlink install resolves to), else in ``share/<package>`` of the install holding
    ``module_file`` or of a prefix of ``AMENT_PREFIX_PATH``.

    ``module_file`` is the caller's ``__file__``, a module of the package's Python package.
    Raises ``error`` listing the places looked in when none holds the file.
    """
    here = pathlib.Path(module_file)
    relative = pathlib.Path(relative)
    candidates = [here.resolve().parents[1] / relative]
    # .../<prefix>/lib/pythonX.Y/site-packages/<package>/<module>.py -> <prefix>/share/...
    if len(here.parents) > 4:
        candidates.append(here.parents[4] / "share" / package / relative)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(pathlib.Path(prefix) / "share" / package / relative)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise error(f"default {what} not found; looked in: " + ", ".join(map(str, candidates)))


def load_yaml_mapping(path: str | os.PathLike, error: type[Exception], what: str) -> dict:
    """The mapping the YAML file ``path`` holds at its top level.

    Raises ``error`` with ``"cannot read {what} {path}: ..."`` for a missing or unreadable file,
    one that is not a regular file (a directory, a FIFO, a device: refused without reading, so a
    FIFO cannot block) or one larger than :data:`MAX_FILE_BYTES`; ``"{what} {path} is not valid
    YAML: ..."`` (one line: the problem and where), ``"{what} {path}: ..."`` for YAML
    nested deeper than :data:`MAX_DEPTH` or expanding to more than :data:`MAX_NODES` values, and
    ``"{what} {path} must be a mapping ..."`` (also for an empty file).
    """
    try:
        text = _read_regular_file(path)
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc}") from exc
    try:
        data = _bounded_safe_load(text)
    except _TooLarge as exc:
        raise error(f"{what} {path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise error(f"{what} {path} is not valid YAML: {_one_line(exc)}") from None
    if not isinstance(data, dict):
        got = "an empty file" if data is None else f"a {type(data).__name__}"
        raise error(f"{what} {path} must be a mapping at the top level, got {got}")
    return data


class _TooLarge(yaml.YAMLError):
    """YAML beyond the bounds of what a share file may hold."""


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader that refuses, while composing, nesting deeper than :data:`MAX_DEPTH`, a
    recursive alias, and a document of more than :data:`MAX_NODES` values with aliases expanded
    (each node's expanded size is computed once, when it is complete: linear in the file)."""

    def __init__(self, stream) -> None:
        super().__init__(stream)
        self._depth = 0
        self._sizes: dict[int, int] = {}

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            anchor = self.peek_event().anchor
            node = self.anchors.get(anchor)
            if node is not None and id(node) not in self._sizes:
                raise _TooLarge(f"the alias *{anchor[:60]} names a value that contains it (recursive)")
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _TooLarge(f"nested deeper than {MAX_DEPTH} levels")
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        size = 1
        if isinstance(node, yaml.SequenceNode):
            size += sum(self._sizes[id(child)] for child in node.value)
        elif isinstance(node, yaml.MappingNode):
            size += sum(self._sizes[id(key)] + self._sizes[id(value)] for key, value in node.value)
        if size > MAX_NODES:
            raise _TooLarge(f"more than {MAX_NODES} values with its aliases expanded (line "
                            f"{node.start_mark.line + 1}: anchors and aliases repeat what they name)")
        self._sizes[id(node)] = size
        return node


def _bounded_safe_load(text: bytes):
    """``yaml.safe_load`` within :class:`_BoundedLoader`'s bounds."""
    loader = _BoundedLoader(text)
    try:
        node = loader.get_single_node()
        try:
            return None if node is None else loader.construct_document(node)
        except (ValueError, OverflowError) as exc:  # e.g. an integer of more than 4300 digits
            raise yaml.YAMLError(f"a value cannot be read: {exc}") from None
    finally:
        loader.dispose()


def _one_line(exc: yaml.YAMLError) -> str:
    """A PyYAML error on one line: what is wrong and where (line, column), without the snippet."""
    if not isinstance(exc, yaml.MarkedYAMLError):
        return " ".join(str(exc).split())[:2 * QUOTE_CHARS]
    parts = []
    for text, mark in ((exc.context, exc.context_mark), (exc.problem, exc.problem_mark)):
        if text:
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
            parts.append(" ".join(str(text).split())[:QUOTE_CHARS] + where)
    return ": ".join(parts) or type(exc).__name__


def _read_regular_file(path: str | os.PathLike) -> bytes:
    """The bytes of a regular file of at most :data:`MAX_FILE_BYTES`; anything else is refused
    (OSError) before a read could block or fill the memory."""
    # O_NONBLOCK: opening a FIFO returns at once instead of waiting for a writer.
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = next((name for is_kind, name in _KINDS if is_kind(mode)), "an unknown kind")
        raise OSError(f"not a regular file ({kind})")
    with os.fdopen(fd, "rb") as file:
        data = file.read(MAX_FILE_BYTES + 1)  # at most one byte more, even if the file grows
    if len(data) > MAX_FILE_BYTES:
        raise OSError(f"larger than {MAX_FILE_BYTES} bytes, too large for this kind of file")
    return data
