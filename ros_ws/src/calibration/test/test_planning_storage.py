"""Unit tests of pose planning, YAML storage and sample averaging (no ROS)."""

import dataclasses
import math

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


def _same(a, b) -> bool:
    """Equal field values: arrays by value, NaN equal to NaN, dicts and dataclasses field by field."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if dataclasses.is_dataclass(a) and type(a) is type(b):
        return all(_same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@pytest.mark.parametrize("estimate_noise, noise", [
    (True, solvers.NoiseModel()),                                   # both DRFs; blocks estimated (inf scales too)
    (False, solvers.NoiseModel.relative_pose_only(0.2, 0.04, 0.1, 0.01)),
    (True, solvers.NoiseModel(0.15, 0.05, base_drf_translation_mm=0.3, base_drf_rotation_deg=0.02))])
def test_save_then_load_gives_every_field_back(tmp_path, estimate_noise, noise):
    """Every field of the calibration and the samples survives the file, the noise model
    included (issue 24 item 4: its fields read NaN after a load)."""
    data = synthetic.make_dataset(6, robot_rotation_noise_deg=0.05)
    result = solvers.calibrate(data.drf_T_tool, data.base_T_tcp, noise=noise, estimate_noise=estimate_noise,
                               reject_outliers=True)
    stored = storage.StoredCalibration.from_result(result, 1.7e9 + 0.25)
    assert stored.noise == result.noise and stored.noise_estimated is estimate_noise
    samples = [storage.Sample(a, b, loc_T_drf=data.loc_T_drf[i], loc_T_tool=data.loc_T_tool[i], stamp=i + 0.5,
                              frames=7, drf_spread_mm=0.01 * i, tool_spread_mm=0.2,
                              tool_rotation_spread_deg=float("nan") if i == 3 else 0.003)
               for i, (a, b) in enumerate(zip(data.drf_T_tool, data.base_T_tcp, strict=True))]
    calibration, loaded = storage.load(storage.save(tmp_path / "cal.yaml", stored, samples))
    for field in dataclasses.fields(storage.StoredCalibration):
        mine, theirs = getattr(stored, field.name), getattr(calibration, field.name)
        if field.name in ("tcp_T_tool", "drf_T_base"):
            assert np.allclose(mine, theirs, atol=1e-15), field.name
        else:
            assert _same(mine, theirs), (field.name, mine, theirs)
    assert calibration.noise == result.noise          # the NoiseModel itself, base DRF entries included
    for sample, back in zip(samples, loaded, strict=True):
        for field in dataclasses.fields(storage.Sample):
            mine, theirs = getattr(sample, field.name), getattr(back, field.name)
            if isinstance(mine, np.ndarray):
                assert np.allclose(mine, theirs, atol=1e-15), field.name
            else:
                assert _same(mine, theirs), (field.name, mine, theirs)


def test_a_file_without_a_noise_model_loads_with_none(tmp_path):
    data = synthetic.make_dataset(2)
    stored = storage.StoredCalibration.from_result(solvers.calibrate(data.drf_T_tool, data.base_T_tcp), 1.0e9)
    stored = dataclasses.replace(stored, noise=None, noise_estimated=False, noise_scale=math.nan, noise_scales={})
    calibration, _ = storage.load(storage.save(tmp_path / "old.yaml", stored, []))
    assert calibration.noise is None and math.isnan(calibration.noise_scale) and calibration.noise_scales == {}


def test_a_bad_noise_model_in_a_file_is_refused_naming_it(tmp_path):
    data = synthetic.make_dataset(2)
    stored = storage.StoredCalibration.from_result(solvers.calibrate(data.drf_T_tool, data.base_T_tcp), 1.0e9)
    path = storage.save(tmp_path / "cal.yaml", stored, [])
    text = path.read_text()
    path.write_text(text.replace("tracker_translation_mm: 0.", "tracker_translation_mm: -0.", 1))
    with pytest.raises(storage.StorageError, match=r"calibration.noise_model: noise model: tracker_translation_mm"):
        storage.load(path)
