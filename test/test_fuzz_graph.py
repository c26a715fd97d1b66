"""The robustness battery in the suite: Hypothesis-generated requests against LIVE nodes.

One graph for the module (lwr_sim, tracker_sim, calibration, targeting; fast config). Every
IterativeTargeting and MoveToPose goal, and every calibration request and file, gets a clear
answer within a bound (a status of the contract with a message, or ``success`` with one); a
goal still running at its bound is canceled and must end CANCELED within a second bound; an
invalid goal never moves the arm (joint states before and after are identical); every node
still serves a valid request afterwards. The reach check, the absurd target and the safety
envelope are checked here too, on the same graph, against the simulators' ground truth.

Examples are derandomized (a fixed sequence, the same in CI) and bounded so that the module
runs in well under two minutes. ``FUZZ_SCALE=k`` multiplies every example count (the battery
of docs/robustness_battery.md) and ``FUZZ_TALLY=file.json`` writes, per section, how many
requests were tried and how each ended.
"""

from __future__ import annotations

import collections
import json
import math
import os
import time

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PoseStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import JointState

from calibration import procedure, storage, synthetic
from graph_harness import LiveGraph
from lwr_sim.kinematics import READY_BASE_T_TCP
from targeting_core import contract, se3
from targeting_core.contract import Status
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix
from targeting_interfaces.action import IterativeTargeting, MoveToPose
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


def tally(section: str, outcome: str) -> None:
    TALLY[section]["tried"] += 1
    TALLY[section][outcome] += 1


class FuzzGraph(LiveGraph):
    """The module's graph, with the robot-state topics the checks read and the goal runner."""

    def __init__(self, tmp_path) -> None:
        super().__init__(tmp_path / "run", extra_params=FAST)
        self.tmp_path = tmp_path
        try:
            self.joints = self.client.collect(JointState, contract.JOINT_STATES)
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

huge = st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300])
not_positive = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, -1e300]), st.floats(-1e6, -1e-9))
TARGETING_CORRUPTIONS = {
    "position": st.tuples(st.sampled_from("xyz"), huge),
    "orientation": st.tuples(unit := st.floats(-2.0, 2.0), unit, unit, unit).filter(
        lambda q: abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 0.01),
    "frame_id": st.sampled_from(["", "lwr_base", "tool", "Localizer", "map", "localizer/", "x" * 300]),
    "translation_tolerance_mm": not_positive,
    "rotation_tolerance_deg": not_positive,
    "gain": st.one_of(huge, st.floats(1.0001, 1e6), st.floats(-1e6, -1e-9)),
    "confidence": st.one_of(st.floats(1e-9, 0.5), st.floats(0.99991, 1e6), st.just(math.nan)),
    "settle_samples": st.integers(contract.SAMPLES_LIMIT + 1, 2**32 - 1),
    "max_samples": st.integers(contract.SAMPLES_LIMIT + 1, 2**32 - 1),
    "law": st.integers(3, 255),
    "distance_m": st.sampled_from([2.5, 1e3, 1e300]),
    "out_of_reach_m": st.sampled_from([0.9, 1.2]),
}
"""Each makes a goal invalid: a malformed field, or a target nobody can reach (the target moved
that far along the base's x axis: beyond the tool's reach, or absurdly far)."""


def corrupt_target(target: PoseStamped, corruptions: dict) -> dict:
    """Apply the ``position``, ``orientation`` and ``frame_id`` corruptions to a goal's
    ``target``; returns the other corruptions (the goal's own fields)."""
    rest = {}
    for name, value in corruptions.items():
        if name == "position":
            setattr(target.pose.position, value[0], value[1])
        elif name == "orientation":
            o = target.pose.orientation
            o.x, o.y, o.z, o.w = value
        elif name == "frame_id":
            target.header.frame_id = value
        else:
            rest[name] = value
    return rest


@st.composite
def malformed_goals(draw):
    names = draw(st.lists(st.sampled_from(sorted(TARGETING_CORRUPTIONS)), min_size=1, max_size=3, unique=True))
    return {name: draw(TARGETING_CORRUPTIONS[name]) for name in names}


def targeting_goal(live, corruptions: dict) -> IterativeTargeting.Goal:
    loc_T_target = live.target_near((10.0, -5.0, 5.0), 2.0)
    shift = corruptions.get("distance_m", corruptions.get("out_of_reach_m"))
    if shift is not None:
        base_T_tcp = live.true_base_T_tcp()
        base_T_tcp[0, 3] += shift
        loc_T_target = live.scene.loc_T_tool(base_T_tcp)
    goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(loc_T_target, contract.LOCALIZER),
                                   translation_tolerance_mm=2.0, rotation_tolerance_deg=0.5)
    for name, value in corrupt_target(goal.target, corruptions).items():
        if name not in ("distance_m", "out_of_reach_m"):
            setattr(goal, name, value)
    return goal


