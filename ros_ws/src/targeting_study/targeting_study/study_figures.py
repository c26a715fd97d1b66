"""The robustness study's figures (matplotlib, Agg backend), in the paper's style: Figure 3
(iterations at N^θ_MAX per perturbation), Figure 4 (maximum iterations vs N^θ with the fit and
the linearised theory), the gain study, the noise Monte-Carlo and the 2-D grid heat map.
Each ``figure_*`` writes one PNG into every folder of ``dirs`` and returns the paths."""

from __future__ import annotations

import pathlib
from collections.abc import Sequence

import numpy as np

from targeting_study import perturbations as pert
from targeting_study.study import PAPER, OneAtATime, exp_model


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed), imported on first use."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, name: str, dirs: Sequence[pathlib.Path]) -> list[str]:
    """Write ``fig`` as ``name`` into every folder of ``dirs`` (created), close it, return the paths."""
    written = []
    for d in dirs:
        d.mkdir(parents=True, exist_ok=True)
        fig.savefig(d / name, dpi=90)
        written.append(str(d / name))
    pyplot().close(fig)
    return written


def figure3(res: OneAtATime, summary: dict, dirs) -> list[str]:
    """Iterations vs each B_0/T perturbation at that parameter's N^θ_MAX (paper Fig. 3)."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(9, 6.4), sharey=True)
    for ax, key in zip(axes.ravel(), pert.PERTURBATIONS, strict=True):
        entry = summary["parameters"][key]
        cols = res.parameter == key
        n_max = entry["n_theta_max_deg"]
        if n_max is None:
            ax.set_title(f"{entry['label']}: no convergence at N^θ = 0")
            continue
        row = int(np.flatnonzero(res.n_theta_deg == n_max)[0])
        ax.plot(res.value[cols], res.iterations[row, cols], "o-", ms=2.5, lw=1, label="simulation")
        theory = res.theory[row, cols].astype(float)
        theory[theory < 0] = np.nan  # the linearisation needs more than the cap there
        ax.plot(res.value[cols], theory, "--", lw=1, color="0.4", label="linearised theory (gap: > cap)")
        paper_its = PAPER[key]["iterations_at_max"]
        if paper_its is not None:
            ax.axhline(paper_its, color="tab:red", ls=":", lw=1, label=f"paper (~{paper_its:g})")
        unit = "°" if entry["unit"] == "deg" else " mm"
        ax.set_title(f"{entry['label']} at N^θ_MAX = {n_max:g}° (paper {PAPER[key]['n_theta_max_deg']:g}°)",
                     fontsize=10)
        ax.set_xlabel(f"{entry['label']} [{unit.strip()}]")
        ax.set_ylabel("iterations")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Iterations to converge at N^θ_MAX, one perturbation at a time (cf. paper Fig. 3)", fontsize=11)
    fig.tight_layout()
    return save(fig, "fig3_iterations_at_nmax.png", dirs)


def figure4(res: OneAtATime, summary: dict, dirs) -> list[str]:
    """Max iterations over all B_0/T perturbations vs N^θ, fit and theory (paper Fig. 4)."""
    plt = pyplot()
    table = summary["max_iterations_vs_n_theta"]
    x = np.array(table["n_theta_deg"])
    y = np.array([np.nan if v is None else v for v in table["max_iterations"]], float)
    th = np.array([np.nan if v is None else v for v in table["linear_theory_max_iterations"]], float)
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.plot(x, y, "o", ms=2.5, label="simulation: max over all B_0, T perturbations")
    fit = summary["fit"]
    if fit.get("a") is not None:
        xf = np.linspace(0, fit["range_deg"][1], 300)
        ax.plot(xf, exp_model(xf, fit["a"], fit["b"], fit["c"]), "-", color="tab:orange",
                label=f"fit {fit['a']:.3g}·e^({fit['b']:.3g}·N^θ) + {fit['c']:.3g}, R² = {fit['r_squared']:.3f}")
    ax.plot(x, th, "--", color="0.35", lw=1.2, label="linearised theory (per-move factor 2 sin(N^θ/2) for k = 1)")
    limit = summary["theory"]["convergence_limit_deg"]
    ax.axvline(limit, color="k", lw=0.8, ls=":", label=f"theory limit {limit:g}°")
    overall = summary["overall_n_theta_max_deg"]
    if overall is not None:
        ax.axvline(overall, color="tab:green", lw=0.8, ls="-.", label=f"our N^θ_MAX {overall:g}°")
    ax.axvline(PAPER["overall"]["n_theta_max_deg"], color="tab:red", lw=0.8, ls=":", label="paper ~55°")
    ax.set_xlabel("N^θ [deg]")
    ax.set_ylabel(f"max iterations (cap {summary['settings']['max_iter']})")
    ax.set_ylim(0, 105)
    ax.set_title(f"Maximum iterations vs calibration error N^θ (k = {res.gain:g}; cf. paper Fig. 4)", fontsize=11)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return save(fig, "fig4_max_iterations.png", dirs)


def figure_laws(summaries: dict[str, dict], max_iter: int, dirs) -> list[str]:
    """Max iterations over all B_0/T perturbations vs N^θ for each law in one figure
    (``scripts/sweep --law both``), each with its N^θ_MAX."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    for name, summary in summaries.items():
        table = summary["max_iterations_vs_n_theta"]
        x = np.array(table["n_theta_deg"])
        y = np.array([np.nan if v is None else v for v in table["max_iterations"]], float)
        overall = summary["overall_n_theta_max_deg"]
        shown = overall if overall is not None else "—"
        line, = ax.plot(x, y, "o-", ms=2.0, lw=0.8, label=f"{name} law: N^θ_MAX {shown}°")
        if overall is not None:
            ax.axvline(overall, color=line.get_color(), lw=0.8, ls="-.")
    ax.axvline(PAPER["overall"]["n_theta_max_deg"], color="tab:red", lw=0.8, ls=":", label="paper ~55°")
    ax.set_xlabel("N^θ [deg]")
    ax.set_ylabel(f"max iterations (cap {max_iter}; no point: some case did not converge)")
    ax.set_ylim(0, max_iter + 5)
    ax.set_title("Maximum iterations vs calibration error N^θ: the paper's law and the adaptive law", fontsize=11)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return save(fig, "fig_laws_max_iterations.png", dirs)


