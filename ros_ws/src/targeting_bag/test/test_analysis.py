"""Analysis of synthetic recorded runs with a known truth, cut-short bags and things that are
not bags (ROS-free, fast)."""

import json
import pathlib
import subprocess

import numpy as np
import pytest

from targeting_bag import analyse_cli, analysis, bagfile, report, synthetic
from targeting_core import contract

REPO = pathlib.Path(__file__).resolve().parents[4]
CONVERGED = contract.Status.CONVERGED.name


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A recorded run of three goals (N = 0, 20, 40 deg) and what really happened."""
    folder = tmp_path_factory.mktemp("analysis")
    messages, goals, truth = synthetic.simulate_run(
        [synthetic.GoalSpec(0.0), synthetic.GoalSpec(20.0), synthetic.GoalSpec(40.0)])
    bag = folder / "bag"
    synthetic.write_bag(bag, messages, custom_data={"seed": "7", "git_describe": "v0-test"})
    scene = folder / "scene.yaml"
    scene.write_text(truth.scene_yaml())
    return bag, scene, goals, messages


def test_goals_iterations_and_errors_match_the_run(run):
    bag, scene, goals, messages = run
    result = analysis.analyse_bag(bag, analysis.load_scene_truth(scene))
    assert not result.cut_short and result.true_error_note == ""
    assert [g.goal_id for g in result.goals] == [g.goal_id for g in goals]
    published = {m.goal_id: m for topic, _, m in messages if topic == contract.TARGETING_RESULT}
    for found, true in zip(result.goals, goals, strict=True):
        sent = published[true.goal_id]
        assert found.status == sent.status_name == true.status == CONVERGED
        assert found.iterations == sent.iterations == true.iterations
        assert found.translation_error_mm == pytest.approx(sent.translation_error_mm)
        assert found.rotation_error_deg == pytest.approx(sent.rotation_error_deg)
        assert [h.iteration for h in found.history] == list(range(true.iterations + 1))
        assert [h.translation_error_mm for h in found.history] == pytest.approx(true.tracker_mm)
        assert [h.true_translation_error_mm for h in found.history] == pytest.approx(true.true_mm, abs=1e-6)
        assert [h.true_rotation_error_deg for h in found.history] == pytest.approx(true.true_deg, abs=1e-6)
        assert found.true_translation_error_mm == pytest.approx(true.true_mm[-1], abs=1e-6)
        assert found.translation_tolerance_mm == 0.8 and found.rotation_tolerance_deg == 0.05
        assert found.calibration is not None and found.calibration.method == "refined"
        assert found.calibration.x_error_deg == pytest.approx(0.0, abs=1e-6)
        assert found.mean_iteration_time_s == pytest.approx(1.0) if found.iterations else True
    # The paper's law: a larger N^theta needs more iterations.
    assert [g.injected_calibration_error_deg for g in result.goals] == [0.0, 20.0, 40.0]
    assert result.goals[0].iterations < result.goals[1].iterations < result.goals[2].iterations


def test_true_error_differs_from_what_the_tracker_saw(run):
    bag, scene, goals, _ = run
    result = analysis.analyse_bag(bag, analysis.load_scene_truth(scene))
    first = result.goals[0].history[0]
    # The synthetic tracker is perturbed, so the two errors are close but not the same.
    assert first.true_translation_error_mm != pytest.approx(first.translation_error_mm, abs=1e-4)
    assert first.true_translation_error_mm == pytest.approx(first.translation_error_mm, abs=0.2)


def test_cli_writes_table_plots_html_and_json(run, tmp_path, capsys):
    bag, scene, goals, _ = run
    out = tmp_path / "report"
    assert analyse_cli.main([str(bag), "--out", str(out), "--scene", str(scene)]) == 0
    printed = capsys.readouterr().out
    assert CONVERGED in printed and "v0-test" in printed and str(out / "report.html") in printed
    rows = [line for line in printed.splitlines() if any(g.goal_id[:8] in line for g in goals)]
    assert len(rows) == 3 and all(CONVERGED in line for line in rows)
    for name in ("errors.png", "path.png", "report.html", "analysis.json"):
        assert (out / name).stat().st_size > 1000, name
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 2 and "src='http" not in page
    data = json.loads((out / "analysis.json").read_text())
    assert [g["iterations"] for g in data["goals"]] == [g.iterations for g in goals]

    assert analyse_cli.main([str(bag), "--json", "--no-report", "--scene", str(scene)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["cut_short"] is False and data["metadata"]["seed"] == "7"
    assert data["goals"][2]["true_rotation_error_deg"] == pytest.approx(goals[2].true_deg[-1], abs=1e-6)


def test_without_scene_the_true_error_is_left_out(run, tmp_path):
    bag, _, goals, _ = run
    result = analysis.analyse_bag(bag, scene=None, scene_note="no scene file")
    assert result.true_error_note == "no scene file"
    assert all(h.true_translation_error_mm is None for g in result.goals for h in g.history)
    assert [g.iterations for g in result.goals] == [g.iterations for g in goals]


def test_truncated_bag_is_read_up_to_where_it_ends(run, tmp_path, capsys):
    bag, scene, goals, _ = run
    cut = bagfile.copy_truncated(bag, tmp_path / "cut", keep_fraction=0.6)
    result = analysis.analyse_bag(cut, analysis.load_scene_truth(scene))
    assert result.cut_short and "torn record" in result.cut_short_reason
    assert 1 <= len(result.goals) <= len(goals)
    assert result.goals[0].iterations == goals[0].iterations
    assert analyse_cli.main([str(cut), "--no-report", "--scene", str(scene)]) == 0
    captured = capsys.readouterr()
    assert "CUT SHORT" in captured.out and "cut short" in captured.err


def test_goal_cut_off_mid_run_has_no_result(run, tmp_path):
    _, scene, goals, messages = run
    last_iteration = max(i for i, (topic, _, m) in enumerate(messages)
                         if topic == contract.TARGETING_ITERATION and m.goal_id == goals[2].goal_id
                         and m.iteration == 3)
    killed = tmp_path / "killed"
    synthetic.write_bag(killed, messages[: last_iteration + 1], close=False)  # a SIGKILL'ed recorder
    result = analysis.analyse_bag(killed, analysis.load_scene_truth(scene))
    assert result.cut_short and "did not close" in result.cut_short_reason
    assert [g.status for g in result.goals] == [CONVERGED, CONVERGED, analysis.NO_RESULT]
    assert result.goals[2].iterations == 3 and not result.goals[2].has_result


def _bad_inputs(tmp_path: pathlib.Path) -> dict[str, pathlib.Path]:
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    empty_dir = tmp_path / "empty"
    empty_dir.mkdir()
    bad_meta = tmp_path / "bad_meta"
    bad_meta.mkdir()
    (bad_meta / "metadata.yaml").write_text("rosbag2_bagfile_information: {storage_identifier: mcap,"
                                            " relative_file_paths: [x.mcap]}\n")
    fake_mcap = tmp_path / "fake.mcap"
    fake_mcap.write_bytes(bagfile.MCAP_MAGIC + bytes(range(256)) * 4)
    empty_file = tmp_path / "empty.mcap"
    empty_file.write_bytes(b"")
    return {"text": text, "empty dir": empty_dir, "metadata without mcap": bad_meta,
            "garbage after magic": fake_mcap, "empty file": empty_file,
            "missing": tmp_path / "nope"}


def test_anything_not_a_bag_is_one_line_error(tmp_path, capsys):
    for what, path in _bad_inputs(tmp_path).items():
        with pytest.raises(bagfile.BagError):
            analysis.analyse_bag(path)
        assert analyse_cli.main([str(path), "--no-report"]) == 1, what
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and err.startswith("analyse: error:"), (what, err)
        assert "Traceback" not in err


def test_scripts_analyse_runs_as_a_command(run, tmp_path):
    bag, scene, _, _ = run
    done = subprocess.run([str(REPO / "scripts" / "analyse"), str(bag), "--scene", str(scene),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert CONVERGED in done.stdout
    junk = subprocess.run([str(REPO / "scripts" / "analyse"), str(REPO / "Makefile")],
                          capture_output=True, text=True, timeout=120)
    assert junk.returncode == 1 and len(junk.stderr.strip().splitlines()) == 1
    assert "Traceback" not in junk.stderr


def test_default_scene_loads():
    truth = analysis.load_scene_truth(None)
    assert truth.loc_T_tool(np.eye(4)).shape == (4, 4)


def test_bounds_and_frames_per_goal_are_read(run, capsys):
    bag, scene, goals, messages = run
    result = analysis.analyse_bag(bag, analysis.load_scene_truth(scene))
    published = {m.goal_id: m for topic, _, m in messages if topic == contract.TARGETING_RESULT}
    for found, true in zip(result.goals, goals, strict=True):
        assert found.translation_error_bound_mm == pytest.approx(true.bound_mm[-1])
        assert found.rotation_error_bound_deg == pytest.approx(true.bound_deg[-1])
        assert found.translation_error_bound_mm > found.translation_error_mm
        assert found.confidence == pytest.approx(synthetic.CONFIDENCE)
        assert found.frames == true.frames == published[true.goal_id].frames == 20 * (true.iterations + 1)
        assert found.samples == 20
        assert [h.rotation_error_bound_deg for h in found.history] == pytest.approx(true.bound_deg)
        assert all(h.rotation_error_lower_deg <= h.rotation_error_deg < h.rotation_error_bound_deg
                   for h in found.history)
        assert found.truly_within is True
    assert result.truth_check.summary() == "truth check: 3/3 CONVERGED goals truly within tolerance"
    table = analysis.summary_table(result)
    header = next(line for line in table.splitlines() if line.lstrip().startswith("#"))
    assert "bound mm" in header and "bound deg" in header and "frames" in header
    row = next(line for line in table.splitlines() if goals[2].goal_id[:8] in line)
    assert f"{goals[2].bound_deg[-1]:.4f}" in row and f" {goals[2].frames} " in row
    assert table.splitlines()[-1] == "truth check: 3/3 CONVERGED goals truly within tolerance"


@pytest.fixture(scope="module")
def biased_run(tmp_path_factory):
    """Three goals; the second's tracker reports the tool turned by 0.2 deg, so the loop
    stops CONVERGED on what it sees while the tool is truly outside the 0.05 deg tolerance."""
    folder = tmp_path_factory.mktemp("biased")
    messages, goals, truth = synthetic.simulate_run(
        [synthetic.GoalSpec(0.0), synthetic.GoalSpec(40.0, tracker_bias_deg=0.2), synthetic.GoalSpec(20.0)])
    bag = folder / "bag"
    synthetic.write_bag(bag, messages)
    scene = folder / "scene.yaml"
    scene.write_text(truth.scene_yaml())
    return bag, scene, goals


def test_converged_goal_truly_outside_tolerance_is_reported(biased_run, tmp_path, capsys):
    bag, scene, goals = biased_run
    assert [g.status for g in goals] == [CONVERGED] * 3
    assert goals[1].tracker_deg[-1] < 0.05 < goals[1].true_deg[-1]  # the claim fails for real
    assert goals[0].true_deg[-1] < 0.05 and goals[2].true_deg[-1] < 0.05
    result = analysis.analyse_bag(bag, analysis.load_scene_truth(scene))
    assert [g.truly_within for g in result.goals] == [True, False, True]
    check = result.truth_check
    assert (check.converged, check.checked, check.within, check.ok) == (3, 3, 2, False)
    assert check.summary() == "truth check: 2/3 CONVERGED goals truly within tolerance"
    assert len(check.outside) == 1 and check.outside[0].startswith(f"G2 ({goals[1].goal_id[:8]}): ")
    assert f"{goals[1].true_deg[-1]:.4f} deg" in check.outside[0]

    out = tmp_path / "report"
    assert analyse_cli.main([str(bag), "--out", str(out), "--scene", str(scene)]) == 0
    printed = capsys.readouterr().out
    assert "truth check: 2/3 CONVERGED goals truly within tolerance" in printed
    assert f"  truly outside: G2 ({goals[1].goal_id[:8]})" in printed
    page = (out / "report.html").read_text()
    assert "<h2>Truth check</h2><p class='warn'>truth check: 2/3" in page.replace("\n", "")
    assert f"<li>G2 ({goals[1].goal_id[:8]})" in page and "(OUTSIDE tolerance)" in page
    data = json.loads((out / "analysis.json").read_text())
    assert data["truth_check"]["checked"] == 3 and len(data["truth_check"]["outside"]) == 1
    assert [g["truly_within"] for g in data["goals"]] == [True, False, True]


def test_old_bag_without_bounds_still_analyses(tmp_path, capsys):
    legacy = synthetic.legacy_typestore()
    messages, goals, truth = synthetic.simulate_run(
        [synthetic.GoalSpec(0.0), synthetic.GoalSpec(40.0, tracker_bias_deg=0.2)], typestore=legacy)
    bag = tmp_path / "old"
    synthetic.write_bag(bag, messages, typestore=legacy)
    with bagfile.open_bag(bag) as opened:  # the bag carries the old definitions
        recorded = {r.topic: r.msg for r in opened.messages([contract.TARGETING_RESULT, contract.TARGETING_ITERATION])}
    assert not hasattr(recorded[contract.TARGETING_RESULT], "frames")
    assert not hasattr(recorded[contract.TARGETING_ITERATION], "translation_error_bound_mm")
    scene = tmp_path / "scene.yaml"
    scene.write_text(truth.scene_yaml())

    result = analysis.analyse_bag(bag, analysis.load_scene_truth(scene))
    assert [g.status for g in result.goals] == [CONVERGED, CONVERGED]
    assert [g.iterations for g in result.goals] == [g.iterations for g in goals]
    for found in result.goals:
        assert (found.translation_error_bound_mm, found.rotation_error_bound_deg, found.confidence,
                found.samples, found.frames) == (None, None, None, None, None)
        assert all(h.samples is None and h.rotation_error_bound_deg is None for h in found.history)
    assert result.goals[1].true_rotation_error_deg == pytest.approx(goals[1].true_deg[-1], abs=1e-6)
    assert result.truth_check.summary() == "truth check: 1/2 CONVERGED goals truly within tolerance"

    assert analyse_cli.main([str(bag), "--out", str(tmp_path / "report"), "--scene", str(scene)]) == 0
    printed = capsys.readouterr().out
    row = next(line for line in printed.splitlines() if goals[0].goal_id[:8] in line)
    assert row.split()[6] == "-" and row.split()[8] == "-" and row.split()[11] == "-"  # bounds, frames
    assert "truly outside: G2" in printed and "bounds: upper confidence bounds" not in printed
    assert (tmp_path / "report" / "report.html").stat().st_size > 1000


def test_truth_check_without_ground_truth_says_so(run):
    bag, _, _, _ = run
    check = analysis.analyse_bag(bag, scene=None, scene_note="no scene file").truth_check
    assert (check.converged, check.checked, check.outside) == (3, 0, [])
    assert check.summary() == ("truth check: 0/0 CONVERGED goals truly within tolerance "
                               "(3 without a true error: no scene file)")


def test_truly_within_is_strict_and_needs_every_value():
    assert analysis.truly_within(0.79, 0.049, 0.8, 0.05) is True
    assert analysis.truly_within(0.8, 0.01, 0.8, 0.05) is False
    assert analysis.truly_within(0.1, 0.05, 0.8, 0.05) is False
    assert analysis.truly_within(None, 0.01, 0.8, 0.05) is None
    assert analysis.truly_within(0.1, 0.01, None, 0.05) is None


def test_every_contract_status_is_named_in_the_tables(tmp_path):
    """Every contract.Status shows under its contract name in the summary table, the JSON and
    the HTML report, whether the result names it (``status_name``) or only has its code (a
    bag whose results leave ``status_name`` empty); a code the contract does not know shows as
    its number. The statuses come from the enum, so one added later is checked too."""
    ts = bagfile.make_typestore()
    unknown = max(contract.Status) + 1
    sent = [(status, name) for status in contract.Status for name in (status.name, "")] + [(unknown, "")]
    results = [(contract.TARGETING_RESULT, 1.0 + k, synthetic.message(
        ts, contract.TOPICS_BY_NAME[contract.TARGETING_RESULT].msgtype, goal_id=f"{k:032x}", status=int(code),
        status_name=name)) for k, (code, name) in enumerate(sent)]
    synthetic.write_bag(tmp_path / "bag", results)
    result = analysis.analyse_bag(tmp_path / "bag")
    expected = [status.name for status in contract.Status for _ in range(2)] + [str(unknown)]
    column = analysis.SUMMARY_COLUMNS.index("status")
    assert [row[column] for row in analysis.summary_rows(result)] == expected
    assert [goal["status"] for goal in analysis.to_dict(result)["goals"]] == expected
    assert result.truth_check.converged == 2
    page = report.write_html(result, [], tmp_path / "report.html").read_text()
    assert all(f"<h3>G{k + 1}: {name} <small>" in page for k, name in enumerate(expected))
