"""The marker-level tracker model: noise statistics (white and drifting), visibility, volume,
outliers, the fit, the predicted pose covariance and its cache, the stream faults and
determinism."""

import dataclasses
import hashlib
import math

import numpy as np
import pytest

from targeting_core import se3
from targeting_core.measurement import FrameNoise
from tracker_sim.optotrak import (
    DrfVisibility,
    FaultConfig,
    Optotrak,
    PoseCovarianceCache,
    RigidBody,
    TrackerConfig,
    TrackerStream,
    fit_rigid,
    predicted_pose_covariance,
)
from tracker_sim.scene import load_scene


@pytest.fixture(scope="module")
def scene():
    return load_scene()


@pytest.fixture(scope="module")
def ready_poses(scene):
    return scene.true_body_poses(scene.ready_base_T_tcp)


def test_status_values_match_the_message_constants():
    from targeting_interfaces.msg import DrfStatus

    for status in DrfVisibility:
        assert getattr(DrfStatus, status.name) == status.value


# --------------------------------------------------------------------------- the fit

def test_fit_recovers_an_exact_pose_and_rejects_degenerate_sets():
    rng = np.random.default_rng(0)
    model = rng.normal(scale=0.05, size=(6, 5, 3))
    a_T_b = se3.se3_exp(rng.normal(size=(6, 6)))
    measured = se3.transform_points(a_T_b, model)
    pose, residual, ok = fit_rigid(model, measured)
    np.testing.assert_allclose(pose, a_T_b, atol=1e-12)
    assert residual.max() < 1e-12 and ok.all()
    # Weights select markers: a wildly wrong marker with weight 0 does not matter.
    measured[:, 0] += 1.0
    weights = np.ones((6, 5))
    weights[:, 0] = 0.0
    pose, residual, ok = fit_rigid(model, measured, weights)
    np.testing.assert_allclose(pose, a_T_b, atol=1e-12)
    assert ok.all() and np.all(residual[:, 0] > 0.5)
    # Fewer than three points, or collinear points: no pose.
    weights[:, 1:3] = 0.0
    assert not fit_rigid(model, measured, weights)[2].any()
    line = np.outer(np.arange(4.0), [0.01, 0.02, 0.0])
    assert not fit_rigid(line, line)[2]


def test_fit_never_returns_a_reflection():
    model = np.array([[0.0, 0, 0], [0.05, 0, 0], [0, 0.06, 0], [0.03, 0.02, 0]])
    mirrored = model * np.array([1.0, 1.0, -1.0]) + [0.0, 0.0, 2.0]  # planar: mirror = rotation
    pose, _, ok = fit_rigid(model, mirrored)
    assert ok and np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)
    cloud = np.array([[0.0, 0, 0], [0.05, 0, 0], [0, 0.06, 0], [0, 0, 0.04]])
    pose, residual, ok = fit_rigid(cloud, cloud * np.array([1.0, 1.0, -1.0]))
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0) and residual.max() > 1e-3


# --------------------------------------------------------------------------- noise

def test_marker_noise_is_anisotropic_and_quantised(scene, ready_poses):
    tracker = Optotrak(scene.bodies, scene.tracker, seed=3)
    true = tracker.true_marker_positions(ready_poses)[1, :4]
    errors = np.array([tracker.measure(ready_poses)[1].marker_positions - true for _ in range(2000)])
    std_mm = errors.reshape(-1, 3).std(axis=0) * 1e3
    np.testing.assert_allclose(std_mm, [0.1, 0.1, 0.15], rtol=0.06)
    positions_um = tracker.measure(ready_poses)[1].marker_positions * 1e5  # units of 0.01 mm
    np.testing.assert_allclose(positions_um, np.round(positions_um), atol=1e-6)


