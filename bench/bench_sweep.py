"""The paper's full one-at-a-time Table 2 sweep (241 N^θ × 424 perturbations = 102,184 cases).

Measures the vectorised engine (``targeting_core.sweep.simulate``) on the whole sweep, a
per-case Python loop over the production law (``law.next_base_T_tcp`` / ``within_tolerance``,
4x4 numpy per move) on a random subset in the same run, the resulting speed-up, and the peak
memory of the process (also for a 10x larger sweep, to show memory stays bounded).
"""

from __future__ import annotations

import time

import numpy as np

from bench.common import Row, peak_rss_mib
from targeting_core import law, se3, sweep
from targeting_study import perturbations as pert

NAME = "sweep"


def _paper_inputs(n_step: float = 0.25):
    study = pert.SCENE_STUDY
    bases, targets = [], []
    for key in pert.PERTURBATIONS:
        b0, tg = study.poses(key, pert.grid_values(key))
        bases.append(b0)
        targets.append(tg)
    n_theta = np.arange(0.0, 60.0 + 1e-9, n_step)
    return np.concatenate(bases), np.concatenate(targets), pert.calibration_error(n_theta)


def _loop_case(base_T_tcp, loc_T_target, n_pose, tol_mm=0.8, tol_deg=0.05, max_iter=100) -> int:
    """One case the straightforward way: eq. (8) with the production law, pose by pose."""
    for j in range(max_iter + 1):
        tool_T_target = se3.inverse(base_T_tcp) @ loc_T_target
        if law.within_tolerance(tool_T_target, tol_mm, tol_deg, length_unit_m=False):
            return j
        if j < max_iter:
            base_T_tcp = law.next_base_T_tcp(base_T_tcp, n_pose, tool_T_target)
    return -1


def run(quick: bool = False) -> list[Row]:
    bases, targets, n_pose = _paper_inputs()
    total = n_pose.shape[0] * bases.shape[0]

    def full():
        return sweep.simulate(bases[None], targets[None], n_pose[:, None])

    iterations = full()  # warm-up (and the reference result)
    times = []
    for _ in range(1 if quick else 3):
        start = time.perf_counter()
        full()
        times.append(time.perf_counter() - start)
    wall = min(times)

    # Per-case loop on a random subset of the same cases (same iteration mix), side by side.
    rng = np.random.default_rng(0)
    subset = rng.choice(total, size=40 if quick else 300, replace=False)
    i_theta, i_case = np.unravel_index(subset, iterations.shape)
    start = time.perf_counter()
    looped = np.array([_loop_case(bases[c], targets[c], n_pose[t]) for t, c in zip(i_theta, i_case, strict=True)])
    loop_s = time.perf_counter() - start
    agree = bool(np.array_equal(looped, iterations[i_theta, i_case]))
    start = time.perf_counter()
    sweep.simulate(bases[i_case], targets[i_case], n_pose[i_theta])
    subset_vec_s = time.perf_counter() - start

    loop_rate = subset.size / loop_s
    vec_rate = total / wall
    speedup = vec_rate / loop_rate
    peak = peak_rss_mib()
    rows = [
        Row(NAME, "full Table 2 sweep wall time", wall, "s", "<= 0.5 s", wall <= 0.5,
            f"{total:,} cases, {int(np.where(iterations < 0, 101, iterations + 1).sum()):,} residual "
            f"evaluations, best of {len(times)}"),
        Row(NAME, "vectorised throughput", vec_rate, "cases/s"),
        Row(NAME, "per-case Python loop throughput", loop_rate, "cases/s",
            note=f"{subset.size} random cases of the sweep, "
                 f"law.next_base_T_tcp per move; results {'identical' if agree else 'DIFFER'}"),
        Row(NAME, "speed-up (full sweep vs per-case loop)", speedup, "x", ">= 1000x", speedup >= 1000,
            f"loop would take {total / loop_rate / 60:.1f} min for the sweep"),
        Row(NAME, "speed-up on the loop's subset alone", loop_s / subset_vec_s, "x",
            note=f"{subset.size} cases: per-call overhead dominates the vectorised time"),
        Row(NAME, "peak memory (full sweep)", peak, "MiB", "< 1024 MiB", peak < 1024.0, "process peak RSS"),
    ]
    if not quick:
        # 10x the cases (N^θ step 0.025°): chunking keeps the working set the same.
        big_bases, big_targets, big_n = _paper_inputs(0.025)
        start = time.perf_counter()
        sweep.simulate(big_bases[None], big_targets[None], big_n[:, None])
        big_wall = time.perf_counter() - start
        big_peak = peak_rss_mib()
        big_total = big_n.shape[0] * big_bases.shape[0]
        rows.append(Row(NAME, f"peak memory after a {big_total / 1e6:.2f}M-case sweep", big_peak, "MiB",
                        "< 1024 MiB", big_peak < 1024.0, f"{big_wall:.2f} s; chunked, bounded working set"))
    if not agree:
        rows.append(Row(NAME, "per-case loop disagreements", float(np.sum(looped != iterations[i_theta, i_case])),
                        "cases", "0", False))
    return rows


if __name__ == "__main__":
    for row in run(quick=False):
        print(row)