def figure_gain(study_rows: list[dict], dirs) -> list[str]:
    """Max iterations vs N^θ for every gain of the gain study, each with its theory limit."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    for row in study_rows:
        x = np.array(row["n_theta_deg"])
        y = np.array([np.nan if v is None else v for v in row["max_iterations"]], float)
        line, = ax.plot(x, y, "-", lw=1.3, label=f"k = {row['gain']:g}: N^θ_MAX {row['n_theta_max_deg']}°, "
                                                  f"theory limit {row['convergence_limit_deg']:.1f}°")
        ax.axvline(row["convergence_limit_deg"], color=line.get_color(), lw=0.7, ls=":")
    ax.set_xlabel("N^θ [deg]")
    ax.set_ylabel("max iterations over all B_0, T perturbations")
    ax.set_ylim(0, 105)
    ax.set_title("Gain k < 1 pushes the limit: convergence while |1 − k e^{iN^θ}| < 1 (dotted)", fontsize=11)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return save(fig, "gain_study.png", dirs)


def figure_noise(noise: dict, dirs) -> list[str]:
    """Success rate and iteration quantiles vs N^θ of the noise Monte-Carlo."""
    plt = pyplot()
    rows = noise["per_n_theta"]
    x = np.array([r["n_theta_deg"] for r in rows])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4.2))
    ax1.plot(x, [100 * r["success_rate"] for r in rows], "-", label="with noise")
    ax1.plot(x, [100 * r["deterministic_success_rate"] for r in rows], "--", color="0.4", label="no noise")
    ax1.set_xlabel("N^θ [deg]")
    ax1.set_ylabel("converged within the cap [%]")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    q = lambda key: np.array([np.nan if r["iterations"] is None else r["iterations"][key] for r in rows])  # noqa: E731
    ax2.fill_between(x, q("p5"), q("p95"), alpha=0.25, label="5–95 %")
    ax2.plot(x, q("p50"), "-", label="median")
    ax2.set_xlabel("N^θ [deg]")
    ax2.set_ylabel("iterations (converged cases)")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle(f"Monte-Carlo with tracker noise ({noise['sigma_per_axis_mm']:.3g} mm, "
                 f"{noise['sigma_per_axis_deg']:.3g}° per axis per measurement)", fontsize=11)
    fig.tight_layout()
    return save(fig, "noise.png", dirs)


def figure_grid(grid: dict, n_max: np.ndarray, va: np.ndarray, vb: np.ndarray, dirs) -> list[str]:
    """Heat map of N^θ_MAX over a 2-D grid of two perturbations."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 5))
    mesh = ax.pcolormesh(vb, va, n_max, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="N^θ_MAX [deg]")
    la, lb = (pert.TABLE2[k] for k in grid["parameters"])
    ax.set_xlabel(f"{lb.label} [{lb.unit}]")
    ax.set_ylabel(f"{la.label} [{la.unit}]")
    ax.set_title(f"N^θ_MAX with {la.label} and {lb.label} varied together", fontsize=11)
    fig.tight_layout()
    return save(fig, f"grid_{grid['parameters'][0]}_{grid['parameters'][1]}.png", dirs)