def test_pose_noise_matches_marker_noise_propagated_through_the_fit(scene, ready_poses):
    """Over many frames of a static DRF, the spread of the fitted pose (body-frame twist of
    inv(true) @ measured) matches the linearised prediction, and the fit is unbiased."""
    tracker = Optotrak(scene.bodies, scene.tracker, seed=11)
    n = 3000
    frames = [tracker.measure(ready_poses) for _ in range(n)]
    for index, body in enumerate(scene.bodies):
        measured = np.array([f[index].loc_T_body for f in frames])
        error = se3.inverse(ready_poses[index]) @ measured
        twist = np.concatenate([error[:, :3, 3], se3.so3_log(error[:, :3, :3])], axis=1)
        predicted = np.sqrt(np.diag(predicted_pose_covariance(body, ready_poses[index], scene.tracker)))
        # Relative standard error of a std estimate is 1/sqrt(2n) = 1.3 %: 6 % is > 4 sigma.
        np.testing.assert_allclose(twist.std(axis=0), predicted, rtol=0.06, err_msg=body.name)
        assert np.all(np.abs(twist.mean(axis=0)) < 4.5 * predicted / np.sqrt(n)), body.name
        # And the figures quoted in the report are of this order (mm / deg, per frame).
        t_mm, r_deg = se3.distance_mm_deg(ready_poses[index], measured)
        assert 0.05 < np.sqrt(np.mean(t_mm ** 2)) < 0.2 and 0.05 < np.sqrt(np.mean(r_deg ** 2)) < 0.4


def test_noise_free_tracker_is_exact(scene, ready_poses):
    quiet = dataclasses.replace(scene.tracker, noise_lateral_mm=0.0, noise_depth_mm=0.0, resolution_mm=0.0)
    frame = Optotrak(scene.bodies, quiet).measure(ready_poses)
    for body, truth in zip(frame, ready_poses, strict=True):
        np.testing.assert_allclose(body.loc_T_body, truth, atol=1e-12)
        assert body.fit_rms_mm < 1e-9


def test_same_seed_same_measurements(scene, ready_poses):
    def run(seed):
        tracker = Optotrak(scene.bodies, scene.tracker, seed=seed)
        return np.array([[b.loc_T_body for b in tracker.measure(ready_poses)] for _ in range(5)])

    np.testing.assert_array_equal(run(4), run(4))
    assert not np.array_equal(run(4), run(5))


def test_enabling_a_fault_does_not_change_the_noise_sequence(scene, ready_poses):
    plain = Optotrak(scene.bodies, scene.tracker, seed=2).measure(ready_poses)
    faulty = Optotrak(scene.bodies, scene.tracker, FaultConfig(dropout_probability=0.5),
                      seed=2).measure(ready_poses)
    np.testing.assert_array_equal(plain[1].loc_T_body, faulty[1].loc_T_body)


# --------------------------------------------------------------------------- drifting noise

def _stream_fingerprint(scene, tracker_config):
    """sha256 of 60 frames of a faulty stream (dropouts, outliers) through a slow tilt: frame
    numbers and marker positions in quantisation steps (integers: exact on any platform)."""
    stream = TrackerStream(Optotrak(scene.bodies, tracker_config,
                                    FaultConfig(dropout_probability=0.1, outlier_probability=0.05), seed=7))
    rows = []
    for i in range(60):
        frame = stream.next_frame(i * 0.0025, scene.true_body_poses(scene.tool_tilted(scene.ready_base_T_tcp,
                                                                                      0.5 * i)))
        if frame is None:
            rows.append(np.full(25, -1, dtype=np.int64))
            continue
        steps = np.concatenate([b.marker_positions.ravel() for b in frame.bodies]) / 1e-5
        steps = np.where(np.isnan(steps), -10 ** 9, np.rint(np.nan_to_num(steps)))
        rows.append(np.concatenate([[frame.frame_number], steps]).astype(np.int64))
    return hashlib.sha256(np.concatenate(rows).tobytes()).hexdigest()


