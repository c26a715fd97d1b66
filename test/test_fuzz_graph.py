"""The robustness battery in the suite: Hypothesis-generated requests against LIVE nodes.

One graph for the module (lwr_sim, tracker_sim, calibration, targeting; fast config). Every
IterativeTargeting, AlignTrajectory and MoveToPose goal, and every calibration request and file
(alias bombs and oversized ones too), gets a clear answer within a bound (a status of the
contract with a message, or ``success`` with one); a goal still running at its bound is canceled
and must end CANCELED within a second bound; an invalid goal never moves the arm (joint states
before and after are identical); every node still serves a valid request afterwards. Then goals
at once, Ctrl-C on a client mid-goal and, last, /targeting killed under a client's goal. The
reach check and the safety envelope are checked against the simulators' ground truth.

Examples are derandomized (the same every run) and bounded so that the module runs in under two
minutes. ``FUZZ_SCALE=k`` multiplies every example count (docs/robustness_battery.md) and
``FUZZ_TALLY=file.json`` writes, per section, how many requests were tried and how each ended.
"""

from __future__ import annotations

import collections
import itertools
import json
import math
import os
import pathlib
import signal
import subprocess
import time

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PoseStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

import fuzz_requests as kinds
from calibration import storage, synthetic
from graph_harness import REPO_ROOT, LiveGraph, default_sigint, wait_for_line
from lwr_sim.kinematics import READY_BASE_T_TCP
from targeting_core import contract, se3
from targeting_core.contract import Status
from targeting_core.ros_actions import SafeActionClient
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix, stamp_to_seconds
from targeting_interfaces.action import AlignTrajectory, IterativeTargeting, MoveToPose
from targeting_interfaces.msg import TargetingResult
from targeting_interfaces.srv import AddSample, ComputeCalibration, LoadCalibration, SaveCalibration

pytestmark = pytest.mark.graph

FAST = {"lwr_sim": {"time_scale": 0.02},
        "targeting": {"settle_samples": 10, "max_samples": 40, "tool_pose_timeout": 2.0, "default_law": "paper"},
        "calibration": {"frames_per_sample": 5}}
INVALID_BOUND_S = 3.0
"""An invalid goal or request is answered within this (measured: about 0.1 s)."""
RUN_BOUND_S = 6.0
"""A valid goal still running after this is canceled ..."""
CANCEL_BOUND_S = 3.0
"""... and must then end CANCELED within this."""
EXPLICIT_BOUND_S = 30.0
"""The bound of the explicit goals after the fuzz (a busy machine once took 6 s for one
measurement)."""
FUZZ = settings(deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))
SCALE = int(os.environ.get("FUZZ_SCALE", "1"))
TALLY: collections.defaultdict[str, collections.Counter] = collections.defaultdict(collections.Counter)
"""Per section, the outcomes of the requests tried (written to FUZZ_TALLY at the end)."""


def examples(n: int) -> settings:
    return settings(FUZZ, max_examples=n * SCALE)


def tally(section: str, outcome: str, **faults: bool) -> None:
    """Count one request of ``section`` and how it ended; ``faults`` (``arm_moved``, ``data_lost``)
    count when true, before the test's assertion on them."""
    TALLY[section]["tried"] += 1
    TALLY[section][outcome] += 1
    for fault, happened in faults.items():
        TALLY[section][fault.replace("_", " ")] += int(happened)


