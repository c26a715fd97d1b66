"""The registration and the surgeon's error in a bag (targeting_bag.registration_view): a synthetic
plan run whose registrations have known errors, so the true TRE and the true total target error
are known in closed form; the FWM 1998 prediction recomputed here from its formula; the terminal
table, --json and the report; bags without a registration or without its truth (ROS-free)."""

import dataclasses
import json

import numpy as np
import pytest

from targeting_bag import analyse_cli, analysis, bagfile, synthetic
from targeting_bag import synthetic_plan as sp
from targeting_bag.registration_view import LineGoal, Registration, registration_view
from targeting_core import contract, se3

FLE_MM = 0.3


def _apply(a_T_b, points):
    return np.asarray(points, dtype=float) @ a_T_b[:3, :3].T + a_T_b[:3, 3]


def _mm(pose_m):
    out = np.array(pose_m, dtype=float)
    out[:3, 3] *= 1e3
    return out


def fwm_rms_tre_mm(fiducials_mm, fle_mm, point_mm):
    """Fitzpatrick, West & Maurer 1998, eq. (46): <TRE²> = (FLE²/N)(1 + 1/3 Σ_k d_k²/f_k²), with d_k
    the distance of the point from principal axis k of the fiducials and f_k their RMS distance
    from it (written out axis by axis, independently of the package's code)."""
    fiducials = np.asarray(fiducials_mm, dtype=float)
    centroid = fiducials.mean(axis=0)
    _, _, axes = np.linalg.svd(fiducials - centroid)        # rows: the principal axes
    total = 0.0
    for axis in axes:
        def off_axis(v, axis=axis):
            v = np.atleast_2d(v) - centroid
            return np.linalg.norm(v - np.outer(v @ axis, axis), axis=1)
        total += off_axis(point_mm)[0] ** 2 / np.mean(off_axis(fiducials) ** 2)
    return float(np.sqrt(fle_mm ** 2 / len(fiducials) * (1.0 + total / 3.0)))


@dataclasses.dataclass
class PlanRun:
    bag: object
    scene: object
    truth: synthetic.Truth
    deltas: list            # image_T_image of each registration's error (mm): est = true @ delta
    ests_m: list
    fiducials: dict
    patient_mm: dict
    specs: list
    goals: list


def _delta_mm(axis, angle_deg, shift_mm):
    return se3.make_pose(se3.axis_angle_rotation(axis, np.radians(angle_deg)), shift_mm)


@pytest.fixture(scope="module")
def plan_run(tmp_path_factory):
    """A registration at 1 s whose error is a pure 0.5 mm shift along image x, one goal on it, a
    second registration at 5 s turned by 0.3 deg and shifted, and two goals on that one."""
    folder = tmp_path_factory.mktemp("plan")
    truth = sp.plan_truth()
    ts = bagfile.make_typestore()
    rng = np.random.default_rng(11)
    fiducials = sp.head_fiducials_mm(truth)
    patient_mm = {n: _apply(_mm(truth.patient_T_image), p) + rng.normal(scale=0.15, size=3)
                  for n, p in fiducials.items()}
    deltas = [_delta_mm([1, 0, 0], 0.0, [0.5, 0.0, 0.0]), _delta_mm([0.3, -1.0, 0.4], 0.3, [0.2, -0.3, 0.1])]
    ests = [truth.patient_T_image @ se3.make_pose(d[:3, :3], d[:3, 3] * 1e-3) for d in deltas]
    c = sp.head_center_image_mm(truth)
    specs = [sp.TrajectorySpec("L-AMY", tuple(c + [70.0, 20.0, 50.0]), tuple(c + [15.0, 5.0, -10.0])),
             sp.TrajectorySpec("R-HIP", tuple(c + [-60.0, 30.0, 55.0]), tuple(c + [-20.0, 10.0, -5.0]),
                               lateral_offset_mm=0.25, target_error_bound_mm=0.35),
             sp.TrajectorySpec("R-INS", tuple(c + [-30.0, -60.0, 60.0]), tuple(c + [-5.0, -20.0, 5.0]),
                               tilt_deg=0.2, target_error_bound_mm=0.5)]
    first, goals_a = sp.simulate_plan_run(specs[:1], truth, ests[0], start_s=2.0, typestore=ts)
    rest, goals_b = sp.simulate_plan_run(specs[1:], truth, ests[1], start_s=6.0, typestore=ts)
    messages = first + rest + [
        (contract.REGISTRATION_RESULT, 1.0, sp.registration_message(ts, 1.0, ests[0], fiducials, patient_mm, FLE_MM)),
        (contract.REGISTRATION_RESULT, 5.0, sp.registration_message(ts, 5.0, ests[1], fiducials, patient_mm, FLE_MM,
                                                                    outlier="F3"))]
    synthetic.write_bag(folder / "bag", sorted(messages, key=lambda m: m[1]), typestore=ts)
    scene = folder / "scene.yaml"
    scene.write_text(truth.scene_yaml())
    return PlanRun(folder / "bag", scene, truth, deltas, ests, fiducials, patient_mm, specs, goals_a + goals_b)


