"""Property and regression tests of targeting_core.se3 (group axioms in the style of jaxlie)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from targeting_core import se3

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
unit_vectors = hnp.arrays(float, 3, elements=finite).filter(lambda v: np.linalg.norm(v) > 1e-3)
angles = st.floats(0.0, np.pi, allow_nan=False)
translations = hnp.arrays(float, 3, elements=st.floats(-2.0, 2.0, allow_nan=False))
twists = hnp.arrays(float, 6, elements=st.floats(-2.0, 2.0, allow_nan=False))


@st.composite
def poses(draw, max_angle=np.pi):
    axis = draw(unit_vectors)
    angle = draw(st.floats(0.0, max_angle, allow_nan=False))
    return se3.make_pose(se3.axis_angle_rotation(axis, angle), draw(translations))


@st.composite
def twists_inside_injectivity_radius(draw):
    """Twists (v, omega) with |omega| < pi, where se3_log is the inverse of se3_exp."""
    axis = draw(unit_vectors)
    angle = draw(st.floats(0.0, np.pi - 1e-6, allow_nan=False))
    return np.concatenate([draw(translations), axis / np.linalg.norm(axis) * angle])


def assert_pose_close(a, b, atol=1e-9):
    np.testing.assert_allclose(a, b, atol=atol, rtol=0)


# --------------------------------------------------------------------------- group axioms

@given(poses(), poses(), poses())
def test_composition_is_associative(a, b, c):
    assert_pose_close((a @ b) @ c, a @ (b @ c))


@given(poses())
def test_inverse_is_two_sided(a_T_b):
    assert_pose_close(a_T_b @ se3.inverse(a_T_b), np.eye(4))
    assert_pose_close(se3.inverse(a_T_b) @ a_T_b, np.eye(4))
    assert_pose_close(se3.inverse(a_T_b), np.linalg.inv(a_T_b))


@given(poses())
def test_identity_is_neutral(a_T_b):
    assert_pose_close(se3.identity() @ a_T_b, a_T_b)
    assert_pose_close(a_T_b @ se3.identity(), a_T_b)


@given(poses(), poses())
def test_composition_closes_in_the_group(a, b):
    assert se3.is_rigid(a @ b)


def test_identity_batch_shapes():
    assert se3.identity(3).shape == (3, 4, 4)
    assert se3.identity((2, 5)).shape == (2, 5, 4, 4)


# --------------------------------------------------------------------------- exp / log

@given(poses(max_angle=np.pi - 1e-6))
def test_se3_log_exp_round_trip(a_T_b):
    assert_pose_close(se3.se3_exp(se3.se3_log(a_T_b)), a_T_b, atol=1e-8)


@given(twists_inside_injectivity_radius())
def test_se3_exp_log_round_trip(xi):
    np.testing.assert_allclose(se3.se3_log(se3.se3_exp(xi)), xi, atol=1e-8)


@given(twists)
def test_se3_exp_matches_the_matrix_exponential(xi):
    """The closed form against the oracle: exp of the 4x4 se(3) matrix by scipy's expm."""
    assert_pose_close(se3.se3_exp(xi), expm(se3.hat(xi)), atol=1e-9)


def test_se3_exp_matches_the_matrix_exponential_on_the_series_branch():
    for angle in [0.0, 1e-9, 1e-6, 9e-5]:
        xi = np.concatenate([[0.3, -1.2, 0.7], np.array([0.6, 0.0, -0.8]) * angle])
        assert_pose_close(se3.se3_exp(xi), expm(se3.hat(xi)), atol=1e-14)


@given(unit_vectors, angles)
def test_so3_exp_matches_scipy(axis, angle):
    rotvec = axis / np.linalg.norm(axis) * angle
    np.testing.assert_allclose(se3.so3_exp(rotvec), Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-12)