@examples(30)
@given(corruptions=malformed_goals())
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
        assert result.status in (Status.CONVERGED, Status.MAX_ITERATIONS), result.message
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
    at most one correction outside it; a plain goal converges truly within tolerance."""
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

MOVE_CORRUPTIONS = {
    "position": st.tuples(st.sampled_from("xyz"), huge),
    "orientation": TARGETING_CORRUPTIONS["orientation"],
    "frame_id": st.sampled_from(["", "localizer", "lwr_tcp", "LWR_BASE", "x" * 300]),
    "duration_scale": st.one_of(huge, st.sampled_from([1e-300, 5e-324]), st.floats(-1e6, -1e-12),
                                st.floats(1e5, 1e12), st.floats(1e-12, 9e-5)),
    "far": st.sampled_from([(1.5, 0.0, 0.4), (0.05, 0.0, 0.40), (0.0, 0.0, 1.5)]),
}


@st.composite
def malformed_moves(draw):
    names = draw(st.lists(st.sampled_from(sorted(MOVE_CORRUPTIONS)), min_size=1, max_size=3, unique=True))
    return {name: draw(MOVE_CORRUPTIONS[name]) for name in names}


@examples(20)
@given(corruptions=malformed_moves())
def test_malformed_moves_are_refused_fast_and_never_move_the_arm(live, corruptions):
    target = READY_BASE_T_TCP.copy()
    if "far" in corruptions:
        target[:3, 3] = corruptions["far"]
    goal = MoveToPose.Goal(target=matrix_to_pose_stamped(target, contract.LWR_BASE))
    goal.duration_scale = corrupt_target(goal.target, corruptions).get("duration_scale", goal.duration_scale)
    before = live.joints_now()
    result, seconds, canceled = live.run(MoveToPose, contract.MOVE_TO_POSE, goal)
    tally("malformed MoveToPose goals", str(result.status))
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
    tally("valid MoveToPose goals", str(result.status))
    assert not canceled and result.status == MoveToPose.Result.REACHED, result.message
    reached = pose_stamped_to_matrix(result.final_tcp_pose)
    assert float(se3.distance_mm_deg(reached, target)[0]) < 1e-2
    live.alive()


def test_the_robot_goes_home_after_the_move_fuzz(live):
    result, _, _ = live.run(MoveToPose, contract.MOVE_TO_POSE,
                            MoveToPose.Goal(target=matrix_to_pose_stamped(READY_BASE_T_TCP, contract.LWR_BASE)))
    assert result.status == MoveToPose.Result.REACHED, result.message


# ------------------------------------------------------------------ calibration services and files

def call(live, srv_type, name, request, bound=INVALID_BOUND_S):
    started = time.monotonic()
    response = live.client.call(srv_type, name, request, timeout=bound + 5.0)
    return response, time.monotonic() - started


def load(live, path):
    """LoadCalibration of ``path``: ``(response, seconds)``."""
    return call(live, LoadCalibration, contract.CALIBRATION_LOAD, LoadCalibration.Request(path=str(path)))


@examples(8)
@given(frames=st.one_of(st.integers(0, 20), st.integers(1001, 2**32 - 1)),
       timeout=st.one_of(huge, st.floats(-1e6, 1e6), st.just(0.0)))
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


def _good_file(path):
    """A calibration file as the node saves it: five simulated samples, solved by Shah's method."""
    cell = synthetic.SimulatedCell(5)
    outcome = procedure.auto_calibrate(cell.base_T_tcp, procedure.ProcedureConfig(pose_count=5, seed=5, method="shah"),
                                       cell.move, cell.sample)
    assert outcome.succeeded, outcome.message
    return storage.save(path, storage.StoredCalibration.from_result(outcome.result, 1.0e9), outcome.samples)


yaml_leaf = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(), st.text(max_size=20))
yaml_docs = st.recursive(yaml_leaf, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=12), inner, max_size=4)), max_leaves=20)


@st.composite
def bad_files(draw, good_text: str):
    kind = draw(st.sampled_from(["bytes", "yaml", "truncated", "mutated", "deep"]))
    if kind == "bytes":
        return draw(st.binary(max_size=400))
    if kind == "yaml":
        return yaml.safe_dump(draw(yaml_docs)).encode()
    if kind == "truncated":
        return good_text[:draw(st.integers(0, len(good_text) - 40))].encode()
    if kind == "deep":
        depth = draw(st.integers(33, 5000))
        return ("calibration: " + "[" * depth + "]" * depth + "\n").encode()
    doc = yaml.safe_load(good_text)
    section = draw(st.sampled_from(["calibration", "samples"]))
    if section == "samples" and doc.get("samples"):
        doc["samples"][0][draw(st.sampled_from(sorted(doc["samples"][0])))] = draw(yaml_leaf)
    else:
        doc["calibration"][draw(st.sampled_from(sorted(doc["calibration"])))] = draw(yaml_docs)
    return yaml.safe_dump(doc, sort_keys=False).encode()


@pytest.fixture(scope="module")
def good_calibration(live):
    return _good_file(live.tmp_path / "good.yaml")


def test_load_refuses_every_bad_file_with_a_reason(live, good_calibration):
    text = good_calibration.read_text()
    counter = iter(range(10**6))

    @examples(30)
    @given(data=bad_files(text))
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