# The fingerprint of the model before the drift existed (same scene, seed and faults).
WHITE_STREAM_SHA256 = "6d0ba2e571605b6fa7b792fb2f878be4947f66b44f20895db59bcac3928e4177"


@pytest.mark.parametrize("time_s, fraction", [(0.0, 0.0), (0.5, 0.0), (0.0, 0.5)])
def test_without_a_drifting_share_the_stream_is_the_white_one_bit_for_bit(scene, time_s, fraction):
    """Fraction 0 (or correlation time 0: a white 'correlated' share) leaves every draw and
    every fault as it was; a drifting share changes the noise."""
    config = dataclasses.replace(scene.tracker, noise_correlation_time_s=time_s, noise_correlated_fraction=fraction)
    assert _stream_fingerprint(scene, config) == WHITE_STREAM_SHA256
    drifting = dataclasses.replace(config, noise_correlation_time_s=0.5, noise_correlated_fraction=0.5)
    assert _stream_fingerprint(scene, drifting) != WHITE_STREAM_SHA256


DRIFT_FRACTION, DRIFT_TIME_S, DRIFT_PERIOD_S, DRIFT_FRAMES = 0.5, 0.1, 0.01, 10000


@pytest.fixture(scope="module")
def drifting_run(scene, ready_poses):
    """10,000 frames at 100 Hz of both (still) DRFs with half the noise variance drifting with
    a 0.1 s correlation time (no quantisation): marker errors ``(n, 2, 4, 3)`` [m] and pose
    errors ``(n, 2, 6)`` as (v, omega) twists in the body frames."""
    config = dataclasses.replace(scene.tracker, resolution_mm=0.0, noise_correlation_time_s=DRIFT_TIME_S,
                                 noise_correlated_fraction=DRIFT_FRACTION)
    tracker = Optotrak(scene.bodies, config, seed=21)
    stream = TrackerStream(tracker)
    true = tracker.true_marker_positions(ready_poses)
    markers, poses = np.empty((DRIFT_FRAMES, 2, 4, 3)), np.empty((DRIFT_FRAMES, 2, 4, 4))
    for i in range(DRIFT_FRAMES):
        frame = stream.next_frame(i * DRIFT_PERIOD_S, ready_poses)
        for b, body in enumerate(frame.bodies):
            markers[i, b], poses[i, b] = body.marker_positions, body.loc_T_body
    error = se3.inverse(ready_poses) @ poses
    twists = np.concatenate([error[..., :3, 3], se3.so3_log(error[..., :3, :3])], axis=-1)
    return config, markers - true, twists


def test_drifting_marker_noise_is_ar1_with_the_configured_share_and_time(drifting_run):
    """Lag-k autocorrelation of every marker coordinate ~ f exp(-k dt / tau), the variance per
    axis unchanged. Sampling error (Bartlett, 24 series of 10,000 frames, sum of rho_j^2 = 1.13):
    sd 0.0037 of an autocorrelation and 0.45 % of a standard deviation (8 series per axis), so
    the tolerances (0.02, 2.5 %) are > 5 sd: a failure by chance has probability < 1e-6."""
    config, errors, _ = drifting_run
    per_axis = (errors ** 2).reshape(DRIFT_FRAMES, -1, 3).mean(axis=(0, 1))
    np.testing.assert_allclose(np.sqrt(per_axis), config.sigma_m, rtol=0.025)
    unit = (errors / config.sigma_m).reshape(DRIFT_FRAMES, -1)
    power = np.mean(unit * unit)
    for lag in (1, 2, 5, 10, 30):
        expected = DRIFT_FRACTION * math.exp(-lag * DRIFT_PERIOD_S / DRIFT_TIME_S)
        assert np.mean(unit[:-lag] * unit[lag:]) / power == pytest.approx(expected, abs=0.02), lag
    # The drift is anisotropic too: its 1 s means (95 % drift) spread 1.5 times as far in depth
    # (800 independent depth and 1600 lateral means: sd 3.1 % of the ratio; an isotropic drift
    # would give 1.0).
    slow = errors.reshape(-1, 100, 8, 3).mean(axis=1)
    ratio = np.sqrt(np.mean(slow[..., 2] ** 2) / np.mean(slow[..., :2] ** 2))
    assert ratio == pytest.approx(config.noise_depth_mm / config.noise_lateral_mm, rel=0.16)


