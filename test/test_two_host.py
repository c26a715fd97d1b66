"""A two-host deployment, for real: the tracker and the robot on one host, calibration,
targeting and the recorder on the other, joined by a veth link between two network
namespaces (the project's own test hosts). Discovery is limited to that link's subnet and
shared memory is off, so every message between the hosts crosses the link.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess

import pytest

from graph_harness import REPO_ROOT, TwoHosts, wait_for_line
from targeting_core import se3

AVAILABLE, WHY = TwoHosts.available()
pytestmark = [pytest.mark.graph, pytest.mark.slow,
              pytest.mark.skipif(not AVAILABLE, reason=f"two-host test skipped: {WHY}")]

SCRIPTS = REPO_ROOT / "scripts"
UDP_ONLY = REPO_ROOT / "ros_ws" / "src" / "targeting_bringup" / "config" / "fastdds_udp_only.xml"


def _wait_for_line(path, text, proc, timeout):
    def running():
        if proc.poll() is not None:
            raise AssertionError(f"{path.name}: exited {proc.returncode}:\n{path.read_text(errors='replace')[-3000:]}")

    wait_for_line(path, text, timeout, check=running)


def _stop(proc, timeout=30):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
    return proc.returncode


def _teardown(procs, hosts) -> None:
    """Stop every node process (already gone is fine), then remove the namespaces."""
    for proc in procs:
        try:
            _stop(proc, timeout=10)
        except ProcessLookupError:
            pass
    hosts.close()


def test_calibrate_and_target_across_two_hosts(tmp_path, ros_domain):
    import yaml

    from tracker_sim.scene import load_scene

    # The tracker's delivered rate across the link varies on a busy machine: measure with 20
    # frames and wait up to 5 s for them rather than the default 50 within 2 s.
    config = yaml.safe_load((REPO_ROOT / "ros_ws/src/targeting_bringup/config/default.yaml").read_text())
    config["targeting"]["ros__parameters"].update(settle_samples=20, tool_pose_timeout=5.0)
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(config))
    hosts = TwoHosts(index=ros_domain % 250)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTDDS_DEFAULT_PROFILES_FILE=str(UDP_ONLY))
    env.pop("ROS_STATIC_PEERS", None)
    procs = []
    try:
        logs = {name: tmp_path / f"{name}.log" for name in ("sensors", "planning")}
        sensors = subprocess.Popen(
            hosts.command(0, [str(SCRIPTS / "bringup"), "--nodes", "lwr_sim,tracker_sim",
                              "--config", str(tmp_path / "config.yaml"), "--run-dir", str(tmp_path / "sensors")]),
            env=env, stdout=open(logs["sensors"], "w"), stderr=subprocess.STDOUT, start_new_session=True)
        procs.append(sensors)
        planning = subprocess.Popen(
            hosts.command(1, [str(SCRIPTS / "bringup"), "--nodes", "calibration,targeting",
                              "--config", str(tmp_path / "config.yaml"),
                              "--record", str(tmp_path / "bags"), "--run-dir", str(tmp_path / "planning")]),
            env=env, stdout=open(logs["planning"], "w"), stderr=subprocess.STDOUT, start_new_session=True)
        procs.append(planning)
        _wait_for_line(logs["sensors"], "graph is up", sensors, 90)
        _wait_for_line(logs["planning"], "graph is up", planning, 90)
        tx_before = hosts.tx_bytes(0)

        calibrate = subprocess.run(
            hosts.command(1, [str(SCRIPTS / "calibrate"), "--output", str(tmp_path / "calibration.yaml"),
                              "--timeout", "120"]),
            env=env, capture_output=True, text=True, timeout=180)
        assert calibrate.returncode == 0, calibrate.stdout[-3000:] + calibrate.stderr[-3000:]
        assert (tmp_path / "calibration.yaml").exists()

        scene = load_scene()
        base_T_tcp = scene.ready_base_T_tcp @ se3.make_pose(
            se3.axis_angle_rotation([0.2, 1.0, 0.0], math.radians(6.0)), [0.02, -0.015, 0.01])
        loc_T_target = scene.loc_T_drf @ scene.drf_T_base @ base_T_tcp @ scene.tcp_T_tool
        xyz, quat = se3.xyz_quat_from_pose(loc_T_target)
        target = subprocess.run(
            hosts.command(1, [str(SCRIPTS / "target"), *[f"{v * 1e3:.4f}" for v in xyz],
                              "--quat", *[f"{v:.9f}" for v in quat], "--timeout", "240"]),
            env=env, capture_output=True, text=True, timeout=300)
        assert target.returncode == 0, target.stdout[-3000:] + target.stderr[-3000:]
        assert "CONVERGED" in target.stdout
        assert "iteration   0" in target.stdout

        # The tracker stream (and the robot state) crossed the link: megabytes, not discovery chatter.
        assert hosts.tx_bytes(0) - tx_before > 1_000_000

        assert _stop(planning) == 0, logs["planning"].read_text()[-3000:]
        assert _stop(sensors) == 0, logs["sensors"].read_text()[-3000:]
        bags = list((tmp_path / "bags").iterdir())
        assert len(bags) == 1
        from collections import Counter

        from targeting_bag.bagfile import open_bag

        with open_bag(bags[0]) as bag:
            assert not bag.cut_short
            counts = Counter(connection.topic for connection, _, _ in bag.raw_messages())
        assert counts.get("/tracker/tool/pose", 0) > 100
        assert counts.get("/lwr/ground_truth/tcp_pose", 0) > 100
        assert counts.get("/targeting/result", 0) == 1
        assert counts.get("/calibration/hand_eye", 0) >= 1
    finally:
        _teardown(procs, hosts)


def test_impaired_link_still_converges_and_a_cut_link_never_yields_a_wrong_pose(tmp_path, ros_domain):
    """Impairments across the link: 1 % of tracker frames lost — injected at the source by
    tracker_sim's fault model, because this machine's kernel has no netem qdisc and no packet
    filter — still converge; cutting the link mid-goal ends the goal with a failure status
    within its timeouts, never CONVERGED on a stale pose."""
    import yaml

    from tracker_sim.scene import load_scene

    scene = load_scene()
    config = yaml.safe_load((REPO_ROOT / "ros_ws/src/targeting_bringup/config/default.yaml").read_text())
    config["tracker_sim"]["ros__parameters"].update(fault_dropout_probability=0.01)
    config["targeting"]["ros__parameters"].update(calibration_file=str(tmp_path / "truth.yaml"),
                                                  settle_samples=20, tool_pose_timeout=5.0, robot_state_timeout=1.0,
                                                  # ~15 moves per goal of the paper's law: the link is
                                                  # cut mid-goal
                                                  injected_calibration_error_deg=40.0, default_law="paper")
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(config))
    (tmp_path / "truth.yaml").write_text(yaml.safe_dump(
        {"calibration": {"tcp_T_tool": se3.pose_to_dict(scene.tcp_T_tool),
                         "drf_T_base": se3.pose_to_dict(scene.drf_T_base)}}))

    hosts = TwoHosts(index=ros_domain % 250)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTDDS_DEFAULT_PROFILES_FILE=str(UDP_ONLY))
    env.pop("ROS_STATIC_PEERS", None)
    procs = []

    def target(base_T_tcp, timeout):
        xyz, quat = se3.xyz_quat_from_pose(scene.loc_T_drf @ scene.drf_T_base @ base_T_tcp @ scene.tcp_T_tool)
        return subprocess.Popen(
            hosts.command(1, [str(SCRIPTS / "target"), *[f"{v * 1e3:.4f}" for v in xyz], "--quat",
                              *[f"{v:.9f}" for v in quat], "--timeout", str(timeout)]),
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    try:
        logs = {name: tmp_path / f"{name}.log" for name in ("sensors", "planning")}
        for host, (name, nodes) in enumerate([("sensors", "lwr_sim,tracker_sim"), ("planning", "targeting")]):
            procs.append(subprocess.Popen(
                hosts.command(host, [str(SCRIPTS / "bringup"), "--config", str(tmp_path / "config.yaml"),
                                     "--nodes", nodes, "--run-dir", str(tmp_path / name)]),
                env=env, stdout=open(logs[name], "w"), stderr=subprocess.STDOUT, start_new_session=True))
        _wait_for_line(logs["sensors"], "graph is up", procs[0], 90)
        _wait_for_line(logs["planning"], "graph is up", procs[1], 90)

        near = scene.ready_base_T_tcp @ se3.make_pose(se3.axis_angle_rotation([1.0, 0.3, 0.0], math.radians(5.0)),
                                                     [0.015, 0.01, -0.01])
        done = target(near, 120)
        out, _ = done.communicate(timeout=150)
        assert done.returncode == 0 and "CONVERGED" in out, out[-3000:]

        far = scene.ready_base_T_tcp @ se3.make_pose(se3.axis_angle_rotation([0.0, 1.0, 0.3], math.radians(12.0)),
                                                    [0.04, -0.03, 0.02])
        running = target(far, 120)
        seen = []
        for line in running.stdout:  # follow the goal until it has made a few moves
            seen.append(line)
            if line.startswith("iteration   3"):
                break
        assert seen and seen[-1].startswith("iteration   3"), "".join(seen)
        subprocess.run(["ip", "-n", hosts.names[1], "link", "set", hosts.devices[1], "down"], check=True)
        rest, _ = running.communicate(timeout=60)
        out = "".join(seen) + rest
        assert running.returncode == 1, out[-3000:]
        assert "CONVERGED" not in out
        assert any(status in out for status in ("TOOL_NOT_VISIBLE", "ROBOT_FAILED")), out[-3000:]
    finally:
        _teardown(procs, hosts)
