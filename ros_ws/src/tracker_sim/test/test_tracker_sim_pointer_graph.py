"""The real /tracker_sim node with its simulated hand, without a robot on the graph: set to touch
F3 through SetParameters, it publishes /tracker/pointer/pose against the ground truth (the
hand's pose at each stamp, the scene's F3 under the tip) within the noise, with the pointer's
status; a bad hand_fiducial is refused with the reason while it keeps serving; put away, the
pointer is NOT_VISIBLE and no pose is published."""

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import qos_profile_sensor_data

from targeting_core import contract, se3
from targeting_core.ros_client import GraphError
from targeting_core.ros_conversions import pose_stamped_to_matrix
from targeting_interfaces.msg import DrfStatus, TrackerStatus
from tracker_sim.hand import Hand, HandSettings
from tracker_sim.scene import load_scene

pytestmark = pytest.mark.graph

SEED = 3


def _seconds(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_hand_touches_f3_and_the_pointer_pose_matches_the_truth(ros, launch):
    scene = load_scene()
    node = ros.node("pointer_graph_test")
    statuses = ros.collect(node, TrackerStatus, contract.TRACKER_STATUS, 100)
    pointer = ros.collect(node, PoseStamped, contract.TRACKER_POINTER_POSE, qos_profile_sensor_data)
    proc = launch("tracker_sim", "tracker_sim", params={"frame_rate_hz": 100.0, "seed": SEED})
    ros.wait_until(lambda: len(statuses) > 10, timeout=30.0, what=f"statuses (log: {proc.log()[-800:]})")
    # Away by default: the pointer NOT_VISIBLE saying why; no robot: only its DRFs lack truth.
    last = statuses[-1]
    assert last.pointer.name == "pointer" and last.pointer.status == DrfStatus.NOT_VISIBLE
    assert "hand_mode away" in last.pointer.message and not pointer
    assert last.tool.status == DrfStatus.NO_GROUND_TRUTH and last.patient_drf.status == DrfStatus.OK

    ros.client.set_parameters("tracker_sim", {"hand_mode": "touch", "hand_fiducial": "F3"})
    ros.wait_until(lambda: len(pointer) > 200, timeout=20.0, what=f"pointer poses (log: {proc.log()[-800:]})")
    assert "hand: touch F3" in proc.log()
    hand = Hand(scene, HandSettings("touch", "F3", scene.pointer_setup.tremor_mm), SEED)
    poses = list(pointer)
    assert all(p.header.frame_id == contract.LOCALIZER for p in poses)
    measured = np.array([pose_stamped_to_matrix(p, expected_frame=contract.LOCALIZER) for p in poses])
    truth = np.array([scene.loc_T_patient @ hand.patient_T_pointer(_seconds(p)) for p in poses])
    error_mm, error_deg = se3.distance_mm_deg(truth, measured)
    # One frame's noise: ~0.1 mm, ~0.1 deg RMS (the Certus's); never near a millimetre.
    assert error_mm.max() < 0.6 and error_deg.max() < 1.0
    assert 0.03 < np.sqrt(np.mean(error_mm ** 2)) < 0.3
    # The tip in patient_drf, averaged over the frames (tremor and noise average out), is on F3.
    tips = se3.inverse(scene.loc_T_patient) @ measured
    tips_mm = (tips[:, :3, :3] @ scene.pointer_t_tip_mm * 1e-3 + tips[:, :3, 3]) * 1e3
    assert np.linalg.norm(tips_mm.mean(axis=0) - scene.true_fiducial_mm("F3")) < 0.1
    spread_mm = np.sqrt(np.mean(np.sum((tips_mm - scene.true_fiducial_mm("F3")) ** 2, axis=1)))
    assert 0.5 * scene.pointer_setup.tremor_mm < spread_mm < 3.0 * scene.pointer_setup.tremor_mm
    seen = [s for s in list(statuses) if s.pointer.visible]
    assert seen and all(s.pointer.status == DrfStatus.OK and s.pointer.markers_seen == s.pointer.markers_total == 4
                        and np.any(s.pointer.pose_covariance) for s in seen[-50:])

    # A bad fiducial is refused naming it; the node keeps serving, still touching F3.
    with pytest.raises(GraphError, match="hand_fiducial 'F99' is not a fiducial of the scene"):
        ros.client.set_parameters("tracker_sim", {"hand_fiducial": "F99"})
    count = len(pointer)
    ros.wait_until(lambda: len(pointer) > count + 50, timeout=10.0, what="pointer poses after the refusal")
    last = pose_stamped_to_matrix(pointer[-1])
    assert se3.distance_mm_deg(scene.loc_T_patient @ hand.patient_T_pointer(_seconds(pointer[-1])), last)[0] < 0.6

    # Put away: NOT_VISIBLE, and no pointer pose stamped after it.
    ros.client.set_parameters("tracker_sim", {"hand_mode": "away"})
    ros.wait_until(lambda: statuses[-1].pointer.status == DrfStatus.NOT_VISIBLE, timeout=5.0, what="pointer away")
    away_since = _seconds(statuses[-1])
    count = len(statuses)
    ros.wait_until(lambda: len(statuses) > count + 20, timeout=5.0, what="frames while away")
    assert not [p for p in pointer if _seconds(p) >= away_since]
    assert proc.returncode is None, proc.log()
