"""Graph test: /calibration with the real /lwr_sim and /tracker_sim recovers the scene's true X
and Y by auto_calibrate (sent as scripts/calibrate sends it), publishes them transient-local,
saves / loads them, answers bad requests with messages, and ends a canceled auto_calibrate
promptly."""

import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus

from calibration import cli
from targeting_core import contract, se3
from targeting_core.ros_client import GraphError
from targeting_core.ros_conversions import pose_msg_to_matrix
from targeting_interfaces.action import AutoCalibrate
from targeting_interfaces.msg import HandEyeCalibration
from targeting_interfaces.srv import AddSample, ComputeCalibration, LoadCalibration, SaveCalibration
from tracker_sim.scene import load_scene

pytestmark = pytest.mark.graph

# The benchmark's accuracy of "refined" at 0.15 mm / 0.05 deg tracker noise is ~0.35 mm /
# 0.04 deg (X) and ~0.45 mm / 0.04 deg (Y), median; these limits are ~3x that.
X_LIMITS = (1.2, 0.15)     # mm, deg
Y_LIMITS = (1.5, 0.15)


def _errors(estimate, truth):
    return (float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3]) * 1e3),
            float(se3.rotation_angle_deg(se3.inverse(truth) @ estimate)))


def test_auto_calibrate_recovers_scene(ros, launch, tmp_path):
    scene = load_scene()
    robot = launch("lwr_sim", "lwr_sim", params={"time_scale": 0.03, "kinematic_error.position_mm": 0.0,
                                                  "kinematic_error.orientation_deg": 0.0})
    tracker = launch("tracker_sim", "tracker_sim", params={"seed": 3})
    calib = launch("calibration", "calibration", params={"frames_per_sample": 10, "motion_timeout": 4.0})
    try:
        _scenario(ros, scene, robot, tracker, calib, tmp_path)
    except BaseException:
        print("---- calibration log ----\n" + calib.log()[-6000:])
        raise


def _scenario(ros, scene, robot, tracker, calib, tmp_path):
    client = ros.client

    def first_sample():
        try:
            request = AddSample.Request(frames=5, timeout=2.0)
            return client.call(AddSample, contract.CALIBRATION_ADD_SAMPLE, request).success
        except GraphError:      # discovery still settling on a loaded machine
            return False

    ros.wait_until(first_sample, timeout=40.0, what="a first sample (graph up, DRFs visible)")

    feedback = []
    save_path = tmp_path / "cal.yaml"
    try:
        result = cli.run_auto_calibrate(poses=14, save_path=str(save_path), timeout=100.0, server_timeout=20.0,
                                        on_feedback=feedback.append)
    except GraphError as exc:   # the goal was canceled
        states = [(f.pose_index, f.state, f.message) for f in feedback]
        pytest.fail(f"auto_calibrate: {exc}: feedback {states}\n{calib.log()[-3000:]}\n{robot.log()[-2000:]}")
    logs = calib.log()[-3000:]
    assert result.success, f"{result.message}\n{logs}"
    assert result.poses_planned == 14 and result.poses_sampled + result.poses_skipped == 14
    assert result.poses_sampled >= 10, result.message
    assert {"moving", "sampling", "computing"} <= {f.state for f in feedback}

    x_err = _errors(pose_msg_to_matrix(result.calibration.tcp_t_tool), scene.tcp_T_tool)
    y_err = _errors(pose_msg_to_matrix(result.calibration.drf_t_base), scene.drf_T_base)
    assert x_err[0] < X_LIMITS[0] and x_err[1] < X_LIMITS[1], f"X error {x_err}: {result.message}"
    assert y_err[0] < Y_LIMITS[0] and y_err[1] < Y_LIMITS[1], f"Y error {y_err}: {result.message}"
    cal = result.calibration
    assert cal.method == "refined" and cal.sample_count >= 10
    assert 0.0 < cal.translation_rms_mm < 2.0 and 0.0 < cal.drf_t_base_translation_std_mm < 2.0
    assert result.saved_path == str(save_path) and save_path.exists()
    table = cli.residual_table(save_path).splitlines()
    assert len([line for line in table if line[:6].strip().isdigit()]) == result.poses_sampled
    assert "np." not in "\n".join(table) and table[-2].startswith("X = tcp_T_tool: translation [")

    # Late joiners get the calibration (transient local).
    received = client.collect(HandEyeCalibration, contract.CALIBRATION_HAND_EYE)
    ros.wait_until(lambda: received, timeout=10.0, what=contract.CALIBRATION_HAND_EYE)
    assert received[-1].method == "refined"

    # Bad requests: the node answers with reasons and keeps serving.
    bad = client.call(ComputeCalibration, contract.CALIBRATION_COMPUTE, ComputeCalibration.Request(method="nope"))
    assert not bad.success and "unknown method" in bad.message
    few = client.call(ComputeCalibration, contract.CALIBRATION_COMPUTE, ComputeCalibration.Request(clear_samples=False))
    assert few.success      # the auto_calibrate samples are stored and can be recomputed
    missing = client.call(LoadCalibration, contract.CALIBRATION_LOAD,
                          LoadCalibration.Request(path=str(tmp_path / "no.yaml")))
    assert not missing.success and "cannot read" in missing.message

    # Recompute the stored samples with another method, then load the saved file back.
    shah = client.call(ComputeCalibration, contract.CALIBRATION_COMPUTE, ComputeCalibration.Request(method="shah"))
    assert shah.success and len(shah.translation_residuals_mm) == result.poses_sampled
    loaded = client.call(LoadCalibration, contract.CALIBRATION_LOAD, LoadCalibration.Request(path=str(save_path)))
    assert loaded.success and loaded.calibration.method == "refined"
    ros.wait_until(lambda: received[-1].method == "refined" and len(received) >= 3, timeout=10.0,
                   what="the loaded calibration published")
    saved = client.call(SaveCalibration, contract.CALIBRATION_SAVE,
                        SaveCalibration.Request(path=str(tmp_path / "b.yaml")))
    assert saved.success and (tmp_path / "b.yaml").exists()

    # Canceled once the robot moves: CANCELED within moments, the stored samples kept.
    handles, canceled = [], []

    def cancel_when_moving(fb):
        if fb.state == "moving" and handles and not canceled:
            canceled.append(handles[0].cancel_goal_async())

    started = time.monotonic()
    outcome = client.send_goal(AutoCalibrate, contract.AUTO_CALIBRATE, AutoCalibrate.Goal(pose_count=14),
                               timeout=60.0, on_feedback=cancel_when_moving, on_accepted=handles.append)
    assert outcome.status == GoalStatus.STATUS_CANCELED and outcome.result.message == "canceled", outcome
    assert time.monotonic() - started < 20.0
    kept = client.call(ComputeCalibration, contract.CALIBRATION_COMPUTE, ComputeCalibration.Request(method="shah"))
    assert kept.success and len(kept.translation_residuals_mm) == result.poses_sampled
    for proc in (robot, tracker, calib):
        assert proc.returncode is None, proc.log()[-2000:]
