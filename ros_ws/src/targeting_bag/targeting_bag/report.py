"""PNG plots and a self-contained HTML report of an :class:`~targeting_bag.analysis.Analysis`
(ROS-free; matplotlib with the Agg backend, images embedded base64 in the HTML)."""

from __future__ import annotations

import base64
import html
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from targeting_bag.cell_view import plot_cell  # noqa: E402
from targeting_bag.plan_view import PLAN_COLUMNS, PlanView, plan_rows, plot_plan  # noqa: E402
from targeting_bag.records import Analysis, GoalRecord  # noqa: E402
from targeting_bag.registration_view import RegistrationView, plot_registration  # noqa: E402
from targeting_bag.summary import (  # noqa: E402
    FIDUCIAL_COLUMNS,
    SUMMARY_COLUMNS,
    TRAJECTORY_ERROR_COLUMNS,
    fiducial_rows,
    number_text,
    registration_headline,
    summary_rows,
    to_json,
    trajectory_error_rows,
    within_bound_text,
)
from targeting_bag.truth import TruthCheck  # noqa: E402
from targeting_core import contract  # noqa: E402

_FLOOR = 1e-4
"""Errors are drawn no lower than this on the log axes (an exact zero has no logarithm)."""


def _label(goal: GoalRecord) -> str:
    n = goal.injected_calibration_error_deg
    return f"G{goal.index + 1}" + (f" N={n:.0f}°" if n is not None else "")


def _colors(count: int):
    cmap = plt.get_cmap("tab10" if count <= 10 else "viridis")
    return [cmap(i if count <= 10 else i / max(1, count - 1)) for i in range(count)]


def tolerance_line(tolerances) -> tuple[float, str] | None:
    """The one tolerance line of an error panel, ``(value, label)``: the goals' common tolerance,
    or the tightest when they differ (a line goal's pose tolerance depends on its depth), the
    label giving their range; None without any."""
    values = sorted({round(float(t), 9) for t in tolerances})
    if not values:
        return None
    if len(values) == 1:
        return values[0], f"tolerance {values[0]:g}"
    return values[0], f"tolerance {values[0]:.3g} (tightest of {values[0]:.3g}–{values[-1]:.3g})"


