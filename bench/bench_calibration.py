"""AX = YB accuracy and speed: our solvers against OpenCV's on the same synthetic data.

20 flange poses (rotations +-45 deg about random axes, translations +-200 mm, tracker 2 m
away), tracker noise 0.15 mm / 0.05 deg and 0.5 mm / 0.2 deg (per axis, body frames),
median over seeded trials of the rotation (deg) and translation (mm) errors of X =
tcp_T_tool and Y = drf_T_base. OpenCV (benchmark-only dependency) runs
calibrateRobotWorldHandEye (SHAH, LI) and calibrateHandEye (TSAI, PARK, HORAUD, ANDREFF,
DANIILIDIS; Y then recovered as our AX = XB methods do). Its input conventions are checked
on noise-free data first.

A third case (:func:`calibration.synthetic.lever_arm_problem`, issue 24 item 7) puts the base DRF up to 1.5 m from
the robot base at a random orientation, flange rotations up to 45 deg about random axes and
+-0.2 m about the ready pose, and noise on the tool-in-DRF pose only (0.15 mm per axis added in
the DRF frame, 0.05 deg per axis rotated in the tool frame; the robot exact): medians and 95th
percentiles of the four errors, refined against the best OpenCV method on each.
"""

from __future__ import annotations

import statistics
import time

import cv2
import numpy as np

from bench.common import Row
from calibration import solvers, synthetic
from targeting_core import se3

NOISE_LEVELS = ((0.15, 0.05), (0.5, 0.2))
LEVER_ARM_LABEL = "lever arm 1.5 m, tool pose only 0.15 mm/0.05 deg"
ERRORS = ("X rot", "X trans", "Y rot", "Y trans")
UNITS = ("deg", "mm", "deg", "mm")
CV_ROBOT_WORLD = {"SHAH": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "LI": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
CV_HAND_EYE = {"TSAI": cv2.CALIB_HAND_EYE_TSAI, "PARK": cv2.CALIB_HAND_EYE_PARK,
               "HORAUD": cv2.CALIB_HAND_EYE_HORAUD, "ANDREFF": cv2.CALIB_HAND_EYE_ANDREFF,
               "DANIILIDIS": cv2.CALIB_HAND_EYE_DANIILIDIS}


def _split(poses: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    return [p[:3, :3].copy() for p in poses], [p[:3, 3:4].copy() for p in poses]


def opencv_robot_world(drf_T_tool: np.ndarray, base_T_tcp: np.ndarray, flag: int):
    """calibrateRobotWorldHandEye solves cTw wTb = cTg gTb. With c = tool, w = base DRF,
    g = flange, b = robot base: cTw = inv(A_i), gTb = inv(B_i), wTb = Y, cTg = inv(X)."""
    r_w2c, t_w2c = _split(se3.inverse(drf_T_tool))
    r_b2g, t_b2g = _split(se3.inverse(base_T_tcp))
    r_b2w, t_b2w, r_g2c, t_g2c = cv2.calibrateRobotWorldHandEye(r_w2c, t_w2c, r_b2g, t_b2g, method=flag)
    tool_T_tcp = se3.make_pose(r_g2c, t_g2c.ravel())
    return se3.inverse(tool_T_tcp), se3.make_pose(r_b2w, t_b2w.ravel())


def opencv_hand_eye(drf_T_tool: np.ndarray, base_T_tcp: np.ndarray, flag: int):
    """calibrateHandEye (eye-in-hand) solves bTg gTc cTt = const. With g = flange, c = tool,
    t = base DRF: bTg = B_i, cTt = inv(A_i), gTc = X; Y is the average of A_i X^-1 B_i^-1."""
    r_g2b, t_g2b = _split(base_T_tcp)
    r_t2c, t_t2c = _split(se3.inverse(drf_T_tool))
    r_c2g, t_c2g = cv2.calibrateHandEye(r_g2b, t_g2b, r_t2c, t_t2c, method=flag)
    tcp_T_tool = se3.make_pose(r_c2g, t_c2g.ravel())
    drf_T_base = se3.average_poses(drf_T_tool @ se3.inverse(tcp_T_tool) @ se3.inverse(base_T_tcp))
    return tcp_T_tool, drf_T_base


def _solvers() -> dict:
    table = {m: (lambda a, b, m=m: solvers.solve_axyb(a, b, method=m)) for m in solvers.METHODS}
    for name, flag in CV_ROBOT_WORLD.items():
        table[f"cv {name}"] = lambda a, b, f=flag: opencv_robot_world(a, b, f)
    for name, flag in CV_HAND_EYE.items():
        table[f"cv {name}"] = lambda a, b, f=flag: opencv_hand_eye(a, b, f)
    return table


def _errors(tcp_T_tool, drf_T_base, data) -> tuple[float, float, float, float]:
    def one(estimate, truth):
        return (float(se3.rotation_angle_deg(se3.inverse(truth) @ estimate)),
                float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3]) * 1e3))
    return (*one(tcp_T_tool, data.tcp_T_tool), *one(drf_T_base, data.drf_T_base))


