"""The graph experiment's analysis and report (``scripts/sweep --graph``), ROS-free.

Reads each repeat's bag back (:mod:`targeting_bag.analysis`, matched to the runs by goal id),
aggregates the runs per case and N^θ (median and quartiles over repeats, non-converged runs
ranked above the cap), finds the graph's N^θ_MAX, runs the paper-model batch simulation
(``scripts/sweep --paper``) beside it and writes ``cases.csv``, the figures
(:mod:`targeting_bringup.graph_figures`), a self-contained ``report.html`` and ``summary.json``.

Two noiseless simulations stand beside the graph. The "matched" one
(:func:`targeting_bringup.graph_protocol.matched_simulation`) starts from the graph's own start
residuals; the paper-model one is ``scripts/sweep --paper`` itself (X = I, the unrolled poses,
Table 2 simulation steps). What is left between the graph and the matched simulation is
tracker noise, robot error, and the per-case scatter that the repeats average over.
"""

from __future__ import annotations

import argparse
import base64
import csv
import datetime
import html
import json
import math
import pathlib
import sys
import time
from collections.abc import Sequence

import numpy as np

from targeting_bringup.graph_figures import figure3_graph, figure4_graph, figure_status
from targeting_bringup.graph_protocol import (
    CONVERGED,
    CONVERGENCE_FAILURES,
    GEOMETRY_FAILURES,
    NOMINAL,
    PAPER_EXPERIMENT,
    REAL_SECONDS_PER_ITERATION,
    Case,
    Protocol,
)
from targeting_core import contract
from targeting_study import perturbations as pert
from targeting_study import study as st
from targeting_study import study_figures

SCHEMA = "keyhole-targeting/graph-sweep-summary/1"


# --------------------------------------------------------------------------- analysis

def analyse_bags(repeats: Sequence[dict], scene_truth) -> list[dict]:
    """Each run's outcome as read back from its repeat's bag (matched by goal id)."""
    from targeting_bag import analysis as an
    from targeting_bag.bagfile import BagError

    rows = []
    for info in repeats:
        goals, note = {}, ""
        if info.get("bag"):
            try:
                result = an.analyse_bag(info["bag"], scene_truth)
                goals = {g.goal_id: g for g in result.goals}
                info["bag_cut_short"] = result.cut_short
                info["bag_goals"] = len(result.goals)
                info["bag_duration_s"] = result.duration_s
            except BagError as exc:
                note = f"bag unreadable: {exc}"
        for run in info["runs"]:
            row = dict(run)
            goal = goals.get(run.get("goal_id", ""))
            row["bag"] = pathlib.Path(info["bag"]).name if info.get("bag") else ""
            row["from_bag"] = goal is not None
            if goal is not None:
                intervals = [h.interval_s for h in goal.history if h.interval_s is not None]
                row.update(status=goal.status, iterations=goal.iterations,
                           translation_error_mm=goal.translation_error_mm,
                           rotation_error_deg=goal.rotation_error_deg,
                           true_translation_error_mm=goal.true_translation_error_mm,
                           true_rotation_error_deg=goal.true_rotation_error_deg,
                           duration_s=goal.duration_s, measurements=len(goal.history),
                           median_iteration_s=float(np.median(intervals)) if intervals else None,
                           injected_from_bag_deg=goal.injected_calibration_error_deg,
                           agrees_with_action=(goal.iterations == run.get("iterations")
                                               and goal.status == run.get("status")))
            else:
                row["note"] = note or ("no goal sent" if not run.get("goal_id") else "goal not found in the bag")
            rows.append(row)
    return rows


def _iterations_value(row: dict) -> float:
    """Iterations of a run, +inf when it did not converge (counts as above the cap)."""
    return float(row["iterations"]) if row["status"] == CONVERGED else math.inf


def quartiles(values: Sequence[float]) -> dict:
    """Median and quartiles with non-converged runs (inf) ranked above every count; a
    quantile that falls on one is None (more than the cap)."""
    if not values:
        return {"q1": None, "median": None, "q3": None, "n": 0}
    x = np.sort(np.asarray(values, float))
    out = {"n": int(x.size)}
    for name, q in (("q1", 25), ("median", 50), ("q3", 75)):
        v = float(np.percentile(x, q, method="linear")) if np.all(np.isfinite(x)) else _inf_percentile(x, q)
        out[name] = v if math.isfinite(v) else None
    return out


