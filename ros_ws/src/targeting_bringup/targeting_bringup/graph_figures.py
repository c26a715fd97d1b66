"""The graph experiment's figures (``scripts/sweep --graph``): Figures 3 and 4 of the paper
redrawn from the graph's runs beside both noiseless simulations, and how the runs ended.
Each writes one PNG into every folder of ``dirs`` and returns the paths."""

from __future__ import annotations

import math

import numpy as np

from targeting_bringup import graph_protocol as gp
from targeting_core.contract import Status
from targeting_study import perturbations as pert
from targeting_study.study import exp_model
from targeting_study.study_figures import pyplot, save

STATUS_COLORS = {Status.CONVERGED.name: "tab:green", Status.MAX_ITERATIONS.name: "tab:purple",
                 Status.DIVERGED.name: "tab:red", Status.TOOL_NOT_VISIBLE.name: "tab:gray",
                 Status.ROBOT_FAILED.name: "tab:brown"}


def _median_errorbars(entries):
    """Medians and their (lower, upper) quartile distances of entries' ``iterations``."""
    med = np.array([np.nan if e["iterations"]["median"] is None else e["iterations"]["median"] for e in entries])
    q1 = np.array([np.nan if e["iterations"]["q1"] is None else e["iterations"]["q1"] for e in entries])
    q3 = np.array([np.nan if e["iterations"]["q3"] is None else e["iterations"]["q3"] for e in entries])
    return med, np.vstack([np.clip(med - q1, 0, None), np.clip(q3 - med, 0, None)])


def figure3_graph(agg: dict, protocol: gp.Protocol, batch_summary: dict | None, batch_res, cap: int,
                  dirs) -> list[str]:
    """Iterations vs each perturbation at the graph's N^θ_MAX: graph median and quartiles,
    the matched noiseless simulation at the same N^θ, the paper-model simulation at its own
    N^θ_MAX (cf. the paper's Figure 3: experiments solid, simulation dashed)."""
    plt = pyplot()
    keys = [k for k in pert.PERTURBATIONS if k in protocol.values]
    cols = 2 if len(keys) > 1 else 1
    rows_n = math.ceil(len(keys) / cols) or 1
    fig, axes = plt.subplots(rows_n, cols, figsize=(4.6 * cols, 3.3 * rows_n), squeeze=False, sharey=True)
    n_show = agg["overall_n_theta_max_deg"]
    if n_show is None:
        n_show = protocol.n_theta_deg[0]
    for ax, key in zip(axes.ravel(), keys, strict=False):  # the grid may have a spare axis
        entries = sorted([e for e in agg["per_case"] if e["n_theta_deg"] == n_show
                          and e["parameter"] in (key, gp.NOMINAL)], key=lambda e: e["value"])
        x = np.array([e["value"] for e in entries])
        med, err = _median_errorbars(entries)
        ax.errorbar(x, med, yerr=err, fmt="o-", ms=3.5, lw=1.4, capsize=3,
                    label=f"graph, N^θ = {n_show:g}° (median, quartiles)")
        stopped = [e for e in entries if any(s in gp.GEOMETRY_FAILURES for s in e["statuses"])]
        if stopped:
            ax.plot([e["value"] for e in stopped], [cap * 1.02] * len(stopped), "x", color="tab:red",
                    label="tool out of view / robot failed")
        failed = [e for e in entries if any(s in gp.CONVERGENCE_FAILURES for s in e["statuses"])]
        if failed:
            ax.plot([e["value"] for e in failed], [cap] * len(failed), "v", color="tab:purple",
                    label="not converged (some runs)")
        sim = np.array([e["matched_simulation_iterations"] for e in entries], float)
        sim[sim < 0] = np.nan
        ax.plot(x, sim, "--", color="0.3", lw=1.1, label=f"matched simulation, N^θ = {n_show:g}°")
        label = pert.TABLE2[key].label
        title = label
        if batch_summary is not None and batch_res is not None:
            nb = batch_summary["parameters"][key]["n_theta_max_deg"]
            if nb is not None:
                sel = batch_res.parameter == key
                row = int(np.flatnonzero(batch_res.n_theta_deg == nb)[0])
                ax.plot(batch_res.value[sel], batch_res.iterations[row, sel], ":", color="tab:orange", lw=1.2,
                        label="paper-model simulation at its own N^θ_MAX")
                title += f" (paper-model N^θ_MAX {nb:g}°)"
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(f"{label} [{pert.TABLE2[key].unit}]")
        ax.set_ylabel("iterations")
        ax.set_ylim(0, cap * 1.08)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(keys):]:
        ax.axis("off")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    seen = dict(zip(labels, handles, strict=True))
    for ax in axes.ravel()[1:len(keys)]:
        more_handles, more_labels = ax.get_legend_handles_labels()
        for handle, label in zip(more_handles, more_labels, strict=True):
            seen.setdefault(label, handle)
    fig.legend(list(seen.values()), list(seen.keys()), loc="lower center", ncol=2, fontsize=7.5)
    fig.suptitle("Graph experiment: iterations at the graph's N^θ_MAX (cf. paper Fig. 3)", fontsize=11)
    fig.tight_layout(rect=(0, 0.13 if rows_n > 1 else 0.22, 1, 1))
    return save(fig, "graph_fig3_iterations.png", dirs)


