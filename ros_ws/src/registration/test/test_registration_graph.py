"""Graph test: /registration with /tracker_sim's simulated hand, one graph for the module.

``scripts/register`` on the simulator pivot-calibrates the pointer, touches the eight phantom
fiducials and publishes a registration that the scene's TRUE ``patient_T_image`` judges (TRE at
the head centre and at every fiducial below 1 mm, the tip within 0.5 mm of the true one, FRE
plausible for the stated FLE); a fiducial the hand mis-touches by 3 mm is named; a pivot with the
pointer away fails saying why, a running pivot can be canceled, and bad requests get a reason
while the node serves on. The registration graph has no robot: tracker_sim and registration only.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import time

import numpy as np
import pytest
from tf2_msgs.msg import TFMessage

from graph_harness import REPO_ROOT, LiveGraph
from registration import tre
from targeting_core import contract, se3
from targeting_core.markups import load_fiducials
from targeting_core.ros_conversions import pose_msg_to_matrix
from targeting_interfaces.action import PivotCalibrate
from targeting_interfaces.msg import RegistrationResult
from targeting_interfaces.srv import ComputeRegistration, TouchFiducial

pytestmark = pytest.mark.graph

FIDUCIALS = pathlib.Path(__file__).resolve().parents[1] / "config" / "phantom_fiducials.mrk.json"
SCRIPT_TIMEOUT_S = 240.0


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    with LiveGraph(tmp_path_factory.mktemp("registration") / "run", nodes=("tracker_sim", "registration"),
                   client_name="registration_test") as live:
        yield live


def register(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(REPO_ROOT / "scripts" / "register"), *args], capture_output=True, text=True,
                          env=dict(os.environ), timeout=SCRIPT_TIMEOUT_S)


def in_mm(pose_m: np.ndarray) -> np.ndarray:
    pose = np.array(pose_m, dtype=float)
    pose[:3, 3] *= 1e3
    return pose


def test_a_pivot_without_the_pointer_fails_saying_why_and_a_pivot_can_be_canceled(graph):
    client = graph.client
    outcome = client.send_goal(PivotCalibrate, contract.REGISTRATION_PIVOT_CALIBRATE,
                               PivotCalibrate.Goal(duration_s=1.0), timeout=60.0)
    assert not outcome.succeeded and not outcome.result.success
    assert "pointer not seen: 0 poses on /tracker/pointer/pose" in outcome.result.message, outcome.result.message
    assert "hand_mode away" in outcome.result.message
    touch = client.call(TouchFiducial, contract.REGISTRATION_TOUCH, TouchFiducial.Request(name="F1"))
    assert not touch.success and "the pointer is not calibrated" in touch.message

    client.set_parameters("tracker_sim", {"hand_mode": "pivot"})
    feedback = []
    try:
        outcome = client.send_goal(PivotCalibrate, contract.REGISTRATION_PIVOT_CALIBRATE,
                                   PivotCalibrate.Goal(duration_s=30.0), timeout=60.0, on_feedback=feedback.append,
                                   on_accepted=lambda handle: (time.sleep(1.5), client.cancel(handle)))
    finally:
        client.set_parameters("tracker_sim", {"hand_mode": "away"})
    assert outcome.status == 5, outcome.result.message  # GoalStatus.STATUS_CANCELED
    assert outcome.result.message == "pivot calibration canceled" and not outcome.result.success
    assert feedback and feedback[-1].frames > 50 and feedback[-1].rotation_deg > 5.0


def test_register_on_the_simulator_recovers_the_true_registration(graph, tmp_path):
    scene = graph.scene
    out = tmp_path / "registration.json"
    done = register(str(FIDUCIALS), "--json", str(out))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "the simulated hand holds the pointer" in done.stdout and "clean: " in done.stdout
    record = json.loads(out.read_text())
    fiducials = load_fiducials(FIDUCIALS)
    assert list(record["residuals_mm"]) == list(fiducials.names)

    patient_T_image = np.array(record["patient_T_image"])
    true_T = in_mm(scene.patient_T_image)
    head_centre_image = se3.transform_points(se3.inverse(true_T), scene.phantom.center[None] * 1e3)[0]
    points = np.vstack([head_centre_image, fiducials.image_mm])
    true_tre = np.linalg.norm(se3.transform_points(patient_T_image, points) - se3.transform_points(true_T, points),
                              axis=1)
    assert np.all(true_tre < 1.0), true_tre
    _, rotation_deg = se3.distance_mm_deg(true_T, patient_T_image, length_unit_m=False)
    assert rotation_deg < 0.5
    bound = tre.tre_bound_mm(fiducials.image_mm, record["fle_mm"], head_centre_image[None], confidence=0.999)[0]
    assert true_tre[0] < bound, (true_tre[0], bound)
    # FRE of 8 fiducials with the combined FLE F: FRE² ~ (F²/3) χ²(18) / 8; 0.1-0.6 mm covers F 0.3-0.4 mm
    assert 0.1 < record["fre_mm"] < 0.6 and record["outlier"] is None
    assert 0.3 < record["fle_mm"] < 0.45 and record["image_fle_mm"] == pytest.approx(fiducials.fle_mm)
    assert np.linalg.norm(np.array(record["pointer_t_tip_mm"]) - scene.pointer_t_tip_mm) < 0.5

    published = graph.client.latest(RegistrationResult, contract.REGISTRATION_RESULT, timeout=10.0)
    assert published.header.frame_id == contract.PATIENT_DRF and published.child_frame_id == contract.IMAGE
    assert np.allclose(in_mm(pose_msg_to_matrix(published.patient_t_image)), patient_T_image, atol=1e-6)
    assert published.fre_mm == pytest.approx(record["fre_mm"])
    static = graph.client.latest(TFMessage, contract.TF_STATIC, timeout=10.0)
    (transform,) = [t for t in static.transforms if t.child_frame_id == contract.IMAGE]
    assert transform.header.frame_id == contract.PATIENT_DRF
    t = transform.transform.translation
    assert np.allclose([t.x, t.y, t.z], patient_T_image[:3, 3] * 1e-3, atol=1e-9)


def test_a_mistouched_fiducial_is_named(graph, tmp_path):
    out = tmp_path / "mistouched.json"
    graph.client.set_parameters("tracker_sim", {"hand_mistouch_fiducial": "F3", "hand_mistouch_mm": 3.0})
    try:
        done = register(str(FIDUCIALS), "--skip-pivot", "--json", str(out))
    finally:
        graph.client.set_parameters("tracker_sim", {"hand_mistouch_fiducial": "", "hand_mistouch_mm": 0.0})
    assert done.returncode == 1, done.stdout[-3000:] + done.stderr[-3000:]
    record = json.loads(out.read_text())
    assert record["outlier"] == "F3" and "F3 is an outlier" in done.stdout and "<- outlier" in done.stdout
    assert max(record["residuals_mm"], key=record["residuals_mm"].get) == "F3"
    published = graph.client.latest(RegistrationResult, contract.REGISTRATION_RESULT, timeout=10.0)
    assert published.outlier == "F3"  # published all the same: the user decides


BAD_COMPUTE = [
    ({"names": ["F1", "F2"], "image_mm": [0.0] * 6}, "2 fiducial(s) given: a rigid registration needs at least 3"),
    ({"names": ["F1", "F2", "NOPE"], "image_mm": [0.0] * 9}, "not touched: NOPE (touched: F1, F2, F3"),
    ({"names": ["F1", "F2", "F3"], "image_mm": [0.0] * 8}, "image_mm holds 8 values for 3 fiducials"),
    ({"names": ["F1", "F2", "F3"], "image_mm": [1.0, 2.0, math.nan] + [3.0, 4.0, 5.0, 6.0, 7.0, 9.0]},
     "image place of F1 is not finite"),
    ({"names": ["F1", "F1", "F3"], "image_mm": [0.0] * 9}, "fiducial name(s) given twice: F1"),
    ({"names": ["F1", "F2", "F3"], "image_mm": [0.0] * 9, "image_fle_mm": math.inf}, "image_fle_mm must be finite"),
]


def test_bad_requests_get_a_reason_and_the_node_serves_on(graph):
    client = graph.client
    for fields, reason in BAD_COMPUTE:
        request = ComputeRegistration.Request(image_fle_mm=0.3)
        for name, value in fields.items():
            setattr(request, name, value)
        response = client.call(ComputeRegistration, contract.REGISTRATION_COMPUTE, request)
        assert not response.success and response.message.startswith("registration refused: "), response.message
        assert reason in response.message, response.message
        assert "\n" not in response.message
    for request, reason in ((TouchFiducial.Request(name=" "), "the fiducial's name is empty"),
                            (TouchFiducial.Request(name="F1", duration_s=math.nan), "duration_s must be finite"),
                            (TouchFiducial.Request(name="F1", duration_s=1e6), "in [0, 60] s")):
        response = client.call(TouchFiducial, contract.REGISTRATION_TOUCH, request)
        assert not response.success and reason in response.message, response.message
    outcome = client.send_goal(PivotCalibrate, contract.REGISTRATION_PIVOT_CALIBRATE,
                               PivotCalibrate.Goal(duration_s=-1.0), timeout=30.0)
    assert not outcome.succeeded and "duration_s must be finite" in outcome.result.message
    with pytest.raises(Exception, match="pointer_tip_mm must be \\[\\] or 3 finite numbers"):
        client.set_parameters("registration", {"pointer_tip_mm": [1.0, 2.0]})

    fiducials = load_fiducials(FIDUCIALS)
    good = client.call(ComputeRegistration, contract.REGISTRATION_COMPUTE, ComputeRegistration.Request(
        names=list(fiducials.names), image_mm=[float(v) for v in fiducials.image_mm.ravel()], image_fle_mm=0.3))
    assert good.success and good.result.fre_mm > 0.0, good.message
    assert graph.graph.processes["registration"].poll() is None
