"""The simulated hand holding the tracked pointer (numpy only, no ROS).

:meth:`Hand.patient_T_pointer` says where the pointer is at a tracker frame's time ``t`` [s]:
its pose (4x4, metres) in ``patient_drf``, or None when it is out of view. The modes
(:class:`HandSettings`, the node's ``hand_*`` parameters):

* ``away``: the pointer is out of view (the tracker reports it NOT_VISIBLE);
* ``pivot``: the tip held in the scene's divot while the handle sweeps a cone of
  ``pivot_cone_deg`` about a central axis, one turn per ``pivot_period_s``, the cone's angle
  wobbling by :data:`PIVOT_WOBBLE_DEG` and the pointer rolling about its shaft by
  :data:`PIVOT_ROLL_DEG`, so the motion is never about one axis (pivot calibration refuses that);
* ``touch``: the tip on a fiducial, the shaft along the head's inward normal there, tilted only
  as far as the markers need to face the camera, plus the hand's tremor (:class:`Tremor`); the
  mis-touched fiducial has its tip placed ``mistouch_mm`` off the point, tangent to the head.

The pointer frame is the pointer DRF's; the tip sits at the scene's ``pointer_t_tip_mm`` and the
handle's axis is ``h_p = -tip / |tip|`` (from the tip towards the markers). A grip (the pointer's
orientation) is chosen once per setting by a grid search over the handle's direction and the
roll about the shaft, each candidate scored by its worst marker's view angle (what the
tracker's visibility cone is held against, :meth:`RigidBody.view_angles_deg`).

Every motion is a pure function of ``t`` and the seed: the same settings and seed give the same
pose at the same time, so a frame's truth can be recomputed from its stamp.
"""

from __future__ import annotations

import dataclasses
import math
import zlib

import numpy as np

from targeting_core import se3
from tracker_sim.scene import Scene
from tracker_sim.tracker_config import MM

__all__ = ["MODES", "HandError", "HandSettings", "Tremor", "Grip", "touch_grip", "pivot_grip",
           "mistouch_offset_mm", "Hand", "PIVOT_WOBBLE_DEG", "PIVOT_ROLL_DEG", "VIEW_MARGIN_DEG"]

MODES = ("away", "pivot", "touch")

PIVOT_WOBBLE_DEG = 3.0
"""Amplitude of the pivot cone's angle wobble [deg] (period 1.7 turns)."""
PIVOT_ROLL_DEG = 10.0
"""Amplitude of the roll about the shaft while pivoting [deg] (period 0.6 turn)."""
VIEW_MARGIN_DEG = 15.0
"""A touch grip is comfortable when every marker faces the camera this far inside the visibility cone."""
MAX_TOUCH_TILT_DEG = 30.0
"""Farthest a touch's shaft is tilted from the inward normal [deg] (a hand keeps the tip seated)."""
MAX_MISTOUCH_MM = 50.0
MAX_TREMOR_MM = 5.0

_TILT_STEP_DEG = 5.0
_AZIMUTHS = 24
_ROLLS = 72
_PIVOT_TILTS_DEG = np.arange(0.0, 61.0, 5.0)
_PIVOT_ROLLS = 36
_PIVOT_FINALISTS = 24
_PIVOT_SAMPLES = 12
_PIVOT_TURNS = 3


class HandError(ValueError):
    """A hand setting the scene cannot carry out (unknown fiducial, unknown mode, bad number)."""


@dataclasses.dataclass(frozen=True)
class HandSettings:
    """What the hand does; the fields are the node's ``hand_<field>`` parameters."""

    mode: str = "away"
    fiducial: str = ""
    """The fiducial touched in ``touch`` mode ("" : none, the pointer stays away)."""
    tremor_mm: float = 0.0
    """RMS magnitude of the tip's 3-D tremor while touching [mm]."""
    mistouch_fiducial: str = ""
    """The fiducial touched off its point ("" : none)."""
    mistouch_mm: float = 0.0
    """How far off, tangent to the head [mm]."""

    def check(self, scene: Scene) -> HandSettings:
        """``self`` if the scene can carry it out, else :class:`HandError` naming the parameter."""
        if self.mode not in MODES:
            raise HandError(f"hand_mode {self.mode!r} is not one of {', '.join(MODES)}")
        names = list(scene.fiducials_image_mm)
        for key, name in (("hand_fiducial", self.fiducial), ("hand_mistouch_fiducial", self.mistouch_fiducial)):
            if name and name not in names:
                raise HandError(f"{key} {name!r} is not a fiducial of the scene (have {', '.join(names) or 'none'})")
        for key, value, high in (("hand_tremor_mm", self.tremor_mm, MAX_TREMOR_MM),
                                 ("hand_mistouch_mm", self.mistouch_mm, MAX_MISTOUCH_MM)):
            if not (math.isfinite(value) and 0.0 <= value <= high):
                raise HandError(f"{key} must be in [0, {high:g}] mm, got {value}")
        if self.mode != "away" and scene.pointer is None:
            raise HandError(f"hand_mode {self.mode}: the scene has no pointer")
        return self