def check_conventions(table: dict) -> None:
    """Every solver, OpenCV's included, must recover X and Y from noise-free data."""
    data = synthetic.make_dataset(12345, tracker_translation_noise_mm=0.0, tracker_rotation_noise_deg=0.0)
    for name, solve in table.items():
        errs = _errors(*solve(data.drf_T_tool, data.base_T_tcp), data)
        if max(errs) > 1e-4:
            raise RuntimeError(f"{name} does not recover the noise-free truth (errors {errs}): "
                               "input conventions are wrong")


def lever_arm_rows(table: dict, trials: int) -> list[Row]:
    """Refined against the best OpenCV method on the lever-arm problem: the median and the
    95th percentile of each of the four errors (eight figures)."""
    errors = {name: [] for name in table}
    for trial in range(trials):
        data = synthetic.lever_arm_problem(5000 + trial)
        for name, solve in table.items():
            errors[name].append(_errors(*solve(data.drf_T_tool, data.base_T_tcp), data))
    opencv = [n for n in table if n.startswith("cv ")]
    rows = []
    for stat, figure in (("median", np.median), ("95th percentile", lambda v, axis: np.percentile(v, 95, axis=axis))):
        values = {name: figure(np.array(v), axis=0) for name, v in errors.items()}
        for k, (err_name, unit) in enumerate(zip(ERRORS, UNITS, strict=True)):
            best = min(opencv, key=lambda n: values[n][k])
            rows.append(Row("calibration", f"{LEVER_ARM_LABEL} {err_name} {stat} refined", float(values["refined"][k]),
                            unit, f"<= best OpenCV ({best}: {values[best][k]:.4g})",
                            bool(values["refined"][k] <= values[best][k]),
                            f"{trials} trials; li {values['li'][k]:.4g}, cv LI {values['cv LI'][k]:.4g}"))
    return rows


def run(quick: bool = False) -> list[Row]:
    trials = 20 if quick else 100
    table = _solvers()
    check_conventions(table)
    rows: list[Row] = lever_arm_rows(table, trials)
    times = {name: [] for name in table}
    for level, (noise_mm, noise_deg) in enumerate(NOISE_LEVELS):
        errors = {name: [] for name in table}
        predicted = []
        for trial in range(trials):
            data = synthetic.make_dataset(1000 * level + trial, tracker_translation_noise_mm=noise_mm,
                                          tracker_rotation_noise_deg=noise_deg)
            for name, solve in table.items():
                start = time.perf_counter()
                tcp_T_tool, drf_T_base = solve(data.drf_T_tool, data.base_T_tcp)
                times[name].append(time.perf_counter() - start)
                errors[name].append(_errors(tcp_T_tool, drf_T_base, data))
            result = solvers.calibrate(data.drf_T_tool, data.base_T_tcp, method="refined")
            predicted.append((result.tcp_T_tool_translation_std_mm, result.drf_T_base_translation_std_mm))
        medians = {name: np.median(np.array(v), axis=0) for name, v in errors.items()}
        label = f"{noise_mm} mm/{noise_deg} deg"
        opencv = [n for n in table if n.startswith("cv ")]
        for k, (err_name, unit) in enumerate(zip(ERRORS, UNITS, strict=True)):
            best_cv = min(opencv, key=lambda n: medians[n][k])
            for name in table:
                value = float(medians[name][k])
                target, met = "", None
                if name == "refined":
                    target = f"<= best OpenCV ({best_cv}: {medians[best_cv][k]:.4g})"
                    met = value <= medians[best_cv][k]
                rows.append(Row("calibration", f"{label} {err_name} {name}", value, unit, target, met,
                                f"median of {trials} trials"))
        k = ERRORS.index("Y trans")
        best_cv = min(opencv, key=lambda n: medians[n][k])
        gain = 100.0 * (1.0 - medians["refined"][k] / medians[best_cv][k])
        rows.append(Row("calibration", f"{label} refined Y trans better than best OpenCV", gain, "%",
                        ">= 30 %", gain >= 30.0, f"vs {best_cv}"))
        rms_x = float(np.sqrt(np.mean(np.array(errors["refined"])[:, 1] ** 2)))
        rms_y = float(np.sqrt(np.mean(np.array(errors["refined"])[:, 3] ** 2)))
        pred = np.median(np.array(predicted), axis=0)
        rows.append(Row("calibration", f"{label} refined predicted/observed X trans", pred[0] / rms_x, "ratio",
                        "", None, f"1-sigma {pred[0]:.3g} mm vs RMS error {rms_x:.3g} mm"))
        rows.append(Row("calibration", f"{label} refined predicted/observed Y trans", pred[1] / rms_y, "ratio",
                        "", None, f"1-sigma {pred[1]:.3g} mm vs RMS error {rms_y:.3g} mm"))
    for name, values in times.items():
        ms = statistics.median(values) * 1e3
        if name == "refined":
            target, met = "< 50 ms", ms < 50.0
        elif name in solvers.CLOSED_FORM_METHODS:
            target, met = "< 5 ms", ms < 5.0
        else:
            target, met = "", None
        rows.append(Row("calibration", f"solve time {name}", ms, "ms", target, met, "20 samples, median"))
    return rows


if __name__ == "__main__":
    for row in run(quick=False):
        print(f"{row.metric:55s} {row.value:10.4g} {row.unit:5s} {row.target:40s} {row.met}")
