"""The perturbations of the paper's robustness study (Comparetti et al. 2014, §3, Table 2).

* N: the calibration error, a rotation by N^θ about the trisectrix of the first octant,
  (1, 1, 1)/√3, in the tool frame (``X̂ = X @ N``; with the paper's X = I, X̂ = N).
* B_0^θ, T^θ: rotations of the start flange pose B_0 and of the target T about the same
  trisectrix; B_0^d, T^d: translations along the x axis rotated 30° about y and then 30°
  about x, i.e. ``Rx(30°) Ry(30°) (1, 0, 0) = (0.866, 0.25, −0.433)``.
* Ranges and simulation steps of Table 2: N^θ 0–60° by 0.25°, B_0^θ and T^θ 0–60° by 1°,
  B_0^d and T^d 0–150 mm by 1 mm; one parameter varied at a time, the others at nominal.

What the paper leaves open is the nominal B_0 and T the perturbations are applied to. Two
facts pin it down. With the law's residual recursion ``R_{j+1} = N R_j⁻¹ N⁻¹ R_j`` (eq. 8),
a residual that is a rotation about N's own axis commutes with N and is removed in ONE move;
so with identity nominal poses the whole B_0^θ and T^θ sweeps would take one iteration,
whereas the paper's Figure 3 shows 65–95. And Figure 3's iteration counts barely change
over 0–150 mm and 0–60°, which means the start residual was dominated by a fixed offset
between the nominal B_0 and T. Hence :data:`SCENE_STUDY`, the default:

* nominal B_0 = this project's LWR ready pose (flange at (550, 0, 450) mm in ``lwr_base``,
  tool axis pointing straight down) and nominal T = a representative SEEG target in the
  scene's target box ((600, 60, 400) mm, tool axis tilted 20° from vertical), robot base =
  world and X = I as in eq. 8;
* perturbations applied to the pose *components* in the robot base frame, as §3 words it
  ("the rotation and translation components of B_0"): the orientation is rotated about the
  base-frame trisectrix (position unchanged), the position is moved along the 30°/30°
  vector. Because the tool points down, the base-frame trisectrix seen from the tool is
  (1, −1, −1)/√3 (109.5° from N's axis), so no rotation perturbation commutes with N.

:data:`IDENTITY_STUDY` is the literal reading (nominal B_0 = T = I); it shows the
degenerate one-move convergence of the rotation perturbations. Any nominal poses, axes and
frame can be given with :class:`Study`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from targeting_core import se3
from targeting_core.law import TRISECTRIX

__all__ = [
    "TRISECTRIX", "PAPER_TRANSLATION_DIRECTION", "ParameterRange", "TABLE2", "PERTURBATIONS",
    "Study", "SCENE_STUDY", "IDENTITY_STUDY", "STUDIES", "calibration_error", "perturb",
    "grid_values", "translation_direction",
]


def translation_direction(about_y_deg: float = 30.0, about_x_deg: float = 30.0) -> np.ndarray:
    """The x axis rotated by ``about_y_deg`` about y, then by ``about_x_deg`` about x."""
    ry = se3.axis_angle_rotation([0.0, 1.0, 0.0], np.radians(about_y_deg))
    rx = se3.axis_angle_rotation([1.0, 0.0, 0.0], np.radians(about_x_deg))
    return rx @ ry @ np.array([1.0, 0.0, 0.0])


#: The paper's direction for B_0^d and T^d: (0.866, 0.25, −0.433).
PAPER_TRANSLATION_DIRECTION = translation_direction()


@dataclasses.dataclass(frozen=True)
class ParameterRange:
    """One row of Table 2: range, simulation step, experimental step and unit."""

    key: str
    label: str
    start: float
    stop: float
    step: float
    experiment_step: float
    unit: str

    def values(self, step: float | None = None) -> np.ndarray:
        """Grid from start to stop inclusive (``step`` overrides the simulation step)."""
        step = self.step if step is None else float(step)
        if not step > 0:
            raise ValueError(f"{self.key}: step must be > 0, got {step}")
        count = int(np.floor((self.stop - self.start) / step + 1e-9)) + 1
        return self.start + step * np.arange(count)


TABLE2 = {
    "N_theta": ParameterRange("N_theta", "N^θ", 0.0, 60.0, 0.25, 10.0, "deg"),
    "B0_theta": ParameterRange("B0_theta", "B_0^θ", 0.0, 60.0, 1.0, 6.0, "deg"),
    "B0_d": ParameterRange("B0_d", "B_0^d", 0.0, 150.0, 1.0, 15.0, "mm"),
    "T_theta": ParameterRange("T_theta", "T^θ", 0.0, 60.0, 1.0, 6.0, "deg"),
    "T_d": ParameterRange("T_d", "T^d", 0.0, 150.0, 1.0, 15.0, "mm"),
}
#: The four perturbations of B_0 and T, in the paper's order.
PERTURBATIONS = ("B0_theta", "B0_d", "T_theta", "T_d")


def calibration_error(n_theta_deg, axis: Sequence[float] = TRISECTRIX) -> np.ndarray:
    """N: rotation by ``n_theta_deg`` (scalar or array) about ``axis`` in the tool frame."""
    return se3.make_pose(se3.axis_angle_rotation(np.asarray(axis, dtype=float),
                                                 np.radians(np.asarray(n_theta_deg, dtype=float))))


def _pose_mm(xyz_mm, axis, angle_deg) -> np.ndarray:
    return se3.make_pose(se3.axis_angle_rotation(np.asarray(axis, float), np.radians(angle_deg)), xyz_mm)


@dataclasses.dataclass(frozen=True)
class Study:
    """Nominal poses (mm) and perturbation geometry of a one-at-a-time study.

    ``frame="base"`` perturbs pose components in the robot base frame (rotation of the
    orientation about ``rotation_axis``, position unchanged; translation along
    ``translation_direction``); ``frame="local"`` right-multiplies the perturbation, i.e.
    axis and direction are taken in the pose's own (tool) frame.
    """

    name: str
    description: str
    base_T_tcp0: np.ndarray
    loc_T_target: np.ndarray
    n_axis: tuple = tuple(TRISECTRIX)
    rotation_axis: tuple = tuple(TRISECTRIX)
    translation_direction: tuple = tuple(PAPER_TRANSLATION_DIRECTION)
    frame: str = "base"

    def __post_init__(self) -> None:
        if self.frame not in ("base", "local"):
            raise ValueError(f"frame must be 'base' or 'local', got {self.frame!r}")
        for label in ("n_axis", "rotation_axis", "translation_direction"):
            vec = np.asarray(getattr(self, label), dtype=float)
            if vec.shape != (3,) or not np.all(np.isfinite(vec)) or np.linalg.norm(vec) < 1e-9:
                raise ValueError(f"{label} must be a finite non-zero 3-vector, got {vec.tolist()}")
        se3.validate_pose(self.base_T_tcp0, "nominal base_T_tcp0")
        se3.validate_pose(self.loc_T_target, "nominal loc_T_target")

    def to_dict(self) -> dict:
        """Plain-data description for summary.json."""
        def pose(p):
            xyz, quat = se3.xyz_quat_from_pose(p)
            return {"position_mm": [round(float(v), 6) for v in xyz],
                    "orientation_xyzw": [round(float(v), 9) for v in quat],
                    "rotation_vector_deg": [round(float(v), 6) for v in np.degrees(se3.so3_log(p[:3, :3]))]}
        unit = lambda v: [round(float(x), 9) for x in np.asarray(v) / np.linalg.norm(v)]  # noqa: E731
        return {"name": self.name, "description": self.description,
                "nominal_base_T_tcp0": pose(self.base_T_tcp0),
                "nominal_loc_T_target": pose(self.loc_T_target),
                "n_axis": unit(self.n_axis), "rotation_axis": unit(self.rotation_axis),
                "translation_direction": unit(self.translation_direction), "frame": self.frame}

    def replace(self, **changes) -> Study:
        return dataclasses.replace(self, **changes)

    def poses(self, parameter: str, values) -> tuple[np.ndarray, np.ndarray]:
        """``(base_T_tcp0, loc_T_target)`` batches with ``parameter`` set to each value."""
        values = np.asarray(values, dtype=float)
        zero = np.zeros_like(values)
        theta_b = values if parameter == "B0_theta" else zero
        dist_b = values if parameter == "B0_d" else zero
        theta_t = values if parameter == "T_theta" else zero
        dist_t = values if parameter == "T_d" else zero
        if parameter not in PERTURBATIONS:
            raise ValueError(f"unknown perturbation {parameter!r}; choose from {PERTURBATIONS}")
        return (perturb(self.base_T_tcp0, theta_b, dist_b, self.rotation_axis, self.translation_direction, self.frame),
                perturb(self.loc_T_target, theta_t, dist_t, self.rotation_axis, self.translation_direction, self.frame))

    def poses2(self, parameters: tuple[str, str], values_a, values_b) -> tuple[np.ndarray, np.ndarray]:
        """Poses on the 2-D grid ``values_a x values_b`` of two perturbations at once."""
        a, b = parameters
        if a == b or a not in PERTURBATIONS or b not in PERTURBATIONS:
            raise ValueError(f"a grid needs two different perturbations from {PERTURBATIONS}, got {parameters}")
        grid_a, grid_b = np.meshgrid(np.asarray(values_a, float), np.asarray(values_b, float), indexing="ij")
        setting = {p: np.zeros_like(grid_a) for p in PERTURBATIONS}
        setting[a], setting[b] = grid_a, grid_b
        return (perturb(self.base_T_tcp0, setting["B0_theta"], setting["B0_d"], self.rotation_axis,
                        self.translation_direction, self.frame),
                perturb(self.loc_T_target, setting["T_theta"], setting["T_d"], self.rotation_axis,
                        self.translation_direction, self.frame))


def perturb(nominal: np.ndarray, theta_deg, d_mm, rotation_axis=TRISECTRIX,
            direction=PAPER_TRANSLATION_DIRECTION, frame: str = "base") -> np.ndarray:
    """Nominal pose with its rotation component turned by ``theta_deg`` about
    ``rotation_axis`` and its translation moved ``d_mm`` along ``direction`` (batched over
    the broadcast of ``theta_deg`` and ``d_mm``); see :class:`Study` for ``frame``."""
    theta = np.radians(np.asarray(theta_deg, dtype=float))
    dist = np.asarray(d_mm, dtype=float)
    theta, dist = np.broadcast_arrays(theta, dist)
    rot = se3.axis_angle_rotation(np.asarray(rotation_axis, float), theta)
    unit = np.asarray(direction, float) / np.linalg.norm(direction)
    shift = dist[..., None] * unit
    nominal = np.asarray(nominal, dtype=float)
    if frame == "base":
        return se3.make_pose(rot @ nominal[:3, :3], nominal[:3, 3] + shift)
    if frame == "local":
        return nominal @ se3.make_pose(rot, shift)
    raise ValueError(f"frame must be 'base' or 'local', got {frame!r}")


_TOOL_DOWN = se3.axis_angle_rotation([1.0, 0.0, 0.0], np.pi)  # flange z pointing down

SCENE_STUDY = Study(
    name="scene",
    description=("nominal B_0 = LWR ready pose (550, 0, 450) mm, tool down; nominal T = SEEG-like "
                 "target (600, 60, 400) mm, tool tilted 20 deg; perturbations of the pose components "
                 "in the robot base frame (orientation about the base trisectrix, position along "
                 "the 30/30 deg vector); N about the tool-frame trisectrix; X = I (eq. 8)"),
    base_T_tcp0=se3.make_pose(_TOOL_DOWN, [550.0, 0.0, 450.0]),
    loc_T_target=se3.make_pose(se3.axis_angle_rotation([1.0, 1.0, 0.0], np.radians(20.0)) @ _TOOL_DOWN,
                               [600.0, 60.0, 400.0]),
)

IDENTITY_STUDY = Study(
    name="identity",
    description=("literal reading: nominal B_0 = T = I, so B_0 = (Rot(n, B_0^theta), B_0^d u) and "
                 "T = (Rot(n, T^theta), T^d u); rotation perturbations about N's own axis commute "
                 "with N and converge in one move"),
    base_T_tcp0=np.eye(4),
    loc_T_target=np.eye(4),
)

STUDIES = {study.name: study for study in (SCENE_STUDY, IDENTITY_STUDY)}


def grid_values(parameter: str, step: float | None = None) -> np.ndarray:
    """Table 2 values of ``parameter`` (``step`` overrides the simulation step)."""
    try:
        return TABLE2[parameter].values(step)
    except KeyError:
        raise ValueError(f"unknown parameter {parameter!r}; choose from {tuple(TABLE2)}") from None
