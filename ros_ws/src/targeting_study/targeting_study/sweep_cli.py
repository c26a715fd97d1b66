"""``scripts/sweep``: the paper's robustness study (Comparetti et al. 2014, §3–4, Table 2,
Figures 3–4), regenerated with the batch simulator, and its extensions.

Modes
-----
``--paper`` (default): every Table 2 perturbation of B_0 and T, one at a time, times every
N^θ (241 × 424 = 102,184 cases at the paper's steps). Writes into ``--out``:

* ``summary.json`` — N^θ_MAX per varied parameter, iterations there, Pearson r/p between
  iterations and the parameter at N^θ_MAX, the exponential fit a·e^(b·N^θ)+c of the maximum
  iterations vs N^θ with R², the linearised theory, the paper's values beside ours;
* ``cases.csv`` — one row per simulated case;
* ``fig3_iterations_at_nmax.png`` and ``fig4_max_iterations.png`` (paper style, theory drawn in).

``--grid A B``: two perturbations varied together on a coarser grid (default 5° / 5 mm),
every N^θ; writes ``summary.json``, ``grid_cases.csv`` and a heat map of N^θ_MAX.

``--law adaptive`` runs the adaptive law (:mod:`targeting_core.adaptive`, N^θ up to 180° by
default) with the same outputs; ``--law both`` runs both laws on one N^θ grid: the paper's
outputs as above, the adaptive law's beside them (``summary.json`` key ``adaptive``,
``cases_adaptive.csv``) and ``fig_laws_max_iterations.png`` with both laws in one figure.

Extensions (add to either mode): ``--gain K`` runs the law with gain K; ``--gain-study``
repeats the one-at-a-time sweep for several gains over N^θ up to 90° (theory: convergence
while |1 − k e^{iθ}| < 1); ``--noise`` adds a seeded Monte-Carlo with Certus-like tracker
noise (success rate, iteration and final-error quantiles per N^θ).

Definitions: a case converges when the residual is within 0.8 mm and 0.05° after at most
100 moves. N^θ_MAX of a parameter is the largest N^θ of the grid such that every case of
that parameter's sweep converges at it and at every smaller N^θ.

This module is the batch command line over :mod:`targeting_study.study` (analysis) and
:mod:`targeting_study.study_figures`; ``scripts/sweep`` reaches it through
``targeting_bringup.sweep_main``, which adds ``--graph`` (the experiment through the node graph).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import pathlib
import sys
import time
from collections.abc import Sequence

import numpy as np

from targeting_core import contract, se3, sweep
from targeting_study import perturbations as pert
from targeting_study import study as st
from targeting_study import study_figures as figures

SCHEMA = "keyhole-targeting/sweep-summary/1"
ADAPTIVE_N_MAX_DEG = 180.0
"""Default largest N^θ of a run with the adaptive law (it has no 60° limit)."""

BOTH = "both"
"""``--law both``: the paper's law and the adaptive law side by side on one grid."""

QUICK_STEPS = {"N_theta": 2.5, "theta": 10.0, "d": 25.0}
GRID_STEPS = {"theta": 5.0, "d": 5.0}
QUICK_GRID_STEPS = {"theta": 20.0, "d": 50.0}


# --------------------------------------------------------------------------- arguments

