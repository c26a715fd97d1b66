"""The targeting loop's own overhead per iteration, and a 100-iteration run's wall time.

Runs the real graph (lwr_sim, tracker_sim, targeting) at the smallest motion time scale
with the scene's true calibration and an injected N^theta of 58 deg, so that a goal needs
close to 100 iterations. Per iteration, overhead = wall time of the iteration minus the
motion time the robot reported and minus the time spent collecting fresh settled tool
poses (both from /targeting/iteration).
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time

import numpy as np

from bench.common import Row

TIME_SCALE = 0.001
SETTLE_SAMPLES = 5


def run(quick: bool = False) -> list[Row]:
    from rclpy.qos import QoSProfile

    from graph_harness import LiveGraph
    from targeting_core import contract, se3
    from targeting_core.ros_conversions import matrix_to_pose_stamped
    from targeting_interfaces.action import IterativeTargeting
    from targeting_interfaces.msg import TargetingIteration

    injected = 50.0 if quick else 58.0
    with tempfile.TemporaryDirectory() as run_dir, LiveGraph(
            run_dir, nodes=("lwr_sim", "tracker_sim", "targeting"),
            extra_params={"lwr_sim": {"time_scale": TIME_SCALE},
                          "targeting": {"settle_samples": SETTLE_SAMPLES,
                                        "injected_calibration_error_deg": injected,
                                        "max_correction_mm": 1000.0, "max_correction_deg": 180.0,
                                        "envelope_mm": 10000.0, "envelope_deg": 180.0}},
            client_name="bench_targeting") as live:
        client = live.client
        iterations = client.collect(TargetingIteration, contract.TARGETING_ITERATION, qos=QoSProfile(depth=200))
        live.publish_true_calibration()
        base_T_tcp = live.true_base_T_tcp(20.0) @ se3.make_pose(
            se3.axis_angle_rotation([1, -0.3, 0.2], math.radians(10)), [0.02, 0.02, -0.01])
        target = live.scene.loc_T_tool(base_T_tcp)
        live.ros.wait_for_action_server(IterativeTargeting, contract.ITERATIVE_TARGETING, 20.0)
        started = time.perf_counter()
        goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(target, contract.LOCALIZER), max_iterations=100)
        result = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, 600.0).result
        wall = time.perf_counter() - started
        client.wait_until(lambda: len(iterations) >= result.iterations + 1, timeout=5, what="iterations")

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
        Row("targeting", "iterations of the benchmark goal", n, "",
            note=f"N^theta = {injected:g} deg, status {result.status}"),
        Row("targeting", f"wall time of a {n}-iteration goal", wall, "s",
            note=f"time_scale {TIME_SCALE}, {SETTLE_SAMPLES} samples/measurement"),
        Row("targeting", "overhead per iteration (wall - motion - settle), median", statistics.median(overhead_ms),
            "ms",
            target="< 10 ms", met=statistics.median(overhead_ms) < 10.0,
            note="includes the MoveToPose round trip and IK"),
        Row("targeting", "loop's own compute+publish per iteration, median", statistics.median(loop_only_ms), "ms",
            target="< 10 ms", met=statistics.median(loop_only_ms) < 10.0,
            note="wall - move round trip - measurement"),
        Row("targeting", "MoveToPose round trip beyond the motion, median",
            statistics.median((move_wall - motion) * 1e3), "ms",
            note="two Python action hops: goal, then result (lwr_sim publishing state at 100 Hz)"),
        Row("targeting", "measurement (settle + fresh samples) per iteration, median",
            statistics.median(measure) * 1e3, "ms"),
        Row("targeting", "motion time reported by the robot, median", statistics.median(motion) * 1e3, "ms"),
    ]
    return rows
