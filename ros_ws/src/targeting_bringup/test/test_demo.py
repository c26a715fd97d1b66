"""``make demo``'s table and truth check (ROS-free): the bound and frame columns, and the
exit rule's check that every CONVERGED goal is truly within tolerance."""

from targeting_bringup import demo


def _row(target, status="CONVERGED", true_mm=0.1, true_deg=0.02, frames=160):
    return demo.Row(target, 40.0, status, 12, 0.123, 0.201, 0.0312, 0.048, true_mm, true_deg, frames, 0.95)


def test_table_has_bound_and_frame_columns_aligned():
    failing = demo.Row(1, 90.0, "DIVERGED", 2, 31.0, 31.5, 16.7, 16.9, 31.0, 16.7, 640, 0.95, "paper", True)
    lines = demo.table([_row(1), _row(2, frames=12345), _row(3, status="TOOL_NOT_VISIBLE"), failing])
    header = [c.strip() for c in lines[0].split("|")]
    assert header == ["target", "N^theta deg", "law", "status", "iterations", "tracker mm", "bound mm",
                      "tracker deg", "bound deg", "true mm", "true deg", "frames", "X_hat corrected deg"]
    assert [c.strip() for c in lines[2].split("|")] == ["1", "40.0", "default", "CONVERGED", "12", "0.123", "0.201",
                                                        "0.0312", "0.0480", "0.100", "0.0200", "160", "0.00"]
    assert [c.strip() for c in lines[5].split("|")][2:4] == ["paper", "DIVERGED (expected)"]
    bars = [i for i, c in enumerate(lines[0]) if c == "|"]
    assert [i for i, c in enumerate(lines[1]) if c == "+"] == bars
    assert all([i for i, c in enumerate(line) if c == "|"] == bars for line in lines[2:])


def test_truth_check_counts_converged_goals_truly_within_tolerance():
    rows = [_row(1), _row(2, true_deg=0.0555), _row(3, true_mm=0.8), _row(4, status="TOOL_NOT_VISIBLE", true_deg=1.0)]
    check = demo.truth_check(rows)
    assert check.summary() == "truth check: 1/3 CONVERGED goals truly within tolerance"
    assert not check.ok
    assert check.outside[0].startswith("target 2 at N = 40 deg: true 0.100 mm, 0.0555 deg")
    assert check.outside[1].startswith("target 3 at N = 40 deg: true 0.800 mm")
    good = demo.truth_check([_row(1), _row(2)])
    assert good.ok and good.summary() == "truth check: 2/2 CONVERGED goals truly within tolerance"
