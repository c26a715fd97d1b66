"""Unit tests of the line geometry, the line errors and their bounds, the roll choice, the
visibility margin and the tool definition file (targeting_core.line)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import binom

from targeting_core import line as ln
from targeting_core import se3

finite = st.floats(-0.3, 0.3, allow_nan=False)
point = st.tuples(finite, finite, finite).map(np.array)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


def _line(entry=(0.0, 0.0, 0.1), target=(0.02, 0.01, 0.03), standoff=0.01):
    return ln.Line(np.array(entry), np.array(target), standoff)


@st.composite
def lines(draw):
    entry, target = draw(point), draw(point)
    if np.linalg.norm(target - entry) < 0.01:
        target = entry + np.array([0.0, 0.0, 0.05])
    return ln.Line(entry, target, draw(st.floats(0.0, 0.05)))


def _about_own_z(frame_T_tip, roll):
    return frame_T_tip @ se3.make_pose(se3.axis_angle_rotation([0, 0, 1], roll))


# ----------------------------------------------------------------------------------- the line


def test_line_properties():
    line = ln.Line([0.0, 0.0, 0.1], [0.0, 0.0, 0.04], 0.01)
    np.testing.assert_allclose(line.direction, [0, 0, -1])
    assert line.depth_m == pytest.approx(0.06)
    np.testing.assert_allclose(line.tip_position, [0, 0, 0.11])


@pytest.mark.parametrize("entry, target, standoff, words", [
    ([0, 0, math.nan], [0, 0, 0], 0.0, "entry contains NaN"),
    ([0, 0, 0], [0, math.inf, 0], 0.0, "target contains NaN"),
    ([0, 0, 0.1], [0, 0, 0.1], 0.0, "coincide"),
    ([0, 0, 0.1], [0, 0, 0.0], -0.001, "standoff"),
    ([0, 0], [0, 0, 0.0], 0.0, "3 coordinates"),
])
def test_validate_refuses(entry, target, standoff, words):
    with pytest.raises(ln.LineError, match=words):
        ln.Line(entry, target, standoff).validate()


@given(lines(), angle)
@settings(max_examples=200, deadline=None)
def test_tip_pose_on_line_and_roll_round_trip(line, roll):
    frame_T_tip = ln.tip_pose_on_line(line, roll)
    assert se3.is_rigid(frame_T_tip)
    np.testing.assert_allclose(frame_T_tip[:3, 2], line.direction, atol=1e-12)
    np.testing.assert_allclose(frame_T_tip[:3, 3], line.tip_position, atol=1e-12)
    back = ln.roll_of(frame_T_tip, line)
    assert math.isclose(math.remainder(back - roll, 2 * math.pi), 0.0, abs_tol=1e-9)
    errors = ln.line_errors(frame_T_tip, line)
    assert max(errors.entry_mm, errors.target_mm, abs(errors.depth_mm)) < 1e-9
    assert errors.angle_deg < 1e-6


@given(lines(), angle, st.tuples(finite, finite, finite), angle)
@settings(max_examples=100, deadline=None)
def test_roll_is_about_the_line_with_a_reference_frame(line, roll, rotvec, extra):
    frame_T_reference = se3.make_pose(se3.so3_exp(np.array(rotvec) * 10))
    zero = ln.tip_pose_on_line(line, 0.0, frame_T_reference)
    turned = ln.tip_pose_on_line(line, roll, frame_T_reference)
    np.testing.assert_allclose(turned, _about_own_z(zero, roll), atol=1e-12)
    assert math.isclose(math.remainder(ln.roll_of(_about_own_z(turned, extra), line, frame_T_reference)
                                       - roll - extra, 2 * math.pi), 0.0, abs_tol=1e-9)


@given(lines(), angle, st.tuples(finite, finite, finite), st.tuples(finite, finite, finite), angle)
@settings(max_examples=200, deadline=None)
def test_errors_are_invariant_to_roll(line, roll, offset, rotvec, turn):
    frame_T_tip = (se3.translation_pose(np.array(offset) * 0.05) @ ln.tip_pose_on_line(line, roll)
                   @ se3.make_pose(se3.so3_exp(np.array(rotvec) * 0.2)))
    a, b = ln.line_errors(frame_T_tip, line), ln.line_errors(_about_own_z(frame_T_tip, turn), line)
    np.testing.assert_allclose([a.entry_mm, a.target_mm, a.angle_deg, a.depth_mm],
                               [b.entry_mm, b.target_mm, b.angle_deg, b.depth_mm], atol=1e-8)


def test_errors_of_known_displacements():
    line = ln.Line([0.0, 0.0, 0.0], [0.0, 0.0, -0.06], 0.01)
    on_line = ln.tip_pose_on_line(line, 0.3)
    side = se3.translation_pose([0.0005, 0.0, 0.0]) @ on_line
    errors = ln.line_errors(side, line)
    assert errors.entry_mm == pytest.approx(0.5) and errors.target_mm == pytest.approx(0.5)
    assert errors.angle_deg == pytest.approx(0.0, abs=1e-9) and errors.depth_mm == pytest.approx(0.0, abs=1e-9)
    deeper = se3.translation_pose([0.0, 0.0, -0.002]) @ on_line
    assert ln.line_errors(deeper, line).depth_mm == pytest.approx(2.0)
    assert ln.line_errors(deeper, line).entry_mm == pytest.approx(0.0, abs=1e-9)
    theta = math.radians(1.0)
    tilted = on_line @ se3.make_pose(se3.axis_angle_rotation([1, 0, 0], theta))  # about the tip
    errors = ln.line_errors(tilted, line)
    assert errors.angle_deg == pytest.approx(1.0)
    assert errors.entry_mm == pytest.approx(10.0 * math.sin(theta), rel=1e-9)
    assert errors.target_mm == pytest.approx(70.0 * math.sin(theta), rel=1e-9)


# ---------------------------------------------------------------------------------- the bounds


def test_bounds_monte_carlo_cover_the_truth():
    """Each bound at alpha = 0.01 over 2000 trials of random tip poses near the line. The upper
    bounds (the claim the loop makes) miss the truth about ≤ 20 times each (fewer: they are
    conservative); the test fails when a count exceeds the binomial's 1 - 1e-7 quantile at alpha
    (false failure rate below 1e-6 over the four counts if the bounds hold). The lower bounds are
    the same flat-prior quantiles, which for truths within σ of zero miss more often than alpha
    (docstring of LineErrorBounds): they are held to 5 alpha. Bounds so loose that they say
    nothing fail too."""
    rng = np.random.default_rng(15)
    line = ln.Line([0.02, -0.01, 0.08], [0.0, 0.01, 0.02], 0.01)
    sigma_v, sigma_w = 0.15e-3, math.radians(0.04)
    cov = np.diag([sigma_v ** 2, (0.7 * sigma_v) ** 2, (0.5 * sigma_v) ** 2,
                   sigma_w ** 2, (0.6 * sigma_w) ** 2, (0.8 * sigma_w) ** 2])
    chol = np.linalg.cholesky(cov)
    alpha, trials = 0.01, 2000
    misses = np.zeros((4, 2), dtype=int)
    widths = []
    for _ in range(trials):
        true_T_tip = (ln.tip_pose_on_line(line, rng.uniform(-math.pi, math.pi))
                      @ se3.se3_exp(np.concatenate([rng.normal(0, 0.3e-3, 3), rng.normal(0, 1e-3, 3)])))
        measured = true_T_tip @ se3.se3_exp(chol @ rng.standard_normal(6))
        truth = ln.line_errors(true_T_tip, line)
        bounds = ln.line_error_bounds(measured, cov, line, alpha)
        for k, (value, lo, hi) in enumerate([
                (truth.entry_mm, bounds.entry_lower_mm, bounds.entry_upper_mm),
                (truth.target_mm, bounds.target_lower_mm, bounds.target_upper_mm),
                (truth.angle_deg, bounds.angle_lower_deg, bounds.angle_upper_deg),
                (abs(truth.depth_mm), bounds.depth_lower_mm, bounds.depth_upper_mm)]):
            misses[k] += [value < lo, value > hi]
        widths.append(bounds.entry_upper_mm - truth.entry_mm)
    assert misses[:, 1].max() <= binom.ppf(1 - 1e-7, trials, alpha), misses
    assert misses[:, 0].max() <= binom.ppf(1 - 1e-7, trials, 5 * alpha), misses
    assert np.median(widths) < 5 * sigma_v * 1e3


def test_bounds_zero_covariance_are_the_errors():
    line = _line(target=(0.0, 0.0, 0.03))
    frame_T_tip = se3.translation_pose([0.0003, 0.0, 0.0]) @ ln.tip_pose_on_line(line, 0.0)
    bounds = ln.line_error_bounds(frame_T_tip, np.zeros((6, 6)), line, 0.01)
    assert bounds.entry_upper_mm == pytest.approx(bounds.errors.entry_mm) == pytest.approx(0.3)
    assert bounds.within(0.8, 0.05, 2.0) and not bounds.outside(0.8, 0.05, 2.0)
    assert bounds.outside(0.2, 0.05, 2.0)


@pytest.mark.parametrize("cov, alpha, words", [
    (np.full((6, 6), math.nan), 0.01, "finite 6x6"), (np.eye(3), 0.01, "finite 6x6"),
    (np.eye(6) * 1e-8, 0.0, "alpha"), (np.eye(6) * 1e-8, 0.7, "alpha")])
def test_bounds_refuse_bad_input(cov, alpha, words):
    with pytest.raises(ln.LineError, match=words):
        ln.line_error_bounds(np.eye(4), cov, _line(), alpha)


# ------------------------------------------------------------------------- roll and visibility


def test_visibility_margin():
    facing = se3.make_pose(se3.axis_angle_rotation([1, 0, 0], math.pi), [0.0, 0.0, 2.0])  # normal -> camera
    assert ln.visibility_margin_deg(facing, [0, 0, 1], cone_deg=42.0) == pytest.approx(42.0)
    tilted = facing @ se3.make_pose(se3.axis_angle_rotation([0, 1, 0], math.radians(30)))
    assert ln.visibility_margin_deg(tilted, [0, 0, 1], cone_deg=42.0) == pytest.approx(12.0)
    volume = ln.ViewVolume(1.5, 6.0, 25.0, 20.0)
    assert ln.visibility_margin_deg(facing, [0, 0, 1], volume=volume) == pytest.approx(20.0)
    aside = se3.translation_pose([2.0 * math.tan(math.radians(20.0)), 0.0, 0.0]) @ facing
    assert ln.visibility_margin_deg(aside, [0, 0, 1], volume=volume) == pytest.approx(5.0, abs=1e-9)
    near = se3.translation_pose([0.0, 0.0, -1.0]) @ facing
    assert ln.visibility_margin_deg(near, [0, 0, 1], volume=volume) == -90.0


def test_choose_roll_keeps_the_tool_in_view_where_a_fixed_roll_loses_it():
    """A line across the view at 2 m with the default tool: some rolls turn the DRF away
    (negative margin), the choice finds the best one, which is in view."""
    tool = ln.load_tool_definition()
    line = ln.Line([0.0, 0.05, 2.0], [0.0, 0.12, 2.0], 0.01)
    tip_T_tool = se3.inverse(tool.tool_T_tip)

    def margin(loc_T_tip):
        return ln.visibility_margin_deg(loc_T_tip @ tip_T_tool, tool.drf_normal, cone_deg=42.0)

    candidates = ln.roll_candidates(36)
    margins = [margin(ln.tip_pose_on_line(line, r)) for r in candidates]
    roll, best = ln.choose_roll(line, candidates, margin)
    assert min(margins) < 0.0 < best == pytest.approx(max(margins))
    assert roll == pytest.approx(candidates[int(np.argmax(margins))])
    assert margin(ln.tip_pose_on_line(line, roll)) == pytest.approx(best)


def test_choose_roll_skips_infeasible_and_raises_when_none():
    line = _line()
    roll, score = ln.choose_roll(line, [0.0, 1.0, 2.0],
                                 lambda t: None if ln.roll_of(t, line) < 1.5 else 1.0)
    assert (roll, score) == (2.0, 1.0)
    with pytest.raises(ln.LineError, match="no roll"):
        ln.choose_roll(line, [0.0, 1.0], lambda t: None)
    with pytest.raises(ln.LineError):
        ln.roll_candidates(0)


# ---------------------------------------------------------------------------- tool definition


def test_default_tool_definition():
    tool = ln.load_tool_definition()
    assert se3.is_rigid(tool.tool_T_tip)
    np.testing.assert_allclose(np.linalg.norm(tool.drf_normal), 1.0)
    again = ln.tool_definition_from_dict({"tool_T_tip": tool.tool_T_tip_xyz_quat,
                                          "drf_normal": tool.drf_normal.tolist()})
    np.testing.assert_allclose(again.tool_T_tip, tool.tool_T_tip, atol=1e-12)


@pytest.mark.parametrize("data, words", [
    ([], "mapping"), ({"drf_normal": [0, 0, 1]}, "missing 'tool_T_tip'"),
    ({"tool_T_tip": [0] * 7, "drf_normal": [0, 0, 1]}, "quaternion"),
    ({"tool_T_tip": [0, 0, 0, 0, 0, 0, 1], "drf_normal": [0, 0, 2]}, "unit"),
    ({"tool_T_tip": [0, 0, 0, 0, 0, 1], "drf_normal": [0, 0, 1]}, "7 finite"),
    ({"tool_T_tip": [0, 0, 0, 0, 0, 0, 1], "drf_normal": [0, 0, 1], "x": 1}, "unknown"),
])
def test_bad_tool_definitions(data, words):
    with pytest.raises(ln.LineError, match=words):
        ln.tool_definition_from_dict(data)


def test_tool_file_errors_are_line_errors(tmp_path):
    """Reading is targeting_core.share_files' (tested there); here: its errors are LineErrors."""
    with pytest.raises(ln.LineError, match=f"cannot read tool file {tmp_path / 'missing.yaml'}: "):
        ln.load_tool_definition(tmp_path / "missing.yaml")
    (tmp_path / "list.yaml").write_text("[1, 2]\n")
    with pytest.raises(ln.LineError, match="tool file .*list.yaml must be a mapping"):
        ln.load_tool_definition(tmp_path / "list.yaml")


@pytest.mark.parametrize("data", [
    {"tool_T_tip": ["x" * 10**6] * 7, "drf_normal": [0, 0, 1]},
    {"tool_T_tip": [0, 0, 0, 0, 0, 0, 1], "drf_normal": [0.5] * 10**6},
    {"tool_T_tip": [0, 0, 0, 0, 0, 0, 1], "drf_normal": [0, 0, 1], **{k: 1 for k in range(10**5)}, "x": 2},
])
def test_tool_errors_quote_values_short(data):
    """A huge value (or many unknown keys of mixed types) is quoted in a short one-line message."""
    with pytest.raises(ln.LineError) as raised:
        ln.tool_definition_from_dict(data, "tool.yaml")
    assert len(str(raised.value)) < 400 and "\n" not in str(raised.value)
