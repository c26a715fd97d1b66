"""AX = YB when the noise is not what the solver assumes: refined (noise model estimated from
the residuals) against every OpenCV method and against refined with its model fixed.

Three noise models (per-axis 1-sigma, body frames; calibration.noise.NoiseModel) at two levels
L = (0.15 mm, 0.05 deg) and (0.5 mm, 0.2 deg):

* tracker, both DRFs: the tool DRF's and the base DRF's poses noisy by L (what refined's
  default model assumes);
* relative pose only: the relative pose A_i noisy by L in its own frame, the base DRF exact
  (a camera that sees one target; a base DRF averaged far longer than the tool);
* robot dominated: the reported flange pose noisy by L, both DRFs by L / 5.

Every solver gets the same 20-pose data sets (synthetic.make_dataset's cell, its poses exact,
then the model's noise drawn) and knows nothing of the model: refined starts from the default
(Certus-like, both DRFs) model, as ``solve_axyb(..., "refined")`` does. Medians over seeded
trials of the rotation (deg) and translation (mm) errors of X = tcp_T_tool and Y = drf_T_base.
``python -m bench.bench_calibration_noise [--quick]`` prints the study as markdown tables.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from bench.bench_calibration import (
    CV_HAND_EYE,
    CV_ROBOT_WORLD,
    ERRORS,
    UNITS,
    _errors,
    check_conventions,
    opencv_hand_eye,
    opencv_robot_world,
)
from bench.common import Row
from calibration import solvers, synthetic
from calibration.noise import NOISE_BLOCKS, NoiseModel

LEVELS = ((0.15, 0.05), (0.5, 0.2))
MODELS = {
    "tracker, both DRFs": lambda mm, deg: NoiseModel(mm, deg),
    "relative pose only": lambda mm, deg: NoiseModel.relative_pose_only(mm, deg),
    "robot dominated": lambda mm, deg: NoiseModel(mm / 5, deg / 5, mm, deg),
}
REFINED, FIXED = "refined", "refined, model fixed"
OPENCV = tuple(f"cv {name}" for name in (*CV_ROBOT_WORLD, *CV_HAND_EYE))


def _solvers() -> dict:
    """Every solver of the study: name -> (drf_T_tool, base_T_tcp) -> (X, Y, estimated model or None)."""
    def refined(a, b, estimate):
        result = solvers.calibrate(a, b, method="refined", estimate_noise=estimate)
        return result.tcp_T_tool, result.drf_T_base, result.noise
    table = {REFINED: lambda a, b: refined(a, b, True), FIXED: lambda a, b: refined(a, b, False)}
    for name, flag in CV_ROBOT_WORLD.items():
        table[f"cv {name}"] = lambda a, b, f=flag: (*opencv_robot_world(a, b, f), None)
    for name, flag in CV_HAND_EYE.items():
        table[f"cv {name}"] = lambda a, b, f=flag: (*opencv_hand_eye(a, b, f), None)
    return table


def study(trials: int) -> list[dict]:
    """One entry per (model, level): median errors per solver, median estimated block
    1-sigmas, solve times."""
    table = _solvers()
    check_conventions({name: (lambda a, b, s=solve: s(a, b)[:2]) for name, solve in table.items()})
    cells = []
    for level_index, (mm, deg) in enumerate(LEVELS):
        for model_index, (model_name, make) in enumerate(MODELS.items()):
            model = make(mm, deg)
            errors = {name: [] for name in table}
            times = {REFINED: [], FIXED: []}
            estimated = []
            for trial in range(trials):
                seed = 100_000 * (1 + level_index) + 10_000 * model_index + trial
                exact = synthetic.make_dataset(seed, tracker_translation_noise_mm=0.0, tracker_rotation_noise_deg=0.0)
                drf_T_tool, base_T_tcp = model.perturb(exact.drf_T_tool, exact.base_T_tcp,
                                                       np.random.default_rng(seed))
                for name, solve in table.items():
                    start = time.perf_counter()
                    tcp_T_tool, drf_T_base, noise = solve(drf_T_tool, base_T_tcp)
                    if name in times:
                        times[name].append(time.perf_counter() - start)
                    if name == REFINED:
                        estimated.append(np.sqrt(noise.block_variances()))
                    errors[name].append(_errors(tcp_T_tool, drf_T_base, exact))
            cells.append({"model": model_name, "level": f"{mm} mm / {deg} deg", "trials": trials,
                          "medians": {name: np.median(np.array(v), axis=0) for name, v in errors.items()},
                          "estimated_sigma": np.median(np.array(estimated), axis=0),
                          "true_sigma": np.sqrt(model.block_variances()),
                          "solve_ms": {name: 1e3 * statistics.median(v) for name, v in times.items()}})
    return cells


def _best_opencv(medians: dict, k: int) -> str:
    return min(OPENCV, key=lambda name: medians[name][k])


def rows_of(cells: list[dict]) -> list[Row]:
    rows: list[Row] = []
    wins = 0
    for cell in cells:
        medians, label = cell["medians"], f"{cell['model']}, {cell['level']}"
        cell_wins = True
        for k, (err_name, unit) in enumerate(zip(ERRORS, UNITS, strict=True)):
            best = _best_opencv(medians, k)
            value = float(medians[REFINED][k])
            met = value <= medians[best][k]
            cell_wins &= bool(met)
            rows.append(Row("calibration_noise", f"{label}: {err_name} refined", value, unit,
                            f"<= best OpenCV ({best}: {medians[best][k]:.4g})", met,
                            f"model fixed: {medians[FIXED][k]:.4g}; median of {cell['trials']} trials"))
        wins += cell_wins
    rows.append(Row("calibration_noise", "cells where refined <= best OpenCV on all four errors", wins, "cells",
                    f"= {len(cells)}", wins == len(cells), "3 noise models x 2 levels"))
    for name in (REFINED, FIXED):
        ms = statistics.median(c["solve_ms"][name] for c in cells)
        rows.append(Row("calibration_noise", f"calibrate time {name}", ms, "ms", "< 100 ms" if name == REFINED else "",
                        ms < 100.0 if name == REFINED else None, "20 samples, median over the cells"))
    return rows


def run(quick: bool = False) -> list[Row]:
    return rows_of(study(20 if quick else 100))


def markdown(cells: list[dict]) -> str:
    """The study as two markdown tables: median errors per solver, estimated noise."""
    solvers_shown = (REFINED, FIXED, *OPENCV)
    head = ["noise model", "level", "error", *solvers_shown, "refined / best OpenCV"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for cell in cells:
        medians = cell["medians"]
        for k, (err_name, unit) in enumerate(zip(ERRORS, UNITS, strict=True)):
            best = _best_opencv(medians, k)
            values = [f"**{medians[n][k]:.4f}**" if n == best else f"{medians[n][k]:.4f}" for n in solvers_shown]
            ratio = medians[REFINED][k] / medians[best][k]
            lines.append(f"| {cell['model']} | {cell['level']} | {err_name} [{unit}] | " + " | ".join(values)
                         + f" | {ratio:.2f} |")
    lines += ["", "Median 1-sigma of each noise block as refined estimated it (true value in brackets):", ""]
    head = ["noise model", "level", *(f"{b} [{'mm' if b == 'translation' else 'deg'}]" for b in NOISE_BLOCKS),
            "refined calibrate ms", "fixed calibrate ms"]
    lines += ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for cell in cells:
        sigmas = [f"{e:.3f} ({t:.3f})" for e, t in zip(cell["estimated_sigma"], cell["true_sigma"], strict=True)]
        lines.append(f"| {cell['model']} | {cell['level']} | " + " | ".join(sigmas)
                     + f" | {cell['solve_ms'][REFINED]:.1f} | {cell['solve_ms'][FIXED]:.1f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.bench_calibration_noise", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="20 trials per cell instead of 100")
    args = parser.parse_args()
    cells = study(20 if args.quick else 100)
    print(markdown(cells))
    print()
    for row in rows_of(cells)[-3:]:
        print(f"{row.metric}: {row.value:.4g} {row.unit} (target {row.target}: {'met' if row.met else 'NOT met'})"
              if row.met is not None else f"{row.metric}: {row.value:.4g} {row.unit}")


if __name__ == "__main__":
    main()
