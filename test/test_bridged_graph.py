"""Graph test of ``config/bridged_sim.yaml``: the simulators reached only through the standard
boundaries. /targeting's robot is /robot_bridge over lwr_sim's FollowJointTrajectory, its
tracker /igtl_tracker over tracker_sim's PLUS-like OpenIGTLink server; /igtl_server serves the
live state. On that graph: the automatic calibration, goals at N^θ 0° and 40° and two
trajectories of the default plan converge with the truth check (ground truth, as in the demo);
no targeting input comes from a simulator directly; a pyigtl client written here receives
/igtl_server's ToolToTracker in mm matching /tracker/tool/pose; tracker_sim killed mid-goal ends
the goal TOOL_NOT_VISIBLE naming the lost connection, and once it is back the next goal converges.

Goals ask for 1.0 mm / 0.2° (as test_plan_graph.py, to stay short) at confidence 0.999: each
converged goal's true error is outside its tolerance with probability ≤ 0.1 %.
"""

from __future__ import annotations

import contextlib
import io
import os
import pathlib
import signal
import socket
import threading
import time

import numpy as np
import pyigtl
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import qos_profile_sensor_data

from graph_harness import READY_LINES, RosHarness, private_domain, wait_for_line
from targeting_bringup import demo, plan_cli
from targeting_bringup.graph import Graph
from targeting_bringup.target import send_goal
from targeting_core import contract, line
from targeting_core import plan as pl
from targeting_core.ros_conversions import pose_stamped_to_matrix
from tracker_sim.scene import load_scene

pytestmark = pytest.mark.graph
BRIDGED = pathlib.Path(__file__).resolve().parents[1] / "ros_ws/src/targeting_bringup/config/bridged_sim.yaml"
TOL_MM, TOL_DEG, CONFIDENCE = 1.0, 0.2, 0.999


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Bridged:
    """The bridged graph on a private domain (ports of its own), every node ready, a client beside it."""

    def __init__(self, run_dir) -> None:
        self.tracker_port, self.server_port = free_port(), free_port()
        self.scene = load_scene()
        self._stack = contextlib.ExitStack()
        try:
            self.domain_id = self._stack.enter_context(private_domain())
            self.graph = Graph(config=BRIDGED, run_dir=run_dir, respawn=1, log=lambda _m: None, extra_params={
                "tracker_sim": {"igtl_port": self.tracker_port}, "igtl_tracker": {"port": self.tracker_port},
                "igtl_server": {"port": self.server_port}})
            self._stack.callback(self.graph.stop)
            self.graph.start(timeout=90.0)
            for name in self.graph.names:
                wait_for_line(self.log(name), READY_LINES[name], 60.0, check=self.graph.check_alive)
            self.ros = self._stack.enter_context(RosHarness(self.domain_id, "bridged_test"))
        except BaseException:
            self._stack.close()
            raise
        self.client = self.ros.client

    def log(self, name: str):
        return self.graph.run_dir / "logs" / f"{name}.log"

    def logs(self) -> str:
        return "\n".join(f"---- {name}\n{self.graph.tail(name, 25)}" for name in self.graph.names)

    def close(self) -> None:
        self._stack.close()


@pytest.fixture(scope="module")
def bridged(tmp_path_factory):
    graph = Bridged(tmp_path_factory.mktemp("bridged"))
    try:
        yield graph
    finally:
        graph.close()


def goal(bridged: Bridged, loc_T_target: np.ndarray, **fields):
    """One IterativeTargeting goal; (status name, result, true mm, true deg) from ground truth."""
    status, result = send_goal(bridged.client, loc_T_target, tol_mm=TOL_MM, tol_deg=TOL_DEG,
                               confidence=CONFIDENCE, timeout=180.0, **fields)
    true_mm, true_deg = demo.true_tool_error(loc_T_target, demo.ground_truth(bridged.client), bridged.scene)
    return contract.status_name(status), result, true_mm, true_deg


def targets(scene) -> list[np.ndarray]:
    return [scene.loc_T_drf @ scene.drf_T_base @ base_T_tcp @ scene.tcp_T_tool
            for base_T_tcp in demo.seeg_plan(scene.ready_base_T_tcp, 2)]


def publishers(bridged: Bridged, topic: str) -> set[str]:
    """The names of the nodes publishing ``topic``, once discovery has told every name."""
    def names():
        found = {info.node_name for info in bridged.client.node.get_publishers_info_by_topic(topic)}
        return found if found and "_NODE_NAME_UNKNOWN_" not in found else None

    return bridged.ros.wait_until(names, timeout=10.0, what=f"the publishers of {topic}")


def test_targeting_reaches_the_simulators_only_through_the_boundaries(bridged):
    node = bridged.client.node
    bridged.client.latest(PoseStamped, contract.TRACKER_TOOL_POSE, timeout=30.0, qos=qos_profile_sensor_data)
    for topic, publisher in ((contract.TRACKER_TOOL_POSE, "igtl_tracker"), (contract.TRACKER_BASE_DRF_POSE,
                             "igtl_tracker"), (contract.TRACKER_STATUS, "igtl_tracker"),
                             (contract.LWR_TCP_POSE, "robot_bridge")):
        assert publishers(bridged, topic) == {publisher}, topic
    goal_service = f"{contract.MOVE_TO_POSE}/_action/send_goal"
    simulators = {"lwr_sim", "robot_bridge", "tracker_sim"}  # asked by name: discovered first
    bridged.ros.wait_until(lambda: simulators <= set(node.get_node_names()), timeout=10.0,
                           what="lwr_sim, robot_bridge and tracker_sim discovered")
    servers = {name for name in ("lwr_sim", "robot_bridge", "tracker_sim")
               if goal_service in dict(node.get_service_names_and_types_by_node(name, "/"))}
    assert servers == {"robot_bridge"}
    assert contract.CHECK_REACH not in dict(node.get_service_names_and_types_by_node("lwr_sim", "/"))
    # lwr_sim's truth reaches tracker_sim (and this test) only.
    assert publishers(bridged, contract.LWR_GROUND_TRUTH_TCP_POSE) == {"lwr_sim"}