def build_parser() -> argparse.ArgumentParser:
    """The batch study's options (``targeting_bringup.sweep_main`` adds the graph's)."""
    parser = argparse.ArgumentParser(
        prog="scripts/sweep", formatter_class=argparse.RawDescriptionHelpFormatter,
        description=__doc__.split("Definitions:")[0].strip(),
        epilog=("Default study (--study scene): " + pert.SCENE_STUDY.description + ". Why: with "
                "identity nominal poses a rotation perturbation about N's own axis commutes with N "
                "and converges in one move (see --study identity), whereas the paper's Figure 3 "
                "shows 65-95 iterations; see docs/robustness_study.md.\n\n"
                "Poses are 'x y z rx ry rz' (mm, rotation vector in degrees); axes 'x y z'.\n"
                "Example: scripts/sweep --paper --gain-study --noise --out sweep-results"))
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--paper", action="store_true",
                      help="one-at-a-time Table 2 sweep (the default mode)")
    mode.add_argument("--grid", nargs=2, metavar=("A", "B"), choices=pert.PERTURBATIONS,
                      help=f"vary two perturbations at once on a 2-D grid; A, B from {', '.join(pert.PERTURBATIONS)}")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("sweep-results"),
                        help="output folder (created; default: %(default)s)")
    parser.add_argument("--figures-dir", type=pathlib.Path,
                        help="also write the PNG figures here (e.g. docs/figures)")
    parser.add_argument("--quick", action="store_true",
                        help=f"coarse grid for a fast look/tests: N^theta step {QUICK_STEPS['N_theta']} deg, "
                             f"perturbation steps {QUICK_STEPS['theta']} deg / {QUICK_STEPS['d']} mm")
    geometry = parser.add_argument_group("study geometry")
    geometry.add_argument("--study", choices=sorted(pert.STUDIES), default="scene",
                          help="nominal poses and axes: 'scene' (default) or 'identity' (the literal, "
                               "degenerate reading)")
    geometry.add_argument("--nominal-base", type=st.pose_arg, metavar="'X Y Z RX RY RZ'",
                          help="nominal start flange pose B_0 in the robot base frame (overrides --study)")
    geometry.add_argument("--nominal-target", type=st.pose_arg, metavar="'X Y Z RX RY RZ'",
                          help="nominal target T (overrides --study)")
    geometry.add_argument("--n-axis", type=st.axis_arg, metavar="'X Y Z'",
                          help="axis of the calibration error N in the tool frame (default: trisectrix 1 1 1)")
    geometry.add_argument("--rotation-axis", type=st.axis_arg, metavar="'X Y Z'",
                          help="axis of the B_0^theta and T^theta perturbations (default: trisectrix 1 1 1)")
    geometry.add_argument("--translation-direction", type=st.axis_arg, metavar="'X Y Z'",
                          help="direction of B_0^d and T^d (default: x rotated 30 deg about y, then 30 deg about x)")
    geometry.add_argument("--frame", choices=("base", "local"),
                          help="perturb pose components in the robot base frame ('base', default) or "
                               "right-multiply the perturbation in the pose's own frame ('local')")
    steps = parser.add_argument_group("grid steps (defaults: Table 2)")
    steps.add_argument("--n-step", type=st.positive, help="N^theta step in deg (Table 2: 0.25)")
    steps.add_argument("--n-max", type=st.positive, help="largest N^theta in deg (Table 2: 60)")
    steps.add_argument("--theta-step", type=st.positive, help="B_0^theta / T^theta step in deg (Table 2: 1)")
    steps.add_argument("--d-step", type=st.positive, help="B_0^d / T^d step in mm (Table 2: 1)")
    law_args = parser.add_argument_group("targeting law")
    law_args.add_argument("--tol-mm", type=st.positive, default=contract.TOLERANCE_MM,
                          help="translation tolerance (default: %(default)s mm)")
    law_args.add_argument("--tol-deg", type=st.positive, default=contract.TOLERANCE_DEG,
                          help="rotation tolerance (default: %(default)s deg)")
    law_args.add_argument("--max-iter", type=int, default=contract.MAX_ITERATIONS,
                          help="maximum corrective moves (default: %(default)s)")
    law_args.add_argument("--gain", type=st.gain_arg, default=contract.GAIN,
                          help="gain k in (0, 1] of the law (default: %(default)s, the paper's)")
    law_args.add_argument("--law", choices=(*contract.LAW_LABELS, BOTH), default=contract.Law.PAPER.label,
                          help="correction law: the paper's, the adaptive one, or both side by side "
                               "(default: %(default)s; with --graph: paper or adaptive)")
    ext = parser.add_argument_group("extensions")
    ext.add_argument("--gain-study", nargs="*", type=st.gain_arg, metavar="K",
                     help=f"also sweep these gains (default {' '.join(map(str, st.DEFAULT_GAINS))}) over "
                          f"N^theta up to {st.GAIN_STUDY_N_MAX_DEG:g} deg; writes gain_study.png")
    ext.add_argument("--noise", action="store_true",
                     help="also run a seeded Monte-Carlo with Certus-like tracker noise; writes noise.png")
    ext.add_argument("--noise-mm", type=st.non_negative, default=st.SINGLE_FRAME_NOISE_MM,
                     help="single-frame tool pose noise, per axis, mm (default: %(default)s)")
    ext.add_argument("--noise-deg", type=st.non_negative, default=st.SINGLE_FRAME_NOISE_DEG,
                     help="single-frame tool rotation noise, per axis, deg (default: %(default)s)")
    ext.add_argument("--noise-frames", type=int, default=st.DEFAULT_NOISE_FRAMES,
                     help="tracker frames averaged per measurement; noise scales by 1/sqrt (default: "
                          f"%(default)s; the /targeting node averages {contract.SETTLE_SAMPLES})")
    ext.add_argument("--trials", type=int, default=1, help="noisy repetitions of every case (default: %(default)s)")
    ext.add_argument("--seed", type=int, default=0, help="noise seed (default: %(default)s)")
    run_args = parser.add_argument_group("run")
    run_args.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run_args.add_argument("--no-progress", action="store_true", help="no progress bar")
    run_args.add_argument("--chunk-size", type=int, default=sweep.DEFAULT_CHUNK_SIZE,
                          help="cases per batch (bounds memory; default: %(default)s)")
    return parser


