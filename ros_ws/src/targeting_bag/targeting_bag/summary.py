"""The text tables and the JSON of an :class:`~targeting_bag.records.Analysis` (ROS-free):
what ``scripts/analyse`` prints and writes, and the rows the HTML report shows."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from targeting_bag.plan_view import ALIGN_ACTION, PLAN_COLUMNS, plan_rows
from targeting_bag.records import Analysis, GoalRecord
from targeting_bag.registration_view import RegistrationRecord, RegistrationView
from targeting_core import contract


def number_text(value: float | None, digits: int) -> str:
    """``value`` to ``digits`` decimals; ``-`` where the bag does not say (or it is not finite)."""
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def count_text(value: int | None) -> str:
    return "-" if value is None else str(value)


SUMMARY_COLUMNS = ("#", "goal", "N [deg]", "status", "iter", "tracker mm", "bound mm", "tracker deg",
                   "bound deg", "true mm", "true deg", "frames", "time s", "s/iter")


def pose_goals(analysis: Analysis) -> list[GoalRecord]:
    """The goals the summary table lists: every goal but the plan's line goals (AlignTrajectory,
    which the plan table shows with their line errors)."""
    return [g for g in analysis.goals if g.action != ALIGN_ACTION]


def summary_rows(analysis: Analysis) -> list[list[str]]:
    """The summary table's rows (strings), one per pose goal (:func:`pose_goals`); ``-`` where
    the bag does not say."""
    return [[str(g.index + 1), g.goal_id[:8], number_text(g.injected_calibration_error_deg, 1), g.status,
             str(g.iterations), number_text(g.translation_error_mm, 3), number_text(g.translation_error_bound_mm, 3),
             number_text(g.rotation_error_deg, 4), number_text(g.rotation_error_bound_deg, 4),
             number_text(g.true_translation_error_mm, 3), number_text(g.true_rotation_error_deg, 4),
             count_text(g.frames), number_text(g.duration_s, 2), number_text(g.mean_iteration_time_s, 3)]
            for g in pose_goals(analysis)]


def text_table(columns, rows) -> str:
    widths = [max(len(str(c)), *(len(r[i]) for r in rows)) if rows else len(str(c))
              for i, c in enumerate(columns)]
    lines = ["  ".join(str(c).rjust(w) for c, w in zip(columns, widths, strict=True)),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(v.rjust(w) for v, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(lines)


def _header_lines(analysis: Analysis) -> list[str]:
    """The bag, its provenance and what the analysis could not do."""
    lines = [f"bag: {analysis.bag}  ({analysis.duration_s:.1f} s, "
             f"{sum(analysis.message_counts.values())} messages, {len(analysis.goals)} goal(s))"]
    if analysis.cut_short:
        lines.append(f"CUT SHORT: {analysis.cut_short_reason}; read up to where it ends")
    lines += [f"{key}: {analysis.metadata[key]}" for key in ("git_describe", "seed") if analysis.metadata.get(key)]
    if analysis.true_error_note:
        lines.append(f"true errors not computed: {analysis.true_error_note}")
    if analysis.cell_note:
        lines.append(f"3-D view of the cell: {analysis.cell_note}")
    return lines


def _goal_lines(analysis: Analysis) -> list[str]:
    """The goals' table, what its bounds mean and the truth check."""
    if not analysis.goals:
        return [f"no targeting goals in the bag (no {contract.TARGETING_ITERATION} or "
                f"{contract.TARGETING_RESULT} messages)"]
    rows = summary_rows(analysis)
    lines = [text_table(SUMMARY_COLUMNS, rows)] if rows else []
    confidences = sorted({g.confidence for g in pose_goals(analysis) if g.confidence is not None})
    if confidences:
        lines.append("bounds: upper confidence bounds at " + ", ".join(f"{c:.2%}" for c in confidences)
                     + "; frames: tracker frames over the goal")
    return lines + analysis.truth_check.lines()