def figure4_graph(agg: dict, fit: dict, batch_summary: dict | None, cap: int, dirs) -> list[str]:
    """Max iterations over all B_0/T cases vs N^θ: graph median and quartiles over repeats
    with its exponential ``fit``, the matched and the paper-model simulations (cf. paper Fig. 4)."""
    plt = pyplot()
    table = agg["max_iterations_vs_n_theta"]
    x = np.array([r["n_theta_deg"] for r in table])
    med, err = _median_errorbars([{"iterations": r["max_iterations"]} for r in table])
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    ax.errorbar(x, med, yerr=err, fmt="o", ms=5, capsize=3, color="tab:blue",
                label="graph: max over cases (median, quartiles over repeats)")
    failed = [r["n_theta_deg"] for r in table if r["max_iterations"]["median"] is None and r["max_iterations"]["n"]]
    if failed:
        ax.plot(failed, [cap] * len(failed), "v", ms=7, color="tab:purple", label="graph: not converged")
    ok = np.isfinite(med)
    if fit.get("a") is not None:
        xf = np.linspace(0, x[ok].max(), 200)
        ax.plot(xf, exp_model(xf, fit["a"], fit["b"], fit["c"]), "-", color="tab:blue", lw=1,
                label=f"graph fit {fit['a']:.3g}·e^({fit['b']:.3g}·N^θ) + {fit['c']:.3g}, R² = {fit['r_squared']:.3f}")
    ms = np.array([np.nan if r["matched_simulation_max_iterations"] is None else r["matched_simulation_max_iterations"]
                   for r in table], float)
    ax.plot(x, ms, "s--", ms=4, mfc="none", color="0.3", lw=1, label="matched simulation (noiseless)")
    if batch_summary is not None:
        t = batch_summary["max_iterations_vs_n_theta"]
        y = np.array([np.nan if v is None else v for v in t["max_iterations"]], float)
        ax.plot(t["n_theta_deg"], y, ":", color="tab:orange", lw=1.3,
                label="paper-model simulation (scripts/sweep --paper)")
    ax.axvline(gp.PAPER_EXPERIMENT["n_theta_max_deg"], color="tab:red", ls=":", lw=0.8,
               label="paper experiments N^θ_MAX = 50°")
    ax.set_xlabel("N^θ [deg]")
    ax.set_ylabel(f"max iterations (cap {cap})")
    ax.set_ylim(0, cap * 1.08)
    ax.set_title("Graph experiment: maximum iterations vs N^θ (cf. paper Fig. 4)", fontsize=11)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper left")
    fig.tight_layout()
    return save(fig, "graph_fig4_max_iterations.png", dirs)


def figure_status(agg: dict, protocol: gp.Protocol, dirs) -> list[str]:
    """Share of runs per terminal status at every N^θ."""
    plt = pyplot()
    x = np.array(protocol.n_theta_deg)
    statuses = sorted({s for e in agg["per_case"] for s in e["statuses"]},
                      key=lambda s: Status[s].value if s in Status.__members__ else 99)
    fig, ax = plt.subplots(figsize=(7, 3.4))
    bottom = np.zeros_like(x, dtype=float)
    width = 0.8 * (np.min(np.diff(x)) if x.size > 1 else 10.0)
    for s in statuses:
        share = []
        for n in x:
            at = [e for e in agg["per_case"] if e["n_theta_deg"] == n]
            total = sum(e["runs"] for e in at)
            share.append(100.0 * sum(e["statuses"].get(s, 0) for e in at) / total if total else 0.0)
        ax.bar(x, share, width=width, bottom=bottom, color=STATUS_COLORS.get(s, "tab:olive"), label=s)
        bottom += np.array(share)
    ax.set_xlabel("N^θ [deg]")
    ax.set_ylabel("runs [%]")
    ax.set_ylim(0, 100)
    ax.set_title("Graph experiment: how the runs ended", fontsize=11)
    ax.legend(fontsize=7.5, loc="lower left")
    fig.tight_layout()
    return save(fig, "graph_status.png", dirs)
