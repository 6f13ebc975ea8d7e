"""Kinematics: eq. 1-3, 9-13, 17-20."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from host_daemon import kinematics as kin
from host_daemon.estimation import euler_roll_pitch
from sim_board.base_motion import BaseState, euler_zyx_to_quat
from sim_board.geometry import rot_to_quat
from sim_board.plant import ArmPlant, load_plant_params

RX = np.diag([1.0, -1.0, -1.0])
L = 0.4
thetas = st.floats(1e-6, math.pi - 1e-3)
phis = st.floats(-math.pi, math.pi)


def _ee_imu_quat(q_base: tuple[float, ...], theta: float, phi: float) -> np.ndarray:
    """R_W^{S_E} = R_W^V Rx(pi) R_B^E Rx(pi) for a constant-curvature bend."""
    return rot_to_quat(kin.quat_to_rot(q_base) @ RX @ kin.rotation_b_e(theta, phi) @ RX)


# ============================================================================ eq. 12-13
def test_fk_straight_and_smooth_through_zero() -> None:
    assert kin.forward_kinematics(0.0, 1.3, L) == (0.0, 0.0, L)
    # series and closed form meet at the switch-over point
    t = 1e-2
    a_cl, b_cl = (1 - math.cos(t)) / t, math.sin(t) / t
    lo = kin.forward_kinematics(t * (1 - 1e-12), 0.0, 1.0)
    hi = kin.forward_kinematics(t * (1 + 1e-12), 0.0, 1.0)
    assert lo[0] == pytest.approx(a_cl, rel=1e-9) and hi[0] == pytest.approx(a_cl, rel=1e-9)
    assert lo[2] == pytest.approx(b_cl, rel=1e-12) and hi[2] == pytest.approx(b_cl, rel=1e-12)
    # tiny angles: x ~ l theta / 2, no 0/0
    p = kin.forward_kinematics(1e-9, 0.0, L)
    assert p[0] == pytest.approx(L * 0.5e-9, rel=1e-9) and p[2] == pytest.approx(L)


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_fk_of_ik_is_identity_over_the_workspace(x: float, y: float, z: float) -> None:
    """FK(IK(P), arc_length(P)) == P for every point an arc with theta < pi reaches."""
    assume(math.sqrt(x * x + y * y + z * z) > 1e-3)
    assume(2.0 * math.atan2(math.hypot(x, y), z) < math.pi - 1e-3)
    theta, phi = kin.inverse_kinematics((x, y, z))
    length = kin.arc_length_of((x, y, z))
    assert kin.forward_kinematics(theta, phi, length) == pytest.approx((x, y, z), abs=1e-12)
    assert kin.inverse_kinematics((x, y, z), length) == (theta, phi)  # reachable with l


@given(thetas, phis, st.floats(0.05, 1.0))
def test_ik_of_fk_is_identity(theta: float, phi: float, length: float) -> None:
    p = kin.forward_kinematics(theta, phi, length)
    th, ph = kin.inverse_kinematics(p, length)
    assert th == pytest.approx(theta, abs=1e-9)
    assert math.remainder(ph - phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


@given(st.floats(0.01, math.pi - 0.01), phis)
def test_eq13_arccos_form_is_exact_for_constant_curvature(theta: float, phi: float) -> None:
    """2 arccos(|z| / |P|) = theta exactly (|P| = l sinc(t/2), z = |P| cos(t/2))."""
    x, y, z = kin.forward_kinematics(theta, phi, L)
    assert 2.0 * math.acos(abs(z) / math.sqrt(x * x + y * y + z * z)) == pytest.approx(
        theta, abs=1e-7)


def test_ik_axis_and_unreachable() -> None:
    assert kin.inverse_kinematics((0.0, 0.0, L)) == (0.0, 0.0)
    assert kin.inverse_kinematics((0.0, 0.0, L), L) == (0.0, 0.0)
    for bad in [(0.0, 0.0, 0.0), (0.0, 0.0, -0.1), (0.1, 0.0, -0.3), (math.nan, 0.0, 0.3)]:
        with pytest.raises(ValueError):
            kin.inverse_kinematics(bad)
    with pytest.raises(ValueError, match="arc length"):
        kin.inverse_kinematics((0.0, 0.0, 0.5), L)  # straight arm cannot stretch
    with pytest.raises(ValueError, match="arc length"):
        kin.inverse_kinematics((0.1, 0.0, 0.1), L)
    with pytest.raises(ValueError, match="max_theta"):
        kin.inverse_kinematics(kin.forward_kinematics(2.0, 0.0, L), max_theta=1.5)
    # phi by atan2: all four quadrants
    for phi in (0.3, 2.0, -2.0, -0.3):
        assert kin.inverse_kinematics(kin.forward_kinematics(0.5, phi, L))[1] == pytest.approx(phi)


@given(thetas, phis)
def test_rotation_b_e_is_the_arc_tangent(theta: float, phi: float) -> None:
    """R_B^E is a rotation, z_E = [st cp, st sp, ct], no twist, and z_E = dP/ds at the tip."""
    r = kin.rotation_b_e(theta, phi)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.linalg.det(r) == pytest.approx(1.0)
    st_, ct = math.sin(theta), math.cos(theta)
    assert np.allclose(r[:, 2], [st_ * math.cos(phi), st_ * math.sin(phi), ct], atol=1e-12)
    assert kin.config_of_rotation(r)[0] == pytest.approx(theta, abs=1e-9)
    q = rot_to_quat(r)
    assert abs(q[3]) < 1e-12  # twist-free
    # tangent of the arc at s = l (curvature theta / l fixed)
    h = 1e-6
    p1 = np.array(kin.forward_kinematics(theta * (1 + h), phi, L * (1 + h)))
    p0 = np.array(kin.forward_kinematics(theta * (1 - h), phi, L * (1 - h)))
    assert np.allclose((p1 - p0) / (2 * h * L), r[:, 2], atol=1e-6)


# ============================================================================ eq. 3
@given(st.floats(0.0, 2.5), phis, st.floats(0.005, 0.05))
def test_eq3_round_trip(theta: float, phi: float, r_disk: float) -> None:
    dl = kin.tendon_length_changes(theta, phi, r_disk)
    th, ph = kin.config_from_tendon_lengths(dl, r_disk)
    assert th == pytest.approx(theta, abs=1e-12)
    if theta > 1e-6:
        assert math.remainder(ph - phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    # a common-mode stretch of all four tendons does not change the estimate
    th2, _ = kin.config_from_tendon_lengths([d + 0.003 for d in dl], r_disk)
    assert th2 == pytest.approx(theta, abs=1e-12)


def test_eq3_sign_matches_the_simulated_arm() -> None:
    """Gravity-free T2 bend: l - l_i from the plant's exact path lengths gives phi ~ +90 deg."""
    params = load_plant_params(tendon_initial_stretch_m=[0.002] * 4, friction_coefficient=0.0,
                               joint_damping_nms_per_rad=0.05)
    plant = ArmPlant(params, seed=0)
    free_fall = BaseState(accel_w_m_s2=(0.0, 0.0, -9.81))
    for k in range(1500):
        plant.step(1e-3, [0.0, 2.0, 0.0, -2.0] if k < 400 else [0.0] * 4, free_fall)
    tr = plant.truth()
    dl = (params.n_segments * params.segment_length_m - tr.path_length_m).tolist()
    th, ph = kin.config_from_tendon_lengths(dl, params.disk_radius_m)
    assert math.degrees(tr.theta_rad) > 5.0
    assert th == pytest.approx(tr.theta_rad, rel=0.03)
    assert math.degrees(abs(ph - tr.phi_rad)) < 1.0
    assert math.degrees(ph) == pytest.approx(90.0, abs=1.0)


