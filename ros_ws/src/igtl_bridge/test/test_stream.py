"""igtl_bridge.stream: names, mm to m, PLUS's status, staleness, frame rate, backoff."""

import math

import numpy as np
import pytest

from igtl_bridge.stream import (
    Backoff,
    FrameRate,
    IgtlError,
    TrackerStream,
    matrix_mm,
    parse_name_map,
    pose_covariance,
    pose_from_matrix_mm,
)
from targeting_core import contract, se3
from targeting_core.contract import DrfVisibility

BODIES = tuple(contract.IGTL_TRANSFORM_NAMES)
NAMES = dict(contract.IGTL_TRANSFORM_NAMES)


def a_pose(seed=0):
    rng = np.random.default_rng(seed)
    return se3.make_pose(se3.axis_angle_rotation(rng.normal(size=3), 1.1), rng.uniform(-1.5, 1.5, 3))


def test_plus_names_of_the_contract():
    assert NAMES == {"base_drf": "BaseToTracker", "tool": "ToolToTracker", "patient_drf": "PatientToTracker",
                     "pointer": "PointerToTracker"}
    assert contract.IGTL_DEFAULT_PORT == 18944


def test_name_map_parsed_and_checked():
    assert parse_name_map(["tool=StylusToTracker", " base_drf = ReferenceToTracker "], BODIES) == {
        "tool": "StylusToTracker", "base_drf": "ReferenceToTracker"}
    for bad, why in ((["tool"], "body=DeviceName"), (["arm=ArmToTracker"], "none of"),
                     (["tool=A", "tool=B"], "twice"), (["tool=A", "pointer=A"], "share")):
        with pytest.raises(IgtlError, match=why):
            parse_name_map(bad, BODIES)


def test_mm_on_the_wire_metres_back():
    pose = a_pose()
    wire = matrix_mm(pose)
    np.testing.assert_allclose(wire[:3, 3], 1000.0 * pose[:3, 3])
    np.testing.assert_array_equal(wire[:3, :3], pose[:3, :3])
    back = pose_from_matrix_mm(wire.astype(np.float32), "ToolToTracker")  # as pyigtl carries it
    np.testing.assert_allclose(back[:3, 3], pose[:3, 3], atol=1e-7)  # float32 of ~1500 mm: 1e-4 mm
    np.testing.assert_allclose(back[:3, :3].T @ back[:3, :3], np.eye(3), atol=1e-12)
    assert se3.rotation_angle(back[:3, :3].T @ pose[:3, :3]) < 1e-6


@pytest.mark.parametrize("matrix, why", [(np.full((4, 4), np.nan), "finite"), (np.eye(3), "finite 4x4"),
                                         (np.diag([1.0, 1.0, 2.0, 1.0]), "rigid"),
                                         (np.diag([1.0, 1.0, -1.0, 1.0]), "rigid")])
def test_bad_matrices_refused(matrix, why):
    with pytest.raises(IgtlError, match=why):
        pose_from_matrix_mm(matrix, "ToolToTracker")


def test_covariance_from_sigma():
    cov = pose_covariance([1e-4, 2e-4, 3e-4, 1e-3, 2e-3, 3e-3]).reshape(6, 6)
    np.testing.assert_allclose(np.diag(cov), np.square([1e-4, 2e-4, 3e-4, 1e-3, 2e-3, 3e-3]))
    assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
    with pytest.raises(IgtlError, match="6 non-negative"):
        pose_covariance([1.0, -1.0, 0, 0, 0, 0])


def test_stream_frames_staleness_and_status():
    stream = TrackerStream(NAMES, stale_after_s=0.1)
    assert stream.report("tool", 0.0) == (DrfVisibility.NOT_VISIBLE, "no ToolToTracker transform received")
    assert stream.receive("StylusToReference", matrix_mm(a_pose()), 5.0, {}, 1.0) is None  # not mapped
    first = stream.receive("ToolToTracker", matrix_mm(a_pose()), 5.0, {"TransformStatus": "OK"}, 1.0)
    second = stream.receive("BaseToTracker", matrix_mm(a_pose(1)), 5.0, {}, 1.001)
    assert first.new_frame and not second.new_frame and stream.frame_number == 1
    np.testing.assert_allclose(second.loc_T_body, a_pose(1), atol=1e-6)
    assert stream.report("tool", 1.05) == (DrfVisibility.OK, "")
    visibility, text = stream.report("tool", 1.2)
    assert visibility == DrfVisibility.NOT_VISIBLE and "stale" in text and "0.200 s" in text
    invalid = stream.receive("ToolToTracker", matrix_mm(a_pose()), 5.01, {"TransformStatus": "OUT_OF_VIEW"}, 1.3)
    assert invalid.loc_T_body is None and invalid.new_frame and stream.frame_number == 2
    assert stream.report("tool", 1.3) == (DrfVisibility.NOT_VISIBLE, "ToolToTracker transform status OUT_OF_VIEW")
    lost = "OpenIGTLink connection to 127.0.0.1:18944 lost (connection closed by the server)"
    assert stream.report("base_drf", 1.0011, lost) == (DrfVisibility.NOT_VISIBLE, lost)


def test_frame_rate_measured():
    rate = FrameRate(window=20)
    assert rate.hz() == 0.0
    for k in range(100):
        rate.add(3.0 + k / 400.0)
    assert rate.hz() == pytest.approx(400.0)


def test_backoff_doubles_to_its_limit_and_resets():
    backoff = Backoff(0.1, 1.0)
    assert [backoff.failed() for _ in range(6)] == pytest.approx([0.1, 0.2, 0.4, 0.8, 1.0, 1.0])
    backoff.succeeded()
    assert backoff.failed() == pytest.approx(0.1)
    with pytest.raises(IgtlError, match="backoff"):
        Backoff(2.0, 1.0)
    assert math.isfinite(Backoff().failed())