class Tremor:
    """Band-limited 3-D tremor ``d(t)`` [mm] of RMS magnitude ``rms_mm``.

    On each axis :data:`COMPONENTS` sinusoids ``a sin(2 pi f_k t + phi_k)`` with seeded phases;
    the ``3 K`` frequencies interleave evenly over the band (centres of ``3 K`` equal slices,
    dealt round the axes), so one axis's components are ``(high - low) / K`` apart. The time
    mean of ``|d|^2`` is ``3 K a^2 / 2``, hence ``a = rms sqrt(2 / (3 K))``; over a window ``T``
    the cross terms add at most about ``1 / (pi (high - low) / K T)`` of it.
    """

    COMPONENTS = 4

    def __init__(self, rms_mm: float, band_hz: tuple[float, float], seed: int = 0) -> None:
        low, high = band_hz
        count = 3 * self.COMPONENTS
        frequencies = low + (np.arange(count) + 0.5) * (high - low) / count
        self.omega = (2.0 * np.pi * frequencies).reshape(self.COMPONENTS, 3).T  # (3, K): axis j gets j, j+3, ...
        self.phase = np.random.default_rng([int(seed), 0x7E3]).uniform(0.0, 2.0 * np.pi, (3, self.COMPONENTS))
        self.amplitude_mm = float(rms_mm) * math.sqrt(2.0 / count)
        self.rms_mm = float(rms_mm)

    def offset_mm(self, t_s: float | np.ndarray) -> np.ndarray:
        """``d(t)``: (3,) for one time, (n, 3) for n times."""
        t = np.asarray(t_s, dtype=float)
        if self.amplitude_mm == 0.0:
            return np.zeros(t.shape + (3,))
        return self.amplitude_mm * np.sin(t[..., None, None] * self.omega + self.phase).sum(axis=-1)


