"""The report's error figure and summary table with a plan's line goals among the pose goals:
one tolerance line per panel, and line goals only in the plan table (ROS-free, fast)."""

import dataclasses

import pytest

from targeting_bag import analysis, report, synthetic
from targeting_bag.plan_view import ALIGN_ACTION
from targeting_core import contract


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """Three goals of a synthetic run, the last two relabelled as line goals whose pose
    tolerances differ (a line goal's depends on its depth), as a plan run makes them."""
    folder = tmp_path_factory.mktemp("mixed")
    messages, _, truth = synthetic.simulate_run(
        [synthetic.GoalSpec(0.0), synthetic.GoalSpec(10.0), synthetic.GoalSpec(20.0)])
    synthetic.write_bag(folder / "bag", messages)
    scene = folder / "scene.yaml"
    scene.write_text(truth.scene_yaml())
    result = analysis.analyse_bag(folder / "bag", analysis.load_scene_truth(scene))
    pose, *lines = result.goals
    result.goals = [pose] + [dataclasses.replace(g, action=ALIGN_ACTION, trajectory=f"T{k}",
                                                 translation_tolerance_mm=tol, rotation_tolerance_deg=0.05 + k)
                             for k, (g, tol) in enumerate(zip(lines, (0.62, 0.71), strict=True))]
    return result


def test_error_figure_draws_one_tolerance_line_and_label_per_panel(mixed, tmp_path, monkeypatch):
    figures = []
    monkeypatch.setattr(report.plt, "close", figures.append)
    report.plot_errors(mixed, tmp_path / "errors.png")
    (figure,) = figures
    translation, rotation = figure.axes[:2]
    for ax, value, label in ((translation, 0.62, "tolerance 0.62 (tightest of 0.62–0.8)"),
                             (rotation, 0.05, "tolerance 0.05 (tightest of 0.05–1.05)")):
        labels = [t.get_text() for t in ax.texts if t.get_text().startswith("tolerance")]
        dotted = [line for line in ax.lines if line.get_linestyle() == ":"]
        assert labels == [label]
        assert len(dotted) == 1 and list(dotted[0].get_ydata()) == [value, value]


def test_tolerance_line_is_the_common_one_or_the_tightest():
    assert report.tolerance_line([]) is None
    assert report.tolerance_line([0.8, 0.8, 0.8 + 1e-12]) == (0.8, "tolerance 0.8")
    assert report.tolerance_line([0.8, 0.5]) == (0.5, "tolerance 0.5 (tightest of 0.5–0.8)")


def test_summary_table_lists_only_pose_goals(mixed, tmp_path):
    pose = mixed.goals[0]
    rows = analysis.summary_rows(mixed)
    assert [row[1] for row in rows] == [pose.goal_id[:8]]
    table = analysis.summary_table(mixed)
    assert pose.goal_id[:8] in table and not any(g.goal_id[:8] in table for g in mixed.goals[1:])
    page = report.write_html(mixed, [], tmp_path / "report.html").read_text()
    summary = page.split("<h2>Summary</h2>")[1].split("<h2>")[0]
    assert pose.goal_id[:8] in summary and not any(g.goal_id[:8] in summary for g in mixed.goals[1:])
    # Every goal keeps its own section and its place in the JSON.
    assert all(f"<small>({g.goal_id})</small>" in page for g in mixed.goals)
    assert [g["action"] for g in analysis.to_dict(mixed)["goals"]] == ["", ALIGN_ACTION, ALIGN_ACTION]


def test_with_only_line_goals_the_summary_says_so(mixed, tmp_path):
    only_lines = dataclasses.replace(mixed, goals=mixed.goals[1:])
    assert analysis.summary_rows(only_lines) == []
    table = analysis.summary_table(only_lines)
    assert " status " not in table and "truth check:" in table
    page = report.write_html(only_lines, [], tmp_path / "report.html").read_text()
    assert "No pose goals (the plan's line goals are in the plan table)." in page
    assert contract.Status.CONVERGED.name in page