def _inf_percentile(x: np.ndarray, q: float) -> float:
    pos = (x.size - 1) * q / 100.0
    lo, hi = int(math.floor(pos)), int(math.ceil(pos))
    if not math.isfinite(x[hi]):
        return math.inf
    return float(x[lo] + (x[hi] - x[lo]) * (pos - lo))


def _per_case(rows: Sequence[dict], cases: Sequence[Case], protocol: Protocol, matched: np.ndarray,
              batch_lookup: dict) -> list[dict]:
    """Per N^θ and case: its runs' statuses and iteration quartiles beside both simulations."""
    by = {}
    for row in rows:
        by.setdefault((row["case"], row["n_theta_deg"]), []).append(row)
    per_case = []
    for i_n, n_theta in enumerate(protocol.n_theta_deg):
        for i_c, case in enumerate(cases):
            runs = by.get((case.key, n_theta), [])
            per_case.append({
                "case": case.key, "parameter": case.parameter, "value": case.value, "n_theta_deg": n_theta,
                "feasible": case.feasible, "runs": len(runs), "statuses": _count(r["status"] for r in runs),
                "converged_fraction": (sum(r["status"] == CONVERGED for r in runs) / len(runs)) if runs else None,
                "iterations": quartiles([_iterations_value(r) for r in runs]),
                "matched_simulation_iterations": int(matched[i_n, i_c]),
                "batch_simulation_iterations": batch_lookup.get((case.parameter, case.value, n_theta)),
            })
    return per_case


def _failed(entry: dict, kinds: Sequence[str]) -> bool:
    """A per-case entry with a run that ended in one of ``kinds`` or in a status none of them names."""
    return any(entry["statuses"].get(s, 0) for s in kinds) or any(
        s not in (CONVERGED,) + CONVERGENCE_FAILURES + GEOMETRY_FAILURES for s in entry["statuses"])


def _n_max(entries: Sequence[dict], kinds: Sequence[str], n_theta_deg: Sequence[float]) -> float | None:
    """The largest N^θ up to which no entry :func:`_failed` with ``kinds`` (None: not even at the first)."""
    best = None
    for n_theta in n_theta_deg:
        at = [e for e in entries if e["n_theta_deg"] == n_theta]
        if not at or any(_failed(e, kinds) for e in at):
            break
        best = n_theta
    return best


def _parameter_entry(key: str, cases: Sequence[Case], per_case: Sequence[dict], protocol: Protocol,
                     matched: np.ndarray) -> dict:
    """One varied parameter (or the nominal case alone): its N^θ_MAX, the matched simulation's and
    where the cell's geometry got in the way."""
    members = [c.key for c in cases if c.parameter in (key, NOMINAL)]
    entries = [e for e in per_case if e["case"] in members]
    n_theta = np.asarray(protocol.n_theta_deg)

    def matched_max(cols):
        ok = matched[:, cols] >= 0 if np.any(cols) else np.ones((len(protocol.n_theta_deg), 1), bool)
        return st.contiguous_max(n_theta, ok)

    return {
        "label": pert.TABLE2[key].label if key in pert.TABLE2 else "nominal B_0, T",
        "unit": pert.TABLE2[key].unit if key in pert.TABLE2 else "",
        "values": [0.0] + list(protocol.values.get(key, ())),
        # The law's limit: no case that stayed in view and in reach failed to converge.
        "n_theta_max_deg": _n_max(entries, CONVERGENCE_FAILURES, protocol.n_theta_deg),
        # Strict: every case converged, whatever stopped it.
        "n_theta_max_all_cases_deg": _n_max(entries, CONVERGENCE_FAILURES + GEOMETRY_FAILURES, protocol.n_theta_deg),
        "matched_simulation_n_theta_max_deg": matched_max(np.array([c.key in members for c in cases])),
        "matched_simulation_n_theta_max_feasible_deg": matched_max(
            np.array([c.key in members and c.feasible for c in cases])),
        "not_visible_at_target": [c.value for c in cases if c.key in members and not c.visible_target],
        "not_visible_at_start": [c.value for c in cases if c.key in members and not c.visible_start],
        "not_reachable": [c.value for c in cases if c.key in members
                          and not (c.reachable_start and c.reachable_target)],
    }