def test_a_mean_of_frames_is_as_uncertain_as_frame_noise_says(scene, ready_poses, drifting_run):
    """The pose error of one frame has the predicted covariance, and the mean of 50
    consecutive frames that times FrameNoise.variance_factor(50) (0.17 here, against 0.02 for
    white noise). Whitened by the prediction, each body's six components are independent:
    2 x 200 block means x 6 give the factor to 2.9 % (sd), the frames the single-frame
    variance to 0.75 %; the tolerances (15 %, 4 %) are > 5 sd (chance failure < 1e-6)."""
    config, _, twists = drifting_run
    block = 50
    noise = FrameNoise(np.eye(6), DRIFT_PERIOD_S, DRIFT_TIME_S, DRIFT_FRACTION)
    single, means = [], []
    for b, body in enumerate(scene.bodies):
        cholesky = np.linalg.cholesky(predicted_pose_covariance(body, ready_poses[b], config))
        white = np.linalg.solve(cholesky, twists[:, b].T).T
        single.append(np.mean(white ** 2))
        means.append(np.mean(white.reshape(-1, block, 6).mean(axis=1) ** 2))
    assert np.mean(single) == pytest.approx(1.0, rel=0.04)
    assert np.mean(means) == pytest.approx(noise.variance_factor(block), rel=0.15)
    assert noise.variance_factor(block) > 5.0 / block  # the check would fail for white noise


def test_the_drift_follows_the_frame_times(scene, ready_poses):
    """Irregular spacing (gaps of 5 ms, 30 ms and 300 ms in turn, as dropouts and freezes
    make): the correlation of consecutive frames is f exp(-gap / tau) for each gap (0.48, 0.37,
    0.02). 24 series x 1000 pairs per gap: sd about 0.008, tolerance 0.05 (> 5 sd)."""
    config = dataclasses.replace(scene.tracker, resolution_mm=0.0, noise_correlation_time_s=DRIFT_TIME_S,
                                 noise_correlated_fraction=DRIFT_FRACTION)
    tracker = Optotrak(scene.bodies, config, seed=4)
    stream = TrackerStream(tracker)
    gaps = np.tile([0.005, 0.03, 0.3], 1000)
    times = np.concatenate([[0.0], np.cumsum(gaps)])
    true = tracker.true_marker_positions(ready_poses)
    unit = np.array([[b.marker_positions for b in stream.next_frame(t, ready_poses).bodies] for t in times])
    unit = ((unit - true) / config.sigma_m).reshape(len(times), -1)
    power = np.mean(unit * unit)
    for index, gap in enumerate((0.005, 0.03, 0.3)):
        first = np.arange(index, len(gaps), 3)
        correlation = np.mean(unit[first] * unit[first + 1]) / power
        assert correlation == pytest.approx(DRIFT_FRACTION * math.exp(-gap / DRIFT_TIME_S), abs=0.05), gap


# --------------------------------------------------------------------------- pose covariance cache