@dataclasses.dataclass(frozen=True)
class Grip:
    """The pointer's orientation ``patient_R_pointer`` for one tip place, how it was chosen
    (the shaft's tilt from its nominal direction and the roll about it) and its worst marker's
    view angle."""

    patient_R_pointer: np.ndarray
    tilt_deg: float
    roll_deg: float
    worst_view_deg: float


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _basis(axis: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` with columns ``[e1, e2, axis]``: ``e1`` the part of ``reference``
    perpendicular to ``axis`` (default: the coordinate axis least along it)."""
    axis = _unit(np.asarray(axis, dtype=float))
    if reference is None:
        reference = np.where(np.abs(axis[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    e1 = _unit(reference - np.sum(reference * axis, axis=-1, keepdims=True) * axis)
    return np.stack([e1, np.cross(axis, e1), axis], axis=-1)


def _pointer_basis(tip_mm: np.ndarray) -> np.ndarray:
    """``[e1_p, e2_p, h_p]`` in the pointer frame: the handle axis and, as ``e1_p``, the plate
    normal's part perpendicular to it."""
    handle = -_unit(np.asarray(tip_mm, dtype=float))
    return _basis(handle, np.array([0.0, 0.0, 1.0]) if abs(handle[2]) < 0.99 else None)


def _rotations(handles: np.ndarray, rolls_rad: np.ndarray, tip_mm: np.ndarray) -> np.ndarray:
    """``patient_R_pointer`` ``(m, r, 3, 3)`` putting the handle axis on each of ``handles``
    ``(m, 3)`` with each roll ``(r,)``: ``R = B(h) Rz(psi) B_p^T``."""
    cos, sin = np.cos(rolls_rad), np.sin(rolls_rad)
    spin = np.zeros(rolls_rad.shape + (3, 3))
    spin[..., 0, 0], spin[..., 0, 1], spin[..., 1, 0], spin[..., 1, 1], spin[..., 2, 2] = cos, -sin, sin, cos, 1.0
    return _basis(handles)[:, None] @ spin[None] @ _pointer_basis(tip_mm).T


def _poses_m(rotations: np.ndarray, tip_place_mm: np.ndarray, tip_mm: np.ndarray) -> np.ndarray:
    """``patient_T_pointer`` [m] with the tip at ``tip_place_mm``: ``p = place - R tip``."""
    poses = np.zeros(rotations.shape[:-2] + (4, 4))
    poses[..., :3, :3] = rotations
    poses[..., :3, 3] = (tip_place_mm - rotations @ tip_mm) * MM
    poses[..., 3, 3] = 1.0
    return poses


def _worst_view_deg(scene: Scene, patient_T_pointer: np.ndarray) -> np.ndarray:
    """The largest marker view angle ``(...)`` [deg] of pointer poses ``(..., 4, 4)``."""
    return scene.pointer.view_angles_deg(scene.loc_T_patient @ patient_T_pointer).max(axis=-1)


def _tangents(normal: np.ndarray) -> np.ndarray:
    """Two unit tangents ``(2, 3)`` perpendicular to ``normal`` and to each other."""
    basis = _basis(normal)
    return basis[:, :2].T


def _outward_normal(scene: Scene, point_mm: np.ndarray) -> np.ndarray:
    return _unit(np.asarray(point_mm, dtype=float) - scene.phantom.center / MM)


def touch_grip(scene: Scene, point_mm: np.ndarray, approach: np.ndarray | None = None) -> Grip:
    """The grip touching ``point_mm`` (``patient_drf``) with the shaft along ``approach`` (the tip's
    direction of travel; default the head's inward normal there, tilted up to
    :data:`MAX_TOUCH_TILT_DEG`) and the roll about the shaft that shows the markers best.

    Rule: the smallest tilt (5 deg steps, any azimuth) at which every marker faces the camera
    :data:`VIEW_MARGIN_DEG` inside the visibility cone, with the best roll and azimuth there;
    if no tilt is comfortable, the candidate with the best worst marker. A given ``approach``
    is kept as it is; only the roll is chosen.
    """
    point_mm = np.asarray(point_mm, dtype=float)
    tip_mm = scene.pointer_t_tip_mm
    if approach is not None:
        handles, tilts = -_unit(np.asarray(approach, dtype=float))[None], np.zeros(1)
    else:
        outward = _outward_normal(scene, point_mm)
        t1, t2 = _tangents(outward)
        tilt_grid = np.radians(np.arange(_TILT_STEP_DEG, MAX_TOUCH_TILT_DEG + 1e-9, _TILT_STEP_DEG))
        azimuths = np.arange(_AZIMUTHS) * (2.0 * np.pi / _AZIMUTHS)
        tilt, azimuth = (a.ravel() for a in np.meshgrid(tilt_grid, azimuths, indexing="ij"))
        sideways = np.cos(azimuth)[:, None] * t1 + np.sin(azimuth)[:, None] * t2
        handles = np.vstack([outward, np.cos(tilt)[:, None] * outward + np.sin(tilt)[:, None] * sideways])
        tilts = np.r_[0.0, np.degrees(tilt)]
    rolls = np.arange(_ROLLS) * (2.0 * np.pi / _ROLLS)
    rotations = _rotations(handles, rolls, tip_mm)
    worst = _worst_view_deg(scene, _poses_m(rotations, point_mm, tip_mm))  # (m, r)
    comfortable = scene.tracker.visibility_cone_deg - VIEW_MARGIN_DEG
    best_per_handle = worst.min(axis=1)
    chosen = np.flatnonzero(best_per_handle == best_per_handle.min())
    for tilt_deg in np.unique(tilts):
        at_tilt = np.flatnonzero(np.isclose(tilts, tilt_deg))
        if best_per_handle[at_tilt].min() <= comfortable:
            chosen = at_tilt
            break
    handle = chosen[int(np.argmin(best_per_handle[chosen]))]
    roll = int(np.argmin(worst[handle]))
    return Grip(rotations[handle, roll], float(tilts[handle]), float(np.degrees(rolls[roll])),
                float(worst[handle, roll]))


def _pivot_rotations(central: np.ndarray, t_s: np.ndarray | float, cone_deg: float, period_s: float,
                     tip_mm: np.ndarray) -> np.ndarray:
    """``patient_R_pointer(t)`` of the pivot about central grips ``(..., 3, 3)``:
    ``R(t) = Rot(a(t), alpha(t)) R0 Rot(h_p, psi(t))`` with ``a(t) = cos(phi) e1 + sin(phi) e2``
    (``e1, e2`` perpendicular to the central handle), ``phi = 2 pi t / T``,
    ``alpha = cone + w sin(2 pi t / 1.7 T)`` and ``psi = r sin(2 pi t / 0.6 T)`` (:data:`PIVOT_WOBBLE_DEG`,
    :data:`PIVOT_ROLL_DEG`). Rotations about axes through the tip keep it in the divot."""
    turn, alpha, psi = _pivot_angles(np.asarray(t_s, dtype=float), cone_deg, period_s)
    handle = central @ _pointer_basis(tip_mm)  # columns e1, e2, h of the central grip
    axis = np.cos(turn)[..., None] * handle[..., :, 0] + np.sin(turn)[..., None] * handle[..., :, 1]
    roll = se3.axis_angle_rotation(-_unit(tip_mm), psi)
    return se3.axis_angle_rotation(axis, alpha) @ central @ roll


def _pivot_angles(t_s, cone_deg: float, period_s: float):
    """``(phi, alpha, psi)`` [rad] of :func:`_pivot_rotations` at times ``t_s`` (array or float)."""
    turn = 2.0 * np.pi * t_s / period_s
    return (turn, np.radians(cone_deg + PIVOT_WOBBLE_DEG * np.sin(turn / 1.7)),
            np.radians(PIVOT_ROLL_DEG) * np.sin(turn / 0.6))


def _rodrigues(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    """The rotation (3, 3) by ``angle`` [rad] about the unit ``axis``, in plain floats (one frame's
    pivot costs microseconds, not the batched functions' tens of them)."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    k = 1.0 - c
    return np.array([[c + x * x * k, x * y * k - z * s, x * z * k + y * s],
                     [y * x * k + z * s, c + y * y * k, y * z * k - x * s],
                     [z * x * k - y * s, z * y * k + x * s, c + z * z * k]])


def _pivot_sweep_times(period_s: float) -> np.ndarray:
    """Times covering the sweep's extremes: every azimuth step, at both signs of the roll and
    the wobble (the roll and wobble periods are incommensurate with the turn)."""
    return np.arange(_PIVOT_SAMPLES * _PIVOT_TURNS) * (period_s / _PIVOT_SAMPLES)


def pivot_grip(scene: Scene) -> Grip:
    """The central grip of the pivot: the handle within 60 deg of the direction from the head's
    centre to the divot (away from the head) and the roll about it whose whole sweep
    (:func:`_pivot_rotations` over three turns) keeps its worst marker best inside the visibility
    cone. The :data:`_PIVOT_FINALISTS` candidates best seen at the centre are swept."""
    setup = scene.pointer_setup
    tip_mm, divot_mm = setup.tip_mm, setup.divot_mm
    away = _outward_normal(scene, divot_mm)
    t1, t2 = _tangents(away)
    tilt, azimuth = (a.ravel() for a in np.meshgrid(np.radians(_PIVOT_TILTS_DEG[1:]),
                                                    np.arange(_AZIMUTHS) * (2.0 * np.pi / _AZIMUTHS), indexing="ij"))
    sideways = np.cos(azimuth)[:, None] * t1 + np.sin(azimuth)[:, None] * t2
    handles = np.vstack([away, np.cos(tilt)[:, None] * away + np.sin(tilt)[:, None] * sideways])
    rolls = np.arange(_PIVOT_ROLLS) * (2.0 * np.pi / _PIVOT_ROLLS)
    central = _rotations(handles, rolls, tip_mm).reshape(-1, 3, 3)
    at_centre = _worst_view_deg(scene, _poses_m(central, divot_mm, tip_mm))
    finalists = np.argsort(at_centre)[:_PIVOT_FINALISTS]
    times = _pivot_sweep_times(setup.pivot_period_s)
    swept = _pivot_rotations(central[finalists, None], times, setup.pivot_cone_deg, setup.pivot_period_s, tip_mm)
    worst = _worst_view_deg(scene, _poses_m(swept, divot_mm, tip_mm)).max(axis=-1)
    handle, roll = divmod(int(finalists[int(np.argmin(worst))]), _PIVOT_ROLLS)
    tilt_deg = np.degrees(np.arccos(np.clip(handles[handle] @ away, -1.0, 1.0)))
    return Grip(central[handle * _PIVOT_ROLLS + roll], float(tilt_deg), float(np.degrees(rolls[roll])),
                float(worst.min()))


def mistouch_offset_mm(scene: Scene, fiducial: str, distance_mm: float, seed: int = 0) -> np.ndarray:
    """Where a mis-touch puts the tip off ``fiducial`` (3,) [mm, ``patient_drf``]: ``distance_mm``
    tangent to the head at the point, in a direction seeded by ``seed`` and the name."""
    outward = _outward_normal(scene, scene.true_fiducial_mm(fiducial))
    angle = np.random.default_rng([int(seed), zlib.crc32(fiducial.encode())]).uniform(0.0, 2.0 * np.pi)
    t1, t2 = _tangents(outward)
    return distance_mm * (math.cos(angle) * t1 + math.sin(angle) * t2)


class Hand:
    """The hand for one setting: grips chosen at construction, then a pose per frame time."""

    def __init__(self, scene: Scene, settings: HandSettings, seed: int = 0) -> None:
        self.scene, self.settings, self.seed = scene, settings.check(scene), int(seed)
        self.grip: Grip | None = None
        self.away_reason = ""
        self._tip_place_mm = np.zeros(3)
        self._tremor = None
        mode = settings.mode
        if mode == "touch" and not settings.fiducial:
            mode, self.away_reason = "away", "hand_mode touch without hand_fiducial: the pointer is away"
        elif mode == "away":
            self.away_reason = "the hand holds the pointer out of view (hand_mode away)"
        self.mode = mode
        if mode == "touch":
            point = scene.true_fiducial_mm(settings.fiducial)
            self.grip = touch_grip(scene, point)
            self._tip_place_mm = point
            if settings.mistouch_fiducial == settings.fiducial and settings.mistouch_mm > 0.0:
                self._tip_place_mm = point + mistouch_offset_mm(scene, settings.fiducial, settings.mistouch_mm,
                                                                self.seed)
            setup = scene.pointer_setup
            self._tremor = Tremor(settings.tremor_mm, setup.tremor_band_hz, self.seed)
        elif mode == "pivot":
            self.grip = pivot_grip(scene)
            handle = self.grip.patient_R_pointer @ _pointer_basis(scene.pointer_t_tip_mm)
            self._cone_axes = (tuple(handle[:, 0].tolist()), tuple(handle[:, 1].tolist()))
            self._roll_axis = tuple((-_unit(scene.pointer_t_tip_mm)).tolist())

    @property
    def tip_place_mm(self) -> np.ndarray:
        """Where the tip is held without tremor (``patient_drf``, mm): the touched point (mis-touch
        included) or the divot; zeros when away."""
        return self.scene.patient_t_divot_mm if self.mode == "pivot" else self._tip_place_mm.copy()

    def patient_T_pointer(self, t_s: float) -> np.ndarray | None:
        """The pointer's true pose (4x4, metres, ``patient_drf``) at frame time ``t_s``; None when away."""
        if self.mode == "away":
            return None
        setup = self.scene.pointer_setup
        if self.mode == "pivot":  # _pivot_rotations for one time, in plain floats
            turn, alpha, psi = _pivot_angles(float(t_s), setup.pivot_cone_deg, setup.pivot_period_s)
            (a0, a1, a2), (b0, b1, b2) = self._cone_axes
            c, s = math.cos(turn), math.sin(turn)
            cone = _rodrigues((c * a0 + s * b0, c * a1 + s * b1, c * a2 + s * b2), float(alpha))
            rotation = cone @ self.grip.patient_R_pointer @ _rodrigues(self._roll_axis, float(psi))
            return _poses_m(rotation, setup.divot_mm, setup.tip_mm)
        return _poses_m(self.grip.patient_R_pointer, self._tip_place_mm + self._tremor.offset_mm(t_s), setup.tip_mm)

    def describe(self) -> str:
        """One line for the log: what the hand does and how well the markers face the camera."""
        s = self.settings
        if self.mode == "away":
            return f"hand: away: {self.away_reason}"
        cone = self.scene.tracker.visibility_cone_deg
        worst = f"worst marker {self.grip.worst_view_deg:.1f} deg off its line of sight"
        if self.mode == "pivot":
            setup = self.scene.pointer_setup
            return (f"hand: pivot in the divot, cone {setup.pivot_cone_deg:g} deg every {setup.pivot_period_s:g} s, "
                    f"axis {self.grip.tilt_deg:.0f} deg from the head's outward direction; {worst} over the sweep "
                    f"(visibility cone {cone:g} deg)")
        offset = np.linalg.norm(self._tip_place_mm - self.scene.true_fiducial_mm(s.fiducial))
        return (f"hand: touch {s.fiducial}, shaft {self.grip.tilt_deg:.0f} deg from the inward normal, roll "
                f"{self.grip.roll_deg:.0f} deg; {worst} (visibility cone {cone:g} deg); tremor {s.tremor_mm:g} mm RMS"
                + (f"; MIS-TOUCH {offset:.2f} mm off the point" if offset > 0.0 else ""))