class FuzzGraph(LiveGraph):
    """The module's graph, with the robot-state topics the checks read and the goal runner."""

    def __init__(self, tmp_path) -> None:
        super().__init__(tmp_path / "run", extra_params=FAST)
        self.tmp_path = tmp_path
        try:
            self.joints = self.client.collect(JointState, contract.JOINT_STATES)
            self.results = self.client.collect(TargetingResult, contract.TARGETING_RESULT)
            self.ros.wait_for_message(PoseStamped, contract.LWR_GROUND_TRUTH_TCP_POSE, 20.0)
            self.client.wait_until(lambda: self.joints, 20.0, "robot state")
        except BaseException:
            self.close()
            raise

    def joints_now(self) -> np.ndarray:
        count = len(self.joints)
        self.client.wait_until(lambda: len(self.joints) > count, 5.0, "a fresh joint state")
        return np.array(self.joints[-1].position)

    def run(self, action_type, name: str, goal, bound: float = RUN_BOUND_S):
        """Send ``goal``; returns ``(result, seconds to the result, canceled by the test)``. A goal
        not done within ``bound`` is canceled and must end within CANCEL_BOUND_S."""
        action = self.ros.wait_for_action_server(action_type, name, 20.0)
        started = time.monotonic()
        sent = action.send_goal_async(goal)
        assert action.wait(sent, INVALID_BOUND_S), f"{name}: goal not answered within {INVALID_BOUND_S} s"
        handle = sent.result()
        assert handle.accepted, f"{name}: goal rejected"
        future = handle.get_result_async()
        if action.wait(future, bound):
            return future.result().result, time.monotonic() - started, False
        action.wait(handle.cancel_goal_async(), CANCEL_BOUND_S)
        assert action.wait(future, CANCEL_BOUND_S), f"{name}: no result {CANCEL_BOUND_S} s after the cancel"
        return future.result().result, time.monotonic() - started, True

    def alive(self) -> None:
        self.graph.check_alive()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    graph = FuzzGraph(tmp_path_factory.mktemp("fuzz_graph"))
    graph.publish_true_calibration()
    yield graph
    graph.close()
    if os.environ.get("FUZZ_TALLY"):
        with open(os.environ["FUZZ_TALLY"], "w") as handle:
            json.dump({section: dict(counts) for section, counts in TALLY.items()}, handle, indent=1)


# ------------------------------------------------------------------ IterativeTargeting

def targeting_goal(live, corruptions: dict) -> IterativeTargeting.Goal:
    loc_T_target = live.target_near((10.0, -5.0, 5.0), 2.0)
    shift = corruptions.get("distance_m", corruptions.get("out_of_reach_m"))
    if shift is not None:
        base_T_tcp = live.true_base_T_tcp()
        base_T_tcp[0, 3] += shift
        loc_T_target = live.scene.loc_T_tool(base_T_tcp)
    goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(loc_T_target, contract.LOCALIZER),
                                   translation_tolerance_mm=2.0, rotation_tolerance_deg=0.5)
    for name, value in kinds.corrupt_target(goal.target, corruptions).items():
        if name not in ("distance_m", "out_of_reach_m"):
            setattr(goal, name, value)
    return goal


@examples(30)
@given(corruptions=kinds.malformed_goals())
def test_malformed_targeting_goals_end_invalid_fast_and_never_move_the_arm(live, corruptions):
    goal = targeting_goal(live, corruptions)
    before = live.joints_now()
    result, seconds, canceled = live.run(IterativeTargeting, contract.ITERATIVE_TARGETING, goal)
    tally("malformed targeting goals", Status(result.status).name)
    assert not canceled and result.status == Status.INVALID_GOAL, (corruptions, result.status, result.message)
    assert result.message and result.iterations == 0 and seconds < INVALID_BOUND_S, (corruptions, seconds)
    np.testing.assert_array_equal(live.joints_now(), before)
    live.alive()


@examples(3)
@given(tolerance_mm=st.sampled_from([0.0, 1e-6, 2.0]), tolerance_deg=st.sampled_from([0.0, 1e-6, 0.5]),
       max_iterations=st.sampled_from([0, 1, 2**32 - 1]), gain=st.sampled_from([0.0, 0.3, 1.0]),
       confidence=st.sampled_from([0.0, 0.51, 0.9999]), settle=st.sampled_from([0, 1, contract.SAMPLES_LIMIT]),
       law=st.sampled_from([0, 1, 2]))
