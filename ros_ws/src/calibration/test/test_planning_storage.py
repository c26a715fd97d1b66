"""Unit tests of pose planning, YAML storage and sample averaging (no ROS)."""

import numpy as np
import pytest

from calibration import planning, sampling, solvers, storage, synthetic
from targeting_core import se3


def test_plan_is_well_conditioned_and_in_workspace():
    start = synthetic.default_cell()["base_T_tcp_ready"]
    plan = planning.plan_poses(start, count=20, rotation_range_deg=25.0, translation_range_mm=100.0, seed=3)
    assert plan.shape == (20, 4, 4) and np.allclose(plan[0], start)
    assert all(planning.Workspace().contains(p[:3, 3]) for p in plan)
    angles = se3.rotation_angle_deg(se3.inverse(start) @ plan[1:])
    assert np.all(angles <= 25.0 + 1e-9) and np.all(angles >= 0.6 * 25.0 - 1e-9)
    assert solvers.condition_score(plan) > 0.5
    with pytest.raises(ValueError, match="at least 3"):
        planning.plan_poses(start, count=2)


def test_storage_round_trip(tmp_path):
    data = synthetic.make_dataset(4)
    result = solvers.calibrate(data.drf_T_tool, data.base_T_tcp)
    samples = [storage.Sample(a, b, stamp=float(i), frames=10, tool_spread_mm=0.1)
               for i, (a, b) in enumerate(zip(data.drf_T_tool, data.base_T_tcp, strict=True))]
    path = storage.save(tmp_path / "sub" / "cal.yaml", storage.StoredCalibration.from_result(result, 1.0e9), samples)
    calibration, loaded = storage.load(path)
    assert np.allclose(calibration.tcp_T_tool, result.tcp_T_tool, atol=1e-12)
    assert np.allclose(calibration.drf_T_base, result.drf_T_base, atol=1e-12)
    assert calibration.method == "refined" and len(loaded) == 20
    assert np.allclose(loaded[5].drf_T_tool, data.drf_T_tool[5], atol=1e-12)
    x, _ = solvers.solve_axyb([s.drf_T_tool for s in loaded], [s.base_T_tcp for s in loaded], method="shah")
    assert np.linalg.norm(x[:3, 3] - data.tcp_T_tool[:3, 3]) < 2e-3
    (tmp_path / "bad.yaml").write_text("just: text\n")
    with pytest.raises(storage.StorageError, match="not a calibration file"):
        storage.load(tmp_path / "bad.yaml")
    with pytest.raises(storage.StorageError, match="cannot read"):
        storage.load(tmp_path / "missing.yaml")


def test_average_sample_and_stillness():
    rng = np.random.default_rng(0)
    loc_T_drf = se3.translation_pose([0.1, 0.2, 2.0])
    loc_T_tool = se3.translation_pose([0.3, 0.0, 1.9])
    noise = lambda: se3.se3_exp(rng.normal(size=6) * 1e-4)  # noqa: E731
    drf = [(0.01 * k, loc_T_drf @ noise()) for k in range(20)]
    tool = [(0.01 * k, loc_T_tool @ noise()) for k in range(20)]
    tcp = [(0.01 * k - 0.005, se3.translation_pose([0.5, 0.0, 0.4])) for k in range(20)]
    sample = sampling.average_sample(drf, tool, tcp, frames=10)
    assert np.allclose(sample.drf_T_tool, se3.inverse(loc_T_drf) @ loc_T_tool, atol=1e-3)
    assert 0.05 < sample.tool_spread_mm < 0.4
    with pytest.raises(sampling.SamplingError, match="only 20 tracker frames"):
        sampling.average_sample(drf, tool, tcp, frames=30)
    still = [(0.01 * k, np.zeros(7), np.zeros(7)) for k in range(50)]
    assert sampling.is_still(still, 0.5, 0.2, 1e-3)
    moving = [(0.01 * k, np.full(7, 0.01 * k), np.full(7, 1.0)) for k in range(50)]
    assert not sampling.is_still(moving, 0.5, 0.2, 1e-3)


def test_since_takes_the_window_and_the_older_entries_asked_for():
    buffer = [(t, f"entry {t}") for t in (0.0, 1.0, 2.0, 3.0, 4.0)]   # receipt time first
    assert sampling.since(buffer, 2.5, receipt=0) == buffer[3:]
    assert sampling.since(buffer, 2.5, receipt=0, older=1) == buffer[2:]
    assert sampling.since(buffer, 2.0, receipt=0) == buffer[2:]        # at t_start counts
    assert sampling.since(buffer, 9.0, receipt=0, older=2) == buffer[3:]
    assert sampling.since([], 0.0, receipt=0, older=1) == []
