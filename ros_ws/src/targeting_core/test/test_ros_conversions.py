"""Message <-> array conversions: exact round trips and the errors every node relies on."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from targeting_core import se3
from targeting_core.ros_conversions import (
    matrix_to_pose_msg,
    matrix_to_pose_stamped,
    pose_msg_to_matrix,
    pose_stamped_to_matrix,
    seconds_to_stamp,
    stamp_to_seconds,
)

vectors = hnp.arrays(float, 3, elements=st.floats(-10, 10))


@given(vectors.filter(lambda v: np.linalg.norm(v) > 1e-3), st.floats(0.0, math.pi), vectors)
def test_round_trip_matches_se3(axis, angle, xyz):
    a_T_b = se3.make_pose(se3.axis_angle_rotation(axis, angle), xyz)
    msg = matrix_to_pose_msg(a_T_b)
    xyz_ref, quat_ref = se3.xyz_quat_from_pose(a_T_b[None])
    assert [msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w] == \
        pytest.approx(quat_ref[0].tolist(), abs=1e-12)
    assert msg.orientation.w >= 0.0
    np.testing.assert_allclose(pose_msg_to_matrix(msg), a_T_b, atol=1e-12)
    np.testing.assert_allclose(pose_msg_to_matrix(msg), se3.pose_from_xyz_quat(xyz_ref, quat_ref)[0],
                               atol=1e-12)


def test_stamped_checks_the_frame():
    msg = matrix_to_pose_stamped(np.eye(4), "localizer", seconds_to_stamp(12.5))
    assert stamp_to_seconds(msg.header.stamp) == 12.5
    np.testing.assert_array_equal(pose_stamped_to_matrix(msg, "localizer"), np.eye(4))
    with pytest.raises(se3.PoseError, match="frame_id is 'localizer', expected 'lwr_base'"):
        pose_stamped_to_matrix(msg, "lwr_base", name="target")


@pytest.mark.parametrize("field, value, message", [
    ("position.x", math.nan, "position is not finite"),
    ("position.z", math.inf, "position is not finite"),
    ("orientation.y", math.nan, "NaN or infinite"),
    ("orientation.w", 0.5, "not a unit quaternion"),
    ("orientation.w", 0.0, "not a unit quaternion"),
])
def test_bad_poses_say_what_is_wrong(field, value, message):
    msg = matrix_to_pose_msg(np.eye(4))
    part, name = field.split(".")
    setattr(getattr(msg, part), name, value)
    with pytest.raises(se3.PoseError, match=message):
        pose_msg_to_matrix(msg, name="target")


def test_quaternion_tolerance_is_applied():
    msg = matrix_to_pose_msg(np.eye(4))
    msg.orientation.w = 1.0005  # within the default 1e-3
    np.testing.assert_allclose(pose_msg_to_matrix(msg)[:3, :3], np.eye(3), atol=1e-12)
    with pytest.raises(se3.PoseError, match="not a unit quaternion"):
        pose_msg_to_matrix(msg, quaternion_tolerance=1e-4)
