"""scripts/replay against subscribers here: the same number of messages per topic, /clock
carrying the recorded time, stopping at the end."""

import os
import subprocess
import sys

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from targeting_bag import bagfile, synthetic
from targeting_core import contract
from targeting_interfaces.msg import HandEyeCalibration, TargetingIteration, TargetingResult

pytestmark = pytest.mark.graph

T0_NS = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    messages, _, _ = synthetic.simulate_run([synthetic.GoalSpec(0.0), synthetic.GoalSpec(20.0)],
                                            tracker_rate_hz=100.0)
    bag = tmp_path_factory.mktemp("replay") / "bag"
    synthetic.write_bag(bag, messages, t0_ns=T0_NS)
    with bagfile.open_bag(bag) as opened:
        counts = {c.topic: c.msgcount for c in opened.connections if c.msgcount}
        end_ns = opened.start_ns + int(opened.duration_s * 1e9)
    return bag, counts, end_ns


def test_replay_republishes_every_message(ros, recorded):
    bag, counts, end_ns = recorded
    node = ros.node("replay_test_subscriber")
    best_effort = QoSProfile(depth=500, reliability=ReliabilityPolicy.BEST_EFFORT)
    reliable = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    subscriptions = ((contract.TRACKER_TOOL_POSE, PoseStamped, best_effort),
                     (contract.TRACKER_BASE_DRF_POSE, PoseStamped, best_effort),
                     (contract.LWR_GROUND_TRUTH_TCP_POSE, PoseStamped, reliable),
                     (contract.TARGETING_ITERATION, TargetingIteration, reliable),
                     (contract.TARGETING_RESULT, TargetingResult, reliable),
                     (contract.CALIBRATION_HAND_EYE, HandEyeCalibration, latched))
    received = {topic: ros.collect(node, msg_class, topic, qos) for topic, msg_class, qos in subscriptions}
    clock = ros.collect(node, Clock, "/clock", QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert set(received) == set(counts)
    done = subprocess.run([sys.executable, "-m", "targeting_bag.replay", str(bag), "--rate", "4",
                           "--delay", "3"], env=dict(os.environ), capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    ros.wait_until(lambda: all(len(received[t]) >= n for t, n in counts.items()), timeout=10.0,
                   what="every replayed message")
    assert {t: len(msgs) for t, msgs in received.items()} == counts
    assert [m.iteration for m in received[contract.TARGETING_ITERATION]][:3] == [0, 1, 0]
    stamps = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for m in clock]
    assert stamps and stamps == sorted(stamps)
    assert stamps[0] >= T0_NS and stamps[-1] == pytest.approx(end_ns, abs=1e6)


def test_replay_of_selected_topics_and_errors(ros, recorded, tmp_path):
    bag, counts, _ = recorded
    node = ros.node("replay_test_selected")
    results = ros.collect(node, TargetingResult, contract.TARGETING_RESULT, 10)
    iterations = ros.collect(node, TargetingIteration, contract.TARGETING_ITERATION, 10)
    done = subprocess.run([sys.executable, "-m", "targeting_bag.replay", str(bag), "--rate", "50",
                           "--delay", "3", "--topics", contract.TARGETING_RESULT],
                          env=dict(os.environ), capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    ros.wait_until(lambda: len(results) == counts[contract.TARGETING_RESULT], timeout=10.0, what="the results")
    assert iterations == []

    missing = subprocess.run([sys.executable, "-m", "targeting_bag.replay", str(bag), "--topics", "/nope"],
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 1 and "no topic /nope" in missing.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_text("not a bag")
    bad = subprocess.run([sys.executable, "-m", "targeting_bag.replay", str(junk)],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and len(bad.stderr.strip().splitlines()) == 1
    assert "Traceback" not in bad.stderr


def test_loop_replays_until_interrupted(ros, recorded):
    import signal

    bag, counts, _ = recorded
    results = ros.collect(ros.node("replay_test_loop"), TargetingResult, contract.TARGETING_RESULT,
                          QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    proc = subprocess.Popen([sys.executable, "-m", "targeting_bag.replay", str(bag), "--rate", "40",
                             "--loop", "--delay", "0.2"], env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        one_pass = counts[contract.TARGETING_RESULT]
        ros.wait_until(lambda: len(results) > one_pass or proc.poll() is not None, timeout=60.0,
                       what="results of a second pass")
        assert proc.poll() is None, "--loop stopped by itself"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:  # never leave a looping replay behind to load the machine for later tests
        if proc.poll() is None:
            proc.kill()
            out, err = proc.communicate(timeout=10)
            pytest.fail(f"replay --loop did not stop on SIGINT within 30 s:\n{err[-3000:]}")
    assert proc.returncode == 0, err
    published = int(out.split("published ")[1].split()[0])
    assert published > sum(counts.values()), out  # more than one pass


def test_replay_refuses_a_domain_where_its_topics_have_live_publishers(ros, recorded):
    """A live tracker on the domain: replay names it and how to override, exits 1 and
    publishes nothing; --into-live-graph replays anyway."""
    bag, counts, _ = recorded
    node = ros.node("live_tracker")
    node.create_publisher(PoseStamped, contract.TRACKER_TOOL_POSE, 10)  # kept by the node
    results = ros.collect(ros.node("replay_test_live"), TargetingResult, contract.TARGETING_RESULT,
                          QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    command = [sys.executable, "-m", "targeting_bag.replay", str(bag), "--rate", "50", "--delay", "3"]
    refused = subprocess.run(command, env=dict(os.environ), capture_output=True, text=True, timeout=60)
    assert refused.returncode == 1, refused.stderr
    error = [line for line in refused.stderr.splitlines() if line.startswith("replay: error:")]
    assert len(error) == 1 and "Traceback" not in refused.stderr
    assert f"{contract.TRACKER_TOOL_POSE} (/live_tracker)" in error[0]
    assert "--into-live-graph" in error[0] and "ROS_DOMAIN_ID" in error[0]
    assert "published 0 messages" in refused.stdout and results == []  # the replayer is gone: nothing can come
    forced = subprocess.run([*command, "--into-live-graph", "--topics", contract.TARGETING_RESULT],
                            env=dict(os.environ), capture_output=True, text=True, timeout=60)
    assert forced.returncode == 0, forced.stderr
    ros.wait_until(lambda: len(results) == counts[contract.TARGETING_RESULT], timeout=10.0, what="the results")
