"""The HandEyeCalibration message of a calibration in force, which the /calibration node
publishes and returns from compute, load and auto_calibrate."""

from __future__ import annotations

from calibration import solvers, storage
from targeting_core import contract
from targeting_core.ros_conversions import matrix_to_pose_msg
from targeting_interfaces.msg import HandEyeCalibration


def fill_noise(msg: HandEyeCalibration, calibration: storage.StoredCalibration) -> HandEyeCalibration:
    """The noise fields of ``msg``: the model ``calibration`` was weighted with, its per-block
    scales and noise scale (computed, or read back from a file); NaN where it has none (a file
    written before the files held the model)."""
    nan = float("nan")
    model = calibration.noise
    drf_mm, drf_deg = model.base_drf_mm_deg() if model is not None else (nan, nan)
    msg.noise_estimated = bool(model is not None and calibration.noise_estimated)
    msg.tracker_noise_mm = float(model.tracker_translation_mm) if model is not None else nan
    msg.tracker_noise_deg = float(model.tracker_rotation_deg) if model is not None else nan
    msg.base_drf_noise_mm, msg.base_drf_noise_deg = float(drf_mm), float(drf_deg)
    msg.robot_noise_mm = float(model.robot_translation_mm) if model is not None else nan
    msg.robot_noise_deg = float(model.robot_rotation_deg) if model is not None else nan
    msg.noise_scale = float(calibration.noise_scale)
    for block in solvers.NOISE_BLOCKS:
        setattr(msg, f"{block}_noise_scale", float(calibration.noise_scales.get(block, nan)))
    return msg


def calibration_msg(calibration: storage.StoredCalibration, stamp) -> HandEyeCalibration:
    """HandEyeCalibration message of a calibration in force, its noise model included."""
    msg = HandEyeCalibration()
    msg.header.stamp = stamp
    msg.header.frame_id = contract.BASE_DRF
    msg.tcp_t_tool = matrix_to_pose_msg(calibration.tcp_T_tool)
    msg.drf_t_base = matrix_to_pose_msg(calibration.drf_T_base)
    msg.method = calibration.method
    msg.sample_count = int(calibration.sample_count)
    msg.rejected_count = len(calibration.rejected_samples)
    msg.translation_rms_mm = float(calibration.translation_rms_mm)
    msg.rotation_rms_deg = float(calibration.rotation_rms_deg)
    msg.tcp_t_tool_translation_std_mm = float(calibration.tcp_T_tool_translation_std_mm)
    msg.tcp_t_tool_rotation_std_deg = float(calibration.tcp_T_tool_rotation_std_deg)
    msg.drf_t_base_translation_std_mm = float(calibration.drf_T_base_translation_std_mm)
    msg.drf_t_base_rotation_std_deg = float(calibration.drf_T_base_rotation_std_deg)
    msg.condition_score = float(calibration.condition_score)
    return fill_noise(msg, calibration)