def test_calibration_goals_and_plan_converge_truly(bridged):
    client = bridged.client
    try:
        demo.ground_truth(client)
        calibration = demo.calibrate(client, timeout=240.0)
        assert calibration.success, calibration.message
        rows = []
        for injected in (0.0, 40.0):
            client.set_parameters("targeting", {"injected_calibration_error_deg": injected})
            for index, loc_T_target in enumerate(targets(bridged.scene), 1):
                status, result, true_mm, true_deg = goal(bridged, loc_T_target)
                rows.append(demo.Row(index, injected, status, result.iterations, result.translation_error_mm,
                                     result.translation_error_bound_mm, result.rotation_error_deg,
                                     result.rotation_error_bound_deg, true_mm, true_deg, result.frames,
                                     result.confidence))
        client.set_parameters("targeting", {"injected_calibration_error_deg": 0.0})
        args = plan_cli.build_parser().parse_args(["--only", "L-HIPP", "R-HIPP", "--distance-tolerance-mm",
                                                   str(TOL_MM), "--angle-tolerance-deg", str(TOL_DEG)])
        records = plan_cli.run_plan(client, pl.load_plan(plan_cli.default_plan_path()), line.load_tool_definition(),
                                    args, bridged.scene, out=io.StringIO())
    except BaseException:
        print(bridged.logs())
        raise
    print("\n".join(demo.table(rows)))
    assert [r.status for r in rows] == ["CONVERGED"] * 4, "\n".join(demo.table(rows))
    check = demo.truth_check(rows, TOL_MM, TOL_DEG)
    assert check.ok, check
    assert [r["name"] for r in records] == ["L-HIPP", "R-HIPP"]
    assert [r["status"] for r in records] == ["CONVERGED"] * 2, records
    assert plan_cli.truth_check(records, TOL_MM, TOL_DEG).ok and plan_cli.exit_code(records) == 0, records


def test_a_pyigtl_client_receives_the_tool_from_igtl_server_in_mm(bridged):
    tool = bridged.client.collect(PoseStamped, contract.TRACKER_TOOL_POSE, qos_profile_sensor_data)
    bridged.ros.wait_until(lambda: len(tool) > 5, timeout=10.0, what="tool poses")
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", bridged.server_port)
    try:
        messages = []
        deadline = time.monotonic() + 15.0
        while len(messages) < 10 and time.monotonic() < deadline:
            message = client.wait_for_message(contract.IGTL_TRANSFORM_NAMES[contract.TOOL], timeout=1.0)
            if message is not None:
                messages.append(message)
    finally:
        client.stop()
    assert len(messages) == 10, "no ToolToTracker from /igtl_server"
    time.sleep(0.1)
    by_micros = {(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec + 500) // 1000:
                 pose_stamped_to_matrix(msg, contract.LOCALIZER) for msg in list(tool)}
    matched = 0
    for message in messages:
        loc_T_tool = by_micros.get(round(message.timestamp * 1e6))
        if loc_T_tool is None:
            continue  # this test's best-effort subscriber missed that frame
        np.testing.assert_allclose(message.matrix[:3, 3], loc_T_tool[:3, 3] * 1000.0, atol=2e-4)  # mm
        np.testing.assert_allclose(message.matrix[:3, :3], loc_T_tool[:3, :3], atol=1e-6)
        matched += 1
    assert matched >= 5, f"only {matched} of {len(messages)} TRANSFORMs match a /tracker/tool/pose stamp"


def test_tracker_server_killed_mid_goal_then_back(bridged):
    """The first measurement asks for 2000 frames (20 s at 100 Hz): the goal is surely running when
    tracker_sim is killed 2 s in."""
    loc_T_target = targets(bridged.scene)[0]
    outcome = {}
    worker = threading.Thread(target=lambda: outcome.update(result=goal(
        bridged, loc_T_target, settle_samples=2000, max_samples=2000)))
    worker.start()
    time.sleep(2.0)
    assert worker.is_alive(), outcome
    os.killpg(bridged.graph.processes["tracker_sim"].pid, signal.SIGKILL)
    worker.join(timeout=60.0)
    assert not worker.is_alive()
    status, result, _, _ = outcome["result"]
    assert status == "TOOL_NOT_VISIBLE", result.message
    assert f"OpenIGTLink connection to 127.0.0.1:{bridged.tracker_port} lost" in result.message, result.message
    for name in ("igtl_tracker", "robot_bridge", "targeting"):
        assert bridged.graph.processes[name].poll() is None, bridged.graph.tail(name)

    bridged.graph.supervise()  # restarts tracker_sim (respawn 1)
    wait_for_line(bridged.log("tracker_sim"), READY_LINES["tracker_sim"], 60.0, after=1)
    wait_for_line(bridged.log("igtl_tracker"), "OpenIGTLink connected to ", 30.0, after=1)
    status, result, true_mm, true_deg = goal(bridged, loc_T_target)
    assert status == "CONVERGED", result.message
    assert true_mm < TOL_MM and true_deg < TOL_DEG, (true_mm, true_deg)