def test_valid_targeting_goals_end_with_a_status_or_cancel_promptly(live, tolerance_mm, tolerance_deg,
                                                                    max_iterations, gain, confidence, settle, law):
    goal = IterativeTargeting.Goal(
        target=matrix_to_pose_stamped(live.target_near((8.0, 6.0, -4.0), 1.5), contract.LOCALIZER),
        translation_tolerance_mm=tolerance_mm, rotation_tolerance_deg=tolerance_deg, max_iterations=max_iterations,
        gain=gain, confidence=confidence, settle_samples=settle, max_samples=settle, law=law)
    result, _, canceled = live.run(IterativeTargeting, contract.ITERATIVE_TARGETING, goal)
    tally("valid targeting goals (canceled at the bound)", Status(result.status).name)
    assert result.message and result.status in set(Status), (result.status, result.message)
    if canceled:
        assert result.status == Status.CANCELED, result.message
    else:
        assert result.status in (Status.CONVERGED, Status.MAX_ITERATIONS, Status.UNCONFIRMED), result.message
    live.alive()


@examples(4)
@given(delay=st.floats(0.0, 1.0))
def test_a_cancel_mid_goal_stops_the_arm(live, delay):
    """A goal canceled ``delay`` s after it was accepted ends CANCELED (or had already ended)
    within CANCEL_BOUND_S, and the arm is still (zero joint velocity) right after."""
    action = live.client.action(IterativeTargeting, contract.ITERATIVE_TARGETING)
    goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(live.target_near((25.0, -15.0, 10.0), 4.0),
                                                                 contract.LOCALIZER))
    sent = action.send_goal_async(goal)
    assert action.wait(sent, INVALID_BOUND_S) and sent.result().accepted
    time.sleep(delay)  # the drawn moment of the cancel (the test's input, not a wait)
    future = sent.result().get_result_async()
    action.wait(sent.result().cancel_goal_async(), CANCEL_BOUND_S)
    assert action.wait(future, CANCEL_BOUND_S), f"no result {CANCEL_BOUND_S} s after the cancel"
    result = future.result().result
    tally("cancels mid-goal", Status(result.status).name)
    assert result.status in (Status.CANCELED, Status.CONVERGED), (result.status, result.message)
    live.joints_now()
    assert max(abs(v) for v in live.joints[-1].velocity) == 0.0
    live.alive()


def test_reach_envelope_and_service_after_the_fuzz(live):
    """After the fuzz: a target 600 mm further along x is refused naming the reach check, the arm
    unmoved; the paper's law at N = 90 deg is stopped by the envelope, the tool (ground truth)
    at most one correction outside it; a plain goal converges truly within tolerance. From the
    ready pose: the goals above, each relative to the last, may have turned the tool far."""
    home(live)
    base_T_tcp = live.true_base_T_tcp()
    base_T_tcp[0, 3] += 0.6
    before = live.joints_now()
    goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(live.scene.loc_T_tool(base_T_tcp), contract.LOCALIZER))
    result, _, _ = live.run(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, EXPLICIT_BOUND_S)
    assert result.status == Status.INVALID_GOAL and "out of the robot's reach" in result.message, result.message
    np.testing.assert_array_equal(live.joints_now(), before)

    start_tool = live.scene.loc_T_tool(live.true_base_T_tcp())
    target = live.target_near((20.0, 0.0, 0.0), 3.0)
    live.client.set_parameters("targeting", {"injected_calibration_error_deg": 90.0})
    try:
        goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(target, contract.LOCALIZER), law=1,
                                       translation_tolerance_mm=2.0, rotation_tolerance_deg=0.5)
        result, _, canceled = live.run(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, EXPLICIT_BOUND_S)
    finally:
        live.client.set_parameters("targeting", {"injected_calibration_error_deg": 0.0})
    assert not canceled and result.status == Status.DIVERGED, (result.status, result.message)
    assert "left the safety envelope" in result.message, result.message
    end_tool = live.scene.loc_T_tool(live.true_base_T_tcp())
    segment = target[:3, 3] - start_tool[:3, 3]
    s = np.clip((end_tool[:3, 3] - start_tool[:3, 3]) @ segment / (segment @ segment), 0.0, 1.0)
    off_path_mm = np.linalg.norm(end_tool[:3, 3] - (start_tool[:3, 3] + s * segment)) * 1e3
    # The tracker saw it leave: at most one clamped correction (max_correction_mm 50) beyond the envelope.
    assert off_path_mm < 30.0 + 50.0, off_path_mm

    target = live.target_near((-6.0, 4.0, 3.0), 1.0)
    result, _, canceled = live.run(IterativeTargeting, contract.ITERATIVE_TARGETING,
                                   IterativeTargeting.Goal(target=matrix_to_pose_stamped(target, contract.LOCALIZER),
                                                           translation_tolerance_mm=2.0, rotation_tolerance_deg=0.5),
                                   EXPLICIT_BOUND_S)
    assert not canceled and result.status == Status.CONVERGED, result.message
    true_mm, true_deg = se3.distance_mm_deg(live.scene.loc_T_tool(live.true_base_T_tcp()), target)
    assert true_mm < 2.0 + 0.5 and true_deg < 0.5 + 0.1
    live.alive()