def test_pose_covariance_cache_recomputes_only_when_it_can_have_changed(scene, ready_poses):
    tracker = Optotrak(scene.bodies, scene.tracker, seed=6)
    quiet = Optotrak(scene.bodies, dataclasses.replace(scene.tracker, noise_lateral_mm=0.0, noise_depth_mm=0.0,
                                                       resolution_mm=0.0))
    cache = PoseCovarianceCache(scene.bodies, scene.tracker)
    tool = scene.tool

    def same_covariance(actual, expected):
        np.testing.assert_allclose(actual, expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())

    def tool_tilted(angle_deg, model=quiet):
        return model.measure(scene.true_body_poses(scene.tool_tilted(scene.ready_base_T_tcp, angle_deg)))[1]

    first = tool_tilted(0.0, tracker)
    cov = cache.covariance(first, 10.0)
    same_covariance(cov, predicted_pose_covariance(tool, first.loc_T_body, scene.tracker))
    assert cache.recomputed == 1 and not cov.flags.writeable
    # Another noisy frame (0.2 deg of rotation noise) 0.19 s later: the same array, nothing computed.
    assert cache.covariance(tool_tilted(0.0, tracker), 10.19) is cov and cache.recomputed == 1
    # 0.2 s of frame time, or a clock that went back: recomputed.
    assert cache.covariance(first, 10.21) is not cov and cache.recomputed == 2
    cache.covariance(first, 5.0)
    assert cache.recomputed == 3
    # From an exact pose, a turn of 0.9 deg keeps it, 1.1 deg refreshes it (to the new pose's).
    cov = cache.covariance(tool_tilted(0.0), 6.0)
    assert cache.recomputed == 4
    assert cache.covariance(tool_tilted(0.9), 6.01) is cov
    turned = tool_tilted(1.1)
    same_covariance(cache.covariance(turned, 6.02), predicted_pose_covariance(tool, turned.loc_T_body, scene.tracker))
    assert cache.recomputed == 5
    # Fewer markers used: recomputed from those, and larger.
    partial = dataclasses.replace(turned, marker_used=np.array([True, True, True, False]))
    three = cache.covariance(partial, 6.03)
    same_covariance(three, predicted_pose_covariance(tool, turned.loc_T_body, scene.tracker, partial.marker_used))
    assert cache.recomputed == 6 and np.trace(three) > np.trace(cov)
    # No pose, no covariance; each DRF has its own entry.
    hidden = dataclasses.replace(turned, loc_T_body=None, status=DrfVisibility.NOT_VISIBLE)
    assert cache.covariance(hidden, 6.04) is None
    base = tracker.measure(ready_poses)[0]
    same_covariance(cache.covariance(base, 6.05),
                    predicted_pose_covariance(scene.base_drf, base.loc_T_body, scene.tracker))
    assert cache.recomputed == 7


# --------------------------------------------------------------------------- visibility

@pytest.mark.parametrize("azimuth_deg", [0.0, 90.0, 200.0])
def test_tilting_the_tool_past_the_cone_hides_it(scene, azimuth_deg):
    tracker = Optotrak(scene.bodies, scene.tracker, seed=0)
    statuses = []
    for angle in np.arange(0.0, 60.0, 0.5):
        tool = tracker.measure(scene.true_body_poses(
            scene.tool_tilted(scene.ready_base_T_tcp, angle, azimuth_deg)))[1]
        statuses.append(tool.status)
        if tool.status == DrfVisibility.NOT_VISIBLE:
            assert tool.loc_T_body is None and not tool.visible and tool.markers_seen == 0
            assert np.isnan(tool.fit_rms_mm) and "visibility cone" in tool.message
        else:
            assert tool.visible and tool.markers_seen >= 3
    angles = np.arange(0.0, 60.0, 0.5)
    first_lost = angles[statuses.index(DrfVisibility.NOT_VISIBLE)]
    assert 39.0 <= first_lost <= 45.0  # the markers vanish at about 42 deg of tilt
    # Once lost, it stays lost for larger tilts; before, it was fitted.
    lost = statuses.index(DrfVisibility.NOT_VISIBLE)
    assert all(s == DrfVisibility.NOT_VISIBLE for s in statuses[lost:])
    assert all(s in (DrfVisibility.OK, DrfVisibility.PARTIALLY_VISIBLE) for s in statuses[:lost])
    assert statuses[0] == DrfVisibility.OK