@pytest.fixture(scope="module")
def view(plan_run):
    return analysis.analyse_bag(plan_run.bag, analysis.load_scene_truth(plan_run.scene)).registration


def test_each_goal_uses_the_registration_in_force_and_its_target_in_image(plan_run, view):
    assert view is not None and view.note == ""
    assert [t.trajectory for t in view.trajectories] == ["L-AMY", "R-HIP", "R-INS"]
    assert [t.registration for t in view.trajectories] == [0, 1, 1]
    assert [t.goal_id for t in view.trajectories] == [g.goal_id for g in plan_run.goals]
    for found, spec in zip(view.trajectories, plan_run.specs, strict=True):
        # target_patient = est @ target_image, so inv(est) brings back the planned image point
        np.testing.assert_allclose(found.target_image_mm, spec.target_image_mm, atol=1e-6)


def test_true_tre_and_true_total_error_are_the_known_ones(plan_run, view):
    shift = view.trajectories[0]
    # A pure shift δ of the image space: the true TRE is |δ| everywhere, and with the guide on the
    # line planned through the estimate, the true target lies |δ across the line| from the axis.
    assert shift.true_tre_mm == pytest.approx(0.5, abs=1e-9)
    spec = plan_run.specs[0]
    u = np.subtract(spec.target_image_mm, spec.entry_image_mm)
    u /= np.linalg.norm(u)
    delta = np.array([0.5, 0.0, 0.0])
    assert shift.true_total_target_error_mm == pytest.approx(np.linalg.norm(delta - (delta @ u) * u), abs=1e-6)
    true_mm = _mm(plan_run.truth.patient_T_image)
    for found, spec, goal in zip(view.trajectories[1:], plan_run.specs[1:], plan_run.goals[1:], strict=True):
        t = np.asarray(spec.target_image_mm)
        assert found.true_tre_mm == pytest.approx(np.linalg.norm(_apply(plan_run.deltas[1], t) - t), abs=1e-6)
        p = _apply(true_mm, t)                       # the true target, patient_drf [mm]
        tip = _mm(goal.patient_T_tip_true)
        off = p - tip[:3, 3]
        expected = np.linalg.norm(off - (off @ tip[:3, 2]) * tip[:3, 2])
        assert found.true_total_target_error_mm == pytest.approx(expected, abs=1e-6)
        assert found.within_bound == (found.true_total_target_error_mm <= found.total_target_error_bound_mm)
    # the lateral offset of R-HIP's guide adds to its registration error: its total exceeds its TRE across
    assert view.trajectories[1].true_total_target_error_mm > 0.1


def test_predicted_tre_and_the_bounds(plan_run, view):
    image = np.array(list(plan_run.fiducials.values()))
    for found, spec in zip(view.trajectories, plan_run.specs, strict=True):
        assert found.predicted_tre_mm == pytest.approx(fwm_rms_tre_mm(image, FLE_MM, spec.target_image_mm), rel=1e-9)
        # a 3-D Gaussian's 95 % norm quantile lies between its RMS and sqrt(chi2_3(0.95)) = 2.80 times its
        # largest standard deviation (at most the RMS)
        assert found.predicted_tre_mm < found.tre_bound_mm < 2.8 * found.predicted_tre_mm
        assert found.confidence == pytest.approx(synthetic.CONFIDENCE)
        assert found.target_error_bound_mm == spec.target_error_bound_mm
        a, b = found.target_error_bound_mm, found.lateral_tre_bound_mm
        assert max(a, b) < found.total_target_error_bound_mm <= a + b


