"""The registration package's one exception (no ROS): its own module so that
:mod:`registration.tre` and :mod:`registration.solvers` share it; callers import it from
:mod:`registration.solvers`."""

from __future__ import annotations

__all__ = ["RegistrationError"]


class RegistrationError(ValueError):
    """Points, poses or parameters that cannot give a registration, a pivot calibration or an
    error bound (too few, degenerate, not finite, out of range); the message says which and why."""
