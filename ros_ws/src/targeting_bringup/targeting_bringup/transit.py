"""The tip's path of a transit move, as the robot will really drive it (ROS-free).

``scripts/plan`` moves the guide between trajectories through waypoints that keep the tip
outside the head (:func:`targeting_core.plan.transition_poses`), but ``/lwr_sim`` goes from one
waypoint to the next in joint space (IK on its nominal model seeded by the joints it has, then a
quintic whose path is the straight joint segment), so the tip's path between two waypoints is
not the straight chord. :class:`TransitRouter` predicts that path the way lwr_sim will drive
it — the same IK, the joint segment sampled, the nominal forward kinematics, the tip through
the calibration (``tcp_T_tip``) — and where a sample would come nearer the head than
:data:`TRANSIT_MARGIN_MM`, it splits the move at the middle of its straight tip chord, until
every joint segment keeps clear; a move whose straight chord itself crosses the head, or one
still too close after :data:`MAX_SPLITS` halvings, is refused (:class:`~targeting_core.plan.PlanError`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from lwr_sim.kinematics import LwrKinematics
from targeting_core import se3
from targeting_core.plan import Head, PlanError, segment_clearance_m

__all__ = ["TRANSIT_MARGIN_MM", "MAX_SPLITS", "IK_LIMIT_MARGIN_DEG", "TransitRouter", "Transit"]

TRANSIT_MARGIN_MM = 5.0
"""The tip keeps this far from the head's surface along every transit move (more than the
robot's ~1.2 mm inaccuracy and the calibration's error), or no nearer than the move's own ends
where those are nearer (the last stretch along a line comes to the skull)."""
MAX_SPLITS = 6
"""A move is halved at most this many times (at most 64 pieces) before it is refused."""
IK_LIMIT_MARGIN_DEG = 1.0
"""lwr_sim's default ``ik_limit_margin_deg``: its IK keeps the joints this far inside their limits."""
SAMPLE_STEP_DEG = 0.5
"""Joint-path samples: one per this much motion of the joint that moves most (at least 16)."""


@dataclasses.dataclass(frozen=True)
class Transit:
    """A routed transit: the tip poses to send (in ``lwr_base``, splits included), the joints
    lwr_sim will end at, the smallest tip distance from the head along the whole joint path [m]
    and how many waypoints the splits added."""

    base_T_tips: list[np.ndarray]
    q_end: np.ndarray
    clearance_m: float
    added: int


class TransitRouter:
    """Predicts and routes transit moves for one plan frame (``base_T_frame``), head and tip."""

    def __init__(self, kinematics: LwrKinematics, base_T_frame: np.ndarray, head: Head, tcp_T_tip: np.ndarray,
                 margin_m: float = TRANSIT_MARGIN_MM * 1e-3, limit_margin_deg: float = IK_LIMIT_MARGIN_DEG) -> None:
        self.kinematics = kinematics
        self.frame_T_base = se3.inverse(se3.validate_pose(base_T_frame, "base_T_frame"))
        self.head = head
        self.tcp_T_tip = se3.validate_pose(tcp_T_tip, "tcp_T_tip")
        self.tip_T_tcp = se3.inverse(self.tcp_T_tip)
        self.margin_m = float(margin_m)
        self.limit_margin_deg = float(limit_margin_deg)

    def tip_clearance_m(self, q_from: np.ndarray, q_to: np.ndarray) -> float:
        """The smallest distance of the tip from the head's surface along the straight joint
        segment ``q_from`` → ``q_to`` (negative: inside), the ends included."""
        q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
        steps = max(16, math.ceil(math.degrees(float(np.max(np.abs(q_to - q_from)))) / SAMPLE_STEP_DEG))
        s = np.linspace(0.0, 1.0, steps + 1)[:, None]
        tips = self.frame_T_base @ self.kinematics.forward(q_from + s * (q_to - q_from)) @ self.tcp_T_tip
        distances = np.linalg.norm(tips[:, :3, 3] - self.head.center_m, axis=1) - self.head.radius_m
        return float(distances.min())

    def route(self, q_start: np.ndarray, base_T_tips: list[np.ndarray]) -> Transit:
        """The moves from joints ``q_start`` through the tip waypoints ``base_T_tips`` in turn,
        each split where its joint path would bring the tip too near the head; PlanError naming
        the waypoint when a move cannot be made clear (or its pose has no IK solution)."""
        q = np.asarray(q_start, dtype=float)
        current = self.kinematics.forward(q) @ self.tcp_T_tip
        routed: list[np.ndarray] = []
        clearance = math.inf
        for index, base_T_tip in enumerate(base_T_tips):
            base_T_tip = se3.validate_pose(base_T_tip, f"transit waypoint {index + 1}")
            pieces, q, nearest = self._route_move(current, q, base_T_tip, 0, f"transit waypoint {index + 1}")
            routed += pieces
            clearance = min(clearance, nearest)
            current = base_T_tip
        return Transit(routed, q, clearance, len(routed) - len(base_T_tips))

    def _frame_point(self, base_T_tip: np.ndarray) -> np.ndarray:
        return (self.frame_T_base @ base_T_tip)[:3, 3]

    def _route_move(self, start: np.ndarray, q_start: np.ndarray, end: np.ndarray, depth: int,
                    what: str) -> tuple[list[np.ndarray], np.ndarray, float]:
        """``(tip poses, joints at the end, nearest approach)`` of one move, split as needed."""
        a, b = self._frame_point(start), self._frame_point(end)
        allowed = min(self.margin_m, self.head.distance_outside_m(a), self.head.distance_outside_m(b)) - 1e-6
        chord = segment_clearance_m(a, b, self.head)
        if chord < allowed:
            raise PlanError(f"{what}: the straight move comes {-chord * 1e3:.1f} mm inside the head's surface"
                            if chord < 0 else
                            f"{what}: the straight move passes {chord * 1e3:.1f} mm from the head (keep "
                            f"{self.margin_m * 1e3:g} mm)")
        ik = self.kinematics.inverse(end @ self.tip_T_tcp, q_start, limit_margin_deg=self.limit_margin_deg)
        if not ik.success:
            raise PlanError(f"{what}: no joint solution ({ik.status}: {ik.reason})")
        nearest = self.tip_clearance_m(q_start, ik.q)
        if nearest >= allowed:
            return [end], ik.q, nearest
        if depth >= MAX_SPLITS:
            raise PlanError(f"{what}: the arm's joint path would bring the tip {nearest * 1e3:.1f} mm from the "
                            f"head's surface (keep {allowed * 1e3:.1f} mm) even split in {2 ** MAX_SPLITS} moves")
        middle = se3.make_pose(start[:3, :3] @ se3.so3_exp(0.5 * se3.so3_log(start[:3, :3].T @ end[:3, :3])),
                               0.5 * (start[:3, 3] + end[:3, 3]))
        first, q_middle, near_first = self._route_move(start, q_start, middle, depth + 1, what)
        second, q_end, near_second = self._route_move(middle, q_middle, end, depth + 1, what)
        return first + second, q_end, min(near_first, near_second)