def test_registration_figures_residuals_and_true_tre_at_fiducials_and_head_centre(plan_run, view):
    first, second = view.registrations
    assert (first.index, second.index, first.outlier, second.outlier) == (0, 1, "", "F3")
    image = np.array(list(plan_run.fiducials.values()))
    patient = np.array(list(plan_run.patient_mm.values()))
    est_mm = _mm(plan_run.ests_m[1])
    residuals = np.linalg.norm(_apply(est_mm, image) - patient, axis=1)
    assert list(second.residuals_mm) == list(plan_run.fiducials)
    assert list(second.residuals_mm.values()) == pytest.approx(residuals, abs=1e-9)
    assert second.fre_mm == pytest.approx(np.sqrt(np.mean(residuals ** 2)))
    assert second.fle_mm == FLE_MM
    np.testing.assert_allclose(second.patient_T_image, est_mm, atol=1e-9)
    for fid, point in zip(second.fiducials, image, strict=True):
        assert fid.true_tre_mm == pytest.approx(np.linalg.norm(_apply(plan_run.deltas[1], point) - point), abs=1e-6)
        assert fid.predicted_tre_mm == pytest.approx(fwm_rms_tre_mm(image, FLE_MM, point), rel=1e-9)
    centre = _apply(se3.inverse(est_mm), plan_run.truth.head_center_m * 1e3)
    assert second.true_tre_head_center_mm == pytest.approx(
        np.linalg.norm(_apply(plan_run.deltas[1], centre) - centre), abs=1e-6)
    assert first.true_tre_head_center_mm == pytest.approx(0.5, abs=1e-9)
    assert second.predicted_tre_head_center_mm == pytest.approx(fwm_rms_tre_mm(image, FLE_MM, centre), rel=1e-9)


def test_terminal_table_json_and_report(plan_run, view, tmp_path, capsys):
    out = tmp_path / "report"
    assert analyse_cli.main([str(plan_run.bag), "--out", str(out), "--scene", str(plan_run.scene)]) == 0
    printed = capsys.readouterr().out
    assert "registration 2 (4.0 s): FRE" in printed and "outlier F3" in printed
    row = next(line for line in printed.splitlines() if line.split()[:2] == ["R-HIP", "G2"])
    hip = view.trajectories[1]
    assert row.split()[3:9] == [f"{v:.3f}" for v in (hip.predicted_tre_mm, hip.tre_bound_mm, hip.true_tre_mm,
                                                      hip.target_error_bound_mm, hip.total_target_error_bound_mm,
                                                      hip.true_total_target_error_mm)]
    within = sum(t.within_bound for t in view.trajectories)
    assert f"true total target error within its bound: {within}/3 line goals" in printed

    data = json.loads((out / "analysis.json").read_text())["registration"]
    names = {"predicted_tre_mm", "total_target_error_bound_mm", "true_tre_mm", "true_total_target_error_mm"}
    assert all(names <= set(t) for t in data["trajectories"])
    assert data["trajectories"][1]["true_total_target_error_mm"] == pytest.approx(hip.true_total_target_error_mm)
    assert data["registrations"][1]["residuals_mm"]["F3"] == pytest.approx(view.registrations[1].residuals_mm["F3"])
    assert np.allclose(data["registrations"][0]["patient_T_image"], _mm(plan_run.ests_m[0]))

    page = (out / "report.html").read_text()
    assert "<h2>Registration</h2>" in page and "<h3>The surgeon's error at each target</h3>" in page
    assert "<td>R-INS</td><td>G3</td>" in page and page.count("<td>F3</td>") == 2
    assert "alt='registration'" in page and (out / "registration.png").stat().st_size > 10_000
    assert capsys.readouterr().out == ""
    assert analyse_cli.main([str(plan_run.bag), "--json", "--no-report", "--scene", str(plan_run.scene)]) == 0
    assert json.loads(capsys.readouterr().out)["registration"] == data


def test_without_the_true_registration_the_true_values_are_left_out(plan_run, tmp_path):
    truth = dataclasses.replace(plan_run.truth, patient_T_image=None)
    scene = tmp_path / "scene.yaml"
    scene.write_text(truth.scene_yaml())
    found = analysis.analyse_bag(plan_run.bag, analysis.load_scene_truth(scene)).registration
    assert found.note == f"true TRE not computed: the scene {scene} has no frames.patient_T_image"
    assert all(t.true_tre_mm is None and t.true_total_target_error_mm is None and t.within_bound is None
               for t in found.trajectories)
    assert all(t.predicted_tre_mm > 0.0 and t.total_target_error_bound_mm > 0.0 for t in found.trajectories)
    assert found.registrations[0].true_tre_head_center_mm is None
    assert found.registrations[0].predicted_tre_head_center_mm > 0.0
    no_scene = analysis.analyse_bag(plan_run.bag, None, scene_note="no scene file").registration
    assert no_scene.note == "true TRE not computed: no scene file"
    assert no_scene.registrations[0].predicted_tre_head_center_mm is None


