"""The /calibration node's noise-model parameters and the noise fields it publishes with a
result (pure functions of calibration_node and ros_messages: no graph)."""

import dataclasses
import math

import pytest

from calibration import calibration_node, procedure, ros_messages, solvers, storage, synthetic
from calibration.noise import NOISE_BLOCKS, NoiseModel

DEFAULTS = {param.name: param.typed_default() for param in calibration_node.PARAMS}


def test_noise_parameters_and_their_ranges():
    params = {param.name: param for param in calibration_node.PARAMS}
    for name in calibration_node.NOISE_PARAMS:
        assert params[name].low >= 0.0 and params[name].high > params[name].low, name
    model = calibration_node.noise_model(DEFAULTS)
    assert model.base_drf_mm_deg() == NoiseModel().base_drf_mm_deg()       # both DRFs alike
    assert model.block_variances().tolist() == NoiseModel().block_variances().tolist()     # robot exact


def test_base_drf_scale_and_robot_noise_reach_the_model():
    relative = calibration_node.noise_model({**DEFAULTS, "base_drf_noise_scale": 0.0})
    assert relative == NoiseModel.relative_pose_only(0.15, 0.05)     # noise on the relative pose only
    model = calibration_node.noise_model({**DEFAULTS, "tracker_noise_mm": 0.2, "tracker_noise_deg": 0.04,
                                          "base_drf_noise_scale": 0.5, "robot_noise_mm": 0.3,
                                          "robot_noise_deg": 0.1})
    assert model.base_drf_mm_deg() == pytest.approx((0.1, 0.02))
    assert (model.robot_translation_mm, model.robot_rotation_deg) == (0.3, 0.1)


@pytest.mark.parametrize("name, value, entry", [("tracker_noise_mm", math.nan, "tracker_translation_mm"),
                                                ("robot_noise_deg", -0.5, "robot_rotation_deg"),
                                                ("base_drf_noise_scale", math.inf, "base_drf_translation_mm")])
def test_bad_noise_parameters_stop_the_node_naming_them(name, value, entry):
    with pytest.raises(ValueError, match=rf"parameters .*{name}={value}.*noise model: {entry} "):
        calibration_node.noise_model({**DEFAULTS, name: value})


def test_published_noise_fields(tmp_path):
    data = synthetic.make_dataset(3)
    result = solvers.calibrate(data.drf_T_tool, data.base_T_tcp)
    stored = storage.StoredCalibration.from_result(result, 0.0)
    msg = ros_messages.calibration_msg(stored, ros_messages.HandEyeCalibration().header.stamp)
    assert msg.method == "refined" and msg.noise_estimated
    model = result.noise
    assert (msg.tracker_noise_mm, msg.tracker_noise_deg) == (model.tracker_translation_mm, model.tracker_rotation_deg)
    assert (msg.base_drf_noise_mm, msg.base_drf_noise_deg) == model.base_drf_mm_deg()
    assert (msg.robot_noise_mm, msg.robot_noise_deg) == (model.robot_translation_mm, model.robot_rotation_deg)
    assert msg.noise_scale == result.noise_scale
    for block in NOISE_BLOCKS:
        assert getattr(msg, f"{block}_noise_scale") == pytest.approx(result.noise_scales[block], nan_ok=True)
    # Read back from a file, the calibration publishes the same noise fields (issue 24 item 4).
    loaded, _ = storage.load(storage.save(tmp_path / "cal.yaml", stored, []))
    again = ros_messages.calibration_msg(loaded, msg.header.stamp)
    for name in ("noise_estimated", "tracker_noise_mm", "tracker_noise_deg", "base_drf_noise_mm",
                 "base_drf_noise_deg", "robot_noise_mm", "robot_noise_deg", "noise_scale",
                 *(f"{block}_noise_scale" for block in NOISE_BLOCKS)):
        assert getattr(again, name) == pytest.approx(getattr(msg, name), nan_ok=True), name
    unknown = ros_messages.calibration_msg(dataclasses.replace(stored, noise=None, noise_estimated=False,
                                                               noise_scale=math.nan, noise_scales={}), msg.header.stamp)
    assert not unknown.noise_estimated          # a file of an earlier version: no model, NaN fields
    assert all(math.isnan(getattr(unknown, f"{block}_noise_scale")) for block in NOISE_BLOCKS)
    assert math.isnan(unknown.tracker_noise_mm) and math.isnan(unknown.noise_scale)


def test_the_noise_estimate_can_be_switched_off():
    """estimate_noise false: "refined" weighs with the configured model as it is (issue 24 item 4)."""
    params = {param.name: param for param in calibration_node.PARAMS}
    assert params["estimate_noise"].typed_default() is True
    data = synthetic.make_dataset(3)
    samples = [storage.Sample(a, b) for a, b in zip(data.drf_T_tool, data.base_T_tcp, strict=True)]
    configured = calibration_node.noise_model(DEFAULTS)
    for estimate in (True, False):
        options = calibration_node.solver_options({**DEFAULTS, "estimate_noise": estimate})
        result = procedure.solve(samples, "refined", options)
        assert result.noise_estimated is estimate
        assert (result.noise == configured) is not estimate


def test_the_state_file_default_is_per_user_and_per_domain(tmp_path):
    from calibration import state

    env = {"XDG_STATE_HOME": str(tmp_path), "ROS_DOMAIN_ID": "17"}
    assert state.state_path("", env) == tmp_path / "keyhole-targeting" / "calibration_domain17.yaml"
    odd = state.default_path({"XDG_STATE_HOME": "relative", "ROS_DOMAIN_ID": "../x"})
    assert odd.name == "calibration_domain0.yaml" and odd.is_absolute()
    assert state.state_path(str(tmp_path / "mine.yaml"), env) == tmp_path / "mine.yaml"
    params = {param.name: param.typed_default() for param in calibration_node.PARAMS}
    assert params["restore_state"] is True and params["state_file"] == ""
