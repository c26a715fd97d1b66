"""scripts/plan without a graph: a bad plan is refused before anything moves, --help, the
records, the live line, the table and the exit code."""

import json
import types

import pytest
import yaml

from targeting_bringup import plan_cli
from targeting_core import contract
from targeting_core.line import LineErrors


def _result(status=contract.Status.CONVERGED, **fields):
    values = {field: 0.0 for field in plan_cli.RESULT_FIELDS}
    values.update(status=int(status), message="ok", iterations=3, samples=40, confidence=0.95, entry_error_mm=0.2,
                  target_error_mm=0.3, angle_error_deg=0.01, depth_error_mm=-0.4, roll_deg=15.0)
    values.update(fields)
    return types.SimpleNamespace(**values)


def test_help_names_the_options(capsys):
    with pytest.raises(SystemExit) as done:
        plan_cli.main(["--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    for option in ("--json", "--law", "--fixed-roll", "--clearance-mm"):
        assert option in text


@pytest.mark.parametrize("change, words", [
    (lambda d: d.update(frame="camera"), "frame: unknown frame 'camera'"),
    (lambda d: d["trajectories"][3].update(entry_mm=[0.0, float("nan"), 0.0]),
     "trajectory 'R-AMY': entry_mm contains NaN"),
    (lambda d: d["trajectories"][1].pop("target_mm"), "trajectory 'R-HIPP': missing field 'target_mm'"),
])
def test_bad_plan_is_refused_before_the_graph(tmp_path, capsys, change, words):
    data = yaml.safe_load(plan_cli.default_plan_path().read_text())
    change(data)
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(data))
    assert plan_cli.main([str(path)]) == 2
    assert words in capsys.readouterr().err


@pytest.mark.parametrize("options, words", [
    (["--confidence", "2"], "--confidence: confidence must be in (0.5, 0.9999]"),
    (["--distance-tolerance-mm", "-1"], "distance_tolerance_mm must be > 0"),
    (["--angle-tolerance-deg", "200"], "angle_tolerance_deg must be < 90"),
    (["--timeout", "-5"], "--timeout must be finite and > 0 s"),
    (["--final-approach-mm", "nan"], "--final-approach-mm must be finite"),
])
def test_bad_options_are_refused_before_the_graph(monkeypatch, capsys, options, words):
    def no_graph(*_args, **_kwargs):
        raise AssertionError("the graph was reached (the robot could have moved) before the options were checked")

    monkeypatch.setattr(plan_cli, "GraphClient", no_graph)
    assert plan_cli.main(options) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1


def test_unknown_only_name_is_refused(capsys):
    assert plan_cli.main(["--only", "L-HIPP", "NOPE"]) == 2
    assert "NOPE" in capsys.readouterr().err


def test_records_table_and_exit_code(tmp_path):
    good = plan_cli.record_from_result("L-HIPP", _result(), 21.5, LineErrors(0.25, 0.4, 0.012, -0.3))
    assert good["status"] == "CONVERGED" and good["name"] == "L-HIPP" and good["time_s"] == 21.5
    assert good["true_target_error_mm"] == 0.4 and set(plan_cli.RESULT_FIELDS) <= set(good)
    lost = plan_cli.record_from_result("R-HIPP", _result(contract.Status.TOOL_NOT_VISIBLE, samples=0,
                                                         message="no roll keeps the tool in view"), 9.0, None)
    failed = plan_cli.failed_record("L-AMY", contract.Status.ROBOT_FAILED, "approach move failed: x", 3.0)
    assert "true_entry_error_mm" not in lost and failed["iterations"] == 0
    assert "true 0.250/0.400 mm" in plan_cli.live_line(good)
    assert "no roll keeps the tool in view" in plan_cli.live_line(lost)
    lines = plan_cli.table([good, lost, failed])
    assert len(lines) == 6 and "1/3 trajectories CONVERGED, median 9.0 s" in lines[-1]
    assert "n/a" in lines[3] and "0.0120" in lines[2]
    assert plan_cli.exit_code([good]) == 0 and plan_cli.exit_code([good, lost]) == 1 and plan_cli.exit_code([]) == 1
    json.dumps([good, lost, failed])  # the --json records are plain JSON


def test_truth_check_of_converged_trajectories():
    within = plan_cli.record_from_result("A", _result(), 1.0, LineErrors(0.3, 0.6, 0.03, 0.0))
    far_target = plan_cli.record_from_result("B", _result(), 1.0, LineErrors(0.3, 0.85, 0.03, 0.0))
    tilted = plan_cli.record_from_result("C", _result(), 1.0, LineErrors(0.1, 0.2, 0.06, 0.0))
    lost = plan_cli.record_from_result("D", _result(contract.Status.TOOL_NOT_VISIBLE), 1.0, LineErrors(9, 9, 9, 0))
    blind = plan_cli.record_from_result("E", _result(), 1.0, None)
    check = plan_cli.truth_check([within, far_target, tilted, lost, blind])
    assert (check.converged, check.checked, len(check.outside)) == (4, 3, 2) and not check.ok
    assert check.outside[0].startswith("B: true entry 0.300 mm, target 0.850 mm")
    assert plan_cli.truth_check([within, lost]).ok