def plot_errors(result: Analysis, path: pathlib.Path) -> pathlib.Path:
    """Translation and rotation error vs iteration, log scale, one line per goal (solid: as the
    tracker saw it; dashed: true; bars up to the upper confidence bound where the bag has
    it), one tolerance line per panel (:func:`tolerance_line`)."""
    fig, axes = plt.subplots(1, 2, figsize=(12.5, 4.2), constrained_layout=True)
    goals = [g for g in result.goals if g.history]
    colors = _colors(len(goals))
    tolerances = [set(), set()]
    bounded = False
    for goal, color in zip(goals, colors, strict=True):
        j = [h.iteration for h in goal.history]
        for ax, key, bound_key, true_key, tol, k in (
                (axes[0], "translation_error_mm", "translation_error_bound_mm", "true_translation_error_mm",
                 goal.translation_tolerance_mm, 0),
                (axes[1], "rotation_error_deg", "rotation_error_bound_deg", "true_rotation_error_deg",
                 goal.rotation_tolerance_deg, 1)):
            seen = [max(getattr(h, key), _FLOOR) for h in goal.history]
            ax.plot(j, seen, "-o", color=color, ms=3.5, lw=1.4, label=_label(goal))
            bars = [(i, s, getattr(h, bound_key)) for i, s, h in zip(j, seen, goal.history, strict=True)
                    if getattr(h, bound_key) is not None]
            if bars:
                bounded = True
                ax.vlines([b[0] for b in bars], [b[1] for b in bars], [max(b[2], _FLOOR) for b in bars],
                          color=color, lw=2.5, alpha=0.35)
            true = [getattr(h, true_key) for h in goal.history]
            if any(v is not None for v in true):
                ax.plot(j, [max(v, _FLOOR) if v is not None else np.nan for v in true], "--",
                        color=color, lw=1.0, alpha=0.8)
            if tol:
                tolerances[k].add(tol)
    for ax, unit, tols in ((axes[0], "translation error [mm]", tolerances[0]),
                           (axes[1], "rotation error [deg]", tolerances[1])):
        line = tolerance_line(tols)
        if line is not None:
            ax.axhline(line[0], color="black", ls=":", lw=1.2)
            ax.annotate(line[1], (1.0, line[0]), xycoords=("axes fraction", "data"),
                        ha="right", va="bottom", fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel("iteration j")
        ax.set_ylabel(unit)
        ax.grid(True, which="both", alpha=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True)
    if goals:
        handles, labels = axes[0].get_legend_handles_labels()
        handles += [plt.Line2D([], [], color="gray", ls="-"), plt.Line2D([], [], color="gray", ls="--")]
        labels += ["as the tracker saw it", "true (ground truth)"]
        if bounded:
            handles.append(plt.Line2D([], [], color="gray", lw=2.5, alpha=0.35))
            labels.append("up to the upper confidence bound")
        fig.legend(handles[-13:] if len(handles) > 13 else handles,
                   labels[-13:] if len(labels) > 13 else labels, fontsize=7, loc="outside right upper")
    fig.suptitle("Residual error per iteration")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_paths(result: Analysis, path: pathlib.Path) -> pathlib.Path:
    """The tool's path towards the target: its position in the target frame [mm] per
    iteration (3-D, target at the origin) and its distance to the target over time."""
    fig = plt.figure(figsize=(11, 4.6), constrained_layout=True)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    goals = [g for g in result.goals if g.history]
    for goal, color in zip(goals, _colors(len(goals)), strict=True):
        xyz = np.array([h.tool_in_target_mm for h in goal.history], dtype=float)
        ax3.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], "-o", color=color, ms=3, lw=1.2, label=_label(goal))
        ax3.scatter(*xyz[0], color=color, marker="s", s=25)
        t = [h.time_s - goal.history[0].time_s for h in goal.history]
        ax2.plot(t, np.maximum(np.linalg.norm(xyz, axis=1), _FLOOR), "-o", color=color, ms=3,
                 lw=1.2, label=_label(goal))
    ax3.scatter([0], [0], [0], color="black", marker="*", s=80, label="target")
    points = [np.zeros(3)] + [np.array(h.tool_in_target_mm, dtype=float) for g in goals for h in g.history]
    points = np.array([p for p in points if np.all(np.isfinite(p))])
    centre, half = (points.max(0) + points.min(0)) / 2, max(np.ptp(points, axis=0).max() / 2, 1e-3)
    ax3.set_xlim(centre[0] - half, centre[0] + half)
    ax3.set_ylim(centre[1] - half, centre[1] + half)
    ax3.set_zlim(centre[2] - half, centre[2] + half)
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]")
    ax3.set_title("tool position in the target frame (square: start)", fontsize=9)
    ax2.set_yscale("log")
    ax2.set_xlabel("time since the goal's first measurement [s]")
    ax2.set_ylabel("distance to target as measured [mm]")
    ax2.grid(True, which="both", alpha=0.3)
    if goals and len(goals) <= 12:
        ax2.legend(fontsize=7)
    fig.suptitle("Tool path towards the target")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _png_base64(path: pathlib.Path) -> str:
    return base64.b64encode(path.read_bytes()).decode("ascii")


def _html_table(columns, rows) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in row) + "</tr>"
                   for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_CSS = """
body { font-family: sans-serif; margin: 1.5em; color: #222; max-width: 1200px; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f0f0f0; }
.warn { background: #fff3cd; border: 1px solid #e0c060; padding: 0.6em; }
pre { background: #f6f6f6; padding: 0.6em; overflow-x: auto; }
img { max-width: 100%; }
"""


def _interval(lower: float | None, upper: float | None, digits: int) -> str:
    """``lower .. upper`` of a confidence interval, ``-`` when the bag has neither."""
    if lower is None and upper is None:
        return "-"
    return f"{number_text(lower, digits)} .. {number_text(upper, digits)}"


def _bag_parts(result: Analysis) -> list[str]:
    """The page's head, the bag and what the analysis could not do."""
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Targeting run analysis</title>"
             f"<style>{_CSS}</style></head><body>",
             "<h1>Targeting run analysis</h1>",
             f"<p>Bag <code>{html.escape(result.bag)}</code>: {result.duration_s:.1f} s, "
             f"{sum(result.message_counts.values())} messages, {len(result.goals)} goal(s).</p>"]
    if result.cut_short:
        parts.append(f"<p class='warn'><b>Cut short:</b> {html.escape(result.cut_short_reason)}. "
                     "Read up to where it ends.</p>")
    if result.true_error_note:
        parts.append(f"<p class='warn'>True errors not computed: {html.escape(result.true_error_note)}.</p>")
    elif result.scene:
        parts.append(f"<p>True errors from the ground truth and the scene <code>"
                     f"{html.escape(result.scene)}</code>.</p>")
    if result.cell_note:
        parts.append(f"<p class='warn'>3-D view of the cell: {html.escape(result.cell_note)}.</p>")
    return parts