def test_markers_facing_away_one_by_one_give_partial_visibility():
    # Markers with different emission axes: tilting loses them one after the other.
    normals = se3.axis_angle_rotation([[1.0, 0, 0]] * 4, np.radians([0.0, 10.0, 20.0, 30.0])) @ [0, 0, -1.0]
    body = RigidBody("probe", np.array([[0.0, 0, 0], [0.06, 0, 0], [0.0, 0.07, 0], [0.05, 0.08, 0]]), normals)
    tracker = Optotrak([body], TrackerConfig(visibility_cone_deg=35.0))
    loc_T_body = se3.make_pose(None, [0.0, 0.0, 2.0])
    result = tracker.measure([loc_T_body])[0]
    assert result.status == DrfVisibility.OK and result.markers_seen == 4
    tilted = se3.make_pose(se3.axis_angle_rotation([1.0, 0, 0], np.radians(10.0)), [0.0, 0.0, 2.0])
    result = tracker.measure([tilted])[0]
    assert result.status == DrfVisibility.PARTIALLY_VISIBLE and result.markers_seen == 3
    assert result.visible and "1 of 4 markers face away" in result.message
    assert list(result.marker_used) == [True, True, True, False]
    assert np.all(np.isnan(result.marker_positions[3]))


def test_leaving_the_measurement_volume(scene):
    tracker = Optotrak(scene.bodies, scene.tracker)
    loc_T_tool = scene.loc_T_tool(scene.ready_base_T_tcp)
    volume = scene.tracker.volume
    for depth, words in ((volume.near_m - 0.3, "near limit"), (volume.far_m + 0.5, "far limit")):
        moved = loc_T_tool.copy()
        moved[:3, 3] *= depth / np.linalg.norm(moved[:3, 3])  # along the line of sight
        tool = tracker.measure([scene.loc_T_drf, moved])[1]
        assert tool.status == DrfVisibility.OUT_OF_VOLUME and tool.loc_T_body is None
        assert words in tool.message
    sideways = loc_T_tool.copy()
    sideways[0, 3] = sideways[2, 3] * np.tan(np.radians(volume.half_angle_horizontal_deg + 3.0))
    tool = tracker.measure([scene.loc_T_drf, sideways])[1]
    assert tool.status == DrfVisibility.OUT_OF_VOLUME and "off-axis horizontally" in tool.message


# --------------------------------------------------------------------------- outliers

def test_outliers_are_rejected_or_flagged(scene, ready_poses):
    faults = FaultConfig(outlier_probability=0.05)  # reflections 5-50 mm from the marker
    tracker = Optotrak(scene.bodies, scene.tracker, faults, seed=8)
    flagged = fitted_after_rejection = refused = 0
    for _ in range(1500):
        for body, truth in zip(tracker.measure(ready_poses), ready_poses, strict=True):
            if "outlier" in body.message:
                flagged += 1
                if body.visible:
                    fitted_after_rejection += 1
                    assert body.status == DrfVisibility.PARTIALLY_VISIBLE and body.markers_seen == 3
                else:
                    refused += 1
                    assert body.status == DrfVisibility.NOT_VISIBLE
            if body.visible:
                # No fitted pose is dragged off by a reflection: a 5 mm outlier kept in a
                # four-marker fit would shift it by about 1 mm.
                error_mm, _ = se3.distance_mm_deg(truth, body.loc_T_body)
                assert error_mm < 0.6
                assert body.fit_rms_mm < scene.tracker.max_marker_residual_mm
    # About 1 - 0.95^4 = 19 % of body frames carry an outlier.
    assert 400 < flagged < 750 and fitted_after_rejection > 0.8 * flagged and refused > 0


