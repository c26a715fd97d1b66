"""A synthetic targeting run published over the middleware, recorded by the /recorder node
and analysed from the bag: the analysis reproduces the iteration counts and final errors
the run published, and the true errors of its ground truth."""

import signal
import time

import pytest
from geometry_msgs.msg import PoseStamped

from targeting_bag import analysis, bagfile, synthetic
from targeting_core import contract
from targeting_interfaces.msg import HandEyeCalibration, TargetingIteration, TargetingResult

pytestmark = pytest.mark.graph

TIME_SCALE = 0.02
"""Wall seconds per second of the synthetic run."""
TYPES = {contract.LWR_GROUND_TRUTH_TCP_POSE: PoseStamped, contract.TARGETING_ITERATION: TargetingIteration,
         contract.TARGETING_RESULT: TargetingResult}
"""The run's streamed topics; its calibration goes through the harness client (latched)."""


def serialized(typestore, msg) -> bytes:
    return bytes(typestore.serialize_cdr(msg, msg.__msgtype__))


def test_analysis_of_a_recorded_run_reproduces_the_published_results(ros, launch, tmp_path):
    typestore = bagfile.make_typestore()
    messages, goals, truth = synthetic.simulate_run(
        [synthetic.GoalSpec(0.0), synthetic.GoalSpec(30.0)], typestore=typestore)
    node = ros.node("recorded_run_publisher")
    pubs = {topic: node.create_publisher(cls, topic, 100) for topic, cls in TYPES.items()}
    bag = tmp_path / "run"
    recorder = launch("targeting_bag", "recorder", params={"output": str(bag), "flush_period": 0.1})
    ros.wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), timeout=30.0,
                   what="the recorder subscribing")
    # The recorder's side of discovery: the run opens with the latched calibration, whose
    # publisher is announced after the others; the recorder acknowledges it once it matched that
    # publisher, and so every one announced before it.
    topic, t0_s, calibration = messages[0]
    assert topic == contract.CALIBRATION_HAND_EYE
    ros.client.publish(HandEyeCalibration, topic, serialized(typestore, calibration), subscribers=1, timeout=30.0)

    start = time.monotonic() - t0_s * TIME_SCALE
    for topic, t_s, msg in messages[1:]:
        delay = start + t_s * TIME_SCALE - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        pubs[topic].publish(serialized(typestore, msg))
    for pub in pubs.values():
        pub.wait_for_all_acked()
    expected = len(messages)
    ros.wait_until(lambda: (bagfile._read_metadata(bag) or {}).get("message_count", 0) >= expected,
                   timeout=15.0, what="the recorder flushing the run")
    recorder.signal(signal.SIGINT)
    recorder.process.wait(15.0)
    assert recorder.returncode == 0, recorder.log()

    scene = tmp_path / "scene.yaml"
    scene.write_text(truth.scene_yaml())
    result = analysis.analyse_bag(bag, analysis.load_scene_truth(scene))
    assert not result.cut_short
    published = {m.goal_id: m for topic, _, m in messages if topic == contract.TARGETING_RESULT}
    assert [g.goal_id for g in result.goals] == [g.goal_id for g in goals]
    for found, true in zip(result.goals, goals, strict=True):
        assert found.status == published[true.goal_id].status_name == contract.Status.CONVERGED.name
        assert found.iterations == published[true.goal_id].iterations == true.iterations
        assert found.translation_error_mm == pytest.approx(published[true.goal_id].translation_error_mm)
        assert found.rotation_error_deg == pytest.approx(published[true.goal_id].rotation_error_deg)
        assert [h.true_translation_error_mm for h in found.history] == pytest.approx(true.true_mm, abs=1e-6)
        assert found.true_rotation_error_deg == pytest.approx(true.true_deg[-1], abs=1e-6)