@given(unit_vectors, st.floats(0.0, np.pi - 1e-7))
def test_so3_log_recovers_rotation_vector(axis, angle):
    rotvec = axis / np.linalg.norm(axis) * angle
    np.testing.assert_allclose(se3.so3_log(se3.so3_exp(rotvec)), rotvec, atol=1e-9)


def test_so3_log_near_pi_is_accurate():
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    for angle in [np.pi - 1e-9, np.pi - 1e-6, np.pi]:
        omega = se3.so3_log(se3.so3_exp(axis * angle))
        assert abs(np.linalg.norm(omega) - angle) < 1e-9
        # At pi the axis sign is ambiguous; the rotation must still be the same.
        np.testing.assert_allclose(se3.so3_exp(omega), se3.so3_exp(axis * angle), atol=1e-9)


def test_log_of_tiny_rotations_keeps_precision():
    for angle in [1e-15, 1e-12, 1e-9, 1e-6, 1e-4]:
        rotvec = np.array([0.3, -0.4, 0.5]) / np.linalg.norm([0.3, -0.4, 0.5]) * angle
        np.testing.assert_allclose(se3.so3_log(se3.so3_exp(rotvec)), rotvec, rtol=1e-7, atol=1e-20)
        xi = np.concatenate([[0.1, 0.2, 0.3], rotvec])
        np.testing.assert_allclose(se3.se3_log(se3.se3_exp(xi)), xi, rtol=1e-7, atol=1e-15)


def test_se3_exp_is_a_screw_motion():
    # Rotation of 90 deg about z with pitch: exp of (v, omega) with v along z is a helix.
    xi = np.array([0.0, 0.0, 0.5, 0.0, 0.0, np.pi / 2])
    pose = se3.se3_exp(xi)
    assert_pose_close(pose, se3.make_pose(se3.axis_angle_rotation([0, 0, 1], np.pi / 2), [0, 0, 0.5]))


# --------------------------------------------------------------------------- hat, vee, adjoint

@given(twists)
def test_hat_and_vee_are_inverse(xi):
    np.testing.assert_array_equal(se3.vee(se3.hat(xi)), xi)
    np.testing.assert_array_equal(se3.vee(se3.skew(xi[3:])), xi[3:])
    np.testing.assert_array_equal(se3.hat(xi)[3], np.zeros(4))


@given(twists, translations)
def test_hat_acts_as_the_velocity_field(xi, point):
    """hat(v, omega) applied to a homogeneous point gives its velocity omega x p + v: the
    linear part comes first and the rotation part last."""
    velocity = se3.hat(xi) @ np.append(point, 1.0)
    np.testing.assert_allclose(velocity[:3], np.cross(xi[3:], point) + xi[:3], atol=1e-12)
    assert velocity[3] == 0.0


def test_vee_rejects_other_shapes():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\) or \(\.\.\., 4, 4\)"):
        se3.vee(np.zeros((6, 6)))


@given(poses(), twists)
def test_adjoint_is_conjugation_of_the_twist(a_T_b, xi):
    b_T_a = se3.inverse(a_T_b)
    np.testing.assert_allclose(se3.adjoint(a_T_b) @ xi, se3.vee(a_T_b @ se3.hat(xi) @ b_T_a), atol=1e-12)
    # and so it moves exp across a change of frame: T exp(xi) T^-1 == exp(Ad_T xi)
    assert_pose_close(a_T_b @ se3.se3_exp(xi) @ b_T_a, se3.se3_exp(se3.adjoint(a_T_b) @ xi), atol=1e-9)


@given(poses(), poses())
def test_adjoint_is_a_group_homomorphism(a_T_b, b_T_c):
    np.testing.assert_allclose(se3.adjoint(a_T_b @ b_T_c), se3.adjoint(a_T_b) @ se3.adjoint(b_T_c), atol=1e-12)
    np.testing.assert_allclose(se3.adjoint(se3.inverse(a_T_b)), np.linalg.inv(se3.adjoint(a_T_b)), atol=1e-9)
    np.testing.assert_array_equal(se3.adjoint(se3.identity()), np.eye(6))