def test_no_registration_in_the_bag_no_section(plan_run, tmp_path, capsys):
    truth = plan_run.truth
    messages, _ = sp.simulate_plan_run(plan_run.specs, truth, truth.patient_T_image)
    synthetic.write_bag(tmp_path / "bag", messages)
    pose_run, _, _ = synthetic.simulate_run([synthetic.GoalSpec(0.0)])
    synthetic.write_bag(tmp_path / "pose", pose_run)
    for bag, scene in ((tmp_path / "bag", plan_run.scene), (tmp_path / "pose", None)):
        result = analysis.analyse_bag(bag, analysis.load_scene_truth(scene) if scene else None)
        assert result.registration is None
    out = tmp_path / "out"
    assert analyse_cli.main([str(tmp_path / "bag"), "--out", str(out), "--scene", str(plan_run.scene)]) == 0
    printed = capsys.readouterr().out
    assert "FRE" not in printed and "surgeon" not in printed and "plan: 3 trajectories" in printed
    assert "<h2>Registration</h2>" not in (out / "report.html").read_text()
    assert not (out / "registration.png").exists()
    assert json.loads((out / "analysis.json").read_text())["registration"] is None


def test_goals_before_any_registration_and_a_registration_the_model_refuses():
    est = np.eye(4)
    good = Registration(5.0, est, ("A", "B", "C", "D"), np.array([[0, 0, 0], [60, 0, 0], [0, 60, 0], [0, 0, 60.0]]),
                        np.zeros((4, 3)), np.zeros(4), 0.2, 0.3, 0.3)
    collinear = dataclasses.replace(good, time_s=1.0, names=("A", "B", "C"),
                                    image_mm=np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0.0]]))
    goal = LineGoal(4, "g" * 32, "T", contract.Status.CONVERGED.name, contract.PATIENT_DRF, 3.0,
                    np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, 0.03]), 0.4, 0.95)
    no_line = dataclasses.replace(goal, index=5, end_s=8.0, entry_m=goal.target_m)   # entry = target
    view = registration_view([good, collinear], [goal, dataclasses.replace(goal, end_s=6.0),
                                                 dataclasses.replace(goal, frame=contract.LOCALIZER, end_s=7.0),
                                                 no_line])
    assert [r.time_s for r in view.registrations] == [5.0]
    assert [t.registration for t in view.trajectories] == [1] and view.trajectories[0].goal == 4
    assert view.note.startswith("registration 1 at 1.0 s not used: ") and "collinear" in view.note
    assert "1 line goal(s) ended before any registration" in view.note
    assert f"1 line goal(s) not in {contract.PATIENT_DRF}: no registration error" in view.note
    assert "line goal G6 (T) not assessed: axis: expected finite non-zero" in view.note
    assert registration_view([], [goal]) is None
    # A goal that failed before measuring has no targeting bound and no confidence: no total bound
    failed = registration_view([good], [dataclasses.replace(goal, end_s=6.0, target_error_bound_mm=0.0,
                                                            confidence=None)]).trajectories[0]
    assert failed.total_target_error_bound_mm is None and failed.confidence == contract.CONFIDENCE
    assert failed.lateral_tre_bound_mm > 0.0 and failed.within_bound is None



def test_the_scene_truth_has_the_true_registration_and_the_head(plan_run):
    from tracker_sim.scene import load_scene

    scene = load_scene()
    default = analysis.load_scene_truth(None)
    assert scene.patient_T_image is not None and scene.phantom is not None
    np.testing.assert_array_equal(default.patient_T_image, scene.patient_T_image)
    np.testing.assert_array_equal(default.head_center_m, scene.phantom.center)
    frames_only = analysis.load_scene_truth(plan_run.scene)  # a file of frames only
    np.testing.assert_allclose(frames_only.patient_T_image, plan_run.truth.patient_T_image, atol=1e-12)
    np.testing.assert_allclose(frames_only.head_center_m, plan_run.truth.head_center_m, atol=1e-12)
    np.testing.assert_allclose(frames_only.frame_T_loc[contract.PATIENT_DRF],
                               se3.inverse(plan_run.truth.loc_T_patient), atol=1e-12)