def _figure4_table(rows: Sequence[dict], cases: Sequence[Case], protocol: Protocol, matched: np.ndarray) -> list:
    """Figure 4: per repeat, the maximum iterations over every case that did not stop for
    geometry (inf if one of them failed to converge); median and quartiles over repeats."""
    fig4 = []
    repeats = sorted({r["repeat"] for r in rows})
    feasible_cols = np.array([c.feasible for c in cases])
    for i_n, n_theta in enumerate(protocol.n_theta_deg):
        counted = [r for r in rows if r["n_theta_deg"] == n_theta and r["status"] not in GEOMETRY_FAILURES]
        per_repeat = []
        for rep in repeats:
            sel = [r for r in counted if r["repeat"] == rep]
            if sel:
                per_repeat.append(max(_iterations_value(r) for r in sel))
        geometry = sum(1 for r in rows if r["n_theta_deg"] == n_theta and r["status"] in GEOMETRY_FAILURES)
        m = matched[i_n, feasible_cols] if np.any(feasible_cols) else matched[i_n]
        fig4.append({"n_theta_deg": n_theta, "max_iterations": quartiles(per_repeat),
                     "per_repeat_max": [None if not math.isfinite(v) else int(v) for v in per_repeat],
                     "geometry_stops": geometry,
                     "all_runs_iterations": quartiles([_iterations_value(r) for r in counted]),
                     "matched_simulation_max_iterations": int(m.max()) if np.all(m >= 0) else None})
    return fig4


def aggregate(rows: Sequence[dict], cases: Sequence[Case], protocol: Protocol,
              matched: np.ndarray, batch_lookup: dict) -> dict:
    """Per case and N^θ: statuses, iteration quartiles over repeats, both simulations; the
    graph's N^θ_MAX; the Figure 4 table (max iterations over cases per repeat)."""
    per_case = _per_case(rows, cases, protocol, matched, batch_lookup)
    parameters = {key: _parameter_entry(key, cases, per_case, protocol, matched)
                  for key in [NOMINAL] + list(protocol.values)}
    return {"per_case": per_case, "parameters": parameters,
            "overall_n_theta_max_deg": _n_max(per_case, CONVERGENCE_FAILURES, protocol.n_theta_deg),
            "overall_n_theta_max_all_cases_deg": _n_max(per_case, CONVERGENCE_FAILURES + GEOMETRY_FAILURES,
                                                        protocol.n_theta_deg),
            "max_iterations_vs_n_theta": _figure4_table(rows, cases, protocol, matched)}


def fit_max_iterations(agg: dict) -> dict:
    """The exponential fit of the graph's Figure 4 medians (None coefficients below 4 points)."""
    table = agg["max_iterations_vs_n_theta"]
    x = np.array([r["n_theta_deg"] for r in table], float)
    med = np.array([np.nan if r["max_iterations"]["median"] is None else r["max_iterations"]["median"]
                    for r in table], float)
    ok = np.isfinite(med)
    return st.fit_exponential(x[ok], med[ok]) if np.sum(ok) >= 4 else {"a": None}


CSV_COLUMNS = ("repeat", "case", "parameter", "value", "unit", "n_theta_deg", "status", "iterations", "converged",
               "translation_error_mm", "rotation_error_deg", "true_translation_error_mm", "true_rotation_error_deg",
               "duration_s", "median_iteration_s", "measurements", "matched_simulation_iterations",
               "batch_simulation_iterations", "visible_start", "visible_target", "reachable_start",
               "reachable_target", "start_translation_mm",
               "start_rotation_deg", "from_bag", "goal_id", "bag", "message")


def write_cases_csv(path: pathlib.Path, rows: Sequence[dict], cases: Sequence[Case], protocol: Protocol,
                    matched: np.ndarray, batch_lookup: dict) -> None:
    """One row per run: the bag's outcome beside both simulations and the case's geometry."""
    index = {c.key: i for i, c in enumerate(cases)}
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for r in rows:
            case = cases[index[r["case"]]]
            i_n = protocol.n_theta_deg.index(r["n_theta_deg"])
            values = {**r, "parameter": case.parameter, "value": f"{case.value:g}", "unit": case.unit,
                      "converged": int(r["status"] == CONVERGED),
                      "matched_simulation_iterations": int(matched[i_n, index[r["case"]]]),
                      "batch_simulation_iterations": batch_lookup.get((case.parameter, case.value, r["n_theta_deg"]),
                                                                      ""),
                      "visible_start": int(case.visible_start), "visible_target": int(case.visible_target),
                      "reachable_start": int(case.reachable_start), "reachable_target": int(case.reachable_target),
                      "start_translation_mm": f"{case.start_mm:.3f}", "start_rotation_deg": f"{case.start_deg:.3f}",
                      "from_bag": int(bool(r.get("from_bag")))}
            out = []
            for col in CSV_COLUMNS:
                v = values.get(col, "")
                out.append(f"{v:.6g}" if isinstance(v, float) else ("" if v is None else v))
            writer.writerow(out)


