"""Offline check of a surgical plan on a scene: is every trajectory reachable by the arm and
its tool in view of the tracker, at the roll the guide would take (ROS-free).

Uses the ground truth (the scene) and the nominal kinematics, so it predicts what the graph
will do without running it: the default plan is checked by the test suite with it, the plan
benchmark draws random plans with it, and it shows which trajectories a fixed roll loses.
For each trajectory every candidate roll is tried: the flange pose that puts the true guide on
the line (``base_T_tcp = base_T_tip @ inv(tcp_T_tool @ tool_T_tip)``), its inverse kinematics
with a joint-limit margin, and the tracker model's view of the tool's markers there.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from lwr_sim.kinematics import READY, LwrKinematics
from targeting_core import line as ln
from targeting_core import se3
from targeting_core.plan import Head, Plan, Trajectory
from tracker_sim.optotrak import Optotrak
from tracker_sim.scene import Scene

__all__ = ["RollCheck", "TrajectoryCheck", "PlanChecker", "random_plan"]

MIN_JOINT_MARGIN_DEG = 5.0
"""A roll is feasible only with every joint this far inside its limits."""

MIN_VIEW_MARGIN_DEG = 3.0
"""...and every tool marker this far inside the visibility cone (markers ~50 mm from the DRF's
origin see the camera within ~1.5° of it: the margin covers that and the loop's corrections)."""


@dataclasses.dataclass(frozen=True)
class RollCheck:
    """One roll of one trajectory: reachable with the margin, the smallest joint margin and
    the tool markers' margin to the visibility cone (−90 outside the volume)."""

    roll_rad: float
    reachable: bool
    joint_margin_deg: float
    view_margin_deg: float

    @property
    def feasible(self) -> bool:
        return self.reachable and self.view_margin_deg >= MIN_VIEW_MARGIN_DEG


@dataclasses.dataclass(frozen=True)
class TrajectoryCheck:
    """A trajectory's rolls: ``best`` (feasible with the largest view margin, or None) and
    ``fixed`` (the roll kept from the reference pose, roll 0)."""

    name: str
    rolls: tuple[RollCheck, ...]
    fixed: RollCheck

    @property
    def best(self) -> RollCheck | None:
        feasible = [r for r in self.rolls if r.feasible]
        return max(feasible, key=lambda r: r.view_margin_deg) if feasible else None

    @property
    def reachable(self) -> bool:
        return any(r.reachable for r in self.rolls)

    def describe(self) -> str:
        best = self.best
        if best is None:
            why = "no roll reachable" if not self.reachable else "no reachable roll keeps the tool in view"
            return f"{self.name}: infeasible ({why})"
        return (f"{self.name}: roll {math.degrees(best.roll_rad):6.1f} deg, "
                f"view margin {best.view_margin_deg:5.1f} deg, "
                f"joint margin {best.joint_margin_deg:5.1f} deg; fixed roll "
                f"{'in view' if self.fixed.feasible else 'LOSES the tool' if self.fixed.reachable else 'unreachable'}"
                f" ({self.fixed.view_margin_deg:5.1f} deg)")


class PlanChecker:
    """Checks trajectories of plans on one scene with the nominal arm."""

    def __init__(self, scene: Scene, kinematics: LwrKinematics | None = None, roll_count: int = 24) -> None:
        self.scene = scene
        self.kinematics = kinematics or LwrKinematics.nominal()
        self.rolls = ln.roll_candidates(roll_count)
        self._tip_T_tcp = se3.inverse(scene.tcp_T_tool @ scene.tool_T_tip)
        self._tool_view = Optotrak([scene.tool], scene.tracker, seed=0)
        self._base_T_loc = se3.inverse(scene.loc_T_base)
        self.ready_base_T_tip = self.kinematics.forward(READY) @ scene.tcp_T_tool @ scene.tool_T_tip

    def base_T_frame(self, frame: str) -> np.ndarray:
        """The plan frame in ``lwr_base`` (true)."""
        return self._base_T_loc @ se3.inverse(self.scene.frame_T_loc(frame))

    def view_margin_deg(self, base_T_tcp: np.ndarray) -> float:
        """The tool's worst marker margin to the visibility cone [deg]; −90 outside the volume."""
        loc_T_tool = self.scene.loc_T_tool(base_T_tcp)[None]
        markers = self._tool_view.true_marker_positions(loc_T_tool)[0]
        if not np.all(self.scene.tracker.volume.contains(markers)):
            return -90.0
        angles = self._tool_view.marker_view_angles_deg(loc_T_tool)[0]
        return float(self.scene.tracker.visibility_cone_deg - angles.max())

    def check_roll(self, base_line: ln.Line, roll: float, base_T_reference: np.ndarray | None) -> RollCheck:
        base_T_tcp = ln.tip_pose_on_line(base_line, roll, base_T_reference) @ self._tip_T_tcp
        reach = self.kinematics.reach(base_T_tcp, limit_margin_deg=MIN_JOINT_MARGIN_DEG)
        return RollCheck(float(roll), reach.reachable, reach.joint_margin_deg, self.view_margin_deg(base_T_tcp))

    def check(self, trajectory: Trajectory, frame: str | None = None,
              base_T_frame: np.ndarray | None = None) -> TrajectoryCheck:
        """Every candidate roll of one trajectory given in ``frame`` (or ``base_T_frame``'s), and
        the fixed one (reference: the ready pose)."""
        base_line = trajectory.line.transformed(self.base_T_frame(frame) if base_T_frame is None else base_T_frame)
        rolls = tuple(self.check_roll(base_line, r, self.ready_base_T_tip) for r in self.rolls)
        return TrajectoryCheck(trajectory.name, rolls, rolls[0])

    def check_plan(self, plan: Plan) -> list[TrajectoryCheck]:
        return [self.check(t, plan.frame) for t in plan.trajectories]


def random_plan(head: Head, frame: str, up: np.ndarray, count: int, rng: np.random.Generator, *,
                standoff_m: float = 0.01, min_elevation_deg: float = 30.0, max_attempts: int = 5000,
                accept: Callable[[Trajectory], bool] | None = None) -> Plan:
    """``count`` random lines on the upper half of the head (``up``: the vertical in the plan's
    frame): entries on the sphere at least ``min_elevation_deg`` above its equator, targets
    uniform in the inner half of the sphere, at least 20 mm deep; ``accept(trajectory)`` (e.g.
    reachability) filters the draws."""
    up = np.asarray(up, dtype=float) / np.linalg.norm(up)
    trajectories: list[Trajectory] = []
    for _ in range(max_attempts):
        if len(trajectories) == count:
            break
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        if math.degrees(math.asin(min(max(float(direction @ up), -1.0), 1.0))) < min_elevation_deg:
            continue
        entry = head.center_m + head.radius_m * direction
        inner = rng.normal(size=3)
        inner *= 0.5 * head.radius_m * rng.uniform() ** (1 / 3) / np.linalg.norm(inner)
        target = head.center_m + inner
        if np.linalg.norm(target - entry) < 0.02:
            continue
        trajectory = Trajectory(f"R{len(trajectories) + 1:02d}", ln.Line(entry, target, standoff_m))
        if accept is None or accept(trajectory):
            trajectories.append(trajectory)
    if len(trajectories) < count:
        raise ValueError(f"only {len(trajectories)} of {count} random lines accepted in {max_attempts} draws")
    return Plan(frame, head, tuple(trajectories))
