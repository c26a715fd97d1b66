"""The robot's link tree read from its URDF, for ``/tf`` and ``/robot_description`` (ROS-free).

:func:`parse` checks what a transform tree needs (well-formed XML, a ``<robot>``, every joint
with a known type, one parent and one child link, numeric origins and a non-zero axis, one
root, no link with two parents) and raises :class:`UrdfError` naming the file and what is
wrong. :meth:`UrdfTree.joint_transforms` gives ``parent_T_child`` of every joint at given
joint positions: the URDF convention ``origin @ motion(axis, q)`` with the origin's ``rpy``
as fixed-axis roll, pitch, yaw (``Rz(yaw) @ Ry(pitch) @ Rx(roll)``). The kinematics proper
(IK, errors) live in :mod:`lwr_sim.kinematics`; this module only draws the tree.
"""

from __future__ import annotations

import dataclasses
import pathlib
import xml.etree.ElementTree as ET

import numpy as np

from targeting_core import se3

MOVING = ("revolute", "continuous", "prismatic")
KINDS = (*MOVING, "fixed")


class UrdfError(ValueError):
    """A URDF that cannot give a transform tree; the message says where and why."""


@dataclasses.dataclass(frozen=True)
class Joint:
    name: str
    kind: str
    parent: str
    child: str
    parent_T_origin: np.ndarray
    axis: np.ndarray

    def transform(self, q: float = 0.0) -> np.ndarray:
        """``parent_T_child`` at joint position ``q`` [rad or m]."""
        if self.kind == "prismatic":
            return self.parent_T_origin @ se3.make_pose(np.eye(3), self.axis * q)
        if self.kind in ("revolute", "continuous"):
            return self.parent_T_origin @ se3.make_pose(se3.so3_exp(self.axis * q), np.zeros(3))
        return self.parent_T_origin


@dataclasses.dataclass(frozen=True)
class UrdfTree:
    """A robot's joints, the root link and the URDF text they were read from."""

    name: str
    root: str
    joints: tuple[Joint, ...]
    text: str

    @property
    def moving(self) -> tuple[Joint, ...]:
        return tuple(j for j in self.joints if j.kind in MOVING)

    @property
    def fixed(self) -> tuple[Joint, ...]:
        return tuple(j for j in self.joints if j.kind == "fixed")

    def joint_transforms(self, positions: dict[str, float]) -> list[tuple[str, str, np.ndarray]]:
        """``(parent, child, parent_T_child)`` of every moving joint at ``positions`` (by
        joint name; a missing one raises KeyError)."""
        return [(j.parent, j.child, j.transform(float(positions[j.name]))) for j in self.moving]

    def fixed_transforms(self) -> list[tuple[str, str, np.ndarray]]:
        return [(j.parent, j.child, j.transform()) for j in self.fixed]


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's rotation of an ``rpy`` triple: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    return (se3.so3_exp(np.array([0.0, 0.0, yaw])) @ se3.so3_exp(np.array([0.0, pitch, 0.0]))
            @ se3.so3_exp(np.array([roll, 0.0, 0.0])))


def _numbers(text: str | None, default: str, what: str) -> np.ndarray:
    try:
        values = np.array([float(v) for v in (text if text is not None else default).split()])
    except ValueError:
        raise UrdfError(f"{what}: {text!r} is not three numbers") from None
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise UrdfError(f"{what}: {text!r} is not three finite numbers")
    return values


def _joint(element: ET.Element, links: set[str]) -> Joint:
    name = element.get("name") or ""
    what = f"joint {name!r}" if name else "a joint without a name"
    if not name:
        raise UrdfError(f"{what}: every joint needs a name")
    kind = element.get("type")
    if kind not in KINDS:
        raise UrdfError(f"{what}: type {kind!r} is not one of {', '.join(KINDS)}")
    ends = {}
    for end in ("parent", "child"):
        tags = element.findall(end)
        if len(tags) != 1 or not tags[0].get("link"):
            raise UrdfError(f"{what}: needs exactly one <{end} link=...>")
        if tags[0].get("link") not in links:
            raise UrdfError(f"{what}: {end} link {tags[0].get('link')!r} is not a <link> of the robot")
        ends[end] = tags[0].get("link")
    origin = element.find("origin")
    xyz = _numbers(origin.get("xyz") if origin is not None else None, "0 0 0", f"{what} origin xyz")
    rpy = _numbers(origin.get("rpy") if origin is not None else None, "0 0 0", f"{what} origin rpy")
    axis_tag = element.find("axis")
    axis = _numbers(axis_tag.get("xyz") if axis_tag is not None else None, "1 0 0", f"{what} axis")
    norm = float(np.linalg.norm(axis))
    if kind in MOVING and norm < 1e-9:
        raise UrdfError(f"{what}: the axis is zero")
    return Joint(name, kind, ends["parent"], ends["child"], se3.make_pose(rpy_matrix(*rpy), xyz),
                 axis / norm if norm > 0.0 else axis)


def parse(text: str, source: str = "URDF") -> UrdfTree:
    """The tree of a URDF document; :class:`UrdfError` ``"<source>: <reason>"`` if it has none."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UrdfError(f"{source}: not well-formed XML: {exc}") from None
    if root.tag != "robot":
        raise UrdfError(f"{source}: the root element is <{root.tag}>, expected <robot>")
    links = [link.get("name") for link in root.findall("link")]
    if not links or not all(links):
        raise UrdfError(f"{source}: needs <link> elements, each with a name")
    if len(set(links)) != len(links):
        raise UrdfError(f"{source}: link names repeat")
    try:
        joints = tuple(_joint(element, set(links)) for element in root.findall("joint"))
    except UrdfError as exc:
        raise UrdfError(f"{source}: {exc}") from None
    children = [j.child for j in joints]
    twice = sorted({c for c in children if children.count(c) > 1})
    if twice:
        raise UrdfError(f"{source}: link(s) {twice} have more than one parent joint")
    roots = [link for link in links if link not in children]
    if len(roots) != 1:
        raise UrdfError(f"{source}: expected one root link, found {roots or 'none (a loop)'}")
    return UrdfTree(root.get("name") or "", roots[0], joints, text)


def load(path: str | pathlib.Path) -> UrdfTree:
    """:func:`parse` of a file; an unreadable file is a :class:`UrdfError` too."""
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UrdfError(f"{path}: cannot read the URDF: {exc}") from None
    return parse(text, str(path))


__all__ = ["Joint", "UrdfError", "UrdfTree", "load", "parse", "rpy_matrix"]