def test_adjoint_of_a_pure_translation_couples_rotation_into_translation():
    """A unit rotation about the z axis of a frame at t = (1, 0, 0) is, in the parent frame, the
    same rotation with the velocity t x omega = (0, -1, 0) of the parent's origin."""
    xi = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(se3.adjoint(se3.translation_pose([1.0, 0.0, 0.0])) @ xi,
                               [0.0, -1.0, 0.0, 0.0, 0.0, 1.0], atol=1e-15)


# --------------------------------------------------------------------------- distance

@given(unit_vectors, angles, translations)
def test_distance_of_one_pose_is_its_translation_norm_and_angle(axis, angle, translation):
    pose = se3.make_pose(se3.axis_angle_rotation(axis, angle), translation)
    distance_mm, angle_deg = se3.distance_mm_deg(pose)
    assert distance_mm == pytest.approx(np.linalg.norm(translation) * 1e3, rel=1e-12, abs=1e-12)
    assert angle_deg == pytest.approx(np.degrees(angle), abs=1e-7)
    assert se3.distance_mm_deg(pose, length_unit_m=False)[0] == pytest.approx(np.linalg.norm(translation),
                                                                               rel=1e-12, abs=1e-15)


@given(poses(), poses())
def test_distance_between_two_poses_is_that_of_the_motion_and_symmetric(a_T_b, a_T_c):
    b_T_c = se3.inverse(a_T_b) @ a_T_c
    forward = se3.distance_mm_deg(a_T_b, a_T_c)
    np.testing.assert_allclose(forward, se3.distance_mm_deg(b_T_c), atol=1e-9)
    np.testing.assert_allclose(forward, se3.distance_mm_deg(a_T_c, a_T_b), atol=1e-9)
    np.testing.assert_allclose(se3.distance_mm_deg(a_T_b, a_T_b), (0.0, 0.0), atol=1e-9)


def test_distance_broadcasts_one_pose_against_many():
    reference = se3.make_pose(se3.axis_angle_rotation([1, 0, 0], 0.2), [0.1, 0.0, 0.0])
    shifts = np.array([[0.001, 0, 0], [0, 0.002, 0], [0, 0, -0.003]])
    moved = reference @ np.stack([se3.translation_pose(s) for s in shifts])
    distance_mm, angle_deg = se3.distance_mm_deg(reference, moved)
    np.testing.assert_allclose(distance_mm, [1.0, 2.0, 3.0], rtol=1e-9)
    np.testing.assert_allclose(angle_deg, 0.0, atol=1e-9)


# --------------------------------------------------------------------------- power

@pytest.mark.parametrize("angle", [0.9e-4, 1.0e-4, 1.1e-4, 3e-3, 0.99e-2, 1.01e-2, 0.1])
def test_power_is_exact_about_the_series_threshold(angle):
    """Hypothesis found 1e-8 m of error at 1e-4 rad with a 3.5 m translation (se3_log's K² term);
    now under 1e-11 on both sides of the series threshold."""
    axis = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
    a_T_b = se3.make_pose(se3.axis_angle_rotation(axis, angle), [2.0, 2.0, 2.0])
    for k in (0.3, 0.5, 0.9):
        assert_pose_close(se3.power(a_T_b, k) @ se3.power(a_T_b, 1.0 - k), a_T_b, atol=1e-11)
    xi = se3.se3_log(a_T_b)
    assert_pose_close(se3.se3_exp(xi), a_T_b, atol=1e-11)


@given(poses(max_angle=np.pi - 1e-3), st.floats(0.0, 1.0))
def test_power_composes_additively(a_T_b, k):
    assert_pose_close(se3.power(a_T_b, k) @ se3.power(a_T_b, 1.0 - k), a_T_b, atol=1e-8)


