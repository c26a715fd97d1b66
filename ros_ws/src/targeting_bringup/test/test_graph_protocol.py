"""Unit tests of the graph experiment's protocol and aggregation (ROS-free, fast):
targeting_bringup.graph_protocol and graph_report on synthetic runs."""

from __future__ import annotations

import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from targeting_bringup import graph_protocol as gp
from targeting_bringup import graph_report, sweep_main
from targeting_core import contract, se3
from targeting_study import perturbations as pert


def _args(*extra: str):
    return sweep_main.build_parser().parse_args(["--graph", *extra])


# --------------------------------------------------------------------------- the grid

def test_overrides_are_sorted_deduplicated_and_drop_the_nominal_zero():
    protocol = gp.protocol_from_args(_args("--n-theta", "40", "0", "40", "--theta-values", "0", "30", "12",
                                           "--d-values", "150", "--parameters", "T_theta", "B0_d",
                                           "--repeats", "4"))
    assert protocol.n_theta_deg == (0.0, 40.0)
    assert protocol.values == {"T_theta": (12.0, 30.0), "B0_d": (150.0,)}
    assert protocol.repeats == 4 and not protocol.quick
    assert protocol.to_dict()["table2_experiment_steps"]["N_theta"] == pert.TABLE2["N_theta"].experiment_step


@pytest.mark.parametrize("extra, message", [
    (("--n-theta", "-10"), "finite and >= 0"),
    (("--d-values", "nan"), "finite and >= 0"),
    (("--settle-samples", "0"), "settle-samples"),
    (("--repeats", "0"), "repeats"),
])
def test_bad_grids_are_refused(extra, message):
    with pytest.raises(ValueError, match=message):
        gp.protocol_from_args(_args(*extra))


def test_graph_options_and_their_defaults():
    args = _args()
    assert args.graph and not sweep_main.build_parser().parse_args([]).graph
    assert (args.time_scale, args.frame_rate, args.settle_samples, args.goal_timeout) == (
        gp.DEFAULT_TIME_SCALE, gp.DEFAULT_FRAME_RATE_HZ, gp.DEFAULT_SETTLE_SAMPLES, gp.DEFAULT_GOAL_TIMEOUT_S)
    assert args.calibration == "truth" and not args.node_limits and not args.record_all
    # the law's defaults are the contract's
    assert (args.tol_mm, args.tol_deg, args.max_iter, args.gain) == (
        contract.TOLERANCE_MM, contract.TOLERANCE_DEG, contract.MAX_ITERATIONS, contract.GAIN)


def test_graph_is_exclusive_with_the_batch_modes(capsys):
    for mode in (["--paper"], ["--grid", "B0_theta", "T_d"]):
        with pytest.raises(SystemExit) as exc:
            sweep_main.main(["--graph", *mode])
        assert exc.value.code == 2
        assert "--graph" in capsys.readouterr().err