def study_from_args(args: argparse.Namespace) -> pert.Study:
    """The named study with any command-line overrides applied."""
    study = pert.STUDIES[args.study]
    changes = {}
    if args.nominal_base is not None:
        changes["base_T_tcp0"] = args.nominal_base
    if args.nominal_target is not None:
        changes["loc_T_target"] = args.nominal_target
    for name in ("n_axis", "rotation_axis", "translation_direction"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = tuple(float(v) for v in value)
    if args.frame is not None:
        changes["frame"] = args.frame
    if changes:
        study = study.replace(name=study.name + "+custom",
                              description=study.description + " (overridden on the command line: "
                              + ", ".join(sorted(changes)) + ")", **changes)
    return study


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> pert.Study:
    """Reject inconsistent options (``parser.error``, exit 2); the study they describe."""
    if args.max_iter < 0:
        parser.error("--max-iter must be >= 0")
    if args.chunk_size < 1 or args.trials < 1 or args.noise_frames < 1:
        parser.error("--chunk-size, --trials and --noise-frames must be >= 1")
    if args.law == BOTH and (args.grid or getattr(args, "graph", False)):
        parser.error("--law both: only with --paper (the one-at-a-time sweep)")
    try:
        return study_from_args(args)
    except (ValueError, se3.PoseError) as exc:
        parser.error(str(exc))


# --------------------------------------------------------------------------- grid mode

def grid_mode(study: pert.Study, args, n_theta: np.ndarray, out_dir: pathlib.Path, fig_dirs) -> dict:
    """``--grid A B``: both perturbations varied together at every N^θ; writes grid_cases.csv."""
    a, b = args.grid
    steps = QUICK_GRID_STEPS if args.quick else GRID_STEPS

    def step_of(key: str) -> float:
        return (args.theta_step or steps["theta"]) if key.endswith("theta") else (args.d_step or steps["d"])

    va, vb = pert.grid_values(a, step_of(a)), pert.grid_values(b, step_of(b))
    base_T_tcp0, loc_T_target = study.poses2((a, b), va, vb)
    n_pose = pert.calibration_error(n_theta, study.n_axis)
    bar = st.Progress(n_theta.size * va.size * vb.size, "grid", not args.no_progress)
    start = time.perf_counter()
    try:
        its = sweep.simulate(base_T_tcp0[None], loc_T_target[None], n_pose[:, None, None], args.tol_mm, args.tol_deg,
                             args.max_iter, args.gain, chunk_size=args.chunk_size, progress=bar, law=args.law)
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    converged = its >= 0
    n_max = st.contiguous_max_per_case(n_theta, converged.reshape(n_theta.size, -1)).reshape(va.size, vb.size)
    overall = st.contiguous_max(n_theta, converged)
    with (out_dir / "grid_cases.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([a, b, "n_theta_deg", "gain", "iterations", "converged"])
        for i, theta in enumerate(n_theta):
            for ia, x in enumerate(va):
                for ib, y in enumerate(vb):
                    it = int(its[i, ia, ib])
                    writer.writerow([f"{x:g}", f"{y:g}", f"{theta:g}", f"{args.gain:g}", it, int(it >= 0)])
    grid = {"parameters": [a, b], "values": {a: [float(va.min()), float(va.max()), float(step_of(a))],
                                            b: [float(vb.min()), float(vb.max()), float(step_of(b))]},
            "n_cases": int(its.size), "elapsed_s": elapsed, "overall_n_theta_max_deg": overall,
            "n_theta_max_deg": {"min": float(np.nanmin(n_max)), "max": float(np.nanmax(n_max))}
            if np.any(np.isfinite(n_max)) else None}
    if overall is not None:
        row = int(np.flatnonzero(n_theta == overall)[0])
        grid["iterations_at_overall_max"] = {"min": int(its[row].min()), "median": float(np.median(its[row])),
                                             "max": int(its[row].max())}
    if fig_dirs:
        grid["figures"] = figures.figure_grid(grid, n_max, va, vb, fig_dirs)
    return grid


# --------------------------------------------------------------------------- console

def _fmt(v, spec="g") -> str:
    return "—" if v is None else format(v, spec)


def _print_one_at_a_time(summary: dict, file) -> None:
    """N^θ_MAX per parameter beside the paper's, iterations, Pearson, the fit and the theory."""
    print(f"\nRobustness study ({summary['study']['name']}, {summary.get('law', contract.Law.PAPER.label)}'s law, "
          f"k = {summary['settings']['gain']:g}, "
          f"{summary['n_cases']:,} cases in {summary['elapsed_s']:.2f} s)", file=file)
    header = (f"{'parameter':<9} {'N^θ_MAX ours':>12} {'paper':>8} {'iter. at max (min/med/max)':>27} "
              f"{'paper':>6} {'Pearson r':>10} {'p':>9}")
    print(header, file=file)
    print("-" * len(header), file=file)
    for e in summary["parameters"].values():
        its = e.get("iterations_at_max")
        its_text = f"{its['min']}/{its['median']:g}/{its['max']}" if its else "—"
        pr = e.get("pearson_at_max") or {}
        print(f"{e['label']:<9} {_fmt(e['n_theta_max_deg']):>11}° {e['paper']['n_theta_max_deg']:>7g}° "
              f"{its_text:>27} {_fmt(e['paper']['iterations_at_max']):>6} "
              f"{_fmt(pr.get('r'), '.3f'):>10} {_fmt(pr.get('p'), '.2g'):>9}", file=file)
    fit = summary["fit"]
    th = summary["theory"]
    print(f"overall N^θ_MAX {_fmt(summary['overall_n_theta_max_deg'])}° (paper ~55°); linearised theory "
          f"{_fmt(th['linear_theory_overall_n_theta_max_deg'])}°, asymptotic limit {th['convergence_limit_deg']:g}°",
          file=file)
    if fit.get("a") is not None:
        print(f"fit max iterations = {fit['a']:.4g}·exp({fit['b']:.4g}·N^θ) + {fit['c']:.4g}, "
              f"R² = {fit['r_squared']:.4f} (N^θ 0–{fit['range_deg'][1]:g}°)", file=file)


def _print_adaptive(ad: dict, file) -> None:
    print(f"adaptive law on the same grid: overall N^θ_MAX {_fmt(ad['overall_n_theta_max_deg'])}°, per parameter "
          + ", ".join(f"{k} {_fmt(v)}°" for k, v in ad["n_theta_max_deg"].items())
          + f" ({ad['elapsed_s']:.1f} s)", file=file)


def _print_gain_study(gain_study: dict, file) -> None:
    print("\nGain study (N^θ up to 90°):", file=file)
    for row in gain_study["gains"]:
        print(f"  k = {row['gain']:<4g} N^θ_MAX {_fmt(row['n_theta_max_deg']):>6}°  linear theory "
              f"{_fmt(row['linear_theory_n_theta_max_deg']):>6}°  "
              f"limit acos(k/2) = {row['convergence_limit_deg']:.1f}°", file=file)


def _print_noise(nz: dict, file) -> None:
    its = nz["iterations"] or {}
    print(f"\nNoise Monte-Carlo ({nz['sigma_per_axis_mm']:.3g} mm, {nz['sigma_per_axis_deg']:.3g}° per axis, "
          f"seed {nz['seed']}): success {100 * nz['overall_success_rate']:.1f} % of {nz['n_cases']:,} "
          f"({100 * (nz['success_rate_up_to_deterministic_n_theta_max'] or 0):.2f} % up to the noise-free "
          f"N^θ_MAX {_fmt(nz['deterministic_n_theta_max_deg'])}°); "
          f"N^θ_MAX {_fmt(nz['n_theta_max_deg'])}°; iterations median {_fmt(its.get('p50'))}, "
          f"95 % {_fmt(its.get('p95'))}; final true error 95 %: "
          f"{_fmt((nz['final_translation_mm'] or {}).get('p95'), '.3f')} mm, "
          f"{_fmt((nz['final_rotation_deg'] or {}).get('p95'), '.4f')}°", file=file)


def _print_grid(g: dict, file) -> None:
    print(f"\nGrid {g['parameters'][0]} x {g['parameters'][1]}: {g['n_cases']:,} cases in {g['elapsed_s']:.2f} s; "
          f"N^θ_MAX over the grid {g['n_theta_max_deg']}; "
          f"all cells converge up to {_fmt(g['overall_n_theta_max_deg'])}°", file=file)


def print_table(summary: dict, file=sys.stdout) -> None:
    """The console summary: N^θ_MAX per parameter beside the paper's, the fit, the extensions."""
    if summary.get("parameters"):
        _print_one_at_a_time(summary, file)
    sections = ((contract.Law.ADAPTIVE.label, _print_adaptive), ("gain_study", _print_gain_study),
                ("noise", _print_noise), ("grid", _print_grid))
    for key, section in sections:
        if key in summary:
            section(summary[key], file)


# --------------------------------------------------------------------------- main

@dataclasses.dataclass(frozen=True)
class _Steps:
    """The N^θ grid and perturbation steps of a run (None: Table 2's simulation step)."""

    n_step: float
    n_max: float
    theta_step: float | None
    d_step: float | None

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> _Steps:
        """``--n-step``/``--n-max``/``--theta-step``/``--d-step``, else ``--quick``'s or Table 2's
        (N^θ to 180° for the adaptive law, which has no 60° limit)."""
        n_step = args.n_step or (QUICK_STEPS["N_theta"] if args.quick else pert.TABLE2["N_theta"].step)
        theta_step = args.theta_step or (QUICK_STEPS["theta"] if args.quick else None)
        d_step = args.d_step or (QUICK_STEPS["d"] if args.quick else None)
        paper_only = args.law == contract.Law.PAPER.label
        n_max = args.n_max or (pert.TABLE2["N_theta"].stop if paper_only else ADAPTIVE_N_MAX_DEG)
        return cls(n_step, n_max, theta_step, d_step)

    @property
    def n_theta_deg(self) -> np.ndarray:
        return np.arange(0.0, self.n_max + 1e-9, self.n_step)

    def to_dict(self) -> dict:
        return {"N_theta_deg": self.n_step, "N_theta_max_deg": self.n_max,
                "theta_deg": self.theta_step or pert.TABLE2["B0_theta"].step,
                "d_mm": self.d_step or pert.TABLE2["B0_d"].step}


def _summary_head(args: argparse.Namespace, study: pert.Study, steps: _Steps) -> dict:
    """What summary.json says about the run before any result."""
    return {
        "schema": SCHEMA,
        "mode": "grid" if args.grid else "paper",
        "study": study.to_dict(),
        "settings": {"tol_mm": args.tol_mm, "tol_deg": args.tol_deg, "max_iter": args.max_iter, "gain": args.gain,
                     "law": args.law,
                     "quick": bool(args.quick),
                     "steps": steps.to_dict(),
                     "model": "paper eq. (8): X = I, robot base = world, no noise unless stated"},
        "paper": st.PAPER,
    }


class _Run:
    """One batch run: its arguments, study, grid and output folders; each mode adds its part to
    ``summary`` and the figures it wrote to ``written``."""

    def __init__(self, args: argparse.Namespace, study: pert.Study) -> None:
        self.args, self.study = args, study
        self.steps = _Steps.from_args(args)
        self.n_theta = self.steps.n_theta_deg
        self.out_dir = args.out
        self.fig_dirs = [] if args.no_figures else [self.out_dir] + ([args.figures_dir] if args.figures_dir else [])
        self.progress = not args.no_progress
        self.law_settings = {"tol_mm": args.tol_mm, "tol_deg": args.tol_deg, "max_iter": args.max_iter}
        self.summary = _summary_head(args, study, self.steps)
        self.written: list[str] = []
        self.primary = args.law if args.law in contract.LAW_LABELS else contract.Law.PAPER.label  # both: paper's
        self.res: st.OneAtATime | None = None

    def sweep_all(self, law: str | None = None) -> st.OneAtATime:
        """The one-at-a-time sweep with ``law`` (default: the run's primary law)."""
        law = law or self.primary
        args = self.args
        return st.one_at_a_time(self.study, self.n_theta, self.steps.theta_step, self.steps.d_step, args.tol_mm,
                                args.tol_deg, args.max_iter, args.gain, args.chunk_size, self.progress,
                                desc=f"sweep ({law})", law_name=law)

    def grid(self) -> None:
        grid = grid_mode(self.study, self.args, self.n_theta, self.out_dir, self.fig_dirs)
        self.summary["grid"] = grid
        self.summary["n_cases"] = grid["n_cases"]
        self.summary["elapsed_s"] = grid["elapsed_s"]
        self.written += grid.pop("figures", [])

    def paper(self) -> None:
        """The one-at-a-time sweep, with ``--law both`` the adaptive law's beside it."""
        res = self.res = self.sweep_all()
        summary = self.summary
        summary["n_cases"] = int(res.iterations.size)
        summary["elapsed_s"] = res.elapsed_s
        summary.update(st.analyse_one_at_a_time(res))
        st.write_cases_csv(self.out_dir / "cases.csv", res)
        if self.fig_dirs:
            self.written += figures.figure3(res, summary, self.fig_dirs)
            self.written += figures.figure4(res, summary, self.fig_dirs)
        if self.args.law == BOTH:
            self.both_laws()

    def both_laws(self) -> None:
        adaptive = contract.Law.ADAPTIVE.label
        adaptive_res = self.sweep_all(adaptive)
        self.summary[adaptive] = {"elapsed_s": adaptive_res.elapsed_s, **st.analyse_one_at_a_time(adaptive_res)}
        st.write_cases_csv(self.out_dir / "cases_adaptive.csv", adaptive_res)
        if self.fig_dirs:
            self.written += figures.figure_laws({contract.Law.PAPER.label: self.summary,
                                                 adaptive: self.summary[adaptive]},
                                                self.summary["settings"]["max_iter"], self.fig_dirs)

    def gain_study(self) -> None:
        gains = self.args.gain_study or list(st.DEFAULT_GAINS)
        self.summary["gain_study"] = st.gain_study(self.study, gains, self.steps.n_step, self.steps.theta_step,
                                                   self.steps.d_step, **self.law_settings,
                                                   chunk_size=self.args.chunk_size, progress=self.progress)
        if self.fig_dirs:
            self.written += figures.figure_gain(self.summary["gain_study"]["gains"], self.fig_dirs)

    def noise(self) -> None:
        args = self.args
        if self.res is None:
            self.res = self.sweep_all()
        self.summary["noise"] = st.noise_study(self.res, self.study, noise_mm=args.noise_mm, noise_deg=args.noise_deg,
                                               frames=args.noise_frames, trials=args.trials, seed=args.seed,
                                               **self.law_settings, chunk_size=args.chunk_size,
                                               progress=self.progress)
        if self.fig_dirs:
            self.written += figures.figure_noise(self.summary["noise"], self.fig_dirs)

    def write(self, started: float) -> None:
        """summary.json, the console table and the list of what was written."""
        out_dir, summary = self.out_dir, self.summary
        summary["figures"] = [pathlib.Path(f).name for f in self.written if pathlib.Path(f).parent == out_dir]
        summary["total_elapsed_s"] = time.perf_counter() - started
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=st.json_default) + "\n")
        print_table(summary)
        names = sorted({pathlib.Path(f).name for f in self.written})
        print(f"\nwrote {out_dir / 'summary.json'}"
              + (f" and {len(names)} figure(s): {', '.join(names)}" if names else ""))


def run(args: argparse.Namespace, study: pert.Study) -> int:
    """The batch study (``--paper`` or ``--grid`` with the extensions) of checked arguments."""
    job = _Run(args, study)
    job.out_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    if args.grid:
        job.grid()
    else:
        job.paper()
    if args.gain_study is not None:
        job.gain_study()
    if args.noise:
        job.noise()
    job.write(started)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The batch study alone (``scripts/sweep`` without ``--graph``)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    return run(args, check_args(parser, args))


if __name__ == "__main__":
    sys.exit(main())
