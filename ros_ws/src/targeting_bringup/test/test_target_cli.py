"""``scripts/target``: its lines (each error with its bound and the frames), and goals the
/targeting node refuses (bad confidence or sample cap) printed as INVALID_GOAL, exit 1."""

from __future__ import annotations

import math
import types

import pytest

from targeting_bringup import target
from targeting_core import contract


def _feedback(**fields):
    values = dict(iteration=3, translation_error_mm=0.123, rotation_error_deg=0.0312,
                  translation_error_bound_mm=0.201, rotation_error_bound_deg=0.048, samples=160,
                  clamped=False)
    return types.SimpleNamespace(**{**values, **fields})


def test_feedback_line_shows_each_error_with_its_bound_and_the_frames():
    assert target.feedback_line(_feedback()) == (
        "iteration   3:     0.123 mm (<= 0.201)   0.0312 deg (<= 0.0480)  160 frames")
    assert target.feedback_line(_feedback(clamped=True)).endswith("160 frames  (correction clamped)")


def test_result_lines_give_bounds_confidence_and_frames_when_measured():
    result = types.SimpleNamespace(message="converged", iterations=2, translation_error_mm=0.05,
                                   rotation_error_deg=0.012, translation_error_bound_mm=0.11,
                                   rotation_error_bound_deg=0.0391, confidence=0.95, samples=80, frames=230)
    assert target.result_lines(contract.Status.CONVERGED, result) == [
        "CONVERGED: converged",
        "  2 corrective moves, final error 0.050 mm (<= 0.110), 0.0120 deg (<= 0.0391) at 95.00% confidence",
        "  230 tracker frames, 80 in the final measurement"]
    refused = types.SimpleNamespace(message="confidence must be in (0.5, 0.9999], got 1.5", iterations=0,
                                    translation_error_mm=math.nan, rotation_error_deg=math.nan,
                                    translation_error_bound_mm=math.nan, rotation_error_bound_deg=math.nan,
                                    confidence=0.0, samples=0, frames=0)
    assert target.result_lines(contract.Status.INVALID_GOAL, refused) == [
        "INVALID_GOAL: confidence must be in (0.5, 0.9999], got 1.5"]


def test_options_reach_the_goal():
    args = target.build_parser().parse_args(["1", "2", "3", "--confidence", "0.99", "--max-samples", "200"])
    assert (args.confidence, args.max_samples, args.settle_samples) == (0.99, 200, 0)
    defaults = target.build_parser().parse_args(["1", "2", "3"])
    assert (defaults.confidence, defaults.max_samples) == (0.0, 0)


BAD_GOALS = [
    (["--confidence", "1.5"], "confidence must be in (0.5, 0.9999], got 1.5"),
    (["--confidence", "0.5"], "confidence must be in (0.5, 0.9999], got 0.5"),
    (["--confidence", "nan"], "confidence must be in (0.5, 0.9999], got nan"),
    (["--settle-samples", "40", "--max-samples", "20"], "max_samples must be in settle_samples (40)"),
]


@pytest.mark.graph
def test_node_refuses_bad_values_and_the_cli_says_which(launch, capsys):
    node = launch("targeting_core", "targeting")  # no calibration needed: goals are checked first
    for options, says in BAD_GOALS:
        code = target.main(["100", "0", "1500", *options, "--server-timeout", "30", "--timeout", "60"])
        out = capsys.readouterr().out
        assert code == 1, (options, out, node.log()[-2000:])
        assert out.startswith("INVALID_GOAL: ") and says in out, (options, out)
        assert "iteration" not in out
