"""``scripts/sweep --graph``: the paper's experimental protocol through the running graph.

The graph test runs a small subset of the protocol (two N^θ values, three B_0 / T cases, two
repeats) end to end: the graph with noise and robot error, one recorded bag per repeat, the
analysis from the bags, the figures and the report. It checks the outputs' schema and the
physics: at N^θ = 0 the law converges in a few moves, and the moves grow with N^θ. The fast
tests check the protocol and the noiseless counterpart without ROS.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import statistics
import subprocess
import sys

import numpy as np
import pytest

from targeting_bag import browser
from targeting_bringup import graph_protocol as gp
from targeting_bringup import graph_report, sweep_main
from targeting_core import contract, se3, sweep
from targeting_study import perturbations as pert
from tracker_sim.scene import load_scene

ARGV = ["--graph", "--quick", "--n-theta", "0", "40", "--parameters", "B0_theta", "T_d",
        "--theta-values", "30", "--d-values", "150", "--repeats", "2", "--no-progress"]


def _args(*extra: str) -> argparse.Namespace:
    return sweep_main.build_parser().parse_args(["--graph", *extra])


# --------------------------------------------------------------------------- fast, no ROS

def test_default_protocol_is_table2_experiments():
    protocol = gp.protocol_from_args(_args())
    assert protocol.n_theta_deg == (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0)
    assert protocol.values["B0_theta"] == protocol.values["T_theta"] == tuple(np.arange(6.0, 60.1, 6.0))
    assert protocol.values["B0_d"] == protocol.values["T_d"] == tuple(np.arange(15.0, 150.1, 15.0))
    assert protocol.repeats == gp.DEFAULT_REPEATS
    quick = gp.protocol_from_args(_args("--quick"))
    assert quick.n_theta_deg == gp.QUICK["n_theta"] and quick.repeats == gp.QUICK["repeats"]
    with pytest.raises(ValueError, match="repeats"):
        gp.protocol_from_args(_args("--repeats", "0"))


def test_cases_follow_the_paper_study_on_the_ready_orientation():
    scene = load_scene()
    study = gp.graph_study(pert.SCENE_STUDY, scene.ready_base_T_tcp)
    # Same positions as the study; the flange orientation is the robot's ready one.
    assert np.allclose(study.base_T_tcp0[:3, 3], pert.SCENE_STUDY.base_T_tcp0[:3, 3])
    assert np.allclose(study.base_T_tcp0[:3, :3], scene.ready_base_T_tcp[:3, :3], atol=1e-9)
    assert se3.rotation_angle_deg(se3.inverse(study.loc_T_target) @ study.base_T_tcp0) == pytest.approx(20.0)
    protocol = gp.protocol_from_args(_args())
    cases = gp.build_cases(study, protocol, scene)
    assert len(cases) == 1 + 4 * 10 and cases[0].key == gp.NOMINAL
    nominal = cases[0]
    assert nominal.visible_start and nominal.visible_target and nominal.feasible
    # The target is given in the localizer frame from the scene's truth.
    assert np.allclose(nominal.loc_T_target, scene.loc_T_base @ nominal.base_T_tcp_target @ scene.tcp_T_tool)
    # Tilting the target far enough hides the tool from the tracker (the paper: T^theta >= 42 deg).
    hidden = [c.value for c in cases if c.parameter == "T_theta" and not c.visible_target]
    assert hidden and min(hidden) >= 42.0


def test_matched_simulation_is_the_graph_cases_without_noise():
    scene = load_scene()
    study = gp.graph_study(pert.SCENE_STUDY, scene.ready_base_T_tcp)
    protocol = gp.protocol_from_args(_args("--n-theta", "0", "30", "50", "60", "--theta-values", "30",
                                           "--d-values", "150"))
    cases = gp.build_cases(study, protocol, scene)
    its = gp.matched_simulation(cases, protocol.n_theta_deg, study, scene, 0.8, 0.05, 100, 1.0)
    assert its.shape == (4, len(cases))
    assert np.all(its[0] == 1)                    # exact calibration: one move
    assert np.all(its[1] < its[2])                # more moves as N^theta grows
    assert np.all(its[3] == -1)                   # 60 deg: 2 sin(30 deg) = 1, no contraction
    # The same as simulating the tool poses directly (X drops out of the law).
    case = cases[1]
    tool0, tool_target = case.base_T_tcp0 @ scene.tcp_T_tool, case.base_T_tcp_target @ scene.tcp_T_tool
    tool0[:3, 3] *= 1e3
    tool_target[:3, 3] *= 1e3
    direct = sweep.simulate(tool0, tool_target, pert.calibration_error(30.0))
    assert int(direct) == its[1, 1]


def test_quartiles_rank_non_converged_runs_above_the_cap():
    assert graph_report.quartiles([3.0, 5.0, 7.0]) == {"n": 3, "q1": 4.0, "median": 5.0, "q3": 6.0}
    q = graph_report.quartiles([3.0, 5.0, math.inf])
    assert q["median"] == 5.0 and q["q3"] is None
    assert graph_report.quartiles([math.inf, math.inf])["median"] is None


# --------------------------------------------------------------------------- the graph

@pytest.mark.graph
@pytest.mark.slow
def test_quick_graph_sweep_outputs_and_physics(tmp_path):
    out = tmp_path / "graph-sweep"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.run([sys.executable, "-m", "targeting_bringup.sweep_main", *ARGV, "--out", str(out)],
                          capture_output=True, text=True, timeout=170, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "N^θ_MAX" in proc.stdout and "faster" in proc.stdout

    for name in ("summary.json", "cases.csv", "report.html", "graph_fig3_iterations.png",
                 "graph_fig4_max_iterations.png", "graph_status.png", "fig3_iterations_at_nmax.png",
                 "fig4_max_iterations.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["schema"] == graph_report.SCHEMA and summary["mode"] == "graph"
    assert summary["protocol"]["n_theta_deg"] == [0.0, 40.0] and summary["protocol"]["repeats"] == 2
    for key in ("overall_n_theta_max_deg", "n_theta_max_deg", "parameters", "max_iterations_vs_n_theta",
                "per_case", "batch_simulation", "timing", "bags", "figures", "status_counts"):
        assert key in summary, key
    assert len(summary["bags"]) == 2
    assert summary["timing"]["speed_up_per_iteration"] > 1.0
    assert summary["batch_simulation"]["overall_n_theta_max_deg"] > 50.0

    with (out / "cases.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0].keys()) == graph_report.CSV_COLUMNS
    assert len(rows) == 3 * 2 * 2                 # cases x N^theta x repeats
    assert all(r["status"] in contract.Status.__members__ for r in rows)
    sent = [r for r in rows if r["goal_id"]]
    assert sent and all(r["from_bag"] == "1" for r in sent), "every goal is read back from its bag"
    assert summary["runs_agreeing_with_action"] == len(sent)

    def runs(case, n_theta):
        return [r for r in rows if r["case"] == case and float(r["n_theta_deg"]) == n_theta]

    # N^theta = 0: every run converges near the tolerance in a few moves (noise and robot error
    # make it more than one; noise alone puts a 30-frame measurement past 0.05 deg about one time
    # in ten, so a single run can need several more: the tight bound is on the median).
    at_0, at_40 = [], []
    for case in ("nominal", "B0_theta=30"):
        for r in runs(case, 0.0):
            assert r["status"] == "CONVERGED", r
            # The true final error, from the bag's ground truth, is near the tolerance.
            assert float(r["true_translation_error_mm"]) < 1.0 and float(r["true_rotation_error_deg"]) < 0.1, r
            at_0.append(int(r["iterations"]))
        converged_40 = [int(r["iterations"]) for r in runs(case, 40.0) if r["status"] == "CONVERGED"]
        assert converged_40, runs(case, 40.0)
        at_40 += converged_40
    assert statistics.median(at_0) <= 6 and max(at_0) <= 15, at_0
    # 2 sin(20 deg) = 0.68 per move from ~15 deg: 40 deg needs well over ten moves more.
    assert min(at_40) > statistics.median(at_0) + 4, (at_0, at_40)
    table = {r["n_theta_deg"]: r for r in summary["max_iterations_vs_n_theta"]}
    assert table[40.0]["max_iterations"]["median"] > table[0.0]["max_iterations"]["median"]

    report = (out / "report.html").read_text()
    assert report.count("data:image/png;base64,") >= 5
    assert "Why the graph differs from the simulation" in report
    # The report in a real browser, offline (as test_report_browser does for scripts/analyse).
    page = browser.render(out / "report.html")
    assert page.external_requests == [] and page.errors == [], page.console
    assert len(page.images) >= 5 and all(image.natural_width > 0 for image in page.images), page.images
