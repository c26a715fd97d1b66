"""The bumped camera (fault injection): one jump of the stated size, on time, once per arming."""

import math

import numpy as np
import pytest

from targeting_core import se3
from tracker_sim.camera import SETTLE_S, CameraMove, CameraMoveError


def test_the_camera_jumps_once_by_the_stated_distance_and_angle_after_the_delay():
    camera = CameraMove(seed=1)
    assert camera.arm(10.0, 2.0, 3.0, 0.5)
    assert camera.update(11.9) is None and np.array_equal(camera.loc_now_T_loc_scene, np.eye(4))
    jump = camera.update(12.0)
    assert jump is not None and camera.update(20.0) is None
    # The camera's own motion is the inverse of the map of poses: its size is the stated one.
    moved_mm, moved_deg = se3.distance_mm_deg(se3.inverse(jump.loc_new_T_loc_old))
    assert math.isclose(float(moved_mm), 3.0, rel_tol=1e-9) and math.isclose(float(moved_deg), 0.5, rel_tol=1e-9)
    assert np.allclose(camera.loc_now_T_loc_scene, jump.loc_new_T_loc_old)


def test_each_arming_adds_a_jump_and_zero_is_off():
    camera = CameraMove(seed=2)
    assert not camera.arm(0.0, 1.0, 0.0, 0.0) and camera.pending is None
    camera.arm(0.0, 0.0, 1.0, 0.0)
    assert camera.update(0.0) is None  # "now" waits for the rest of one request's figures
    first = camera.update(SETTLE_S)
    camera.arm(5.0, 1.0, 0.0, 0.2)
    assert camera.update(5.5) is None
    second = camera.update(6.0)
    assert np.allclose(camera.loc_now_T_loc_scene, second.loc_new_T_loc_old @ first.loc_new_T_loc_old)
    # Armed, then switched off before its time: no jump.
    camera.arm(10.0, 1.0, 2.0, 0.0)
    camera.arm(10.5, 1.0, 0.0, 0.0)
    assert camera.update(100.0) is None and len(camera.jumps) == 2


def test_the_same_seed_makes_the_same_jump():
    jumps = []
    for _ in range(2):
        camera = CameraMove(seed=7)
        camera.arm(0.0, 0.0, 2.0, 0.3)
        jumps.append(camera.update(1.0).loc_new_T_loc_old)
    assert np.array_equal(*jumps)


def test_one_request_setting_the_figures_one_by_one_makes_one_jump():
    camera = CameraMove(seed=3)
    camera.arm(0.0, 0.0, 0.0, 0.0)  # fault_camera_move_after_s set first: still off
    camera.arm(0.001, 0.0, 2.0, 0.0)  # then the distance
    assert camera.update(0.002) is None
    camera.arm(0.003, 0.0, 2.0, 0.3)  # then the angle
    jump = camera.update(1.0)
    assert (jump.distance_mm, jump.angle_deg) == (2.0, 0.3) and camera.update(2.0) is None


@pytest.mark.parametrize("args", [(-1.0, 1.0, 0.0), (0.0, math.nan, 0.0), (0.0, 1.0, math.inf)])
def test_bad_figures_are_refused(args):
    with pytest.raises(CameraMoveError):
        CameraMove().arm(0.0, *args)