def test_the_sweep_entry_point_needs_no_ros_without_graph():
    code = ("import sys, targeting_bringup.sweep_main as m; m.build_parser(); "
            "print(sorted(k for k in ('rclpy', 'targeting_bringup.graph_runner') if k in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


# --------------------------------------------------------------------------- node settings

def test_node_parameters_seed_each_repeat_and_lift_the_clamps():
    args = _args("--seed", "2", "--time-scale", "0.05", "--settle-samples", "12")
    first, second = gp.node_parameters(args, 0), gp.node_parameters(args, 1)
    assert first["tracker_sim"]["seed"] == 2001 and second["tracker_sim"]["seed"] == 2002
    assert first["lwr_sim"] == {"time_scale": 0.05, "repeatability_seed": 2011}
    assert first["targeting"]["settle_samples"] == 12
    assert first["targeting"]["max_correction_deg"] == 180.0      # the paper's law, unclamped
    assert "max_correction_deg" not in gp.node_parameters(_args("--node-limits"), 0)["targeting"]
    assert first["recorder"]["topics"] == list(gp.ANALYSIS_TOPICS)
    assert "topics" not in gp.node_parameters(_args("--record-all"), 0)["recorder"]
    assert set(first) <= set(contract.NODES)


def test_the_recorded_topics_are_graph_topics_the_analysis_reads():
    assert set(gp.ANALYSIS_TOPICS) <= set(contract.TOPICS_BY_NAME)
    for topic in (contract.TARGETING_ITERATION, contract.TARGETING_RESULT, contract.LWR_GROUND_TRUTH_TCP_POSE,
                  contract.CALIBRATION_HAND_EYE):
        assert topic in gp.ANALYSIS_TOPICS
    assert contract.TRACKER_TOOL_POSE not in gp.ANALYSIS_TOPICS   # the 400 Hz streams only with --record-all


def test_status_classes_are_contract_statuses():
    names = set(contract.Status.__members__)
    assert gp.CONVERGED == "CONVERGED"
    assert set(gp.CONVERGENCE_FAILURES) | set(gp.GEOMETRY_FAILURES) <= names - {gp.CONVERGED}
    assert not set(gp.CONVERGENCE_FAILURES) & set(gp.GEOMETRY_FAILURES)


# --------------------------------------------------------------------------- geometry

def test_graph_study_rolls_both_poses_about_the_flange_axis_only():
    study = pert.SCENE_STUDY
    ready = se3.make_pose(se3.axis_angle_rotation([1.0, 0.0, 0.0], np.pi)
                          @ se3.axis_angle_rotation([0.0, 0.0, 1.0], np.radians(70.0)), [0.5, 0.0, 0.45])
    rolled = gp.graph_study(study, ready)
    assert rolled.name == study.name + "+ready-roll"
    assert np.allclose(rolled.base_T_tcp0[:3, :3], ready[:3, :3], atol=1e-9)
    for before, after in ((study.base_T_tcp0, rolled.base_T_tcp0), (study.loc_T_target, rolled.loc_T_target)):
        assert np.allclose(after[:3, 3], before[:3, 3])                 # positions unchanged
        roll = se3.inverse(before) @ after
        assert np.allclose(roll[:3, 2], [0.0, 0.0, 1.0], atol=1e-9)     # a rotation about the flange z
        assert se3.rotation_angle_deg(roll) == pytest.approx(70.0)
    assert gp.graph_study(study, None) is study
    assert gp.graph_study(rolled, ready) is rolled                       # already on the ready orientation


def test_mm_to_m_scales_the_translation_of_a_copy():
    pose_mm = se3.make_pose(se3.axis_angle_rotation([0.0, 1.0, 0.0], 0.3), [100.0, -20.0, 5.0])
    pose_m = gp.mm_to_m(pose_mm)
    assert np.allclose(pose_m[:3, 3], [0.1, -0.02, 0.005]) and np.array_equal(pose_m[:3, :3], pose_mm[:3, :3])
    assert pose_mm[0, 3] == 100.0
    assert gp.mm_to_m(np.stack([pose_mm, pose_mm])).shape == (2, 4, 4)


# --------------------------------------------------------------------------- aggregation

def _case(key, parameter, value, visible_target=True):
    eye = np.eye(4)
    return gp.Case(key, parameter, value, eye, eye, eye, True, visible_target, True, True, 10.0, 20.0)


def _run(repeat, case, n_theta, status, iterations):
    return {"repeat": repeat, "case": case, "n_theta_deg": n_theta, "status": status, "iterations": iterations,
            "goal_id": f"{repeat}{case}{n_theta}", "from_bag": True}


@pytest.fixture()
def synthetic():
    """Nominal and B0_theta=30 at N^θ 0 and 40 over two repeats, T_theta=60 out of view.
    At 40° one B0_theta run hits the cap; T_theta=60 always ends TOOL_NOT_VISIBLE."""
    cases = [_case(gp.NOMINAL, gp.NOMINAL, 0.0), _case("B0_theta=30", "B0_theta", 30.0),
             _case("T_theta=60", "T_theta", 60.0, visible_target=False)]
    protocol = gp.Protocol((0.0, 40.0), {"B0_theta": (30.0,), "T_theta": (60.0,)}, 2, False)
    its = {(gp.NOMINAL, 0.0): (2, 3), ("B0_theta=30", 0.0): (3, 5), (gp.NOMINAL, 40.0): (14, 16),
           ("B0_theta=30", 40.0): (15, None)}
    rows = []
    for rep in range(2):
        for (case, n_theta), counts in its.items():
            n = counts[rep]
            rows.append(_run(rep, case, n_theta, "CONVERGED" if n is not None else "MAX_ITERATIONS",
                             n if n is not None else 100))
        for n_theta in protocol.n_theta_deg:
            rows.append(_run(rep, "T_theta=60", n_theta, "TOOL_NOT_VISIBLE", 0))
    matched = np.array([[1, 1, 1], [12, 13, -1]])
    return rows, cases, protocol, matched


def test_aggregate_limits_per_parameter(synthetic):
    rows, cases, protocol, matched = synthetic
    agg = graph_report.aggregate(rows, cases, protocol, matched, {})
    p = agg["parameters"]
    assert p[gp.NOMINAL]["n_theta_max_deg"] == 40.0
    assert p["B0_theta"]["n_theta_max_deg"] == 0.0                     # one capped run at 40 deg
    # Out of view is a geometry stop: the law's limit ignores it, the strict limit does not.
    assert p["T_theta"]["n_theta_max_deg"] == 40.0 and p["T_theta"]["n_theta_max_all_cases_deg"] is None
    assert p["T_theta"]["not_visible_at_target"] == [60.0]
    assert p["T_theta"]["matched_simulation_n_theta_max_deg"] == 0.0
    assert p["T_theta"]["matched_simulation_n_theta_max_feasible_deg"] == 40.0
    assert agg["overall_n_theta_max_deg"] == 0.0 and agg["overall_n_theta_max_all_cases_deg"] is None


def test_aggregate_figure4_table(synthetic):
    rows, cases, protocol, matched = synthetic
    table = {r["n_theta_deg"]: r for r in graph_report.aggregate(rows, cases, protocol, matched, {})
             ["max_iterations_vs_n_theta"]}
    assert table[0.0]["per_repeat_max"] == [3, 5] and table[0.0]["max_iterations"]["median"] == 4.0
    assert table[40.0]["per_repeat_max"] == [15, None]                 # repeat 1 did not converge
    assert table[40.0]["max_iterations"]["median"] is None             # ... so the median is above the cap
    assert table[0.0]["geometry_stops"] == table[40.0]["geometry_stops"] == 2
    assert table[40.0]["matched_simulation_max_iterations"] == 13      # feasible cases only


def test_cases_csv_one_row_per_run(synthetic, tmp_path):
    rows, cases, protocol, matched = synthetic
    path = tmp_path / "cases.csv"
    graph_report.write_cases_csv(path, rows, cases, protocol, matched, {("B0_theta", 30.0, 0.0): 7})
    with path.open() as handle:
        out = list(csv.DictReader(handle))
    assert tuple(out[0]) == graph_report.CSV_COLUMNS and len(out) == len(rows)
    b0 = next(r for r in out if r["case"] == "B0_theta=30" and float(r["n_theta_deg"]) == 0.0 and r["repeat"] == "0")
    assert (b0["converged"], b0["matched_simulation_iterations"], b0["batch_simulation_iterations"]) == ("1", "1", "7")
    assert b0["unit"] == "deg" and b0["start_rotation_deg"] == "20.000"
    capped = [r for r in out if r["status"] == "MAX_ITERATIONS"]
    assert len(capped) == 1 and capped[0]["converged"] == "0"


def test_fit_of_the_figure4_medians():
    x = np.arange(0.0, 60.0, 10.0)
    agg = {"max_iterations_vs_n_theta": [{"n_theta_deg": v, "max_iterations": {"median": 2.0 * math.exp(0.07 * v) + 1}}
                                         for v in x]}
    fit = graph_report.fit_max_iterations(agg)
    assert fit["b"] == pytest.approx(0.07, rel=1e-3) and fit["r_squared"] == pytest.approx(1.0)
    assert graph_report.fit_max_iterations({"max_iterations_vs_n_theta": agg["max_iterations_vs_n_theta"][:3]}) == {
        "a": None}