def batch_simulation(study: pert.Study, args, fig_dirs) -> tuple[dict, st.OneAtATime, list[str]]:
    """``scripts/sweep --paper`` (Table 2 simulation steps) and its Figures 3-4."""
    n_theta = np.arange(0.0, pert.TABLE2["N_theta"].stop + 1e-9, pert.TABLE2["N_theta"].step)
    res = st.one_at_a_time(study, n_theta, None, None, args.tol_mm, args.tol_deg, args.max_iter, args.gain,
                           law_name=getattr(args, "law", contract.Law.PAPER.label))
    summary = st.analyse_one_at_a_time(res)
    summary["settings"] = {"max_iter": args.max_iter}
    figures = []
    if fig_dirs:
        figures += study_figures.figure3(res, summary, fig_dirs)
        figures += study_figures.figure4(res, summary, fig_dirs)
    return summary, res, figures


def batch_lookup(res: st.OneAtATime, protocol: Protocol) -> dict:
    """Paper-model simulation iterations at the graph's grid points (where they coincide)."""
    lookup = {}
    for n_theta in protocol.n_theta_deg:
        rows = np.flatnonzero(np.isclose(res.n_theta_deg, n_theta))
        if not rows.size:
            continue
        for key in pert.PERTURBATIONS:
            for value in (0.0,) + tuple(protocol.values.get(key, ())):
                cols = np.flatnonzero((res.parameter == key) & np.isclose(res.value, value))
                if cols.size:
                    lookup[(key if value != 0.0 else NOMINAL, value, n_theta)] = int(res.iterations[rows[0], cols[0]])
    return lookup


# --------------------------------------------------------------------------- the whole report

