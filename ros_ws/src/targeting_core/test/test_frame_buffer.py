"""Unit tests of targeting_core.frame_buffer: freshness, consecutive takes, pairing by stamp,
the tracker's stated noise and status in the errors (no ROS)."""

import threading

import numpy as np
import pytest

from targeting_core import frame_buffer, se3
from targeting_core.contract import BASE_DRF, PATIENT_DRF, DrfVisibility, Status
from targeting_core.frame_buffer import DrfReport, FrameBuffer
from targeting_core.loop import TargetingAborted
from targeting_core.measurement import FrameNoise

PERIOD = 0.01


def pose(x_m: float) -> np.ndarray:
    return se3.pose_from_xyz_quat(np.array([x_m, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))


def never() -> None:
    """A check that never cancels."""


def filled(n: int, drop_reference: frozenset[int] = frozenset()) -> FrameBuffer:
    """A buffer with ``n`` tool frames at stamps k * PERIOD (x = k mm) and the patient DRF in
    every tracker frame but ``drop_reference`` (x = -k mm)."""
    buffer = FrameBuffer((BASE_DRF, PATIENT_DRF))
    for k in range(n):
        buffer.add_tool(k * PERIOD, pose(k * 1e-3))
        if k not in drop_reference:
            buffer.add_reference(PATIENT_DRF, k * PERIOD, pose(-k * 1e-3))
    return buffer


def xs_mm(frames: np.ndarray) -> list[int]:
    return [round(x) for x in frames[:, 0, 3] * 1e3]


def test_a_fresh_take_starts_at_the_first_frame_stamped_after_since():
    taken = filled(20).take(5, since=0.065, reference=None, required=False, timeout_s=0.5, check=never)
    assert xs_mm(taken.loc_T_tool) == [7, 8, 9, 10, 11]
    assert taken.loc_T_reference is None


def test_consecutive_takes_never_take_a_frame_twice():
    buffer = filled(30)
    first = buffer.take(4, since=0.0, reference=None, required=False, timeout_s=0.5, check=never)
    more = buffer.take(6, since=None, reference=None, required=False, timeout_s=0.5, check=never)
    assert xs_mm(first.loc_T_tool) == [0, 1, 2, 3]
    assert xs_mm(more.loc_T_tool) == [4, 5, 6, 7, 8, 9]


def test_required_pairing_skips_the_frames_the_reference_was_not_seen_in():
    taken = filled(20, drop_reference=frozenset({2, 3})).take(
        4, since=0.0, reference=PATIENT_DRF, required=True, timeout_s=0.5, check=never)
    assert xs_mm(taken.loc_T_tool) == [0, 1, 4, 5]
    assert xs_mm(taken.loc_T_reference) == [0, -1, -4, -5]  # the same tracker frames


def test_optional_pairing_keeps_every_tool_frame_and_the_reference_frames_found():
    taken = filled(20, drop_reference=frozenset({1})).take(
        3, since=0.0, reference=PATIENT_DRF, required=False, timeout_s=0.5, check=never)
    assert xs_mm(taken.loc_T_tool) == [0, 1, 2]
    assert xs_mm(taken.loc_T_reference) == [0, -2]
    unseen = filled(5).take(3, since=0.0, reference=BASE_DRF, required=False, timeout_s=0.5, check=never)
    assert unseen.loc_T_reference is None


def test_a_take_waits_for_frames_that_arrive_later():
    buffer = filled(3)

    def deliver():
        for k in range(3, 10):
            buffer.add_tool(k * PERIOD, pose(k * 1e-3))

    started = threading.Event()

    def check():
        if not started.is_set():
            started.set()
            threading.Thread(target=deliver).start()

    taken = buffer.take(6, since=0.0, reference=None, required=False, timeout_s=2.0, check=check)
    assert xs_mm(taken.loc_T_tool) == [0, 1, 2, 3, 4, 5]


def test_no_new_frame_within_the_timeout_is_tool_not_visible_with_the_trackers_word():
    buffer = filled(2)
    buffer.set_status(DrfReport("tool", DrfVisibility.OUT_OF_VOLUME, 2, 4, "beyond the volume"), None, {})
    with pytest.raises(TargetingAborted) as caught:
        buffer.take(5, since=0.0, reference=None, required=False, timeout_s=0.05, check=never)
    assert caught.value.status == Status.TOOL_NOT_VISIBLE
    assert "only 2 of 5 fresh tool frames" in caught.value.message
    assert "tracker reports tool OUT_OF_VOLUME (2/4 markers: beyond the volume)" in caught.value.message


def test_an_unseen_reference_is_named_in_the_error():
    buffer = filled(3)
    buffer.set_status(DrfReport("tool", DrfVisibility.OK), None,
                      {BASE_DRF: (DrfReport(BASE_DRF, DrfVisibility.NOT_VISIBLE, message="occluded"), None)})
    with pytest.raises(TargetingAborted) as caught:
        buffer.take(2, since=0.0, reference=BASE_DRF, required=True, timeout_s=0.05, check=never)
    assert caught.value.status == Status.TOOL_NOT_VISIBLE
    assert "paired with base_drf (tracker reports base_drf NOT_VISIBLE: occluded)" in caught.value.message


def test_the_check_ends_a_wait():
    def cancel():
        raise TargetingAborted(Status.CANCELED, "canceled by the client")

    with pytest.raises(TargetingAborted) as caught:
        filled(1).take(5, since=0.0, reference=None, required=False, timeout_s=5.0, check=cancel)
    assert caught.value.status == Status.CANCELED


def test_frames_overwritten_before_they_were_taken_are_refused():
    buffer = FrameBuffer((BASE_DRF,), capacity=8)
    for k in range(4):
        buffer.add_tool(k * PERIOD, pose(0.0))
    buffer.take(2, since=0.0, reference=None, required=False, timeout_s=0.5, check=never)
    for k in range(4, 20):
        buffer.add_tool(k * PERIOD, pose(0.0))
    with pytest.raises(TargetingAborted) as caught:
        buffer.take(2, since=None, reference=None, required=False, timeout_s=0.5, check=never)
    assert "faster than they were taken" in caught.value.message


def test_the_last_stated_noise_is_kept_and_carried_with_the_frames():
    buffer = filled(10)
    noise = FrameNoise(np.eye(6) * 1e-8, PERIOD)
    reference_noise = FrameNoise(np.eye(6) * 4e-8, PERIOD)
    ok = DrfReport("tool", DrfVisibility.OK)
    buffer.set_status(ok, noise, {PATIENT_DRF: (DrfReport(PATIENT_DRF, DrfVisibility.OK), reference_noise)})
    buffer.set_status(ok, None, {PATIENT_DRF: (DrfReport(PATIENT_DRF, DrfVisibility.OK), None)})
    taken = buffer.take(3, since=0.0, reference=PATIENT_DRF, required=True, timeout_s=0.5, check=never)
    assert taken.noise is noise and taken.reference_noise is reference_noise
    assert buffer.tool_noise is noise


def test_latest_tool_and_the_status_before_any_report():
    buffer = FrameBuffer((BASE_DRF,))
    assert buffer.latest_tool() is None
    assert buffer.tool_says() == "no tracker status received"
    assert buffer.reference_says(BASE_DRF) == "no tracker status received"
    buffer.add_tool(0.0, pose(0.002))
    assert buffer.latest_tool()[0, 3] == pytest.approx(0.002)


def test_a_tracker_that_went_silent_is_said_to_have_stopped():
    """A killed tracker must not be diagnosed by its last status (markers 'outside the volume')."""
    now = [100.0]
    buffer = FrameBuffer((BASE_DRF,), clock=lambda: now[0])
    buffer.set_status(DrfReport("tool", DrfVisibility.OUT_OF_VOLUME, 2, 4, "beyond the volume"), None,
                      {BASE_DRF: (DrfReport(BASE_DRF, DrfVisibility.OK), None)})
    assert "OUT_OF_VOLUME" in buffer.tool_says()
    now[0] += frame_buffer.TRACKER_SILENT_S + 1.0
    assert buffer.tool_says().startswith("the tracker stopped: no /tracker/status for 1.5 s")
    assert buffer.reference_says(BASE_DRF).startswith("the tracker stopped")
