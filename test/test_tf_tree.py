"""The transform tree and robot model on the real graph (docs/design.md §9), and in the bag.

The whole graph runs with the recorder, a perfect robot (no kinematic errors, no scatter:
the gap between ``tool`` and ``tool_model`` is then the calibration's and the tracker's alone)
and the scene's true calibration loaded from a file, so the calibration node publishes Ŷ
and X̂. After bringup a subscriber that starts late must still get ``/tf_static`` (the robot's
fixed joint, Ŷ, X̂, ``tool → tip``), ``/robot_description`` and the markers, and, with ``/tf``, chain:

* ``localizer → base_drf → lwr_base → lwr_link_1 … → lwr_tcp``: equal to the robot's reported
  flange pose through Ŷ (the links are drawn from the same joints and the same URDF, so they
  agree to rounding);
* ``… → lwr_tcp → tool_model`` against the measured ``localizer → tool``: equal within the
  tracker's noise on two single frames (base DRF across its lever arm, tool), far below the
  centimetres and degrees a transform composed the wrong way round would give.

A goal's start puts ``target`` on ``/tf`` and its axes on the markers, its first iteration
the tool's path. The bag then holds
``/tf``, ``/tf_static``, ``/robot_description`` and the markers with their standard type
names and definitions (the RIHS01 hashes of rosbags' jazzy store, see test_tf2_msgs.py).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from calibration import storage
from graph_harness import LiveGraph
from lwr_sim import urdf_tree
from targeting_bag import bagfile
from targeting_bag.tf_tree import TfTree
from targeting_core import contract, se3
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix
from targeting_core.ros_node import topic_qos
from targeting_interfaces.action import IterativeTargeting
from tracker_sim.scene import load_scene

pytestmark = pytest.mark.graph

FAST = {"lwr_sim": {"time_scale": 0.02, "kinematic_error.position_mm": 0.0, "kinematic_error.orientation_deg": 0.0,
                    "repeatability_mm": 0.0}}
NOISE_MM, NOISE_DEG = 1.0, 0.1
"""Bound on tool vs tool_model from single frames: the Certus-like tracker's pose noise
(about 0.1 mm / 0.02 deg per DRF) carried over the base DRF's lever arm to the tool, with
a wide margin; a wrong-way transform is off by centimetres or degrees."""
CHAIN = [contract.LOCALIZER, contract.BASE_DRF, contract.LWR_BASE, *(f"lwr_link_{i}" for i in range(1, 8)),
         contract.LWR_TCP]
SCENE_TOPICS = (contract.TF, contract.TF_STATIC, contract.ROBOT_DESCRIPTION, contract.MARKERS)


def true_calibration_file(path, scene):
    stored = storage.StoredCalibration(
        tcp_T_tool=scene.tcp_T_tool, drf_T_base=scene.drf_T_base, method="scene-truth", sample_count=0,
        rejected_samples=[], translation_rms_mm=0.0, rotation_rms_deg=0.0, translation_residuals_mm=[],
        rotation_residuals_deg=[], computed_at=time.time())
    return storage.save(path, stored, [])


@pytest.fixture
def cell(tmp_path):
    """The whole graph with the recorder, every node ready: everything latched is sent."""
    params = {**FAST, "calibration": {"calibration_file": str(true_calibration_file(tmp_path / "cal.yaml",
                                                                                      load_scene()))}}
    with LiveGraph(tmp_path / "run", record_dir=tmp_path / "bags", extra_params=params) as live:
        yield live.graph, live.ros, live.scene


def test_late_subscriber_chains_the_tree_and_the_bag_has_it(cell):
    graph, ros, scene = cell
    node = ros.node("tf_late_subscriber")  # subscribes late: after every node logged it is ready
    # Latched topics with several publishers: a history deeper than one keeps each publisher's
    # message (tf2's static listener does the same).
    latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    static = ros.collect(node, TFMessage, contract.TF_STATIC, latched)
    moving = ros.collect(node, TFMessage, contract.TF, 1000)  # a deep queue: no transform dropped under load
    description = ros.collect(node, String, contract.ROBOT_DESCRIPTION, topic_qos(contract.ROBOT_DESCRIPTION))
    markers = ros.collect(node, MarkerArray, contract.MARKERS, latched)
    reported = ros.collect(node, PoseStamped, contract.LWR_TCP_POSE, topic_qos(contract.LWR_TCP_POSE))

    # lwr_sim (fixed joint), calibration (Y_hat, X_hat), targeting (tool -> tip): one latched message each.
    namespaces = {"measurement_volume", "guide_axis"} | ({"head_phantom"} if scene.phantom is not None else set())
    ros.wait_until(lambda: len(static) >= 3 and description and reported
                   and namespaces <= {m.ns for array in list(markers) for m in array.markers}, timeout=10,
                   what="latched scene topics")
    tree = TfTree()
    for msg in static:
        tree.add_message(msg, static=True)
    assert tree.parent(contract.LWR_TCP) == "lwr_link_7"
    assert tree.parent(contract.LWR_BASE) == contract.BASE_DRF
    assert tree.parent(contract.TOOL_MODEL) == contract.LWR_TCP
    assert tree.parent(contract.TIP) == contract.TOOL
    assert urdf_tree.parse(description[-1].data).root == contract.LWR_BASE
    drawn = {m.ns: m for array in markers for m in array.markers}
    assert drawn["measurement_volume"].header.frame_id == contract.LOCALIZER
    if scene.phantom is not None:
        assert drawn["head_phantom"].header.frame_id == contract.PATIENT_DRF

    ros.wait_until(lambda: sum(t.child_frame_id == contract.TOOL for m in list(moving) for t in m.transforms) >= 200,
                   timeout=15, what="200 tool frames on /tf")
    reported_pose = pose_stamped_to_matrix(reported[-1], contract.LWR_BASE)
    for msg in list(moving):
        tree.add_message(msg, static=False)
    assert tree.path(contract.LOCALIZER, contract.LWR_TCP) == CHAIN
    assert tree.path(contract.LOCALIZER, contract.TOOL_MODEL) == [*CHAIN, contract.TOOL_MODEL]
    assert tree.parent(contract.TOOL) == contract.LOCALIZER
    if scene.patient_drf is not None:
        assert tree.parent(contract.PATIENT_DRF) == contract.LOCALIZER
    loc_T_drf = tree.pose(contract.LOCALIZER, contract.BASE_DRF)
    loc_T_tcp = tree.pose(contract.LOCALIZER, contract.LWR_TCP)
    # The robot is still: its links and its reported pose are of the same joints.
    np.testing.assert_allclose(loc_T_tcp, loc_T_drf @ scene.drf_T_base @ reported_pose, atol=1e-9)

    stamps, loc_T_tools = tree.samples(contract.TOOL)
    assert np.all(np.diff(stamps) > 0), "tool frames on /tf carry their measurement times"
    start = max(tree.samples(frame)[0][0] for frame in CHAIN if len(tree.samples(frame)[0]))
    stamps, loc_T_tools = stamps[stamps >= start], loc_T_tools[stamps >= start]
    loc_T_models = np.stack([tree.pose(contract.LOCALIZER, contract.TOOL_MODEL, t) for t in stamps])
    distance_mm, angle_deg = se3.distance_mm_deg(se3.average_poses(loc_T_tools), se3.average_poses(loc_T_models))
    print(f"tool vs tool_model over {len(stamps)} frames: {distance_mm:.3f} mm, {angle_deg:.4f} deg")
    assert distance_mm < NOISE_MM and angle_deg < NOISE_DEG, (distance_mm, angle_deg)
    loc_T_tool = loc_T_tools[-1]

    # A goal's start: its target on /tf (goal frame -> target), its axes on the markers.
    goal = IterativeTargeting.Goal(max_iterations=1)
    goal.target = matrix_to_pose_stamped(loc_T_tool @ se3.make_pose(np.eye(3), [0.002, 0.0, 0.0]), contract.LOCALIZER)
    handle = ros.wait_for_action_server(IterativeTargeting, contract.ITERATIVE_TARGETING, 10)
    result = handle.send_goal_async(goal)
    ros.wait_until(lambda: any(t.child_frame_id == contract.TARGET for m in list(moving) for t in m.transforms),
                   timeout=15, what="target on /tf")
    ros.wait_until(lambda: any(m.ns == "goal" for a in list(markers) for m in a.markers), timeout=5,
                   what="goal markers")
    ros.wait_until(lambda: any(m.ns == "tool_path" for a in list(markers) for m in a.markers), timeout=15,
                   what="the goal's tool path")
    ros.wait(result, timeout=10)
    targets = [t for m in list(moving) for t in m.transforms if t.child_frame_id == contract.TARGET]
    assert targets[0].header.frame_id == contract.LOCALIZER
    assert abs(targets[0].transform.translation.x - goal.target.pose.position.x) < 1e-12

    graph.stop()  # the recorder writes what it still holds, then closes the bag
    with bagfile.open_bag(graph.bag_path) as bag:
        recorded = bag.topics()
        counts = {topic: sum(1 for _ in bag.raw_messages([topic])) for topic in SCENE_TOPICS}
        schemas = {c.topic: (c.msgtype, c.msgdef.data, c.digest) for c in bag.connections}
    assert recorded[contract.TF] == contract.TF_MESSAGE
    assert recorded[contract.TF_STATIC] == contract.TF_MESSAGE
    assert recorded[contract.ROBOT_DESCRIPTION] == "std_msgs/msg/String"
    assert recorded[contract.MARKERS] == "visualization_msgs/msg/MarkerArray"
    assert all(counts[topic] > 0 for topic in SCENE_TOPICS), counts
    assert counts[contract.TF_STATIC] >= 3, counts  # lwr_sim, calibration, targeting: latched before the recorder
    standard = get_typestore(Stores.ROS2_JAZZY)
    for topic in SCENE_TOPICS:
        msgtype, definition, digest = schemas[topic]
        assert definition == standard.generate_msgdef(msgtype, ros_version=2)[0], topic
        assert digest == standard.hash_rihs01(msgtype), topic
