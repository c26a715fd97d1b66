"""The robustness study's analysis (Comparetti et al. 2014, §3–4, Table 2, Figures 3–4), ROS-free.

Runs the one-at-a-time sweep on the batch simulator (:mod:`targeting_core.sweep`), finds
N^θ_MAX, fits the iterations' exponential growth, sets the linearised theory and the paper's
numbers beside them, and runs the extensions (gain study, noise Monte-Carlo). The argument
types of ``scripts/sweep`` live here too, so every front end parses poses and gains the same
way. The figures are in :mod:`targeting_study.study_figures`, the command line in
:mod:`targeting_study.sweep_cli`.

Definitions: a case converges when the residual is within the tolerances (default 0.8 mm and
0.05°) after at most the move cap (default 100). N^θ_MAX of a parameter is the largest N^θ of
the grid such that every case of that parameter's sweep converges at it and at every smaller
N^θ.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import pathlib
import sys
import time
import warnings
from collections.abc import Sequence

import numpy as np

from targeting_core import contract, law, se3, sweep
from targeting_study import perturbations as pert

#: What the paper reports (§4 and Figures 3–4). None: not reported as a number.
PAPER = {
    "B0_theta": {"n_theta_max_deg": 55.0, "text": "around 55 deg", "iterations_at_max": 65.0,
                 "iterations_text": "around 65 (Fig. 3, simulation)"},
    "B0_d": {"n_theta_max_deg": 54.25, "text": "54.25 deg", "iterations_at_max": 65.0,
             "iterations_text": "around 65 (Fig. 3, simulation)"},
    "T_theta": {"n_theta_max_deg": 57.5, "text": "around 57.5 deg", "iterations_at_max": 95.0,
                "iterations_text": "around 95 (Fig. 3, simulation)"},
    "T_d": {"n_theta_max_deg": 57.5, "text": "around 57.5 deg", "iterations_at_max": None,
            "iterations_text": "not stated for the simulation (experiments: > 100 beyond 40 mm)"},
    "overall": {"n_theta_max_deg": 55.0, "text": "convergence until N^theta around 55 deg (Fig. 4)"},
    "fit": {"model": "a*exp(b*N_theta)+c", "parameters": None,
            "text": "exponential growth of the iterations with N^theta; coefficients not reported"},
    "pearson": {"text": "iterations almost independent of B_0 and T at N^theta_MAX (alpha = 0.05)"},
}

DEFAULT_GAINS = (1.0, 0.8, 0.6, 0.5, 0.4)
GAIN_STUDY_N_MAX_DEG = 90.0

SINGLE_FRAME_NOISE_MM = 0.06
"""Certus-like position noise of the scene's tool DRF for ONE tracker frame, per axis (4
markers 55–95 mm apart, 0.1–0.15 mm marker noise)."""
SINGLE_FRAME_NOISE_DEG = 0.075
"""The same for the rotation, per axis."""
DEFAULT_NOISE_FRAMES = 10
"""Frames averaged per measurement in the noise Monte-Carlo. The study's published numbers
use 10; the ``/targeting`` node averages ``contract.SETTLE_SAMPLES`` (50) by default."""


# --------------------------------------------------------------------------- argument types

def vector(text: str, length: int, what: str) -> np.ndarray:
    """``length`` finite numbers separated by spaces or commas."""
    try:
        values = np.array([float(v) for v in text.replace(",", " ").split()], dtype=float)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: expected {length} numbers, got {text!r}") from None
    if values.shape != (length,) or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"{what}: expected {length} finite numbers, got {text!r}")
    return values


def pose_arg(text: str) -> np.ndarray:
    """'x y z rx ry rz': position in mm and rotation vector in degrees."""
    v = vector(text, 6, "pose")
    return se3.make_pose(se3.so3_exp(np.radians(v[3:])), v[:3])


def axis_arg(text: str) -> np.ndarray:
    """'x y z', normalised; the zero vector is refused."""
    v = vector(text, 3, "axis")
    if np.linalg.norm(v) < 1e-9:
        raise argparse.ArgumentTypeError("axis must not be the zero vector")
    return v / np.linalg.norm(v)


def positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def non_negative(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def gain_arg(text: str) -> float:
    """A gain of the law, in (0, 1]."""
    value = float(text)
    if not (math.isfinite(value) and 0.0 < value <= 1.0):
        raise argparse.ArgumentTypeError(f"gain must be in (0, 1], got {text!r}")
    return value


# --------------------------------------------------------------------------- statistics

def contiguous_max(n_theta_deg: np.ndarray, converged: np.ndarray) -> float | None:
    """Largest N^θ such that ``converged`` holds there and at every smaller N^θ.

    ``converged``: bool array ``(n_theta, ...)``; all trailing cases must converge.
    """
    ok = np.all(converged.reshape(converged.shape[0], -1), axis=1)
    if not ok[0]:
        return None
    k = int(np.argmin(ok)) if not np.all(ok) else ok.size
    return float(n_theta_deg[k - 1])


def contiguous_max_per_case(n_theta_deg: np.ndarray, converged: np.ndarray) -> np.ndarray:
    """:func:`contiguous_max` for every case column separately (NaN if θ = 0 fails)."""
    ok = np.cumprod(converged, axis=0).astype(bool)
    count = ok.sum(axis=0)
    return np.where(count > 0, n_theta_deg[np.maximum(count - 1, 0)], np.nan)


def exp_model(x, a, b, c):
    """The fitted growth model ``a·e^(b·x) + c``."""
    return a * np.exp(b * x) + c


def fit_exponential(x: np.ndarray, y: np.ndarray) -> dict:
    """Least-squares fit of ``a·e^(b·x) + c`` with its R² (x in degrees)."""
    from scipy.optimize import curve_fit

    x = np.asarray(x, float)
    y = np.asarray(y, float)
    result = {"model": "a*exp(b*N_theta_deg)+c", "a": None, "b": None, "c": None, "r_squared": None,
              "n_points": int(x.size), "range_deg": [float(x.min()), float(x.max())] if x.size else None}
    if x.size < 4 or np.ptp(y) == 0:
        result["note"] = "too few points or constant data to fit"
        return result
    b0 = 0.1
    span = max(np.ptp(y), 1.0)
    a0 = span / max(np.expm1(b0 * np.ptp(x)), 1e-9)
    c0 = float(y.min()) - a0 * math.exp(b0 * float(x.min()))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            (a, b, c), _ = curve_fit(exp_model, x, y, p0=(a0, b0, c0), maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        result["note"] = f"fit failed: {exc}"
        return result
    resid = y - exp_model(x, a, b, c)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    result.update(a=float(a), b=float(b), c=float(c),
                  r_squared=float(1.0 - np.sum(resid ** 2) / ss_tot) if ss_tot > 0 else None)
    return result


def pearson(values: np.ndarray, iterations: np.ndarray) -> dict:
    """Pearson r and two-sided p between a parameter and the iterations (None if constant)."""
    from scipy import stats

    values = np.asarray(values, float)
    iterations = np.asarray(iterations, float)
    if values.size < 3 or np.ptp(values) == 0 or np.ptp(iterations) == 0:
        return {"r": None, "p": None, "significant": None,
                "note": "iterations constant over the parameter" if np.ptp(iterations) == 0 else "too few values"}
    r, p = stats.pearsonr(values, iterations)
    return {"r": float(r), "p": float(p), "significant": bool(p < 0.05)}


def quantiles(x: np.ndarray, qs=(5, 25, 50, 75, 95)) -> dict | None:
    """``{"p5": ..., ...}`` of ``x``; None when empty."""
    x = np.asarray(x, float)
    if x.size == 0:
        return None
    return {f"p{q}": float(v) for q, v in zip(qs, np.percentile(x, qs), strict=True)}


def json_default(value):
    """``json.dumps`` hook for numpy scalars and arrays."""
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value)}")


# --------------------------------------------------------------------------- the sweep

@dataclasses.dataclass
class OneAtATime:
    """Cases of a one-at-a-time sweep: ``iterations[i_theta, i_case]``."""

    n_theta_deg: np.ndarray
    parameter: np.ndarray          # (cases,) perturbation key of each case
    value: np.ndarray              # (cases,) its value (deg or mm)
    base_T_tcp0: np.ndarray        # (cases, 4, 4)
    loc_T_target: np.ndarray       # (cases, 4, 4)
    iterations: np.ndarray         # (n_theta, cases)
    theory: np.ndarray             # (n_theta, cases) linearised prediction
    start_mm: np.ndarray           # (cases,)
    start_deg: np.ndarray          # (cases,)
    gain: float
    elapsed_s: float
    law: str = contract.Law.PAPER.label
    """The correction law simulated, by its label (:data:`targeting_core.contract.LAW_LABELS`)."""


class Progress:
    """tqdm progress bar over cases (a no-op when disabled)."""

    def __init__(self, total: int, desc: str, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=total, desc=desc, unit="case", unit_scale=True, leave=False,
                            file=sys.stderr, mininterval=0.2)

    def __call__(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def one_at_a_time(study: pert.Study, n_theta_deg: np.ndarray, theta_step: float | None,
                  d_step: float | None, tol_mm: float, tol_deg: float, max_iter: int, gain: float,
                  chunk_size: int = sweep.DEFAULT_CHUNK_SIZE, progress: bool = False,
                  desc: str = "sweep", law_name: str = contract.Law.PAPER.label) -> OneAtATime:
    """Simulate every perturbation value (one at a time) at every N^θ with the law ``law_name``."""
    keys, values, bases, targets = [], [], [], []
    for key in pert.PERTURBATIONS:
        step = theta_step if key.endswith("theta") else d_step
        v = pert.grid_values(key, step)
        b0, tg = study.poses(key, v)
        keys += [key] * v.size
        values.append(v)
        bases.append(b0)
        targets.append(tg)
    base_T_tcp0 = np.concatenate(bases)
    loc_T_target = np.concatenate(targets)
    n_pose = pert.calibration_error(n_theta_deg, study.n_axis)
    bar = Progress(n_theta_deg.size * base_T_tcp0.shape[0], desc, progress)
    start = time.perf_counter()
    try:
        iterations = sweep.simulate(base_T_tcp0[None], loc_T_target[None], n_pose[:, None], tol_mm, tol_deg,
                                    max_iter, gain, chunk_size=chunk_size, progress=bar, law=law_name)
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    tool_T_target0 = se3.inverse(base_T_tcp0) @ loc_T_target
    theory = law.linear_iterations(tool_T_target0[None], n_pose[:, None], tol_mm, tol_deg, max_iter, gain)
    start_mm, start_deg = se3.distance_mm_deg(tool_T_target0, length_unit_m=False)
    return OneAtATime(n_theta_deg, np.array(keys), np.concatenate(values), base_T_tcp0, loc_T_target,
                      iterations, theory, start_mm, start_deg, gain, elapsed, law_name)


def analyse_one_at_a_time(res: OneAtATime) -> dict:
    """N^θ_MAX, iterations and Pearson per parameter, the fit and the theory."""
    converged = res.iterations >= 0
    per_parameter = {}
    for key in pert.PERTURBATIONS:
        cols = res.parameter == key
        n_max = contiguous_max(res.n_theta_deg, converged[:, cols])
        per_value = contiguous_max_per_case(res.n_theta_deg, converged[:, cols])
        entry = {"label": pert.TABLE2[key].label, "unit": pert.TABLE2[key].unit,
                 "values": [float(res.value[cols].min()), float(res.value[cols].max())],
                 "n_cases_per_n_theta": int(cols.sum()),
                 "n_theta_max_deg": n_max,
                 "n_theta_max_per_value_deg": {"min": float(np.nanmin(per_value)), "max": float(np.nanmax(per_value))}
                 if np.any(np.isfinite(per_value)) else None,
                 "paper": PAPER[key]}
        if n_max is not None:
            row = int(np.flatnonzero(res.n_theta_deg == n_max)[0])
            its = res.iterations[row, cols]
            entry["iterations_at_max"] = {"min": int(its.min()), "median": float(np.median(its)),
                                          "max": int(its.max())}
            entry["linear_theory_iterations_at_max"] = {"min": int(res.theory[row, cols].min()),
                                                        "max": int(res.theory[row, cols].max())}
            entry["pearson_at_max"] = pearson(res.value[cols], its)
            entry["difference_to_paper_deg"] = n_max - PAPER[key]["n_theta_max_deg"]
        per_parameter[key] = entry

    overall = contiguous_max(res.n_theta_deg, converged)
    all_ok = np.all(converged, axis=1)
    max_its = np.where(all_ok, res.iterations.max(axis=1), -1)
    theory_ok = np.all(res.theory >= 0, axis=1)
    theory_max = np.where(theory_ok, res.theory.max(axis=1), -1)
    fit_rows = res.n_theta_deg <= (overall if overall is not None else -1)
    fit = fit_exponential(res.n_theta_deg[fit_rows], max_its[fit_rows].astype(float))
    rho_at_max = float(law.spectral_radius(np.radians(overall), res.gain)) if overall is not None else None
    return {
        "law": res.law,
        "n_theta_max_deg": {k: v["n_theta_max_deg"] for k, v in per_parameter.items()},
        "overall_n_theta_max_deg": overall,
        "parameters": per_parameter,
        "fit": fit,
        "theory": {
            "law": "paper's (the adaptive law has no such limit: docs/adaptive_law.md)",
            "statement": "linearised: the error perpendicular to N's axis shrinks by |1 - k e^(i N^theta)| per move "
                         "(2 sin(N^theta/2) for k = 1), the error along it by |1 - k|",
            "convergence_limit_deg": float(law.convergence_limit_deg(res.gain)),
            "spectral_radius_at_overall_max": rho_at_max,
            "linear_theory_overall_n_theta_max_deg": contiguous_max(res.n_theta_deg, res.theory >= 0),
        },
        "max_iterations_vs_n_theta": {
            "n_theta_deg": [float(v) for v in res.n_theta_deg],
            "max_iterations": [int(v) if v >= 0 else None for v in max_its],
            "linear_theory_max_iterations": [int(v) if v >= 0 else None for v in theory_max],
            "n_failed": [int(v) for v in (~converged).sum(axis=1)],
        },
        "start_residual": {"translation_mm": [float(res.start_mm.min()), float(res.start_mm.max())],
                           "rotation_deg": [float(res.start_deg.min()), float(res.start_deg.max())]},
    }


def write_cases_csv(path: pathlib.Path, res: OneAtATime) -> None:
    """One row per simulated case of a one-at-a-time sweep."""
    n_theta = np.repeat(res.n_theta_deg, res.value.size)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["parameter", "value", "unit", "n_theta_deg", "gain", "iterations", "converged",
                         "linear_theory_iterations", "start_translation_mm", "start_rotation_deg"])
        units = np.array([pert.TABLE2[k].unit for k in res.parameter])
        cases = res.value.size
        its = res.iterations.reshape(-1)
        theory = res.theory.reshape(-1)
        gain = f"{res.gain:g}"
        for i in range(its.size):
            c = i % cases
            writer.writerow([res.parameter[c], f"{res.value[c]:g}", units[c], f"{n_theta[i]:g}", gain,
                             int(its[i]), int(its[i] >= 0), int(theory[i]),
                             f"{res.start_mm[c]:.4f}", f"{res.start_deg[c]:.4f}"])


# --------------------------------------------------------------------------- extensions

def gain_study(study: pert.Study, gains: Sequence[float], n_step: float, theta_step: float | None,
               d_step: float | None, tol_mm: float, tol_deg: float, max_iter: int,
               chunk_size: int = sweep.DEFAULT_CHUNK_SIZE, progress: bool = False) -> dict:
    """N^θ_MAX and max iterations vs N^θ (0–90°) for several gains."""
    n_theta = np.arange(0.0, GAIN_STUDY_N_MAX_DEG + 1e-9, n_step)
    rows = []
    for k in gains:
        res = one_at_a_time(study, n_theta, theta_step, d_step, tol_mm, tol_deg, max_iter, k,
                            chunk_size, progress, desc=f"gain {k:g}")
        converged = res.iterations >= 0
        all_ok = np.all(converged, axis=1)
        rows.append({
            "gain": float(k),
            "n_theta_max_deg": contiguous_max(n_theta, converged),
            "convergence_limit_deg": float(law.convergence_limit_deg(k)),
            "linear_theory_n_theta_max_deg": contiguous_max(n_theta, res.theory >= 0),
            "iterations_at_10_deg": int(res.iterations[np.argmin(np.abs(n_theta - 10.0))].max()),
            "n_theta_deg": [float(v) for v in n_theta],
            "max_iterations": [int(v) if ok else None
                               for v, ok in zip(res.iterations.max(axis=1), all_ok, strict=True)],
            "elapsed_s": res.elapsed_s,
        })
    return {"gains": rows, "n_theta_range_deg": [0.0, GAIN_STUDY_N_MAX_DEG],
            "note": "finite cap: a small gain converges for larger N^theta but needs more moves "
                    "(at small N^theta the error shrinks only by 1 - k per move), so N^theta_MAX within "
                    "the cap stays below the asymptotic limit acos(k/2)"}


def noise_study(res: OneAtATime, study: pert.Study, *, noise_mm: float, noise_deg: float, frames: int,
                trials: int, seed: int, tol_mm: float, tol_deg: float, max_iter: int,
                chunk_size: int = sweep.DEFAULT_CHUNK_SIZE, progress: bool = False) -> dict:
    """Seeded Monte-Carlo over the same cases with Certus-like measurement noise: ``noise_mm``
    and ``noise_deg`` per axis for one frame, averaged over ``frames`` (σ / √frames)."""
    frames = max(int(frames), 1)
    sigma_mm = noise_mm / math.sqrt(frames)
    sigma_deg = noise_deg / math.sqrt(frames)
    trials = max(int(trials), 1)
    n_pose = pert.calibration_error(res.n_theta_deg, study.n_axis)
    bases = np.tile(res.base_T_tcp0, (trials, 1, 1))
    targets = np.tile(res.loc_T_target, (trials, 1, 1))
    bar = Progress(res.n_theta_deg.size * bases.shape[0], "noise", progress)
    start = time.perf_counter()
    try:
        out = sweep.simulate(bases[None], targets[None], n_pose[:, None], tol_mm, tol_deg, max_iter,
                             res.gain, noise_mm=sigma_mm, noise_deg=sigma_deg, seed=seed,
                             chunk_size=chunk_size, return_details=True, progress=bar, law=res.law)
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    ok = out.iterations >= 0
    per = []
    for i, theta in enumerate(res.n_theta_deg):
        sel = ok[i]
        per.append({
            "n_theta_deg": float(theta),
            "success_rate": float(sel.mean()),
            "deterministic_success_rate": float((res.iterations[i] >= 0).mean()),
            "iterations": quantiles(out.iterations[i][sel]),
            "final_translation_mm": quantiles(out.translation_error_mm[i][sel], (50, 95)),
            "final_rotation_deg": quantiles(out.rotation_error_deg[i][sel], (50, 95)),
        })
    deterministic_max = contiguous_max(res.n_theta_deg, res.iterations >= 0)
    return {
        "law": res.law,
        "sigma_per_axis_mm": sigma_mm, "sigma_per_axis_deg": sigma_deg,
        "single_frame_sigma_mm": noise_mm, "single_frame_sigma_deg": noise_deg,
        "frames_averaged": frames, "trials_per_case": trials, "seed": seed,
        "model": "measured tool pose = true @ E, E = (exp(dw), dt), dw and dt Gaussian per axis in the tool frame; "
                 "stop test and correction use the measurement",
        "n_cases": int(out.iterations.size), "elapsed_s": elapsed,
        "overall_success_rate": float(ok.reshape(-1).mean()),
        "deterministic_n_theta_max_deg": deterministic_max,
        "success_rate_up_to_deterministic_n_theta_max": (
            float(ok[res.n_theta_deg <= deterministic_max].mean()) if deterministic_max is not None else None),
        "n_theta_max_deg": contiguous_max(res.n_theta_deg, ok),
        "iterations": quantiles(out.iterations[ok]),
        "final_translation_mm": quantiles(out.translation_error_mm[ok], (50, 95, 99)),
        "final_rotation_deg": quantiles(out.rotation_error_deg[ok], (50, 95, 99)),
        "per_n_theta": per,
    }
