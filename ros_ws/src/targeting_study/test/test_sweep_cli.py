"""Tests of scripts/sweep's batch study (targeting_study.sweep_cli over targeting_study.study):
output schema and analysis helpers."""

import csv
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from targeting_study import perturbations as pert
from targeting_study import study, sweep_cli

REPO = pathlib.Path(__file__).resolve().parents[4]


@pytest.fixture(scope="module")
def quick_paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    assert sweep_cli.main(["--paper", "--quick", "--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_paper_quick_summary_schema(quick_paper):
    out, summary = quick_paper
    assert summary["schema"] == sweep_cli.SCHEMA and summary["mode"] == "paper"
    assert summary["study"]["name"] == "scene"
    n_theta = pert.TABLE2["N_theta"].values(sweep_cli.QUICK_STEPS["N_theta"])
    per_theta = sum(pert.grid_values(k, sweep_cli.QUICK_STEPS["theta" if k.endswith("theta") else "d"]).size
                    for k in pert.PERTURBATIONS)
    assert summary["n_cases"] == n_theta.size * per_theta
    for key in pert.PERTURBATIONS:
        entry = summary["parameters"][key]
        assert 50.0 <= summary["n_theta_max_deg"][key] == entry["n_theta_max_deg"] < 60.0
        assert entry["paper"]["n_theta_max_deg"] == study.PAPER[key]["n_theta_max_deg"]
        its = entry["iterations_at_max"]
        assert 0 < its["min"] <= its["median"] <= its["max"] <= 100
        assert set(entry["pearson_at_max"]) >= {"r", "p", "significant"}
    fit = summary["fit"]
    assert fit["b"] > 0 and fit["r_squared"] > 0.9  # iterations grow exponentially
    assert summary["theory"]["convergence_limit_deg"] == pytest.approx(60.0)
    table = summary["max_iterations_vs_n_theta"]
    assert len(table["n_theta_deg"]) == len(table["max_iterations"]) == n_theta.size
    its = [v for v in table["max_iterations"] if v is not None]
    assert its == sorted(its)  # non-decreasing with N^theta
    assert set(summary["figures"]) == {"fig3_iterations_at_nmax.png", "fig4_max_iterations.png"}
    for name in summary["figures"]:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 300_000


def test_paper_quick_cases_csv(quick_paper):
    out, summary = quick_paper
    with (out / "cases.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == summary["n_cases"]
    assert list(rows[0]) == ["parameter", "value", "unit", "n_theta_deg", "gain", "iterations", "converged",
                             "linear_theory_iterations", "start_translation_mm", "start_rotation_deg"]
    assert {r["parameter"] for r in rows} == set(pert.PERTURBATIONS)
    for r in rows[:200]:
        assert (int(r["iterations"]) >= 0) == (r["converged"] == "1")
    # the CSV and the summary agree on N^theta_MAX for B_0^theta
    n_max = summary["n_theta_max_deg"]["B0_theta"]
    at_max = [int(r["iterations"]) for r in rows if r["parameter"] == "B0_theta" and float(r["n_theta_deg"]) == n_max]
    assert min(at_max) >= 0 and max(at_max) == summary["parameters"]["B0_theta"]["iterations_at_max"]["max"]


def test_extensions_gain_noise_and_identity_study(tmp_path):
    argv = ["--quick", "--out", str(tmp_path), "--no-progress", "--no-figures", "--gain-study", "1", "0.5",
            "--noise", "--seed", "3", "--study", "identity"]
    assert sweep_cli.main(argv) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    gains = {row["gain"]: row for row in summary["gain_study"]["gains"]}
    assert gains[0.5]["n_theta_max_deg"] > gains[1.0]["n_theta_max_deg"] + 5
    assert gains[0.5]["convergence_limit_deg"] == pytest.approx(75.52, abs=0.01)
    noise = summary["noise"]
    assert 0.0 < noise["overall_success_rate"] <= 1.0 and noise["seed"] == 3
    assert noise["iterations"]["p50"] <= noise["iterations"]["p95"]
    assert len(noise["per_n_theta"]) == len(summary["max_iterations_vs_n_theta"]["n_theta_deg"])
    # identity nominal poses: rotations about N's own axis commute with N -> at most one move
    assert summary["parameters"]["B0_theta"]["iterations_at_max"]["max"] <= 1
    assert summary["parameters"]["T_theta"]["n_theta_max_deg"] == 60.0
    assert summary["figures"] == []


def test_grid_mode(tmp_path):
    assert sweep_cli.main(["--grid", "B0_theta", "T_d", "--quick", "--out", str(tmp_path), "--no-progress"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    grid = summary["grid"]
    assert summary["mode"] == "grid" and grid["parameters"] == ["B0_theta", "T_d"]
    assert 50.0 <= grid["n_theta_max_deg"]["min"] <= grid["n_theta_max_deg"]["max"] < 60.0
    with (tmp_path / "grid_cases.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == grid["n_cases"] and list(rows[0])[:2] == ["B0_theta", "T_d"]
    assert (tmp_path / "grid_B0_theta_T_d.png").stat().st_size < 300_000


def test_custom_geometry_and_bad_arguments(tmp_path, capsys):
    argv = ["--quick", "--out", str(tmp_path), "--no-progress", "--no-figures", "--rotation-axis", "1 0 0",
            "--nominal-base", "550 0 450 180 0 0", "--frame", "local", "--n-max", "30"]
    assert sweep_cli.main(argv) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["study"]["rotation_axis"] == [1.0, 0.0, 0.0] and summary["study"]["frame"] == "local"
    assert summary["overall_n_theta_max_deg"] == 30.0
    for bad in (["--gain", "1.5"], ["--grid", "B0_theta", "nope"], ["--n-axis", "0 0 0"], ["--tol-mm", "-1"]):
        with pytest.raises(SystemExit) as exc:
            sweep_cli.main(bad + ["--out", str(tmp_path)])
        assert exc.value.code == 2


def test_analysis_helpers():
    n_theta = np.array([0.0, 10.0, 20.0, 30.0])
    converged = np.array([[1, 1], [1, 1], [1, 0], [1, 1]], bool)
    assert study.contiguous_max(n_theta, converged) == 10.0
    assert np.array_equal(study.contiguous_max_per_case(n_theta, converged), [30.0, 10.0])
    assert study.contiguous_max(n_theta, ~converged) is None
    x = np.linspace(0, 55, 40)
    fit = study.fit_exponential(x, 0.08 * np.exp(0.12 * x) + 4.0)
    assert fit["b"] == pytest.approx(0.12, rel=1e-4) and fit["r_squared"] == pytest.approx(1.0)
    assert study.pearson(np.arange(10.0), np.full(10, 7.0))["r"] is None
    assert study.pearson(np.arange(10.0), np.arange(10.0) * 2)["r"] == pytest.approx(1.0)


def test_script_help():
    out = subprocess.run([str(REPO / "scripts" / "sweep"), "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    for flag in ("--paper", "--grid", "--graph", "--repeats", "--gain", "--gain-study", "--noise", "--quick",
                 "--out", "--study"):
        assert flag in out.stdout


def test_the_batch_cli_imports_no_ros_nor_a_package_of_its_layer_or_above():
    code = ("import sys, targeting_study.sweep_cli as cli; cli.build_parser(); "
            "print(sorted({k.split('.')[0] for k in sys.modules if k.split('.')[0] in "
            "('targeting_bringup', 'targeting_bag', 'tracker_sim', 'lwr_sim', 'calibration', 'rclpy')}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_law_both_writes_both_laws(tmp_path):
    """``scripts/sweep --paper --law both``: the paper's summary with the adaptive law's beside
    it, on one N^theta grid reaching 180 deg; --law both with --grid is refused."""
    assert sweep_cli.main(["--paper", "--quick", "--law", "both", "--n-step", "30", "--out", str(tmp_path),
                           "--no-progress", "--no-figures"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["settings"]["law"] == "both" and summary["law"] == "paper"
    assert summary["settings"]["steps"]["N_theta_max_deg"] == 180.0
    assert summary["overall_n_theta_max_deg"] == 30.0
    assert summary["adaptive"]["law"] == "adaptive" and summary["adaptive"]["overall_n_theta_max_deg"] == 180.0
    assert (tmp_path / "cases_adaptive.csv").stat().st_size > 0
    with pytest.raises(SystemExit):
        sweep_cli.main(["--grid", "B0_theta", "T_d", "--law", "both", "--out", str(tmp_path)])
