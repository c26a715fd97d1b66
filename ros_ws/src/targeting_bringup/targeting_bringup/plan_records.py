"""The records and tables of ``scripts/plan`` (ROS-free): one JSON record per trajectory, its
live line, the final tables and the truth check."""

from __future__ import annotations

from typing import Any

import numpy as np

from targeting_bag import analysis
from targeting_core import contract
from targeting_core import line as ln

RESULT_FIELDS = ("status", "message", "iterations", "entry_error_mm", "target_error_mm", "angle_error_deg",
                 "depth_error_mm", "entry_error_bound_mm", "target_error_bound_mm", "angle_error_bound_deg",
                 "depth_error_bound_mm", "roll_deg", "samples", "confidence", "calibration_correction_deg")
"""The AlignTrajectory result fields a record carries (``status`` as its name)."""

TRUE_FIELDS = ("true_entry_error_mm", "true_target_error_mm", "true_angle_error_deg")



def record_from_result(name: str, result: Any, time_s: float, truth: ln.LineErrors | None) -> dict:
    """One trajectory's JSON record: the result fields, ``name``, ``time_s`` and the true errors."""
    record: dict[str, Any] = {"name": name}
    for field in RESULT_FIELDS:
        value = getattr(result, field)
        record[field] = contract.status_name(value) if field == "status" else value
    record["time_s"] = round(float(time_s), 3)
    if truth is not None:
        record.update(true_entry_error_mm=truth.entry_mm, true_target_error_mm=truth.target_mm,
                      true_angle_error_deg=truth.angle_deg)
    return record


def failed_record(name: str, status: contract.Status, message: str, time_s: float) -> dict:
    """A trajectory that ended before or without its AlignTrajectory result (e.g. the approach failed)."""
    record = {field: 0 for field in RESULT_FIELDS}
    record.update(name=name, status=status.name, message=message, time_s=round(float(time_s), 3))
    return record


def live_line(record: dict) -> str:
    """One trajectory as it ends (or, with ``iteration``, as it runs)."""
    head = f"{record['name']:>8s} {record.get('status', 'RUNNING'):16s}"
    if record.get("status") not in (None, contract.Status.CONVERGED.name) and not record.get("samples"):
        return f"{head} {record.get('message', '')}"
    iterations = record.get("iterations", record.get("iteration", 0))
    text = (f"{head} it {iterations:3d}  entry {record['entry_error_mm']:6.3f}"
            f"  target {record['target_error_mm']:6.3f} mm  angle {record['angle_error_deg']:7.4f} deg"
            f"  depth {record['depth_error_mm']:+6.2f} mm  roll {record['roll_deg']:6.1f} deg")
    if "time_s" in record:
        text += f"  {record['time_s']:6.1f} s"
    if record.get("true_entry_error_mm") is not None:
        text += (f"  true {record['true_entry_error_mm']:.3f}/{record['true_target_error_mm']:.3f} mm "
                 f"{record['true_angle_error_deg']:.4f} deg")
    return text


TABLE_HEADER = ("trajectory | status           | it | entry mm (bound)  | target mm (bound) | angle deg (bound)  "
                "| depth mm | roll deg | time s | true entry | true target | true angle")


def table(records: list[dict]) -> list[str]:
    """The final table: a header, a rule, a line per trajectory and a summary line."""
    lines = [TABLE_HEADER, "".join("+" if c == "|" else "-" for c in TABLE_HEADER)]
    for r in records:
        true = ("   n/a     |     n/a     |    n/a" if r.get("true_entry_error_mm") is None else
                f"{r['true_entry_error_mm']:10.3f} | {r['true_target_error_mm']:11.3f} | "
                f"{r['true_angle_error_deg']:10.4f}")
        lines.append(f"{r['name']:10s} | {r['status']:16s} | {r['iterations']:2d} | "
                     f"{r['entry_error_mm']:6.3f} ({r['entry_error_bound_mm']:6.3f}) | "
                     f"{r['target_error_mm']:6.3f} ({r['target_error_bound_mm']:6.3f})  | "
                     f"{r['angle_error_deg']:6.4f} ({r['angle_error_bound_deg']:6.4f})  | "
                     f"{r['depth_error_mm']:+8.2f} | {r['roll_deg']:8.1f} | {r['time_s']:6.1f} | {true}")
    converged = sum(r["status"] == contract.Status.CONVERGED.name for r in records)
    times = [r["time_s"] for r in records]
    lines.append(f"{converged}/{len(records)} trajectories CONVERGED"
                 + (f", median {float(np.median(times)):.1f} s per trajectory" if times else ""))
    return lines


SURGEON_HEADER = "trajectory | predicted TRE mm | total bound mm | true TRE mm | true total mm"


def surgeon_table(records: list[dict]) -> list[str]:
    """The registration's share per trajectory of a plan in ``image`` (none: no lines): the
    predicted TRE at the target, the total target error bound, and the true figures."""
    rows = [r for r in records if r.get("predicted_tre_mm") is not None]
    if not rows:
        return []

    def cell(value, width: int) -> str:
        return f"{'n/a':>{width}s}" if value is None else f"{value:{width}.3f}"

    lines = [SURGEON_HEADER, "".join("+" if c == "|" else "-" for c in SURGEON_HEADER)]
    for r in rows:
        lines.append(f"{r['name']:10s} | {cell(r['predicted_tre_mm'], 16)} | "
                     f"{cell(r.get('total_target_error_bound_mm'), 14)} | {cell(r.get('true_tre_mm'), 11)} | "
                     f"{cell(r.get('true_total_target_error_mm'), 13)}")
    checked = [r for r in rows if r.get("true_total_target_error_mm") is not None
               and r.get("total_target_error_bound_mm") is not None]
    if checked:
        totals = [r["true_total_target_error_mm"] for r in checked]
        within = sum(r["true_total_target_error_mm"] <= r["total_target_error_bound_mm"] for r in checked)
        lines.append(f"true total target error within its bound for {within}/{len(checked)}; "
                     f"median {float(np.median(totals)):.3f} mm, max {max(totals):.3f} mm")
    return lines


def truth_check(records: list[dict], distance_tolerance_mm: float = contract.TOLERANCE_MM,
                angle_tolerance_deg: float = contract.TOLERANCE_DEG) -> analysis.TruthCheck:
    """Every CONVERGED trajectory's true entry, target and angle errors against the default
    tolerances (the goals' own: the CLI sends 0, the defaults)."""
    converged = [r for r in records if r["status"] == contract.Status.CONVERGED.name]
    checked = [r for r in converged if r.get("true_entry_error_mm") is not None]
    outside = [f"{r['name']}: true entry {r['true_entry_error_mm']:.3f} mm, target {r['true_target_error_mm']:.3f} mm, "
               f"angle {r['true_angle_error_deg']:.4f} deg (tolerance {distance_tolerance_mm:g} mm, "
               f"{angle_tolerance_deg:g} deg)"
               for r in checked if not (r["true_entry_error_mm"] < distance_tolerance_mm
                                        and r["true_target_error_mm"] < distance_tolerance_mm
                                        and r["true_angle_error_deg"] < angle_tolerance_deg)]
    return analysis.TruthCheck(len(converged), len(checked), outside, "no ground truth on the graph")


def exit_code(records: list[dict]) -> int:
    """0 only when there were trajectories and every one CONVERGED."""
    return 0 if records and all(r["status"] == contract.Status.CONVERGED.name for r in records) else 1