def _truth_parts(check: TruthCheck) -> list[str]:
    style = "" if check.ok else " class='warn'"
    parts = ["<h2>Truth check</h2>",
             f"<p{style}>{html.escape(check.summary())}. For every CONVERGED goal: is its true "
             "error (the ground truth through the scene's true frames) within its tolerances?</p>"]
    if check.outside:
        parts.append("<ul>" + "".join(f"<li>{html.escape(o)}</li>" for o in check.outside) + "</ul>")
    return parts


def _plan_parts(plan: PlanView | None) -> list[str]:
    if plan is None:
        return []
    note = f"; {html.escape(plan.note)}" if plan.note else ""
    return [f"<h2>Plan</h2><p>{len(plan.trajectories)} trajectories in <code>{html.escape(plan.frame)}</code>, "
            f"the last AlignTrajectory goal of each; bounds: upper confidence bounds{note}.</p>",
            _html_table(PLAN_COLUMNS, plan_rows(plan))]


def _registration_parts(view: RegistrationView | None) -> list[str]:
    """The registrations (figures, fiducials and residuals) and the surgeon's error per line goal."""
    if view is None:
        return []
    parts = ["<h2>Registration</h2>"]
    for record in view.registrations:
        style = " class='warn'" if record.outlier else ""
        parts += [f"<p{style}>{html.escape(registration_headline(record))}.</p>",
                  _html_table(FIDUCIAL_COLUMNS, fiducial_rows(record))]
    if view.trajectories:
        parts += ["<h3>The surgeon's error at each target</h3><p>Predicted TRE: RMS at the target "
                  "(Fitzpatrick, West &amp; Maurer 1998), its bound at 95 %; total bound: the registration's "
                  "error across the planned line and the targeting's bound combined, at the goal's confidence; "
                  "true: from the scene's true registration and the true guide at the goal's end.</p>",
                  _html_table(TRAJECTORY_ERROR_COLUMNS, trajectory_error_rows(view))]
    parts += [f"<p>{html.escape(text)}.</p>" for text in (within_bound_text(view), view.note) if text]
    return parts


def _true_error_text(goal: GoalRecord) -> str:
    f = number_text
    verdict = ("" if goal.truly_within is None else
               " (within tolerance)" if goal.truly_within else " (OUTSIDE tolerance)")
    return f"{f(goal.true_translation_error_mm, 3)} mm, {f(goal.true_rotation_error_deg, 4)} deg" + verdict


def _goal_facts(goal: GoalRecord) -> list[tuple[str, str]]:
    """A goal's outcome, one ``(what, value)`` row each."""
    f = number_text
    target = ", ".join(f"{v:.2f}" for v in goal.target_mm) if goal.target_mm else "-"
    return [("message", goal.message or "-"), ("target [mm, localizer]", target),
            ("injected N [deg]", f(goal.injected_calibration_error_deg, 2)),
            ("N axis", ", ".join(f"{v:g}" for v in goal.injected_calibration_error_axis)
             if goal.injected_calibration_error_axis else "-"),
            ("gain", f(goal.gain, 3)),
            ("tolerances", f"{f(goal.translation_tolerance_mm, 3)} mm, "
                           f"{f(goal.rotation_tolerance_deg, 4)} deg"),
            ("final error, upper bound", f"{f(goal.translation_error_mm, 3)} mm (<= "
                                         f"{f(goal.translation_error_bound_mm, 3)}), "
                                         f"{f(goal.rotation_error_deg, 4)} deg (<= "
                                         f"{f(goal.rotation_error_bound_deg, 4)})"),
            ("confidence", f"{goal.confidence:.2%}" if goal.confidence is not None else "-"),
            ("true error", _true_error_text(goal)),
            ("tracker frames", "-" if goal.frames is None else
             f"{goal.frames} ({goal.samples if goal.samples is not None else '-'} in the final measurement)"),
            ("duration [s]", f(goal.duration_s, 2))]


def _calibration_facts(goal: GoalRecord) -> list[tuple[str, str]]:
    """The calibration in force when the goal started, against the scene's truth."""
    f = number_text
    cal = goal.calibration
    if cal is None:
        return [("calibration in force", f"not on {contract.CALIBRATION_HAND_EYE} before the goal")]
    return [("calibration in force", f"{cal.method}, {cal.sample_count} samples, "
                                     f"RMS {cal.translation_rms_mm:.3f} mm / {cal.rotation_rms_deg:.4f} deg"),
            ("X_hat vs true X", f"{f(cal.x_error_mm, 3)} mm, {f(cal.x_error_deg, 4)} deg"),
            ("Y_hat vs true Y", f"{f(cal.y_error_mm, 3)} mm, {f(cal.y_error_deg, 4)} deg")]