def test_motor_angles_to_tendon_lengths() -> None:
    assert kin.tendon_changes_from_motor_angles([1.0, -2.0, 0.0, 0.5], 0.005) == pytest.approx(
        (0.005, -0.01, 0.0, 0.0025))
    assert kin.tendon_changes_from_motor_angles([1.0, 1.0, 1.0, 1.0], 0.005,
                                                [1.0, 0.0, 1.0, 2.0]) == pytest.approx(
        (0.0, 0.005, 0.0, -0.005))
    with pytest.raises(ValueError):
        kin.tendon_changes_from_motor_angles([1.0, 2.0], 0.005)
    with pytest.raises(ValueError):
        kin.config_from_tendon_lengths([0.0] * 3, 0.02)


# ============================================================================ eq. 9-11
@given(thetas, phis, st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-3.1, 3.1))
def test_config_from_attitudes_exact(theta: float, phi: float, roll: float, pitch: float,
                                     yaw: float) -> None:
    """Full quaternions give (theta, phi) exactly, whatever the UAV attitude."""
    qb = euler_zyx_to_quat(roll, pitch, yaw)
    qe = _ee_imu_quat(qb, theta, phi)
    th, ph = kin.config_from_attitudes(qb, qe)
    assert th == pytest.approx(theta, abs=1e-9)
    if theta > 1e-6:
        assert math.remainder(ph - phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-7)