# ------------------------------------------------------------------ MoveToPose

@examples(20)
@given(corruptions=kinds.malformed_moves())
def test_malformed_moves_are_refused_fast_and_never_move_the_arm(live, corruptions):
    target = READY_BASE_T_TCP.copy()
    if "far" in corruptions:
        target[:3, 3] = corruptions["far"]
    goal = MoveToPose.Goal(target=matrix_to_pose_stamped(target, contract.LWR_BASE))
    goal.duration_scale = kinds.corrupt_target(goal.target, corruptions).get("duration_scale", goal.duration_scale)
    before = live.joints_now()
    result, seconds, canceled = live.run(MoveToPose, contract.MOVE_TO_POSE, goal)
    tally("malformed MoveToPose goals", kinds.MOVE_STATUS[result.status])
    refused = (MoveToPose.Result.INVALID_GOAL, MoveToPose.Result.UNREACHABLE, MoveToPose.Result.JOINT_LIMITS)
    assert not canceled and result.status in refused and result.message, (corruptions, result.status, result.message)
    assert seconds < INVALID_BOUND_S, (corruptions, seconds)
    np.testing.assert_array_equal(live.joints_now(), before)
    live.alive()


@examples(5)
@given(offset=st.tuples(*[st.floats(-40.0, 40.0)] * 3), axis=st.tuples(*[st.floats(0.1, 1.0)] * 3),
       angle=st.floats(0.0, 10.0), duration_scale=st.sampled_from([0.0, 0.01, 0.05]))
def test_valid_moves_reach_their_pose_within_the_bound(live, offset, axis, angle, duration_scale):
    target = READY_BASE_T_TCP @ se3.make_pose(se3.axis_angle_rotation(np.array(axis), math.radians(angle)),
                                              np.array(offset) * 1e-3)
    result, _, canceled = live.run(MoveToPose, contract.MOVE_TO_POSE,
                                   MoveToPose.Goal(target=matrix_to_pose_stamped(target, contract.LWR_BASE),
                                                   duration_scale=duration_scale))
    tally("valid MoveToPose goals", kinds.MOVE_STATUS[result.status])
    assert not canceled and result.status == MoveToPose.Result.REACHED, result.message
    reached = pose_stamped_to_matrix(result.final_tcp_pose)
    assert float(se3.distance_mm_deg(reached, target)[0]) < 1e-2
    live.alive()


def test_the_robot_goes_home_after_the_move_fuzz(live):
    result, _, _ = live.run(MoveToPose, contract.MOVE_TO_POSE,
                            MoveToPose.Goal(target=matrix_to_pose_stamped(READY_BASE_T_TCP, contract.LWR_BASE)))
    assert result.status == MoveToPose.Result.REACHED, result.message


# ------------------------------------------------------------------ tolerances out of range, goals at once

SLOW = {"gain": 0.1, "translation_tolerance_mm": 2.0, "rotation_tolerance_deg": 0.5}
"""A goal that runs for seconds: a tenth of the error per move, some 25 moves to its tolerance."""
NEAR_READY = se3.make_pose(se3.axis_angle_rotation(np.array([0.3, 1.0, 0.2]), math.radians(5.0)),
                           np.array([25.0, -15.0, 10.0]) * 1e-3)