def report(args: argparse.Namespace, study: pert.Study, gstudy: pert.Study, protocol: Protocol,
           cases: Sequence[Case], matched: np.ndarray, repeats: Sequence[dict], started: float) -> dict:
    """Analyse the repeats' bags beside both simulations; write cases.csv, the figures,
    report.html and summary.json into ``args.out``, print the console table; the summary.

    ``gstudy`` is the study the graph ran (:func:`~targeting_bringup.graph_protocol.graph_study`),
    ``study`` the paper-model one; ``started`` the ``time.monotonic()`` of the command's start."""
    from targeting_bag.analysis import load_scene_truth

    out_dir = args.out
    fig_dirs = [] if args.no_figures else [out_dir] + ([args.figures_dir] if args.figures_dir else [])
    print("analysing the bags ...", flush=True)
    # (se3's log evaluates both branches of a np.where: its harmless 1/0 is silenced here)
    with np.errstate(divide="ignore", invalid="ignore"):
        rows = analyse_bags(repeats, load_scene_truth())
        batch_summary, batch_res, figures = batch_simulation(study, args, fig_dirs)
    lookup = batch_lookup(batch_res, protocol)
    agg = aggregate(rows, cases, protocol, matched, lookup)
    fit = fit_max_iterations(agg)
    write_cases_csv(out_dir / "cases.csv", rows, cases, protocol, matched, lookup)
    if fig_dirs and rows:
        figures += figure3_graph(agg, protocol, batch_summary, batch_res, args.max_iter, fig_dirs)
        figures += figure4_graph(agg, fit, batch_summary, args.max_iter, fig_dirs)
        figures += figure_status(agg, protocol, fig_dirs)

    index = {c.key: i for i, c in enumerate(cases)}
    extra = [r["iterations"] - int(matched[protocol.n_theta_deg.index(r["n_theta_deg"]), index[r["case"]]])
             for r in rows if r["status"] == CONVERGED
             and matched[protocol.n_theta_deg.index(r["n_theta_deg"]), index[r["case"]]] >= 0]
    intervals = [r["median_iteration_s"] for r in rows if r.get("median_iteration_s")]
    measurements = sum(int(r.get("measurements") or 0) for r in rows)
    moves = sum(int(r.get("iterations") or 0) for r in rows)
    per_it = float(np.median(intervals)) if intervals else None
    total_wall = time.monotonic() - started
    # On the real robot every motion (the corrections and the moves to B_0) with its
    # measurement takes about 3 s.
    real_estimate = REAL_SECONDS_PER_ITERATION * (moves + len(rows)) if rows else None
    timing = {
        "total_wall_s": total_wall,
        "per_repeat_wall_s": [r["wall_s"] for r in repeats],
        "median_startup_s": float(np.median([r["startup_s"] for r in repeats if "startup_s" in r]))
        if any("startup_s" in r for r in repeats) else None,
        "goals": len(rows), "measurements": measurements, "corrective_moves": moves,
        "median_seconds_per_iteration": per_it,
        "speed_up_per_iteration": REAL_SECONDS_PER_ITERATION / per_it if per_it else None,
        "real_time_estimate_s": real_estimate,
        "speed_up_overall": real_estimate / total_wall if real_estimate else None,
        "real_time_model": "paper: ~3 s per motion + measurement; the estimate counts every motion "
                           "(the corrections and the moves to B_0) at 3 s",
        "graph_settings": {"time_scale": args.time_scale, "frame_rate_hz": args.frame_rate,
                           "settle_samples": args.settle_samples},
    }
    summary = {
        "schema": SCHEMA, "mode": "graph",
        "created": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "study": gstudy.to_dict(), "paper_model_study": study.to_dict(), "protocol": protocol.to_dict(),
        "settings": {"tol_mm": args.tol_mm, "tol_deg": args.tol_deg, "max_iter": args.max_iter, "gain": args.gain,
                     "law": getattr(args, "law", contract.Law.PAPER.label), "time_scale": args.time_scale,
                     "frame_rate_hz": args.frame_rate,
                     "settle_samples": args.settle_samples, "calibration": args.calibration,
                     "node_limits": bool(args.node_limits), "seed": args.seed, "record_all": bool(args.record_all),
                     "tracker_noise": "scene default (Certus-like marker noise)",
                     "robot_error": "lwr_sim default (kinematic error ~1.18 mm / 0.95 deg, repeatability 0.05 mm)"},
        "paper_experiment": PAPER_EXPERIMENT,
        "cases": [{"case": c.key, "parameter": c.parameter, "value": c.value, "visible_start": c.visible_start,
                   "visible_target": c.visible_target, "reachable_start": c.reachable_start,
                   "reachable_target": c.reachable_target, "start_translation_mm": c.start_mm,
                   "start_rotation_deg": c.start_deg} for c in cases],
        "overall_n_theta_max_deg": agg["overall_n_theta_max_deg"],
        "overall_n_theta_max_all_cases_deg": agg["overall_n_theta_max_all_cases_deg"],
        "n_theta_max_deg": {k: v["n_theta_max_deg"] for k, v in agg["parameters"].items()},
        "parameters": agg["parameters"],
        "max_iterations_vs_n_theta": agg["max_iterations_vs_n_theta"],
        "graph_fit": fit,
        "iterations_vs_matched_simulation": quartiles(extra) | {"runs": len(extra)} if extra else {},
        "runs_agreeing_with_action": sum(bool(r.get("agrees_with_action")) for r in rows),
        "runs_from_bag": sum(bool(r.get("from_bag")) for r in rows),
        "status_counts": _count(r["status"] for r in rows),
        "per_case": agg["per_case"],
        "batch_simulation": {k: batch_summary[k] for k in ("n_theta_max_deg", "overall_n_theta_max_deg", "fit",
                                                           "theory")},
        "timing": timing,
        "repeats": [{k: v for k, v in r.items() if k != "runs"} for r in repeats],
        "bags": [pathlib.Path(r["bag"]).parent.name + "/" + pathlib.Path(r["bag"]).name
                 for r in repeats if r.get("bag")],
    }
    summary["figures"] = sorted({pathlib.Path(f).name for f in figures if pathlib.Path(f).parent == out_dir})
    write_report(out_dir / "report.html", summary, out_dir)
    summary["figures"].append("report.html")
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default) + "\n")
    print_summary(summary)
    print(f"\nwrote {out_dir / 'summary.json'}, cases.csv, report.html and {len(summary['figures']) - 1} figure(s)")
    return summary


