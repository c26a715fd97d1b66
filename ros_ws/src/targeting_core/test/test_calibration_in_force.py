"""Unit tests of targeting_core.calibration_in_force: which calibration /targeting uses (no ROS)."""

import threading

import numpy as np

from targeting_core.calibration_in_force import CalibrationInForce, HandEye

PUBLISHED = HandEye(np.eye(4), 0.1, 0.2, "/calibration/hand_eye (shah, 20 samples)")
FILE = HandEye(np.diag([1.0, -1.0, -1.0, 1.0]), 0.5, 1.0, "file cal.yaml")


def test_the_file_wins_while_set_and_the_published_one_returns_when_cleared():
    calibration = CalibrationInForce()
    assert calibration.current() is None
    assert calibration.published(PUBLISHED) == f"calibration received: {PUBLISHED.source}"
    assert "in force" in calibration.use_file("cal.yaml", FILE)
    assert calibration.current() is FILE
    line = calibration.published(PUBLISHED)
    assert "not in force: calibration_file 'cal.yaml' is" in line
    assert calibration.current() is FILE
    assert "hand_eye (shah, 20 samples)) is in force" in calibration.use_file("", None)
    assert calibration.current() is PUBLISHED


def test_a_file_that_could_not_be_loaded_leaves_the_published_one_and_says_so():
    calibration = CalibrationInForce()
    assert "waiting for /calibration/hand_eye" in calibration.use_file("missing.yaml", None)
    calibration.published(PUBLISHED)
    assert calibration.current() is PUBLISHED
    assert "not used: the latest on /calibration/hand_eye" in calibration.use_file("missing.yaml", None)


def test_a_goal_waits_for_a_calibration_that_arrives_meanwhile():
    calibration = CalibrationInForce()
    assert calibration.current(wait_s=0.05) is None
    timer = threading.Timer(0.1, calibration.published, args=(PUBLISHED,))
    timer.start()
    try:
        assert calibration.current(wait_s=5.0) is PUBLISHED
    finally:
        timer.join()
