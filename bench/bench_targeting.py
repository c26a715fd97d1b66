"""The targeting loop's own overhead per iteration, and a 100-iteration run's wall time.

Runs the real graph (lwr_sim, tracker_sim, targeting) at the smallest motion time scale
with the scene's true calibration and an injected N^theta of 58 deg, so that a goal needs
close to 100 iterations. Per iteration, overhead = wall time of the iteration minus the
motion time the robot reported and minus the time spent collecting fresh settled tool
poses (both from /targeting/iteration).
"""

from __future__ import annotations

import math
import os
import statistics
import tempfile
import time

import numpy as np

from bench.common import Row

TIME_SCALE = 0.001
SETTLE_SAMPLES = 5


def run(quick: bool = False) -> list[Row]:
    from geometry_msgs.msg import PoseStamped

    from targeting_bringup.graph import Graph
    from targeting_core import contract, se3, testing
    from targeting_core.ros_client import GraphClient
    from targeting_core.ros_conversions import matrix_to_pose_msg, matrix_to_pose_stamped, pose_stamped_to_matrix
    from targeting_interfaces.action import IterativeTargeting
    from targeting_interfaces.msg import HandEyeCalibration, TargetingIteration
    from tracker_sim.scene import load_scene

    scene = load_scene()
    lease = testing.DomainLease()
    os.environ["ROS_DOMAIN_ID"] = str(lease.domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    injected = 50.0 if quick else 58.0
    with tempfile.TemporaryDirectory() as run_dir, Graph(
            nodes=("lwr_sim", "tracker_sim", "targeting"), run_dir=run_dir, log=lambda m: None,
            extra_params={"lwr_sim": {"time_scale": TIME_SCALE},
                          "targeting": {"settle_samples": SETTLE_SAMPLES,
                                        "injected_calibration_error_deg": injected,
                                        "max_correction_mm": 1000.0, "max_correction_deg": 180.0,
                                        "envelope_mm": 10000.0, "envelope_deg": 180.0}}), \
            GraphClient("bench_targeting", domain_id=lease.domain_id) as client:
        iterations = client.collect(TargetingIteration, contract.TARGETING_ITERATION, qos=200)
        msg = HandEyeCalibration(method="scene-truth")
        msg.tcp_t_tool = matrix_to_pose_msg(scene.tcp_T_tool)
        msg.drf_t_base = matrix_to_pose_msg(scene.drf_T_base)
        client.publish(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, msg, subscribers=1)
        base_T_tcp_now = pose_stamped_to_matrix(client.latest(PoseStamped, contract.LWR_GROUND_TRUTH_TCP_POSE, 20.0))
        base_T_tcp = base_T_tcp_now @ se3.make_pose(se3.axis_angle_rotation([1, -0.3, 0.2], math.radians(10)),
                                                    [0.02, 0.02, -0.01])
        target = scene.loc_T_drf @ scene.drf_T_base @ base_T_tcp @ scene.tcp_T_tool
        assert client.action(IterativeTargeting, contract.ITERATIVE_TARGETING).wait_for_server(timeout_sec=20)
        time.sleep(1.0)  # let the calibration reach the node
        started = time.perf_counter()
        goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(target, contract.LOCALIZER), max_iterations=100)
        result = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, 600.0).result
        wall = time.perf_counter() - started
        client.wait_until(lambda: len(iterations) >= result.iterations + 1, timeout=5, what="iterations")
    lease.release()

    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in iterations])
    periods = np.diff(stamps)
    # Iteration j spans feedback j-1 -> j: the move before j, then measurement j.
    motion = np.array([m.motion_duration for m in iterations[1:]])
    measure = np.array([m.measure_time for m in iterations[1:]])
    move_wall = np.array([m.move_time for m in iterations[1:]])
    overhead_ms = (periods - motion - measure) * 1e3
    loop_only_ms = (periods - move_wall - measure) * 1e3
    n = result.iterations
    rows = [
        Row("targeting", "iterations of the benchmark goal", n, "", note=f"N^theta = {injected:g} deg, status {result.status}"),
        Row("targeting", f"wall time of a {n}-iteration goal", wall, "s",
            note=f"time_scale {TIME_SCALE}, {SETTLE_SAMPLES} samples/measurement"),
        Row("targeting", "overhead per iteration (wall - motion - settle), median", statistics.median(overhead_ms), "ms",
            target="< 10 ms", met=statistics.median(overhead_ms) < 10.0,
            note="includes the MoveToPose round trip and IK"),
        Row("targeting", "loop's own compute+publish per iteration, median", statistics.median(loop_only_ms), "ms",
            target="< 10 ms", met=statistics.median(loop_only_ms) < 10.0,
            note="wall - move round trip - measurement"),
        Row("targeting", "MoveToPose round trip beyond the motion, median",
            statistics.median((move_wall - motion) * 1e3), "ms",
            note="two Python action hops: goal, then result (lwr_sim publishing state at 100 Hz)"),
        Row("targeting", "measurement (settle + fresh samples) per iteration, median", statistics.median(measure) * 1e3, "ms"),
        Row("targeting", "motion time reported by the robot, median", statistics.median(motion) * 1e3, "ms"),
    ]
    return rows