def _plan_lines(analysis: Analysis) -> list[str]:
    if analysis.plan is None:
        return []
    return [f"plan: {len(analysis.plan.trajectories)} trajectories in {analysis.plan.frame} "
            "(AlignTrajectory goals by trajectory, the last goal of each)"
            + (f"; {analysis.plan.note}" if analysis.plan.note else ""),
            text_table(PLAN_COLUMNS, plan_rows(analysis.plan))]


FIDUCIAL_COLUMNS = ("fiducial", "residual mm", "predicted TRE mm", "true TRE mm")
TRAJECTORY_ERROR_COLUMNS = ("trajectory", "goal", "status", "predicted TRE mm", "TRE bound mm", "true TRE mm",
                            "target bound mm", "total bound mm", "true total mm", "within")
"""The registration's tables: per fiducial, and per line goal the surgeon's error (the TRE's
bound at 95 %; the targeting's, the total's and "within" at the goal's confidence)."""


def registration_headline(record: RegistrationRecord) -> str:
    """One registration's figures on one line."""
    f = number_text
    line = (f"registration {record.index + 1} ({record.time_s:.1f} s): FRE {f(record.fre_mm, 3)} mm over "
            f"{len(record.fiducials)} fiducials, FLE {f(record.fle_mm, 3)} mm (from the FRE "
            f"{f(record.fle_from_fre_mm, 3)}), " + (f"outlier {record.outlier}" if record.outlier else "clean")
            + (f" ({record.message})" if record.message else ""))
    if record.predicted_tre_head_center_mm is not None:
        line += (f"; TRE at the head centre: predicted {f(record.predicted_tre_head_center_mm, 3)} mm RMS "
                 f"(95 % bound {f(record.tre_bound_head_center_mm, 3)}), true {f(record.true_tre_head_center_mm, 3)}")
    return line


def fiducial_rows(record: RegistrationRecord) -> list[list[str]]:
    return [[fid.name, number_text(fid.residual_mm, 3), number_text(fid.predicted_tre_mm, 3),
             number_text(fid.true_tre_mm, 3)] for fid in record.fiducials]


def trajectory_error_rows(view: RegistrationView) -> list[list[str]]:
    f = number_text
    return [[t.trajectory, f"G{t.goal + 1}", t.status, f(t.predicted_tre_mm, 3), f(t.tre_bound_mm, 3),
             f(t.true_tre_mm, 3), f(t.target_error_bound_mm, 3), f(t.total_target_error_bound_mm, 3),
             f(t.true_total_target_error_mm, 3), "-" if t.within_bound is None else "yes" if t.within_bound else "NO"]
            for t in view.trajectories]


def within_bound_text(view: RegistrationView) -> str:
    """``true total target error within its bound: 11/12 trajectories`` (empty without a truth)."""
    checked = [t.within_bound for t in view.trajectories if t.within_bound is not None]
    return f"true total target error within its bound: {sum(checked)}/{len(checked)} line goals" if checked else ""


def _registration_lines(analysis: Analysis) -> list[str]:
    view = analysis.registration
    if view is None:
        return []
    lines = []
    for record in view.registrations:
        lines += [registration_headline(record), text_table(FIDUCIAL_COLUMNS, fiducial_rows(record))]
    if view.trajectories:
        lines += ["surgeon's error at each target (registration and targeting):",
                  text_table(TRAJECTORY_ERROR_COLUMNS, trajectory_error_rows(view))]
    return lines + [text for text in (within_bound_text(view), view.note) if text]


def summary_table(analysis: Analysis) -> str:
    """The text printed by ``scripts/analyse``: a header, one row per pose goal, the plan and the
    registration."""
    return "\n".join(_header_lines(analysis) + _goal_lines(analysis) + _plan_lines(analysis)
                     + _registration_lines(analysis))


def _clean(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        return _clean(value.item())
    return value


def to_dict(analysis: Analysis) -> dict:
    """Plain data (JSON-safe: NaN and infinities become null)."""
    return _clean(dataclasses.asdict(analysis))


def to_json(analysis: Analysis) -> str:
    return json.dumps(to_dict(analysis), indent=2, allow_nan=False)