def test_two_outliers_in_three_markers_cannot_be_fitted():
    body = RigidBody("tri", np.array([[0.0, 0, 0], [0.06, 0, 0], [0.0, 0.07, 0]]), [0, 0, -1.0])
    tracker = Optotrak([body], TrackerConfig(noise_lateral_mm=0.0, noise_depth_mm=0.0),
                       FaultConfig(outlier_probability=1.0, outlier_min_mm=10.0, outlier_max_mm=10.0))
    result = tracker.measure([se3.make_pose(None, [0.0, 0.0, 2.0])])[0]
    assert result.status == DrfVisibility.NOT_VISIBLE and "do not fit the rigid body" in result.message


# --------------------------------------------------------------------------- the stream

def test_stream_without_ground_truth_reports_why(scene):
    stream = TrackerStream(Optotrak(scene.bodies, scene.tracker))
    frame = stream.next_frame(0.0, None, "ground truth is stale")
    assert frame.frame_number == 1
    for body in frame.bodies:
        assert body.status == DrfVisibility.NO_GROUND_TRUTH and body.loc_T_body is None
        assert body.message == "ground truth is stale" and np.isnan(body.fit_rms_mm)


def test_dropouts_skip_frame_numbers(scene, ready_poses):
    stream = TrackerStream(Optotrak(scene.bodies, scene.tracker, FaultConfig(dropout_probability=0.2), seed=5))
    frames = [stream.next_frame(i * 0.01, ready_poses) for i in range(2000)]
    delivered = [f for f in frames if f is not None]
    assert 0.16 < 1.0 - len(delivered) / len(frames) < 0.24
    numbers = [f.frame_number for f in delivered]
    assert numbers == sorted(set(numbers)) and numbers[-1] == 2000


def test_freeze_repeats_the_last_frame_then_resumes(scene, ready_poses):
    faults = FaultConfig(freeze_after_s=0.5, freeze_duration_s=0.3)
    stream = TrackerStream(Optotrak(scene.bodies, scene.tracker, faults, seed=1))
    frames = [stream.next_frame(t, ready_poses) for t in np.arange(0.0, 1.2, 0.01)]
    frozen = [f for f in frames if f.frozen]
    assert 28 <= len(frozen) <= 31
    first = frozen[0]
    assert all(f.frame_number == first.frame_number for f in frozen)
    assert all(np.array_equal(f["tool"].loc_T_body, first["tool"].loc_T_body) for f in frozen)
    after = frames[max(i for i, f in enumerate(frames) if f.frozen) + 1]
    assert not after.frozen and after.frame_number == first.frame_number + 1
    assert not np.array_equal(after["tool"].loc_T_body, first["tool"].loc_T_body)


def test_bad_configurations_are_rejected():
    with pytest.raises(ValueError, match="visibility_cone_deg"):
        TrackerConfig(visibility_cone_deg=0.0)
    for fraction in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="noise_correlated_fraction"):
            TrackerConfig(noise_correlated_fraction=fraction)
    for time_s in (-1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="noise_correlation_time_s"):
            TrackerConfig(noise_correlation_time_s=time_s)
    with pytest.raises(ValueError, match="dropout_probability"):
        FaultConfig(dropout_probability=1.5)
    with pytest.raises(ValueError, match="outlier_min_mm"):
        FaultConfig(outlier_min_mm=10.0, outlier_max_mm=5.0)
    with pytest.raises(ValueError, match="faults: freeze_duration_s must be finite and >= 0"):
        FaultConfig(freeze_duration_s=-1.0)
    with pytest.raises(TypeError):  # nine figures in one unit: by keyword only
        TrackerConfig(0.1, 0.15)
    body = RigidBody("b", np.eye(3) * 0.05, [0, 0, 1.0])
    tracker = Optotrak([body])
    with pytest.raises(ValueError, match="finite"):
        tracker.measure([np.full((4, 4), np.nan)])
    with pytest.raises(ValueError, match="expected 1 poses"):
        tracker.measure(np.stack([np.eye(4)] * 2))