"""The slow goals' target, the flange's place from the ready pose (a fixed pose: no drift)."""


def slow_goal(live, **fields) -> IterativeTargeting.Goal:
    target = matrix_to_pose_stamped(live.scene.loc_T_tool(READY_BASE_T_TCP @ NEAR_READY), contract.LOCALIZER)
    return IterativeTargeting.Goal(target=target, **{**SLOW, **fields})


def home(live) -> None:
    result, _, _ = live.run(MoveToPose, contract.MOVE_TO_POSE,
                            MoveToPose.Goal(target=matrix_to_pose_stamped(READY_BASE_T_TCP, contract.LWR_BASE)))
    assert result.status == MoveToPose.Result.REACHED, result.message


@examples(12)
@given(field=st.sampled_from(sorted(kinds.TOLERANCES_OUT_OF_RANGE)), data=st.data())
def test_tolerances_out_of_range_are_invalid_and_never_move_the_arm(live, field, data):
    value = data.draw(kinds.TOLERANCES_OUT_OF_RANGE[field])
    if field in ("translation_tolerance_mm", "rotation_tolerance_deg"):
        action, name, goal = IterativeTargeting, contract.ITERATIVE_TARGETING, slow_goal(live, **{field: value})
    else:
        goal = kinds.line_goal(live.scene.patient_T_tip(live.true_base_T_tcp()), field, value)
        action, name = AlignTrajectory, contract.ALIGN_TRAJECTORY
    before = live.joints_now()
    result, seconds, canceled = live.run(action, name, goal)
    moved = not np.array_equal(live.joints_now(), before)
    tally("tolerances out of range", Status(result.status).name, arm_moved=moved)
    assert not canceled and result.status == Status.INVALID_GOAL and result.message, (field, value, result.message)
    assert seconds < INVALID_BOUND_S and not moved, (field, value, seconds)
    live.alive()


def deep_action_client(live, action_type, name: str) -> SafeActionClient:
    """An action client whose answers queue 100 deep (rclpy keeps 10: 50 answers at once could be
    lost on this side, which is not what is tested), destroyed with the GraphClient's own."""
    qos = QoSProfile(depth=100)
    client = SafeActionClient(live.client.node, action_type, name, goal_service_qos_profile=qos,
                              result_service_qos_profile=qos, cancel_service_qos_profile=qos)
    with live.client._lock:
        live.client._actions[(action_type, f"{name} (deep)")] = client
    return client


def test_50_moves_at_once_are_all_answered_and_one_moves_at_a_time(live):
    """Every goal is answered within the bound (accepted or rejected), every accepted one ends
    within it, REACHED or BUSY; the moving ones' feedback intervals never overlap."""
    action = deep_action_client(live, MoveToPose, contract.MOVE_TO_POSE)
    assert action.wait_for_server(20.0)
    moving: dict[int, list[float]] = collections.defaultdict(list)
    sent = [action.send_goal_async(MoveToPose.Goal(target=matrix_to_pose_stamped(
        READY_BASE_T_TCP @ se3.translation_pose([0.0, 0.0, 0.002 * (i % 10 + 1)]), contract.LWR_BASE),
        duration_scale=0.5), feedback_callback=lambda _fb, i=i: moving[i].append(time.monotonic()))
        for i in range(50)]
    deadline = time.monotonic() + INVALID_BOUND_S
    answered = [action.wait(future, max(0.0, deadline - time.monotonic())) for future in sent]
    results = [future.result().get_result_async() if done and future.result().accepted else None
               for future, done in zip(sent, answered, strict=True)]
    deadline = time.monotonic() + RUN_BOUND_S
    ended = [result is None or action.wait(result, max(0.0, deadline - time.monotonic())) for result in results]
    for done, result, end in zip(answered, results, ended, strict=True):
        tally("50 MoveToPose goals at once", "hang" if not (done and end) else
              kinds.MOVE_STATUS[result.result().result.status] if result else "rejected")
    assert all(answered) and all(ended), (sum(answered), sum(ended))
    statuses = collections.Counter(kinds.MOVE_STATUS[r.result().result.status] for r in results if r is not None)
    assert set(statuses) <= {"REACHED", "BUSY"} and statuses["REACHED"] >= 1, statuses
    spans = sorted((times[0], times[-1]) for times in moving.values())
    assert all(later[0] > earlier[1] for earlier, later in itertools.pairwise(spans)), spans
    live.alive()


