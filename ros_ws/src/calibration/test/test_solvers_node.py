"""The /calibration node's noise-model parameters and the noise fields it publishes with a
result (pure functions of calibration_node and ros_messages: no graph)."""

import math

import pytest

from calibration import calibration_node, ros_messages, solvers, storage, synthetic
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


def test_published_noise_fields():
    data = synthetic.make_dataset(3)
    result = solvers.calibrate(data.drf_T_tool, data.base_T_tcp)
    stored = storage.StoredCalibration.from_result(result, 0.0)
    msg = ros_messages.calibration_msg(stored, ros_messages.HandEyeCalibration().header.stamp, result)
    assert msg.method == "refined" and msg.noise_estimated
    model = result.noise
    assert (msg.tracker_noise_mm, msg.tracker_noise_deg) == (model.tracker_translation_mm, model.tracker_rotation_deg)
    assert (msg.base_drf_noise_mm, msg.base_drf_noise_deg) == model.base_drf_mm_deg()
    assert (msg.robot_noise_mm, msg.robot_noise_deg) == (model.robot_translation_mm, model.robot_rotation_deg)
    assert msg.noise_scale == result.noise_scale
    for block in NOISE_BLOCKS:
        assert getattr(msg, f"{block}_noise_scale") == pytest.approx(result.noise_scales[block], nan_ok=True)
    loaded = ros_messages.calibration_msg(stored, msg.header.stamp)      # from a file: no noise model
    assert not loaded.noise_estimated
    assert all(math.isnan(getattr(loaded, f"{block}_noise_scale")) for block in NOISE_BLOCKS)
    assert math.isnan(loaded.tracker_noise_mm) and math.isnan(loaded.noise_scale)