@given(poses(max_angle=np.pi - 1e-3))
def test_power_endpoints_and_half(a_T_b):
    assert_pose_close(se3.power(a_T_b, 1.0), a_T_b, atol=1e-8)
    assert_pose_close(se3.power(a_T_b, 0.0), np.eye(4))
    half = se3.power(a_T_b, 0.5)
    assert_pose_close(half @ half, a_T_b, atol=1e-8)
    np.testing.assert_allclose(se3.rotation_angle(half), se3.rotation_angle(a_T_b) / 2, atol=1e-9)


def test_power_batches_over_gains():
    pose = se3.make_pose(se3.axis_angle_rotation([0, 1, 0], 0.8), [0.1, 0, 0])
    out = se3.power(pose, np.array([0.0, 0.5, 1.0]))
    assert out.shape == (3, 4, 4)
    assert_pose_close(out[2], pose, atol=1e-12)


# --------------------------------------------------------------------------- rotation angle

@given(unit_vectors, angles)
def test_rotation_angle_is_axis_angle_magnitude(axis, angle):
    rot = se3.axis_angle_rotation(axis, angle)
    assert abs(se3.rotation_angle(rot) - angle) < 1e-9
    assert abs(se3.rotation_angle_deg(se3.make_pose(rot)) - np.degrees(angle)) < 1e-7


def test_rotation_angle_near_zero_and_pi():
    axis = [0.0, 0.6, 0.8]
    for angle in [0.0, 1e-12, 1e-8, np.pi - 1e-8, np.pi]:
        assert abs(se3.rotation_angle(se3.axis_angle_rotation(axis, angle)) - angle) < 1e-11
    # arccos of the trace loses everything at 1e-8 rad; we must not.
    assert se3.rotation_angle(se3.axis_angle_rotation(axis, 1e-8)) == pytest.approx(1e-8, rel=1e-6)


def test_axis_angle_rotation_and_translation_pose():
    pose = se3.make_pose(se3.axis_angle_rotation([0, 0, 2], np.pi / 2))
    np.testing.assert_allclose(se3.transform_points(pose, np.array([[1.0, 0, 0]])), [[0, 1, 0]], atol=1e-12)
    shift = se3.translation_pose([1.0, 2.0, 3.0])
    np.testing.assert_allclose(se3.translation(shift), [1, 2, 3])
    with pytest.raises(se3.PoseError, match="zero vector"):
        se3.axis_angle_rotation([0, 0, 0], 1.0)


# --------------------------------------------------------------------------- quaternions

@given(unit_vectors, angles, st.booleans())
def test_quaternion_round_trip_and_sign(axis, angle, flip):
    rot = se3.axis_angle_rotation(axis, angle)
    quat = se3.quat_from_matrix(rot)
    assert quat[3] >= 0.0
    assert abs(np.linalg.norm(quat) - 1.0) < 1e-12
    q = -quat if flip else quat
    np.testing.assert_allclose(se3.matrix_from_quat(q), rot, atol=1e-12)
    scipy_q = Rotation.from_matrix(rot).as_quat()
    assert min(np.abs(scipy_q - quat).max(), np.abs(scipy_q + quat).max()) < 1e-9


def test_quaternion_near_pi_rotations_use_stable_branches():
    for axis in np.eye(3):
        rot = se3.axis_angle_rotation(axis, np.pi)
        quat = se3.quat_from_matrix(rot)
        np.testing.assert_allclose(np.abs(quat), np.append(axis, 0.0), atol=1e-12)
        np.testing.assert_allclose(se3.matrix_from_quat(quat), rot, atol=1e-12)


@given(unit_vectors, st.floats(0.0, np.pi), hnp.arrays(float, 4, elements=st.floats(-1, 1)))
def test_single_pose_fast_paths_match_the_batched_ones(axis, angle, raw_quat):
    """quat_from_matrix and matrix_from_quat take a scalar path for one pose; it must give
    what the batched path gives, near pi too (the branch choice)."""
    rot = se3.axis_angle_rotation(axis, angle)
    np.testing.assert_allclose(se3.quat_from_matrix(rot), se3.quat_from_matrix(rot[None])[0], atol=1e-12)
    if np.linalg.norm(raw_quat) > 1e-3:
        np.testing.assert_allclose(se3.matrix_from_quat(raw_quat),
                                   se3.matrix_from_quat(raw_quat[None])[0], atol=1e-12)