def test_goals_at_once_while_a_targeting_goal_runs(live):
    """Two targeting goals at once: one runs, the other is rejected at once; while the first runs
    a third is rejected, and a foreign MoveToPose ends BUSY naming /targeting (the goal's arm)."""
    home(live)
    action, feedback = live.client.action(IterativeTargeting, contract.ITERATIVE_TARGETING), []
    sent = [action.send_goal_async(slow_goal(live), feedback_callback=feedback.append) for _ in range(2)]
    assert all(action.wait(future, INVALID_BOUND_S) for future in sent)
    accepted = [future.result() for future in sent if future.result().accepted]
    tally("goals at once while a targeting goal runs", f"{len(accepted)} of 2 targeting goals accepted")
    assert len(accepted) == 1
    result = accepted[0].get_result_async()
    third = action.send_goal_async(slow_goal(live))
    assert action.wait(third, INVALID_BOUND_S) and not third.result().accepted and not result.done()
    tally("goals at once while a targeting goal runs", "a third targeting goal rejected")
    live.client.wait_until(lambda: feedback, EXPLICIT_BOUND_S, "the running goal's first measurement")
    move, seconds, _ = live.run(MoveToPose, contract.MOVE_TO_POSE, MoveToPose.Goal(
        target=matrix_to_pose_stamped(READY_BASE_T_TCP, contract.LWR_BASE), owner="/fuzz"))
    tally("goals at once while a targeting goal runs", f"a foreign MoveToPose {kinds.MOVE_STATUS[move.status]}")
    assert move.status == MoveToPose.Result.BUSY and "/targeting" in move.message and not result.done(), move.message
    assert seconds < INVALID_BOUND_S, seconds
    action.wait(accepted[0].cancel_goal_async(), CANCEL_BOUND_S)
    assert action.wait(result, CANCEL_BOUND_S) and result.result().result.status == Status.CANCELED
    live.alive()


# ------------------------------------------------------------------ Ctrl-C on a client mid-goal

def start_client(live, name: str) -> tuple[subprocess.Popen, pathlib.Path]:
    """The user's program (kinds.CLIENT) in a process of its own, once its goal is accepted;
    returns it and its stderr file."""
    out, err = live.tmp_path / f"{name}.out", live.tmp_path / f"{name}.err"
    fields = json.dumps({"loc_T_target": live.scene.loc_T_tool(READY_BASE_T_TCP @ NEAR_READY).tolist(), **SLOW})
    with open(out, "w") as stdout, open(err, "w") as stderr:
        proc = subprocess.Popen([str(REPO_ROOT / "scripts" / "ros"), "python", "-c", kinds.CLIENT, fields],
                                stdout=stdout, stderr=stderr, start_new_session=True, preexec_fn=default_sigint)

    def running():
        assert proc.poll() is None, f"the client exited {proc.returncode}: {err.read_text()[-2000:]}"

    wait_for_line(out, "accepted", 60.0, check=running)
    return proc, err


