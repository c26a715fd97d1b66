"""Unit tests of targeting_core.safety: the envelope's geometry (Hypothesis) and, against the
simulated cell's ground truth, that it passes converging goals and stops a diverging law."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from targeting_core import law, se3
from targeting_core.cell import SimulatedCell
from targeting_core.contract import Status
from targeting_core.loop import LoopConfig, TargetingAborted, run_targeting
from targeting_core.safety import Envelope, GoalEnvelope, SafetyError, target_distance_problem

unit = st.floats(-1.0, 1.0, allow_nan=False)
vectors = st.tuples(unit, unit, unit).map(np.array).filter(lambda v: np.linalg.norm(v) > 1e-3)


def pose(axis, angle_deg, xyz_m):
    return se3.make_pose(se3.axis_angle_rotation(np.asarray(axis, dtype=float), math.radians(angle_deg)), xyz_m)


START = pose([0.2, 1.0, 0.1], 170.0, [0.55, 0.0, 0.45])


@settings(max_examples=200, deadline=None, derandomize=True)
@given(axis=vectors, angle=st.floats(0.0, 170.0), offset=vectors, length_mm=st.floats(0.0, 200.0),
       s=st.floats(0.0, 1.0))
def test_the_path_itself_is_inside(axis, angle, offset, length_mm, s):
    """Every pose of the straight path with its geodesic rotation deviates by (nearly) nothing."""
    end = START @ pose(axis, angle, offset / np.linalg.norm(offset) * length_mm * 1e-3)
    envelope = Envelope(START, end, 1.0, 1.0)
    rotation = START[:3, :3] @ se3.so3_exp(s * se3.so3_log(START[:3, :3].T @ end[:3, :3]))
    on_path = se3.make_pose(rotation, (1 - s) * START[:3, 3] + s * end[:3, 3])
    distance_mm, angle_deg = envelope.deviation(on_path)
    assert distance_mm < 1e-6 and angle_deg < 1e-3
    assert envelope.problem(on_path) == ""


@settings(max_examples=200, deadline=None, derandomize=True)
@given(direction=vectors, side_mm=st.floats(0.0, 100.0), s=st.floats(0.0, 1.0), tilt=st.floats(0.0, 90.0))
def test_deviation_is_the_distance_from_the_segment_and_the_geodesic(direction, side_mm, s, tilt):
    """A pose moved ``side_mm`` perpendicular to the segment and tilted by ``tilt`` about an axis
    perpendicular to the (single-axis) geodesic is that far out."""
    end = START.copy()
    end[:3, 3] += [0.1, 0.0, 0.0]  # along x of the base, no rotation: the geodesic is the start's orientation
    perpendicular = np.array([0.0, direction[1], direction[2]])
    if np.linalg.norm(perpendicular) < 1e-3:
        perpendicular = np.array([0.0, 1.0, 0.0])
    perpendicular /= np.linalg.norm(perpendicular)
    probe = se3.make_pose(START[:3, :3] @ se3.axis_angle_rotation(direction, math.radians(tilt)),
                          START[:3, 3] + [0.1 * s, 0.0, 0.0] + perpendicular * side_mm * 1e-3)
    distance_mm, angle_deg = Envelope(START, end, 30.0, 20.0).deviation(probe)
    assert distance_mm == pytest.approx(side_mm, abs=1e-6)
    assert angle_deg == pytest.approx(tilt, abs=1e-6)
    message = Envelope(START, end, 30.0, 20.0).problem(probe)
    assert (message == "") == (side_mm <= 30.0 and tilt <= 20.0)
    if message:
        assert message.startswith("left the safety envelope") and "30 mm / 20 deg" in message


def test_beyond_the_ends_counts_from_the_nearer_end():
    end = START @ pose([0, 0, 1], 30.0, [0.0, 0.0, 0.0])
    end[:3, 3] += [0.1, 0.0, 0.0]
    envelope = Envelope(START, end, 30.0, 20.0)
    behind = START.copy()
    behind[:3, 3] -= [0.04, 0.0, 0.0]
    assert envelope.deviation(behind)[0] == pytest.approx(40.0)
    overshoot = START @ pose([0, 0, 1], 55.0, [0.0, 0.0, 0.0])  # 25 deg past the end of a 30 deg turn
    overshoot[:3, 3] = end[:3, 3]
    assert envelope.deviation(overshoot)[1] == pytest.approx(25.0, abs=1e-6)


def test_flange_poses_are_judged_by_the_tool_they_carry():
    x_hat = pose([1, 0, 0.3], 40.0, [0.0, 0.05, 0.1])
    tool_T_target = pose([0, 1, 0], 10.0, [0.02, 0.0, 0.0])
    envelope = Envelope.around_goal(START, x_hat, tool_T_target, 30.0, 20.0)
    assert envelope.flange_problem(START) == ""
    assert envelope.flange_problem(law.next_base_T_tcp(START, x_hat, tool_T_target)) == ""
    # A pure rotation of the flange by 20 deg swings the 11 cm tool by about 39 mm.
    swung = START @ pose([1, 0, 0], 20.0, [0, 0, 0])
    assert "left the safety envelope" in envelope.flange_problem(swung)


def test_bad_envelopes_and_absurd_targets():
    for radius, angle in ((0.0, 20.0), (30.0, 0.0), (math.nan, 20.0), (30.0, 200.0)):
        with pytest.raises(SafetyError):
            Envelope(START, START, radius, angle)
    sheared = START.copy()
    sheared[0, 1] = 0.4
    with pytest.raises(SafetyError, match="rigid"):
        Envelope(START, sheared, 30.0, 20.0)
    assert target_distance_problem(pose([0, 0, 1], 0.0, [0.3, 0.4, 0.0]), 2000.0) == ""
    assert "farther than the robot" in target_distance_problem(pose([0, 0, 1], 0.0, [1e300, 0.0, 0.0]), 2000.0)
    far_pose = pose([0, 0, 1], 0.0, [3.0, 0.0, 0.0])
    assert target_distance_problem(far_pose, 2000.0).startswith("target 3000 mm from the tool")
    assert "from the origin of base_drf" in target_distance_problem(pose([0, 0, 1], 0.0, [3.0, 0.0, 0.0]), 2000.0,
                                                                   "the origin of base_drf")


def run_guarded(n_theta_deg: float, seed: int, radius_mm=30.0, angle_deg=20.0, distance_mm=20.0, tilt_deg=5.0):
    """One goal in the simulated cell with the envelope wrapped around its moves as the node
    does; returns the outcome, the envelope and the cell."""
    rng = np.random.default_rng(seed)
    cell = SimulatedCell(seed=seed)
    x_hat = law.inject_calibration_error(cell.tcp_T_tool, n_theta_deg, rng.normal(size=3))
    target = cell.target_near_start(distance_mm, tilt_deg, axis=rng.normal(size=3))
    state = {"true_tool": []}

    def on_iteration(it):
        state["latest"] = it
        state.setdefault("envelope", GoalEnvelope.from_first_measurement(
            it.base_T_tcp, x_hat, it.loc_T_tool, it.tool_T_target, radius_mm, angle_deg))

    def move(base_T_tcp_next):
        problem = (state["envelope"].measured_problem(state["latest"].loc_T_tool)
                   or state["envelope"].flange_problem(base_T_tcp_next))
        if problem:
            raise TargetingAborted(Status.DIVERGED, problem)
        cell.move(base_T_tcp_next)
        state["true_tool"].append(cell.loc_T_tool_true())

    outcome = run_targeting(target, x_hat, LoopConfig(max_iterations=60), cell.measure, move, on_iteration)
    return outcome, state["envelope"], cell, target, state["true_tool"]


def test_the_envelope_lets_converging_goals_through():
    """N^θ up to 40° with targets 20 mm / 5° away (the cell's truth; the worst deviation of
    such goals measured over 5 seeds is 21 mm / 4.6°): all 10 converge, truly within 1 mm."""
    for seed in range(10):
        outcome, envelope, cell, target, true_tool = run_guarded(40.0 if seed % 2 else 20.0, seed)
        assert outcome.status == Status.CONVERGED, outcome.message
        true_mm, _ = cell.true_error(target)
        assert true_mm < 1.0
        for commanded in cell.moves:
            assert envelope.flange_problem(commanded) == ""
        for loc_T_tool in true_tool:  # noise of one frame is microns: well inside
            assert envelope.measured_problem(loc_T_tool) == ""


def test_the_envelope_stops_the_papers_law_beyond_its_limit():
    """At N^θ = 90° the paper's law spirals away (issue 16: DIVERGED 60-100 mm from its start).
    With the envelope it ends DIVERGED "left the safety envelope": no command outside it was
    sent, and the true tool (the cell's truth, which X̂ misplaces) was inside it at every
    measurement but the last, which is at most one clamped correction (50 mm) beyond it."""
    for seed in range(6):
        outcome, envelope, cell, _, true_tool = run_guarded(90.0, seed)
        assert outcome.status == Status.DIVERGED and "left the safety envelope" in outcome.message, outcome.message
        assert all(envelope.flange_problem(commanded) == "" for commanded in cell.moves)
        assert all(envelope.measured_problem(loc_T_tool) == "" for loc_T_tool in true_tool[:-1])
        if true_tool:
            assert envelope.measured.deviation(true_tool[-1])[0] < 30.0 + 50.0


Z = np.array([0.0, 0.0, 1.0])


@settings(max_examples=200, deadline=None, derandomize=True)
@given(roll_deg=st.floats(-180.0, 180.0), tilt_axis=vectors, tilt_deg=st.floats(0.0, 60.0), s=st.floats(0.0, 1.0))
def test_a_free_axis_frees_the_roll_and_bounds_the_axis_direction(roll_deg, tilt_axis, tilt_deg, s):
    """A line goal's envelope (free axis = the guide's z): any roll about the guide is inside; a
    tilt of the guide counts as the angle of its direction from the arc of directions."""
    end = START @ pose([1.0, 0.0, 0.0], 10.0, [0.02, 0.0, 0.0])
    free = Envelope(START, end, 5.0, 3.0, free_axis=Z)
    fixed = Envelope(START, end, 5.0, 3.0)
    on_path = se3.make_pose(START[:3, :3] @ se3.axis_angle_rotation([1.0, 0.0, 0.0], math.radians(10.0 * s)),
                            START[:3, 3] + s * (end[:3, 3] - START[:3, 3]))
    rolled = on_path @ pose(Z, roll_deg, [0.0, 0.0, 0.0])
    assert free.deviation(rolled)[1] == pytest.approx(0.0, abs=1e-6)
    if abs(roll_deg) > 3.5:
        assert fixed.problem(rolled), "without a free axis the roll counts"
    tilted = rolled @ pose(tilt_axis, tilt_deg, [0.0, 0.0, 0.0])
    direction = tilted[:3, :3] @ Z
    arc = [(START[:3, :3] @ se3.axis_angle_rotation([1.0, 0.0, 0.0], math.radians(10.0 * t))) @ Z
           for t in np.linspace(0.0, 1.0, 2001)]
    expected = min(math.degrees(math.acos(min(1.0, float(direction @ u)))) for u in arc)
    assert free.deviation(tilted)[1] == pytest.approx(expected, abs=0.02)


def test_a_line_goals_envelope_lets_a_roll_change_through_and_stops_a_tilt():
    first = pose([0.3, 1.0, 0.0], 40.0, [0.1, 0.2, 0.3])
    envelope = GoalEnvelope.from_first_measurement(START, np.eye(4), first, pose(Z, 0.0, [0.0, 0.0, 0.01]),
                                                   30.0, 20.0, free_axis=Z)
    assert not envelope.measured_problem(first @ pose(Z, 150.0, [0.0, 0.0, 0.005]))
    assert not envelope.flange_problem(START @ pose(Z, -120.0, [0.0, 0.0, 0.005]))
    assert "deg from the straight path" in envelope.flange_problem(START @ pose([1.0, 0.0, 0.0], 25.0, [0.0, 0.0, 0.0]))
    with pytest.raises(SafetyError, match="free axis"):
        Envelope(START, START, 5.0, 3.0, free_axis=np.zeros(3))