def _count(items) -> dict:
    """How often each item occurs, in order of first occurrence."""
    out: dict = {}
    for item in items:
        out[item] = out.get(item, 0) + 1
    return out


def json_default(value):
    """``json.dumps`` hook: numpy values as numbers, a non-finite float as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return st.json_default(value)


def print_summary(summary: dict, file=sys.stdout) -> None:
    """The console table: N^θ_MAX per parameter and the Figure 4 numbers."""
    print("\nGraph experiment (median over repeats; '>cap': not converged)", file=file)
    header = (f"{'varied':<16} {'graph':>7} {'all cases':>9} {'matched sim':>11} {'paper-model sim':>15} "
              f"{'paper exp.':>10}")
    print(header, file=file)
    print("-" * len(header), file=file)
    batch = summary["batch_simulation"]["n_theta_max_deg"]
    for key, p in summary["parameters"].items():
        print(f"{p['label']:<16} {_f(p['n_theta_max_deg']):>6}° {_f(p['n_theta_max_all_cases_deg']):>8}° "
              f"{_f(p['matched_simulation_n_theta_max_feasible_deg']):>10}° {_f(batch.get(key)):>14}° {'50':>9}°",
              file=file)
    print(f"overall N^θ_MAX: graph {_f(summary['overall_n_theta_max_deg'])}° (all cases "
          f"{_f(summary['overall_n_theta_max_all_cases_deg'])}°), paper-model simulation "
          f"{_f(summary['batch_simulation']['overall_n_theta_max_deg'])}°, paper experiments 50°", file=file)
    print(f"\n{'N^θ':>5} {'max its (median)':>16} {'quartiles':>13} {'matched sim':>11} {'geometry stops':>14}",
          file=file)
    for r in summary["max_iterations_vs_n_theta"]:
        m = r["max_iterations"]
        print(f"{r['n_theta_deg']:>4g}° {_f(m['median'], 'g', '>cap'):>16} "
              f"{_f(m['q1'], 'g', '>cap') + '-' + _f(m['q3'], 'g', '>cap'):>13} "
              f"{_f(r['matched_simulation_max_iterations'], 'g', '>cap'):>11} {r['geometry_stops']:>14}", file=file)
    t = summary["timing"]
    print(f"\nstatuses: {summary['status_counts']}; {summary['runs_from_bag']}/{t['goals']} runs read back from the "
          f"bags, {summary['runs_agreeing_with_action']} agree with the action results", file=file)
    print(f"speed: {_f(t['median_seconds_per_iteration'], '.3f')} s per iteration (real robot ~3 s): "
          f"{_f(t['speed_up_per_iteration'], '.0f')}x faster; whole run {t['total_wall_s']:.0f} s wall vs "
          f"~{_f(t['real_time_estimate_s'], '.0f')} s in real time ({_f(t['speed_up_overall'], '.1f')}x)", file=file)


# --------------------------------------------------------------------------- report.html

def _img(path: pathlib.Path, alt: str) -> str:
    if not path.is_file():
        return f"<p>(figure {html.escape(path.name)} not written)</p>"
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _table(columns, rows) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _f(v, spec="g", none="—"):
    return none if v is None else format(v, spec)


def differences(summary: dict) -> list[str]:
    """Why the graph's numbers differ from the simulations', with this run's numbers."""
    t = summary["timing"]
    n0 = next((r for r in summary["max_iterations_vs_n_theta"] if r["n_theta_deg"] == 0.0), None)
    extra = summary.get("iterations_vs_matched_simulation", {})
    lines = [
        "<b>Tracker noise.</b> The graph measures the tool by averaging "
        f"{summary['settings']['settle_samples']} tracker frames, which leaves about "
        f"{st.SINGLE_FRAME_NOISE_MM / math.sqrt(summary['settings']['settle_samples']):.3f} mm and "
        f"{st.SINGLE_FRAME_NOISE_DEG / math.sqrt(summary['settings']['settle_samples']):.3f}° of "
        f"noise per axis. Against a {summary['settings']['tol_deg']:g}° tolerance, the loop then stops only once a "
        "measurement falls inside it, "
        "so it takes a move or two more than the noiseless law"
        + (f" (median extra moves over the matched simulation, converged runs: {_f(extra.get('median'))}; "
           f"quartiles {_f(extra.get('q1'))} to {_f(extra.get('q3'))})" if extra else "")
        + ". Near the limit the noise also decides whether the last measurements dip under the tolerance "
          f"before the {summary['settings']['max_iter']}-move cap.",
        "<b>Robot error.</b> lwr_sim's true kinematics differ from the nominal model it reports (about 1.2 mm and "
        "1° over the workspace) and every motion scatters by its repeatability. The law corrects the robot's "
        "error the way it corrects N: even at N^θ = 0 one move is not enough"
        + (f" (N^θ = 0: max iterations median {_f(n0['max_iterations']['median'])})" if n0 else "")
        + ". The simulations have a perfect robot: exactly one move at N^θ = 0.",
        "<b>Averaging.</b> Each graph point is the median of "
        f"{summary['protocol']['repeats']} repeat(s), with quartiles, on a freshly started graph with new noise "
        "seeds. The simulations are deterministic: one value per case.",
        "<b>Geometry.</b> The graph's tool must stay inside the tracker's 42° visibility cone and the robot "
        "within reach. Cases whose target or path turns the markers away end TOOL_NOT_VISIBLE (the paper lost "
        "its markers for T^θ ≥ 42°), and those that leave the arm's reach end ROBOT_FAILED. They are shown as "
        "crosses and left out of N^θ_MAX, and the strict limit "
        "over all cases is reported beside it. The simulations see no camera.",
        "<b>Nominal poses.</b> The paper-model simulation (scripts/sweep --paper) uses X = I and the study's "
        "flange orientation. The graph uses the cell's true X (a 124° rotation) and the flange rolled onto the "
        "ready orientation, which changes the start residual a little. The matched simulation runs exactly the "
        "graph's start residuals without noise, so it isolates noise and robot error.",
        "<b>Grid.</b> The graph's N^θ steps are the paper's experimental 10°: its N^θ_MAX is a grid value (the "
        "limit lies between it and the next step), while the paper-model simulation resolves 0.25°.",
        f"<b>Speed.</b> {t.get('median_seconds_per_iteration') or float('nan'):.3f} s per iteration (motion and "
        f"measurement) against ~{REAL_SECONDS_PER_ITERATION:g} s on the real robot: "
        f"{t.get('speed_up_per_iteration') or float('nan'):.0f}× faster than real time.",
    ]
    return lines


