"""From the planning images to the patient, on a live graph (lwr_sim, tracker_sim, targeting,
registration; the scene's true calibration published): a plan in ``image`` with no registration
is refused before the robot moves; ``scripts/register`` registers the phantom's fiducials with the
simulated hand; ``scripts/plan`` runs two trajectories of the Slicer default plan through that
registration. Judged on the ground truth: the registration's true TRE, each trajectory's true
total target error (the true target point from the true guide axis) within its bound and under
1.0 mm, and the achieved lines written as Slicer markups valid against Slicer's schema.

Failure rate: the reported total bound is at the goal's 95 %; asserted on two trajectories it
would fail up to 10 % of runs, so the test holds each true total error to the same bound at
99.99 % (at most 2e-4 of runs fail by chance) and to the 1.0 mm ceiling. The 95 % bound's coverage
is shown by the registration package's Monte Carlo and by make demo's 12 trajectories.
"""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from sensor_msgs.msg import JointState

from graph_harness import REPO_ROOT, LiveGraph
from registration import tre
from targeting_bringup import plan_cli, register_cli
from targeting_core import contract, markups
from targeting_core import plan as pl

pytestmark = pytest.mark.graph

FAST = {"lwr_sim": {"time_scale": 0.02}}
SCHEMA = json.loads((REPO_ROOT / "ros_ws" / "src" / "targeting_core" / "test" / "data"
                     / "markups-schema-v1.0.3.json").read_text())
SLICER_PLAN = plan_cli.default_plan_path(plan_cli.DEFAULT_SLICER_PLAN)
TRAJECTORIES = ("L-HIPP", "R-AMY")
TOLERANCES = ("--distance-tolerance-mm", "0.8", "--angle-tolerance-deg", "0.2")
"""Looser in angle than the default 0.05 deg to keep the test short (as test_plan_graph)."""


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    run = tmp_path_factory.mktemp("image_plan")
    with LiveGraph(run / "run", nodes=("lwr_sim", "tracker_sim", "targeting", "registration"),
                   extra_params=FAST) as live:
        live.publish_true_calibration()
        yield live


def registered_fiducials(graph) -> np.ndarray:
    """The image fiducials of the registration in force."""
    return plan_cli.registration_in_force(graph.client).image_fiducials_mm


def _joints(graph) -> np.ndarray:
    return np.array(graph.client.latest(JointState, contract.JOINT_STATES, timeout=10.0).position)


def test_a_plan_in_image_without_a_registration_is_refused_before_the_robot_moves(graph, capsys):
    before = _joints(graph)
    assert plan_cli.main([str(SLICER_PLAN), "--only", TRAJECTORIES[0]]) == 2
    assert "needs a registration in force" in capsys.readouterr().err
    np.testing.assert_allclose(_joints(graph), before, atol=1e-9)


def test_register_then_plan_on_the_slicer_plan(graph, tmp_path):
    out = tmp_path / "registration.json"
    assert register_cli.main(["--json", str(out)]) in (register_cli.EXIT_CLEAN, register_cli.EXIT_OUTLIER)
    registered = json.loads(out.read_text())
    patient_T_image_mm = np.array(registered["patient_T_image"])
    true_mm = graph.scene.patient_T_image.copy()
    true_mm[:3, 3] *= 1e3
    head_mm = np.array([1.5, 21.0, 38.0, 1.0])  # the head's centre in image (tracker_sim/config/scene.yaml)
    assert np.linalg.norm((patient_T_image_mm - true_mm) @ head_mm) < 0.5, registered

    achieved, records = tmp_path / "achieved.mrk.json", tmp_path / "records.json"
    code = plan_cli.main([str(SLICER_PLAN), "--only", *TRAJECTORIES, *TOLERANCES, "--slicer-out", str(achieved),
                          "--json", str(records)])
    records = json.loads(records.read_text())
    assert code == 0, records
    assert [r["name"] for r in records] == list(TRAJECTORIES)
    planned = {t.name: t for t in pl.load_plan(SLICER_PLAN).trajectories}
    for r in records:
        assert r["status"] == "CONVERGED", r
        assert r["true_total_target_error_mm"] <= 1.0, r
        line = planned[r["name"]].line
        bound = tre.total_target_error_bound_mm(registered_fiducials(graph), registered["fle_mm"],
                                                line.target * 1e3, line.target - line.entry,
                                                r["target_error_bound_mm"], 0.9999, r["confidence"])
        assert r["true_total_target_error_mm"] <= bound, (r, bound)
        assert 0.0 < r["predicted_tre_mm"] < r["total_target_error_bound_mm"], r

    document = json.loads(achieved.read_text())
    jsonschema.Draft7Validator(SCHEMA).validate(document)
    lines = {line.name: line for line in markups.load_lines(achieved)}
    assert set(lines) == set(TRAJECTORIES)
    for name, line in lines.items():
        # The achieved line is where the guide went: within the true total error (plus the
        # registration's own error, both well under 2 mm) of the planned target.
        assert np.linalg.norm(line.target_mm - planned[name].line.target * 1e3) < 2.0, name