@examples(2)
@given(delay=st.floats(0.0, 2.0))
def test_ctrl_c_on_a_client_mid_goal_cancels_it_and_the_arm_stops(live, delay):
    """SIGINT ``delay`` s after the goal was accepted: the goal ends CANCELED, the client exits 130
    saying so without a traceback, and the arm is still (zero joint speed) 1 s after the signal."""
    home(live)
    before = len(live.results)
    proc, err = start_client(live, f"ctrl_c_{before}")
    time.sleep(delay)  # the drawn moment of the Ctrl-C (the test's input, not a wait)
    sent_at = stamp_to_seconds(live.client.now())
    os.killpg(proc.pid, signal.SIGINT)
    code, text = kinds.finish(proc, 30.0), err.read_text()
    still = live.client.wait_until(lambda: (m := live.joints[-1]) and stamp_to_seconds(m.header.stamp) > sent_at + 1.0
                                   and m, 10.0, "a joint state 1 s after the Ctrl-C")
    ended = live.client.wait_until(lambda: live.results[before:], 10.0, "the goal's result")[0]
    moving = max(abs(v) for v in still.velocity) > 0.0
    tally("Ctrl-C on a client mid-goal", f"{ended.status_name}, exit {code}", arm_moved=moving)
    assert code == 130 and "it ended CANCELED" in text and not any(word in text for word in kinds.NOISE), (code, text)
    assert ended.status == Status.CANCELED and not moving, (ended.message, still.velocity)
    live.alive()


# ------------------------------------------------------------------ calibration services and files

def call(live, srv_type, name, request, bound=INVALID_BOUND_S):
    started = time.monotonic()
    response = live.client.call(srv_type, name, request, timeout=bound + 5.0)
    return response, time.monotonic() - started


def load(live, path, bound=INVALID_BOUND_S):
    """LoadCalibration of ``path``: ``(response, seconds)``."""
    return call(live, LoadCalibration, contract.CALIBRATION_LOAD, LoadCalibration.Request(path=str(path)), bound)


@examples(8)
@given(frames=st.one_of(st.integers(0, 20), st.integers(1001, 2**32 - 1)),
       timeout=st.one_of(kinds.huge, st.floats(-1e6, 1e6), st.just(0.0)))
def test_add_sample_answers_every_request(live, frames, timeout):
    response, seconds = call(live, AddSample, contract.CALIBRATION_ADD_SAMPLE,
                             AddSample.Request(frames=frames, timeout=timeout), bound=10.0)
    tally("add_sample requests", "success" if response.success else "refused")
    assert response.message, (frames, timeout)
    if not (math.isfinite(timeout) and timeout >= 0.0) or frames > 1000:
        assert not response.success, (frames, timeout, response.message)
        assert seconds < INVALID_BOUND_S
    live.alive()


@examples(6)
@given(method=st.one_of(st.sampled_from(["", "shah", "li", "tsai", "park", "daniilidis", "refined", "REFINED"]),
                        st.text(max_size=40)), clear=st.booleans())
def test_compute_answers_every_method(live, method, clear):
    response, seconds = call(live, ComputeCalibration, contract.CALIBRATION_COMPUTE,
                             ComputeCalibration.Request(method=method.replace("\x00", ""), clear_samples=clear),
                             bound=10.0)
    tally("compute requests", "success" if response.success else "refused")
    assert response.message and seconds < 10.0, (method, response.message)
    live.alive()


@pytest.fixture(scope="module")
def good_calibration(live):
    """A calibration file as the node saves it: five simulated samples, solved by Shah's method."""
    return synthetic.saved_calibration(live.tmp_path / "good.yaml", 5, seed=5)[0]


def test_load_refuses_every_bad_file_with_a_reason(live, good_calibration):
    text = good_calibration.read_text()
    counter = iter(range(10**6))

    @examples(30)
    @given(data=kinds.bad_files(text))
    def check(data):
        path = live.tmp_path / f"bad_{next(counter)}.yaml"
        path.write_bytes(data)
        response, seconds = load(live, path)
        tally("calibration files loaded", "success" if response.success else "refused")
        assert response.message and seconds < INVALID_BOUND_S, response.message
        if not response.success:
            assert str(path) in response.message, response.message
        live.alive()

    check()
    for path in ("", "/", str(live.tmp_path), str(live.tmp_path / "missing.yaml"), "/proc/self/mem", "x" * 5000):
        response, _ = load(live, path)
        assert not response.success and response.message, (path, response.message)
    loaded, _ = load(live, good_calibration)
    assert loaded.success, loaded.message
    live.alive()