def write_report(path: pathlib.Path, summary: dict, out_dir: pathlib.Path) -> None:
    """The self-contained HTML report: the batch simulation and the graph experiment side by side."""
    params = summary["parameters"]
    batch = summary.get("batch_simulation") or {}
    rows = []
    for key, p in params.items():
        b = (batch.get("n_theta_max_deg") or {}).get(key) if key != NOMINAL else None
        paper_sim = st.PAPER.get(key, {}).get("n_theta_max_deg") if key != NOMINAL else None
        rows.append([p["label"], _f(p["n_theta_max_deg"]), _f(p["n_theta_max_all_cases_deg"]),
                     _f(p["matched_simulation_n_theta_max_feasible_deg"]), _f(b), "50", _f(paper_sim),
                     ", ".join(f"{v:g}" for v in p["not_visible_at_target"]) or "—",
                     ", ".join(f"{v:g}" for v in p["not_reachable"]) or "—"])
    fig4_rows = [[_f(r["n_theta_deg"]), _f(r["max_iterations"]["median"], "g", "> cap"),
                  f"{_f(r['max_iterations']['q1'], 'g', '> cap')} – {_f(r['max_iterations']['q3'], 'g', '> cap')}",
                  _f(r["all_runs_iterations"]["median"], "g", "> cap"),
                  _f(r["matched_simulation_max_iterations"], "g", "> cap"), r["geometry_stops"]]
                 for r in summary["max_iterations_vs_n_theta"]]
    t = summary["timing"]
    timing_rows = [["wall time, whole command", f"{t['total_wall_s']:.1f} s"],
                   ["graph start-up per repeat (median)", f"{_f(t.get('median_startup_s'), '.1f')} s"],
                   ["targeting goals / measurements", f"{t['goals']} / {t['measurements']}"],
                   ["wall time per iteration (median over goals)",
                    f"{_f(t.get('median_seconds_per_iteration'), '.3f')} s"],
                   ["real robot per iteration (paper)", f"~{REAL_SECONDS_PER_ITERATION:g} s"],
                   ["speed-up per iteration", f"{_f(t.get('speed_up_per_iteration'), '.0f')}×"],
                   ["real-time estimate of this run / wall time",
                    f"{_f(t.get('real_time_estimate_s'), '.0f')} s / {t['total_wall_s']:.0f} s = "
                    f"{_f(t.get('speed_up_overall'), '.1f')}×"]]
    css = ("body{font-family:sans-serif;max-width:1250px;margin:1em auto;padding:0 1em}"
           "table{border-collapse:collapse;margin:.6em 0}td,th{border:1px solid #bbb;padding:2px 7px;"
           "font-size:13px;text-align:right}th{background:#eee}.pair{display:flex;gap:12px;flex-wrap:wrap}"
           ".pair div{flex:1;min-width:480px}.pair img{width:100%}li{margin:.35em 0}")
    s = summary["settings"]
    doc = [f"<!doctype html><html><head><meta charset='utf-8'><title>Robustness study: simulation and graph</title>"
           f"<style>{css}</style></head><body>",
           "<h1>Robustness study: batch simulation and graph experiment</h1>",
           f"<p>Generated {html.escape(summary['created'])} by <code>scripts/sweep --graph"
           f"{' --quick' if summary['protocol']['quick'] else ''}</code>. "
           f"Study: {html.escape(summary['study']['description'])}.</p>",
           "<h2>Batch simulation (paper model, <code>scripts/sweep --paper</code>)</h2>",
           "<p>Noiseless eq. (8) with X = I at the Table 2 simulation steps; N^θ_MAX per parameter: "
           + html.escape(", ".join(f"{k} {_f(v)}°" for k, v in (batch.get("n_theta_max_deg") or {}).items()))
           + f"; overall {_f(batch.get('overall_n_theta_max_deg'))}°.</p>",
           "<h2>Graph experiment (<code>scripts/sweep --graph</code>)</h2>",
           f"<p>The paper's experimental protocol through the running graph (lwr_sim time_scale {s['time_scale']:g}, "
           f"tracker {s['frame_rate_hz']:g} Hz, {s['settle_samples']} frames per measurement, calibration "
           f"{html.escape(s['calibration'])}, {'node clamps kept' if s['node_limits'] else 'no per-move clamp'}), "
           f"{summary['protocol']['repeats']} repeat(s) of N^θ "
           f"{', '.join(f'{v:g}' for v in summary['protocol']['n_theta_deg'])}°, "
           "recorded to MCAP and analysed from the bags. Tracker noise and robot error are on.</p>",
           "<h3>Figure 3 and Figure 4: simulation (left) and graph (right)</h3>",
           "<div class='pair'><div>" + _img(out_dir / "fig3_iterations_at_nmax.png", "simulation Fig. 3")
           + "</div><div>" + _img(out_dir / "graph_fig3_iterations.png", "graph Fig. 3") + "</div></div>",
           "<div class='pair'><div>" + _img(out_dir / "fig4_max_iterations.png", "simulation Fig. 4")
           + "</div><div>" + _img(out_dir / "graph_fig4_max_iterations.png", "graph Fig. 4") + "</div></div>",
           "<div class='pair'><div>" + _img(out_dir / "graph_status.png", "statuses") + "</div></div>",
           "<h3>N^θ_MAX [deg]</h3>",
           _table(["varied", "graph", "graph, all cases", "matched sim.", "paper-model sim.", "paper exp.",
                   "paper sim.", "T not visible at", "not reachable at"], rows),
           f"<p>Overall N^θ_MAX of the graph: <b>{_f(summary['overall_n_theta_max_deg'])}°</b> "
           f"(all cases, counting geometry stops: {_f(summary['overall_n_theta_max_all_cases_deg'])}°); "
           f"paper experiments 50°.</p>",
           "<h3>Maximum iterations vs N^θ</h3>",
           _table(["N^θ", "graph max (median)", "quartiles", "graph all runs (median)", "matched sim. max",
                   "geometry stops"], fig4_rows),
           "<h3>Why the graph differs from the simulation</h3><ul>"
           + "".join(f"<li>{line}</li>" for line in differences(summary)) + "</ul>",
           "<h3>Speed</h3>", _table(["", ""], timing_rows),
           "<p>Bags: " + html.escape(", ".join(summary["bags"])) + ". Per-run numbers: cases.csv; all numbers: "
           "summary.json.</p></body></html>"]
    path.write_text("\n".join(doc))