def test_single_pose_fast_paths_give_nan_for_garbage():
    assert np.all(np.isnan(se3.matrix_from_quat(np.zeros(4))))
    assert np.all(np.isnan(se3.matrix_from_quat([np.nan, 0.0, 0.0, 1.0])))
    assert np.all(np.isnan(se3.quat_from_matrix(np.full((3, 3), np.nan))))


@given(poses())
def test_xyz_quat_and_dict_round_trips(a_T_b):
    xyz, quat = se3.xyz_quat_from_pose(a_T_b)
    assert_pose_close(se3.pose_from_xyz_quat(xyz, quat), a_T_b)
    assert_pose_close(se3.pose_from_dict(se3.pose_to_dict(a_T_b)), a_T_b)


def test_pose_from_dict_rejects_bad_data():
    with pytest.raises(se3.PoseError, match="position"):
        se3.pose_from_dict({"orientation": [0, 0, 0, 1]})
    with pytest.raises(se3.PoseError, match="unit quaternion"):
        se3.pose_from_dict({"position": [0, 0, 0], "orientation": [0, 0, 0, 2]})
    with pytest.raises(se3.PoseError, match="not finite"):
        se3.pose_from_dict({"position": [0, float("nan"), 0], "orientation": [0, 0, 0, 1]})


def test_validate_quaternion():
    se3.validate_quaternion([0, 0, 0, 1])
    se3.validate_quaternion([0, 0, 0, 1.0005])
    for bad, match in [([0, 0, 0, 1.1], "unit"), ([0, 0, float("nan"), 1], "NaN"), ([0, 0, 1], "4 components")]:
        with pytest.raises(se3.PoseError, match=match):
            se3.validate_quaternion(bad)


# --------------------------------------------------------------------------- averaging

def test_average_quaternions_is_sign_invariant_and_correct():
    rng = np.random.default_rng(7)
    truth = Rotation.from_rotvec([0.3, -0.2, 1.0])
    noise = Rotation.from_rotvec(rng.normal(scale=0.01, size=(200, 3)))
    quats = (truth * noise).as_quat()
    quats[::2] *= -1.0  # each quaternion and its negative are the same rotation
    mean = se3.average_quaternions(quats)
    err = se3.rotation_angle(se3.matrix_from_quat(mean).T @ truth.as_matrix())
    assert err < 3 * 0.01 * np.sqrt(3) / np.sqrt(200)
    assert err > 0.0


def test_average_quaternions_weights_select():
    quats = np.array([se3.quat_from_matrix(se3.axis_angle_rotation([0, 0, 1], a)) for a in (0.0, 1.0)])
    mean = se3.average_quaternions(quats, weights=[0.0, 1.0])
    np.testing.assert_allclose(se3.rotation_angle(se3.matrix_from_quat(mean)), 1.0, atol=1e-12)


def test_average_poses_of_symmetric_set_is_centre():
    centre = se3.make_pose(se3.axis_angle_rotation([1, 1, 0], 0.4), [0.5, -0.2, 2.0])
    deltas = [se3.se3_exp(s * np.eye(6)[i] * 0.01) for i in range(6) for s in (-1, 1)]
    poses_ = np.stack([centre @ d for d in deltas])
    assert_pose_close(se3.average_poses(poses_), centre, atol=1e-5)
    np.testing.assert_allclose(se3.translation(se3.average_poses(poses_[None]))[0],
                               se3.translation(se3.average_poses(poses_)))


# --------------------------------------------------------------------------- orthonormalize