def test_save_answers_every_path(live, good_calibration):
    load(live, good_calibration)
    for path, ok in ((str(live.tmp_path / "saved.yaml"), True), (str(live.tmp_path / "no" / "dir" / "x.yaml"), None),
                     ("/proc/forbidden.yaml", False), (str(live.tmp_path), False), ("/" + "x" * 5000, False)):
        response, seconds = call(live, SaveCalibration, contract.CALIBRATION_SAVE, SaveCalibration.Request(path=path))
        assert response.message and seconds < INVALID_BOUND_S, (path, response.message)
        if ok is not None:
            assert response.success == ok, (path, response.message)
    reloaded, _ = load(live, live.tmp_path / "saved.yaml")
    assert reloaded.success, reloaded.message
    live.alive()


# ------------------------------------------------------------------ calibration files past the node's bounds

FILE_BOUND_S = 10.0
"""A calibration file (at most 4 MiB) is answered within this (measured: 2.6 s for 2,800 samples)."""


@pytest.fixture(scope="module")
def calibration_in_force(live):
    """A calibration loaded with two samples (too few: every compute fails and keeps it); returns
    the calibration and one sample as a flow mapping."""
    path, _ = synthetic.saved_calibration(live.tmp_path / "six.yaml", 6, seed=4)
    calibration, samples = storage.load(path)
    loaded, _ = load(live, storage.save(live.tmp_path / "in_force.yaml", calibration, samples[:2]))
    assert loaded.success, loaded.message
    sample = yaml.safe_load(path.read_text())["samples"][0]
    return calibration, yaml.safe_dump(sample, default_flow_style=True, width=10**6).strip()


def in_force_unchanged(live, calibration) -> bool:
    """Whether the node's calibration in force and samples are still those of ``calibration_in_force``."""
    saved, _ = call(live, SaveCalibration, contract.CALIBRATION_SAVE, SaveCalibration.Request(
        path=str(live.tmp_path / "now.yaml")))
    now, samples = storage.load(saved.path)
    return len(samples) == 2 and all(np.allclose(getattr(now, name), getattr(calibration, name), rtol=0, atol=1e-12)
                                     for name in ("tcp_T_tool", "drf_T_base"))


def test_bomb_files_are_refused_and_the_calibration_in_force_stays(live, calibration_in_force):
    calibration, sample = calibration_in_force
    counter = iter(range(10**6))

    @examples(6)
    @given(bomb=kinds.bomb_files(sample))
    def check(bomb):
        path = live.tmp_path / f"bomb_{next(counter)}.yaml"
        path.write_text(bomb[1])
        loaded, load_s = load(live, path, FILE_BOUND_S)
        computed, compute_s = call(live, ComputeCalibration, contract.CALIBRATION_COMPUTE,
                                   ComputeCalibration.Request(method="shah"), FILE_BOUND_S)
        kept = in_force_unchanged(live, calibration)
        tally("calibration files past the bounds", f"{bomb[0]} refused" if not loaded.success else f"{bomb[0]} loaded",
              data_lost=not kept)
        for response, seconds in ((loaded, load_s), (computed, compute_s)):
            message = response.message
            assert not response.success and message and "\n" not in message and len(message) < 500, message
            assert seconds < FILE_BOUND_S, (bomb[0], seconds, message)
        assert kept
        live.alive()

    check()


# ------------------------------------------------------------------ last: /targeting killed mid-goal

def test_a_client_names_the_server_that_died_mid_goal(live):
    """kill -9 of /targeting while a client's goal runs: the client ends with a GraphError naming
    the server within ~30 s (the middleware's lease). Last in the module: /targeting stays dead."""
    live.publish_true_calibration()  # the calibration files above published others
    home(live)
    proc, err = start_client(live, "server_death")
    live.graph.processes["targeting"].send_signal(signal.SIGKILL)
    killed = time.monotonic()
    code, text = kinds.finish(proc, 60.0), err.read_text()
    seconds = time.monotonic() - killed
    tally("/targeting killed mid-goal", f"client exit {code} after {seconds:.0f} s")
    assert code == 2 and f"{contract.ITERATIVE_TARGETING}: the action server left the graph" in text, (code, text)
    assert not any(word in text for word in kinds.NOISE) and seconds < 45.0, (seconds, text)