_ITERATION_COLUMNS = ("j", "t [s]", "tracker mm", "bounds mm", "tracker deg", "bounds deg", "true mm", "true deg",
                      "frames", "clamped", "spread mm", "since prev. [s]", "measure [s]", "move [s]")


def _iteration_rows(goal: GoalRecord) -> list[list[str]]:
    f = number_text
    return [[str(h.iteration), f(h.time_s, 2), f(h.translation_error_mm, 4),
             _interval(h.translation_error_lower_mm, h.translation_error_bound_mm, 4),
             f(h.rotation_error_deg, 5), _interval(h.rotation_error_lower_deg, h.rotation_error_bound_deg, 5),
             f(h.true_translation_error_mm, 4), f(h.true_rotation_error_deg, 5),
             "-" if h.samples is None else str(h.samples),
             "yes" if h.clamped else "", f(h.tool_samples_spread_mm, 4), f(h.interval_s, 3),
             f(h.measure_time_s, 3), f(h.move_time_s, 3)] for h in goal.history]


def _goal_parts(goal: GoalRecord) -> list[str]:
    return [f"<h3>G{goal.index + 1}: {html.escape(goal.status)} "
            f"<small>({html.escape(goal.goal_id)})</small></h3>",
            _html_table(("", ""), _goal_facts(goal) + _calibration_facts(goal)),
            "<details><summary>iterations</summary>" + _html_table(_ITERATION_COLUMNS, _iteration_rows(goal))
            + "</details>"]


def _recording_parts(result: Analysis) -> list[str]:
    """The bag's metadata and its messages per topic."""
    meta = {k: v for k, v in result.metadata.items() if v}
    parts = ["<h2>Recording</h2>"] if meta else []
    for key, value in meta.items():
        parts.append(f"<p><b>{html.escape(key)}</b></p><pre>{html.escape(value)}</pre>")
    return parts + ["<h3>Messages per topic</h3>",
                    _html_table(("topic", "messages"), sorted(result.message_counts.items()))]


def write_html(result: Analysis, images: list[pathlib.Path], path: pathlib.Path) -> pathlib.Path:
    """A self-contained HTML report: the bag's metadata, the summary and per-goal tables and
    the plots (embedded)."""
    parts = _bag_parts(result)
    rows = summary_rows(result)
    parts += ["<h2>Summary</h2>", _html_table(SUMMARY_COLUMNS, rows) if rows else
              "<p>No pose goals (the plan's line goals are in the plan table).</p>"]
    parts += _truth_parts(result.truth_check)
    parts += _plan_parts(result.plan)
    parts += _registration_parts(result.registration)
    parts += [f"<p><img alt='{html.escape(image.stem)}' src='data:image/png;base64,{_png_base64(image)}'></p>"
              for image in images]
    parts.append("<h2>Goals</h2>")
    for goal in result.goals:
        parts += _goal_parts(goal)
    parts += _recording_parts(result)
    parts.append("</body></html>")
    path.write_text("\n".join(parts), encoding="utf-8")
    return path


def write_report(result: Analysis, out_dir: pathlib.Path) -> dict[str, pathlib.Path]:
    """Write ``errors.png``, ``plan.png`` (the plan in the head's frame, when the bag has
    AlignTrajectory goals), ``registration.png`` (predicted vs true TRE and total target error per
    line goal, when the bag has a registration and such goals), ``path.png``, ``cell.png`` (the
    3-D view of the cell, when the bag has /tf), ``report.html`` and ``analysis.json`` into
    ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    images = [plot_errors(result, out_dir / "errors.png"), plot_paths(result, out_dir / "path.png")]
    files = {"errors": images[0], "path": images[1]}
    if result.plan is not None:
        files["plan"] = plot_plan(result.plan, out_dir / "plan.png")
        images.insert(1, files["plan"])
    if result.registration is not None and result.registration.trajectories:
        files["registration"] = plot_registration(result.registration, out_dir / "registration.png")
        images.insert(2 if "plan" in files else 1, files["registration"])
    if result.cell is not None:
        plot_cell(result.cell, out_dir / "cell.png")
        files["cell"] = out_dir / "cell.png"
        images.append(files["cell"])
    files["html"] = write_html(result, images, out_dir / "report.html")
    json_path = out_dir / "analysis.json"
    json_path.write_text(to_json(result) + "\n", encoding="utf-8")
    files["json"] = json_path
    return files
