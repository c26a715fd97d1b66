"""Monte-Carlo tests of the stopping rule against the truth (ROS-free).

Each trial (:func:`targeting_core.cell.stop_trials`) places the simulated tool at a random
true error from the target — most of them near the tolerance, where a false claim is
likeliest — and lets the loop take one measurement: a CONVERGED there is a stop, and the
trial counts as false when the true error is outside the tolerance. The rule claims that at
most ``1 - confidence`` of its stops are false; these tests check that rate, and that the
rule still stops (a rule that never converges would pass the first check trivially).

Failure rates: with ``n`` stops and a true false-stop rate p, the observed rate exceeds
``1 - confidence`` = 0.05 with probability below exp(−n·D(0.05‖p)) (Chernoff; D = 0.0063
nats for p = 0.03): below 1e-6 for n ≥ 2,200 and p ≤ 0.03. The measured rate is far below
that (0 false stops in every run so far). The suite's runs are sized to take about a minute;
``make bench`` runs the same trials to more than 10,000 stops and reports the rate.
"""

from __future__ import annotations

import numpy as np

from targeting_core.cell import stop_trials
from targeting_core.loop import LoopConfig


def test_false_converged_rate_is_within_the_stated_confidence():
    config = LoopConfig()
    stops, false, frames = stop_trials(5_000, config, seed=1)
    assert stops >= 2_200, f"the rule stopped only {stops} times in 5,000 trials"
    assert false / stops <= 1.0 - config.confidence, f"{false} false of {stops} stops"
    assert np.median(frames) <= config.max_samples


def test_correlated_noise_stays_honest_when_the_tracker_states_it():
    # Half of the marker variance drifts with a 0.5 s correlation time: a 3.2 s window cannot
    # average it away, so 0.05 deg cannot be confirmed; 0.3 deg can.
    config = LoopConfig(tolerance_deg=0.3)
    drift = {"correlation_time_s": 0.5, "correlated_fraction": 0.5}
    stops, false, _ = stop_trials(1_200, config, seed=2, **drift)
    assert stops >= 400
    assert false / stops <= 1.0 - config.confidence, f"{false} false of {stops} stops"
    # The same drift with a tracker that does not state it: the frames' scatter is fooled.
    blind_stops, blind_false, _ = stop_trials(1_200, config, seed=2, report_noise=False, **drift)
    assert blind_false / max(blind_stops, 1) > false / stops + 0.01


def test_a_higher_confidence_needs_more_frames_and_stops_no_more_falsely():
    runs = {c: stop_trials(800, LoopConfig(confidence=c), seed=3) for c in (0.9, 0.99)}
    for confidence, (stops, false, _) in runs.items():
        assert stops >= 250 and false / stops <= 1.0 - confidence
    assert np.mean(runs[0.99][2]) > np.mean(runs[0.9][2])
