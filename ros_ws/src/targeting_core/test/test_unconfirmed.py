"""UNCONFIRMED: a tolerance the tracker's stated noise cannot confirm ends the goal early with
its bounds, never CONVERGED and never a hundred moves chasing the tracker's drift (the simulated
cell, judged on its truth; seeded, so deterministic)."""

import math

import numpy as np
import pytest

from targeting_core import adaptive, law
from targeting_core.cell import SimulatedCell
from targeting_core.contract import Status
from targeting_core.loop import LoopConfig, run_targeting

DRIFT = {"correlation_time_s": 0.5, "correlated_fraction": 0.5}
"""Correlated tracker noise: half the frame variance an AR(1) drift of 0.5 s (issue's setting)."""
MOVES_LIMIT = 15


def _goal(seed: int, config: LoopConfig, **cell_options):
    cell = SimulatedCell(seed=seed, **cell_options)
    x_hat = law.inject_calibration_error(cell.tcp_T_tool, 40.0, np.ones(3))
    target = cell.target_near_start(20.0, 5.0)
    outcome = run_targeting(target, x_hat, config, cell.measure, cell.move,
                            correction_law=adaptive.AdaptiveLaw(x_hat))
    return outcome, cell.true_error(target)


@pytest.mark.parametrize("seed", range(12))
def test_an_unconfirmable_tolerance_ends_unconfirmed_within_a_few_moves(seed):
    outcome, _ = _goal(seed, LoopConfig(), **DRIFT)
    assert outcome.status == Status.UNCONFIRMED, outcome.message
    assert outcome.iterations <= MOVES_LIMIT
    assert "cannot confirm the tolerance at 95 % confidence" in outcome.message
    assert "against 0.05 deg with 320 frames" in outcome.message
    assert math.isfinite(outcome.rotation_error_bound_deg) and outcome.rotation_error_bound_deg > 0.05


@pytest.mark.parametrize("seed", range(6))
def test_the_same_tracker_confirms_a_tolerance_above_its_floor(seed):
    config = LoopConfig(tolerance_deg=0.3)
    outcome, (true_mm, true_deg) = _goal(seed, config, **DRIFT)
    assert outcome.status == Status.CONVERGED, outcome.message
    assert true_mm < config.tolerance_mm and true_deg < config.tolerance_deg


@pytest.mark.parametrize("seed", range(6))
def test_a_tracker_without_drift_never_ends_unconfirmed(seed):
    outcome, (true_mm, true_deg) = _goal(seed, LoopConfig())
    assert outcome.status == Status.CONVERGED, outcome.message
    assert true_mm < 0.8 and true_deg < 0.05
