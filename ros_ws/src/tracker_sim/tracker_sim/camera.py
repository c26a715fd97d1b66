"""A bumped camera (fault injection, ROS-free): the localizer jumps once relative to the world.

Someone knocks the tracker's stand: every pose the tracker measures (both DRFs, the patient
DRF, the tool) changes by the same rigid motion of its own frame, ``loc_new_T_loc_old``. A
target held in a DRF's frame is unaffected (the DRF moved in the localizer frame alike); a
target held in ``localizer`` now lies elsewhere relative to the patient and the robot.

:class:`CameraMove` is armed with a delay, a distance and an angle (the ``fault_camera_move_*``
parameters of ``/tracker_sim``); once the delay has passed since it was armed the camera jumps,
once, by that distance along a direction and that angle about an axis both drawn from the
seeded generator; each arming adds one more jump to the ones before, and arming again before
the jump replaces the pending one. 0 mm and 0° is off.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from targeting_core import se3

SETTLE_S = 0.05
"""A jump comes at least this long after its arming: one parameter request sets the three figures
one after another, each arming anew, and must make one jump with all three, not one per figure."""


class CameraMoveError(ValueError):
    """A camera move that cannot be armed (negative or non-finite figures)."""


@dataclasses.dataclass(frozen=True)
class Jump:
    """One jump: when it happened (the caller's clock) and the camera's motion."""

    time_s: float
    distance_mm: float
    angle_deg: float
    loc_new_T_loc_old: np.ndarray


class CameraMove:
    """The camera's accumulated jumps; see the module docstring."""

    def __init__(self, seed: int = 0) -> None:
        self._rng = np.random.default_rng([seed, 0xCA])
        self._pending: tuple[float, float, float] | None = None
        self.loc_now_T_loc_scene = np.eye(4)
        """All jumps so far: maps poses in the scene's localizer frame to the current one."""
        self.jumps: list[Jump] = []

    def arm(self, now_s: float, after_s: float, distance_mm: float, angle_deg: float) -> bool:
        """Schedule a jump ``after_s`` (at least :data:`SETTLE_S`) after ``now_s``; 0 mm and 0°
        disarms. Returns whether armed."""
        for name, value in (("after_s", after_s), ("distance_mm", distance_mm), ("angle_deg", angle_deg)):
            if not (math.isfinite(value) and value >= 0.0):
                raise CameraMoveError(f"camera move {name} must be finite and >= 0, got {value}")
        if distance_mm == 0.0 and angle_deg == 0.0:
            self._pending = None
            return False
        self._pending = (now_s + max(after_s, SETTLE_S), distance_mm, angle_deg)
        return True

    @property
    def pending(self) -> tuple[float, float, float] | None:
        """``(time_s, distance_mm, angle_deg)`` of the scheduled jump, or None."""
        return self._pending

    def update(self, now_s: float) -> Jump | None:
        """Make the scheduled jump if its time has come; returns it (once), else None."""
        if self._pending is None or now_s < self._pending[0]:
            return None
        _, distance_mm, angle_deg = self._pending
        self._pending = None
        direction, axis = self._rng.normal(size=(2, 3))
        loc_old_T_loc_new = se3.make_pose(
            se3.axis_angle_rotation(axis / np.linalg.norm(axis), math.radians(angle_deg)),
            direction / np.linalg.norm(direction) * distance_mm * 1e-3)
        jump = Jump(now_s, distance_mm, angle_deg, se3.inverse(loc_old_T_loc_new))
        self.loc_now_T_loc_scene = jump.loc_new_T_loc_old @ self.loc_now_T_loc_scene
        self.jumps.append(jump)
        return jump


__all__ = ["SETTLE_S", "CameraMove", "CameraMoveError", "Jump"]
