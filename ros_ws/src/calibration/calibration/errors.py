"""The calibration solvers' one exception (no ROS): its own module so that
:mod:`calibration.noise` and :mod:`calibration.solvers` share it; callers import it from
:mod:`calibration.solvers`."""

from __future__ import annotations

__all__ = ["CalibrationError"]


class CalibrationError(ValueError):
    """The samples or the noise model cannot determine X and Y (degenerate, too few,
    invalid); says why."""
