"""A package's YAML files: finding one in the package's ``config`` directory (source tree or the
install's ``share/<package>``) and loading it as a mapping, with errors naming the file (no ROS).

Every caller passes its own exception type (``LineError``, ``PlanError``, ``SceneError``: one per
domain) and what its file is called in messages (``"tool file"``, ``"plan"``, ``"scene file"``).
"""

from __future__ import annotations

import os
import pathlib
import stat

import yaml

__all__ = ["share_file", "load_yaml_mapping"]

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))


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

    Raises ``error`` with ``"cannot read {what} {path}: ..."`` for a missing or unreadable file
    or one that is not a regular file (a directory, a FIFO, a device: refused without reading,
    so a FIFO cannot block), ``"{what} {path} is not valid YAML: ..."`` and
    ``"{what} {path} must be a mapping ..."`` (also for an empty file).
    """
    try:
        text = _read_regular_file(path)
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{what} {path} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        got = "an empty file" if data is None else f"a {type(data).__name__}"
        raise error(f"{what} {path} must be a mapping at the top level, got {got}")
    return data


def _read_regular_file(path: str | os.PathLike) -> bytes:
    """The bytes of a regular file; anything else is refused (OSError) before a read could block."""
    # O_NONBLOCK: opening a FIFO returns at once instead of waiting for a writer.
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = next((name for is_kind, name in _KINDS if is_kind(mode)), "an unknown kind")
        raise OSError(f"not a regular file ({kind})")
    with os.fdopen(fd, "rb") as file:
        return file.read()
