"""igtl_bridge.live_state: the guide tip in image, the target, against poses built by hand."""

import numpy as np

from igtl_bridge.live_state import LiveState
from targeting_core import se3


def pose(axis, angle, xyz):
    return se3.make_pose(se3.axis_angle_rotation(np.asarray(axis, float), angle), xyz)


def test_tool_tip_and_target():
    tool_T_tip = pose([0, 0, 1], 0.0, [0.0, 0.0, 0.12])
    state = LiveState(tool_T_tip, pairing_s=0.05)
    loc_T_tool = pose([1, 0.2, 0], 0.7, [0.1, 0.2, 1.4])
    assert [name for name, _ in state.transforms(10.0, loc_T_tool)] == ["ToolToTracker"]

    loc_T_patient = pose([0, 1, 0], 0.3, [0.0, 0.1, 1.5])
    patient_T_image = pose([1, 1, 0], 2.0, [0.05, -0.02, 0.08])
    state.set_registration(patient_T_image)
    state.set_patient(10.0, loc_T_patient)
    # An image point p is at loc_T_patient · patient_T_image · p in localizer; the tip is there.
    tip_in_loc = (loc_T_tool @ tool_T_tip)[:3, 3]
    image_T_tip = dict(state.transforms(10.0, loc_T_tool))["GuideTipToImage"]
    np.testing.assert_allclose((loc_T_patient @ patient_T_image @ image_T_tip)[:3, 3], tip_in_loc, atol=1e-12)
    assert state.image_T_tip(10.06, loc_T_tool) is None  # patient pose too old for this frame
    assert state.image_T_tip(9.99, loc_T_tool) is None  # a patient pose from the future of the tool frame

    target = pose([0, 0, 1], 1.0, [0.2, 0.0, 1.3])
    state.set_target(target)
    np.testing.assert_array_equal(dict(state.transforms(10.0, loc_T_tool))["TargetToTracker"], target)
    state.set_target(None)
    assert "TargetToTracker" not in dict(state.transforms(10.0, loc_T_tool))
