"""Turning a window of tracker frames and robot poses into one calibration sample (no ROS)."""

from __future__ import annotations

import numpy as np

from calibration.storage import Sample
from targeting_core import se3

__all__ = ["SamplingError", "pair_by_stamp", "spread", "average_sample", "is_still", "since", "visibility_problem"]


class SamplingError(ValueError):
    """The window cannot give a sample; says why."""


def pair_by_stamp(drf: list[tuple[float, np.ndarray]], tool: list[tuple[float, np.ndarray]],
                  tolerance_s: float = 1e-4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames of both DRFs taken at the same tracker stamp: ``(stamps, loc_T_drf, loc_T_tool)``."""
    tool_by_stamp = {round(t / tolerance_s): pose for t, pose in tool}
    stamps, drf_poses, tool_poses = [], [], []
    for t, pose in drf:
        match = tool_by_stamp.get(round(t / tolerance_s))
        if match is not None:
            stamps.append(t)
            drf_poses.append(pose)
            tool_poses.append(match)
    return np.array(stamps), np.array(drf_poses).reshape(-1, 4, 4), np.array(tool_poses).reshape(-1, 4, 4)


def spread(poses: np.ndarray, mean: np.ndarray) -> tuple[float, float]:
    """RMS ``(translation mm, rotation deg)`` of poses about their mean."""
    trans_mm, angle_deg = se3.distance_mm_deg(mean, poses)
    return float(np.sqrt(np.mean(trans_mm ** 2))), float(np.sqrt(np.mean(angle_deg ** 2)))


def average_sample(drf: list[tuple[float, np.ndarray]], tool: list[tuple[float, np.ndarray]],
                   tcp: list[tuple[float, np.ndarray]], frames: int,
                   max_robot_spread_mm: float = 0.05) -> Sample:
    """Average the last ``frames`` frames seen by both DRFs, and the robot poses reported over
    the same window (stamps), into a :class:`Sample`.

    Raises :class:`SamplingError` when too few synchronised frames exist, when no robot pose
    lies in or just before the window, or when the robot moved during it."""
    stamps, loc_T_drf, loc_T_tool = pair_by_stamp(drf, tool)
    if len(stamps) < frames:
        raise SamplingError(f"only {len(stamps)} tracker frames saw both DRFs, {frames} needed")
    order = np.argsort(stamps)[-frames:]
    stamps, loc_T_drf, loc_T_tool = stamps[order], loc_T_drf[order], loc_T_tool[order]
    t_first, t_last = float(stamps[0]), float(stamps[-1])
    tcp_stamps = np.array([t for t, _ in tcp])
    if len(tcp_stamps) == 0:
        raise SamplingError("no robot pose (/lwr/tcp_pose) received")
    inside = (tcp_stamps >= t_first) & (tcp_stamps <= t_last)
    before = np.flatnonzero(tcp_stamps < t_first)
    if before.size:                  # the pose in force at the window's start
        inside[before[np.argmax(tcp_stamps[before])]] = True
    if not np.any(inside):
        raise SamplingError("no robot pose reported during the tracker window "
                            f"({t_first:.3f}..{t_last:.3f} s); are the clocks of the nodes in step?")
    base_T_tcp_frames = np.array([pose for (t, pose), keep in zip(tcp, inside, strict=True) if keep])
    base_T_tcp = se3.average_poses(base_T_tcp_frames)
    robot_spread_mm, _ = spread(base_T_tcp_frames, base_T_tcp)
    if robot_spread_mm > max_robot_spread_mm:
        raise SamplingError(f"the robot moved during the sample window (reported pose spread "
                            f"{robot_spread_mm:.3f} mm)")
    mean_drf, mean_tool = se3.average_poses(loc_T_drf), se3.average_poses(loc_T_tool)
    drf_spread_mm, _ = spread(loc_T_drf, mean_drf)
    tool_spread_mm, tool_rotation_spread_deg = spread(loc_T_tool, mean_tool)
    return Sample(drf_T_tool=se3.inverse(mean_drf) @ mean_tool, base_T_tcp=base_T_tcp,
                  loc_T_drf=mean_drf, loc_T_tool=mean_tool, stamp=0.5 * (t_first + t_last),
                  frames=frames, drf_spread_mm=drf_spread_mm, tool_spread_mm=tool_spread_mm,
                  tool_rotation_spread_deg=tool_rotation_spread_deg)


def is_still(joint_states: list[tuple[float, np.ndarray, np.ndarray]], now: float, duration_s: float,
             velocity_threshold: float) -> bool:
    """True when joint states ``(receipt time, positions, velocities)`` cover the last
    ``duration_s`` and show no joint moving faster than ``velocity_threshold`` rad/s (the
    position change is used where velocities are not reported)."""
    recent = [js for js in joint_states if js[0] >= now - duration_s]
    older = [js for js in joint_states if js[0] < now - duration_s]
    if not recent or not older:
        return False                 # the window is not covered yet
    window = [older[-1]] + recent
    for _, _, velocity in window:
        if velocity.size and np.max(np.abs(velocity)) > velocity_threshold:
            return False
    positions = np.array([p for _, p, _ in window])
    span = window[-1][0] - window[0][0]
    drift = np.max(np.abs(positions[-1] - positions[0])) if len(positions) > 1 else 0.0
    return bool(drift <= velocity_threshold * max(span, 1e-3))


def since(buffer, t_start: float, receipt: int, older: int = 0) -> list:
    """The entries of ``buffer`` (tuples in receipt order, the receipt time at index ``receipt``)
    received at or after ``t_start``, plus the ``older`` ones before them: walks back from the
    newest, so a wait costs the window only."""
    taken = []
    for entry in reversed(buffer):
        if entry[receipt] < t_start:
            if older <= 0:
                break
            older -= 1
        taken.append(entry)
    taken.reverse()
    return taken


def visibility_problem(statuses: list, consecutive: int) -> str | None:
    """Why no sample can be taken when the last ``consecutive`` tracker statuses (objects with
    ``base_drf`` and ``tool`` DRF statuses: ``visible``, ``markers_seen``, ``markers_total``,
    ``message``) all miss the same DRF; None while either DRF was seen among them, or while
    fewer statuses arrived."""
    recent = statuses[-consecutive:]
    if len(recent) < consecutive:
        return None
    for attr, label in (("base_drf", "base DRF"), ("tool", "tool DRF")):
        if not any(getattr(s, attr).visible for s in recent):
            last = getattr(recent[-1], attr)
            return (f"{label} not visible ({last.markers_seen}/{last.markers_total} markers): "
                    f"{last.message or 'no pose'}")
    return None