@given(poses())
def test_orthonormalize_fixes_drift(a_T_b):
    rng = np.random.default_rng(0)
    noisy = a_T_b.copy()
    noisy[:3, :3] += rng.normal(scale=1e-6, size=(3, 3))
    assert not se3.is_rigid(noisy, atol=1e-9)
    fixed = se3.normalize_pose(noisy)
    assert se3.is_rigid(fixed, atol=1e-12)
    assert np.abs(fixed - a_T_b).max() < 1e-5


def test_orthonormalize_never_returns_a_reflection():
    reflection = np.diag([1.0, 1.0, -1.0])
    fixed = se3.orthonormalize(reflection)
    assert np.linalg.det(fixed) == pytest.approx(1.0)


# --------------------------------------------------------------------------- batching, errors

def test_batched_functions_agree_with_single_calls():
    rng = np.random.default_rng(3)
    batch = se3.make_pose(Rotation.random(16, random_state=rng).as_matrix(), rng.normal(size=(16, 3)))
    targets = se3.make_pose(Rotation.random(16, random_state=rng).as_matrix(), rng.normal(size=(16, 3)))
    for fn in (se3.inverse, se3.se3_log, se3.rotation_angle, se3.quat_from_matrix):
        together = fn(batch)
        for i in range(16):
            np.testing.assert_allclose(together[i], fn(batch[i]), atol=1e-12)
    for fn in (se3.adjoint, se3.vee, lambda t: se3.hat(se3.se3_log(t))):
        together = fn(batch)
        for i in range(16):
            np.testing.assert_allclose(together[i], fn(batch[i]), atol=1e-12)
    dist_mm, ang_deg = se3.distance_mm_deg(batch, targets)
    assert dist_mm.shape == ang_deg.shape == (16,)
    for i in range(16):
        np.testing.assert_allclose((dist_mm[i], ang_deg[i]), se3.distance_mm_deg(batch[i], targets[i]))
    pts = rng.normal(size=(16, 5, 3))
    moved = se3.transform_points(batch, pts)
    np.testing.assert_allclose(moved[3], (batch[3][:3, :3] @ pts[3].T).T + batch[3][:3, 3])


def test_vee_inverts_skew():
    v = np.array([[1.0, -2.0, 3.0], [0.5, 0.0, 0.1]])
    np.testing.assert_allclose(se3.vee(se3.skew(v)), v)
    np.testing.assert_allclose(se3.skew(v[0]) @ [4.0, 5.0, 6.0], np.cross(v[0], [4.0, 5.0, 6.0]))


def test_validate_pose_says_what_is_wrong():
    good = se3.make_pose(se3.axis_angle_rotation([0, 1, 0], 0.3))
    assert se3.validate_pose(good) is not None
    with pytest.raises(se3.PoseError, match=r"shape \(\.\.\., 4, 4\)"):
        se3.validate_pose(np.eye(3))
    nan = good.copy()
    nan[0, 3] = np.nan
    with pytest.raises(se3.PoseError, match="NaN"):
        se3.validate_pose(nan, name="loc_T_tool")
    sheared = good.copy()
    sheared[0, 1] += 0.1
    with pytest.raises(se3.PoseError, match="not a rigid transform"):
        se3.validate_pose(np.stack([good, sheared]))
    assert list(se3.is_rigid(np.stack([good, sheared, nan]))) == [True, False, False]
    assert not se3.is_rigid(np.eye(3))


def test_make_pose_broadcasts_and_accessors_are_views():
    pose = se3.make_pose(np.eye(3), np.zeros((4, 3)))
    assert pose.shape == (4, 4, 4)
    assert se3.rotation(pose).shape == (4, 3, 3)
    assert se3.translation(pose).shape == (4, 3)


@settings(max_examples=50)
@given(poses(), poses())
def test_names_cancel(loc_T_drf, drf_T_tool):
    """a_T_b @ b_T_c == a_T_c: the tool in the localizer, through the DRF, and back."""
    loc_T_tool = loc_T_drf @ drf_T_tool
    assert_pose_close(se3.inverse(loc_T_drf) @ loc_T_tool, drf_T_tool, atol=1e-9)