@given(st.floats(0.01, 2.5), phis, st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
       st.floats(-3.1, 3.1), st.floats(-1.0, 1.0))
def test_no_twist_yaw_recovers_a_yaw_offset(theta: float, phi: float, roll: float,
                                            pitch: float, yaw: float, offset: float) -> None:
    """The EE filter's yaw off by `offset`: the no-twist constraint finds -offset."""
    qb = euler_zyx_to_quat(roll, pitch, yaw)
    qe = kin.quat_mul(kin.quat_about_z(offset), tuple(_ee_imu_quat(qb, theta, phi)))
    psi, sens = kin.no_twist_yaw(qb, qe)
    assume(sens > 0.3)  # config_from_attitudes_no_twist aligns above min_sensitivity = 0.3
    assert math.remainder(psi + offset, 2 * math.pi) == pytest.approx(0.0, abs=1e-7)
    th, ph = kin.config_from_attitudes_no_twist(qb, qe)
    assert th == pytest.approx(theta, abs=1e-7)
    assert math.remainder(ph - phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("pitch_base", [0.0, 0.3, -0.2])
@pytest.mark.parametrize("phi", [0.0, math.pi / 2, math.pi, -math.pi / 2])
def test_config_from_tilts_exact_on_the_tendon_axes(pitch_base: float, phi: float) -> None:
    """eq. 9-11 with n_+ = x_B: exact for bends along a tendon axis from a pitched base."""
    qb = euler_zyx_to_quat(0.0, pitch_base, 0.0)
    for theta in (0.05, 0.5, 1.2):
        qe = _ee_imu_quat(qb, theta, phi)
        if abs(math.sin(phi)) > 0.5 and pitch_base != 0.0:
            continue  # a roll-axis bend from a pitched base mixes roll and pitch
        rb, pb = euler_roll_pitch(qb)
        re, pe = euler_roll_pitch(qe)
        th, ph = kin.config_from_tilts(rb, pb, re, pe)
        assert th == pytest.approx(theta, abs=1e-9)
        assert math.remainder(ph - phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_config_from_tilts_model_error_on_a_diagonal_bend() -> None:
    """The roll/pitch normals are not exact off the axes (this is why it is not the default)."""
    qb = (1.0, 0.0, 0.0, 0.0)
    qe = _ee_imu_quat(qb, 1.0, math.pi / 4)
    rb, pb = euler_roll_pitch(qb)
    re, pe = euler_roll_pitch(qe)
    th, ph = kin.config_from_tilts(rb, pb, re, pe)
    assert math.degrees(abs(th - 1.0)) > 2.0
    assert math.degrees(abs(ph - math.pi / 4)) > 5.0
    # small bends are nearly exact
    qe = _ee_imu_quat(qb, 0.1, math.pi / 4)
    th, ph = kin.config_from_tilts(*euler_roll_pitch(qb), *euler_roll_pitch(qe))
    assert math.degrees(abs(th - 0.1)) < 0.05 and math.degrees(abs(ph - math.pi / 4)) < 0.2


# ============================================================================ eq. 1-2
def test_world_chain_hand_computed() -> None:
    """UAV at (1, 2, 3) yawed 90 deg, d_base 0.05, arm bent 90 deg toward +x_B, l = 0.4.

    P_B = l/(pi/2) [1, 0, 1] = 0.254648 [1, 0, 1]; in V (Rx(pi), -d_base):
    [0.254648, 0, -0.304648]; in W (Rz(90): x -> y): (1, 2.254648, 2.695352).
    z_E = x_B -> x_V -> y_W; x_E = -z_B -> z_V -> z_W.
    """
    c = 0.4 / (math.pi / 2)
    t = kin.ee_pose_world((1.0, 2.0, 3.0), euler_zyx_to_quat(0.0, 0.0, math.pi / 2), 0.05,
                          math.pi / 2, 0.0, 0.4)
    assert t[:3, 3] == pytest.approx([1.0, 2.0 + c, 3.0 - 0.05 - c], abs=1e-12)
    assert t[:3, 2] == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    assert t[:3, 0] == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)
    assert t[3] == pytest.approx([0.0, 0.0, 0.0, 1.0])
    # straight arm, level UAV at the origin: the tip hangs d_base + l below V
    t0 = kin.ee_pose_world((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 0.05, 0.0, 0.0, 0.4)
    assert t0[:3, 3] == pytest.approx([0.0, 0.0, -0.45])


# ============================================================================ eq. 17-20
@given(thetas, phis)
def test_config_error_zero_at_target(theta: float, phi: float) -> None:
    assert kin.config_error(theta, phi, theta, phi) == (0.0, 0.0)
    assert kin.error_to_tendons(0.0, 0.0) == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("theta0", [0.0, 0.2])
def test_config_error_signs_per_tendon(theta0: float) -> None:
    """Target bent toward +x_B: T1 pulls more, T3 less; toward +y_B: T2 more, T4 less."""
    e = kin.error_to_tendons(*kin.config_error(theta0, math.pi, 0.4, 0.0))
    assert e[0] > 0.0 and e[2] < 0.0 and abs(e[1]) < 1e-12 and abs(e[3]) < 1e-12
    e = kin.error_to_tendons(*kin.config_error(theta0, -math.pi / 2, 0.4, math.pi / 2))
    assert e[1] > 0.0 and e[3] < 0.0 and abs(e[0]) < 1e-12 and abs(e[2]) < 1e-12
    e = kin.error_to_tendons(*kin.config_error(0.4, 0.0, theta0, 0.0))  # overshoot toward +x
    assert e[0] < 0.0 and e[2] > 0.0


@given(st.floats(0.01, 1.5), phis)
def test_error_to_tendons_follows_eq3(theta_d: float, phi_d: float) -> None:
    """From straight, E is parallel to the eq. 3 length changes of the target (sin t vs t)."""
    e = np.array(kin.error_to_tendons(*kin.config_error(0.0, 0.0, theta_d, phi_d)))
    dl = np.array(kin.tendon_length_changes(theta_d, phi_d, 0.025))
    assert np.allclose(e * theta_d * 0.025 / math.sin(theta_d), dl, atol=1e-12)


def test_config_error_uses_sin_theta() -> None:
    """|v| = sin(theta), the projection of the unit EE normal on the base plane."""
    ex, ey = kin.config_error(0.0, 0.0, 1.0, 0.7)
    assert math.hypot(ex, ey) == pytest.approx(math.sin(1.0))


@pytest.mark.parametrize(("theta", "phi"), [(0.5, 0.78), (1.2, 2.0), (2.0, -0.5), (0.3, 0.0)])
def test_cardan_twist_matches_the_joint_product(theta: float, phi: float) -> None:
    """Twist of (Rx(alpha) Ry(beta))^5 equals cardan_twist; the no-twist solve honours it."""
    n = 5
    a, b = -(theta / n) * math.sin(phi), (theta / n) * math.cos(phi)
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    r_be = np.linalg.matrix_power(rx @ ry, n)
    q = rot_to_quat(r_be)
    th0, ph0 = kin.config_of_rotation(r_be)
    twist = kin.cardan_twist(th0, ph0, n)  # the model takes the tip's (theta, phi)
    assert 2 * math.atan2(q[3], q[0]) == pytest.approx(twist, abs=2e-4)
    if phi != 0.0:
        assert abs(twist) > 1e-3
    # an EE filter yaw off by 0.4 rad: the constraint with this twist recovers it exactly
    qb = euler_zyx_to_quat(0.1, -0.2, 0.5)
    qe = rot_to_quat(kin.quat_to_rot(qb) @ RX @ r_be @ RX)
    qe_off = kin.quat_mul(kin.quat_about_z(0.4), tuple(qe))
    psi, _ = kin.no_twist_yaw(qb, qe_off, twist)
    assert psi == pytest.approx(-0.4, abs=1e-3)
    th, ph = kin.config_from_attitudes_no_twist(qb, qe_off, cardan_segments=n)
    if theta <= 1.2:  # beyond ~1.5 rad the 3-step refinement is only good to ~1 deg
        assert th == pytest.approx(th0, abs=1e-3) and ph == pytest.approx(ph0, abs=1e-3)


def test_rotation_error_form_is_zero_at_target_monotonic_and_signed_like_the_projection() -> None:
    import math

    from host_daemon.kinematics import config_error, config_error_rotation

    for theta_d in (0.2, 1.0, 1.5):
        assert config_error_rotation(theta_d, 0.7, theta_d, 0.7) == pytest.approx((0.0, 0.0))
    # target bent toward +x_B: both forms ask T1 (e_x > 0) from a straight arm
    assert config_error_rotation(0.0, 0.0, 0.5, 0.0)[0] > 0
    assert config_error(0.0, 0.0, 0.5, 0.0)[0] > 0
    # past 90 deg the projection's sign flips (the runaway), the rotation form's does not
    target = math.radians(90)
    for theta in (math.radians(100), math.radians(130)):
        assert config_error(theta, 0.0, target, 0.0)[0] > 0  # wrong: asks for more bend
        assert config_error_rotation(theta, 0.0, target, 0.0)[0] < 0  # right: asks for less
