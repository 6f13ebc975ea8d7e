"""Physical behaviour of the plant: the brief's requirements 1-6 and 8."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_board.plant import ArmPlant

from .conftest import FREE_FALL, make_plant, pitched, run


def test_straight_arm_with_pretension_stays_straight() -> None:
    """Req. 1: no load, tendons at pretension, small initial disturbance: theta < 0.1 deg at 5 s."""
    plant = make_plant(tendon_initial_stretch_m=[0.002] * 4)
    assert np.allclose(plant.truth().tension_n, 0.002 * 8000.0)
    q0 = np.radians(0.3) * np.array([1, -1, 0.5, 1, -0.5, 0.2, 1, 1, -1, 0.3])
    plant.set_joint_state(q0)
    assert math.degrees(plant.truth().theta_rad) > 0.5
    run(plant, 5.0)
    tr = plant.truth()
    assert math.degrees(tr.theta_rad) < 0.1
    assert np.all(tr.tension_n > 15.0) and not tr.slack.any()


def statics_planar_chain(k_joint: float, payload_kg: float, g: float) -> np.ndarray:
    """Independent statics: arm horizontal (gravity along +x_B), tendons slack.

    Joint k (centre of segment k) balances k_joint * beta_k against the moment of
    the gravity of everything distal of it. Masses: 12 g per rigid body between
    joints, 6 g for the last half segment, payload 20 mm beyond the tip. Solved by
    fixed-point iteration beta <- tau_g(beta) / k_joint.
    """
    seg, n = 0.08, 5
    m_seg = 0.060 / n
    beta = np.zeros(n)
    for _ in range(200):
        psi = np.cumsum(beta)  # direction of body k, from z_B toward x_B
        dirs = np.stack([np.sin(psi), np.cos(psi)], axis=1)  # (x, z)
        joints = [np.array([0.0, seg / 2])]
        for k in range(n - 1):
            joints.append(joints[-1] + seg * dirs[k])
        tip = joints[-1] + seg / 2 * dirs[-1]
        pts = [joints[k] + seg / 2 * dirs[k] for k in range(n - 1)]
        pts += [joints[-1] + seg / 4 * dirs[-1], tip + 0.02 * dirs[-1]]
        masses = [m_seg] * (n - 1) + [m_seg / 2, payload_kg]
        bodies = [*range(n), n - 1]
        tau = np.array([
            sum(
                m * g * (p[1] - joints[k][1])
                for p, m, b in zip(pts, masses, bodies, strict=True)
                if b >= k
            )
            for k in range(n)
        ])
        beta = tau / k_joint
    return beta


@pytest.fixture(scope="module")
def horizontal_arm() -> ArmPlant:
    """UAV pitched 90 deg, slack tendons, 0.26 kg payload, settled for 8 s."""
    plant = make_plant(
        payload_kg=0.26,
        joint_stiffness_nm_per_rad=4.0,
        joint_damping_nms_per_rad=0.3,
        tendon_initial_stretch_m=[-0.06] * 4,
    )
    run(plant, 8.0, base=pitched(math.pi / 2))
    return plant


def test_equilibrium_under_tip_load_matches_statics(horizontal_arm: ArmPlant) -> None:
    """Req. 2: the simulated equilibrium equals the hand-computed planar statics."""
    tr = horizontal_arm.truth()
    expected = statics_planar_chain(4.0, 0.26, 9.81)
    assert np.all(tr.slack)
    assert np.abs(tr.joint_angles_rad[0::2]).max() < 1e-9  # no out-of-plane motion
    assert np.abs(tr.joint_rates_rad_s).max() < 1e-4  # settled
    assert tr.joint_angles_rad[1::2] == pytest.approx(expected, abs=2e-4)
    assert tr.phi_rad == pytest.approx(0.0, abs=1e-9)


def test_curvature_is_not_constant_under_load(horizontal_arm: ArmPlant) -> None:
    """Req. 3: proximal joints bend more than distal ones."""
    beta = horizontal_arm.truth().joint_angles_rad[1::2]
    assert np.all(beta > 0.0)
    assert np.all(np.diff(beta) < 0.0)
    assert beta[0] > 2.0 * beta[-1]


def test_tendon_paid_out_fast_goes_slack(plant: ArmPlant) -> None:
    """Req. 4: tension exactly 0 and the ADC reads its zero-torque value (within noise)."""
    run(plant, 0.3, cmd=[-10.0, 0.0, 0.0, 0.0])
    tr = plant.truth()
    assert tr.slack[0] and tr.tension_n[0] == 0.0 and tr.motor_torque_nm[0] == 0.0
    assert not tr.slack[1:].any()
    p = plant.params
    zero = p.torque_adc_zero_counts + p.torque_adc_counts_per_nm * p.torque_sensor_offset_nm[0]
    sigma = p.torque_adc_counts_per_nm * p.torque_sensor_noise_nm
    reads = np.array([plant.read_torque_adc()[0] for _ in range(400)])
    assert np.abs(reads - zero).max() <= 5 * sigma + 1
    assert abs(reads.mean() - zero) < 1.5
    # the taut channels read well above zero
    assert plant.read_torque_adc()[1] > zero + 200


def test_motor_cannot_exceed_stall_torque() -> None:
    """Req. 5: winding in against a (nearly) rigid arm saturates tension at stall / r_pulley."""
    plant = make_plant(joint_stiffness_nm_per_rad=300.0, tendon_initial_stretch_m=[0.001] * 4)
    stall_n = plant.params.stall_tension_n
    peak = 0.0
    for _ in range(3000):
        plant.step(0.001, [10.5, 0.0, 0.0, 0.0])
        peak = max(peak, plant.truth().tension_n[0]) if _ % 50 == 0 else peak
    tr = plant.truth()
    assert tr.tension_n[0] == pytest.approx(stall_n, rel=0.02)
    assert peak <= 1.02 * stall_n
    assert tr.motor_torque_nm[0] <= 1.02 * plant.params.motor_stall_torque_nm
    assert abs(tr.motor_speed_rad_s[0]) < 0.2  # stalled: no speed left
    # the torque sensor sees it too (gain 1.02 on channel 1): near the top of the ADC range
    counts = plant.read_torque_adc()[0]
    expected = 200 + 8000 * (1.02 * 0.441 + 0.002)
    assert abs(counts - expected) < 50


@pytest.mark.parametrize(("tendon", "phi_deg"), [(0, 0.0), (1, 90.0), (2, 180.0), (3, -90.0)])
def test_pulling_a_tendon_bends_toward_it(tendon: int, phi_deg: float) -> None:
    """Req. 6: T1 -> phi = 0, T2 -> +90 deg (+y_B), T3 -> 180, T4 -> -90; eq. 3 to first order."""
    plant = make_plant(tendon_initial_stretch_m=[0.002] * 4, friction_coefficient=0.0,
                       joint_damping_nms_per_rad=0.05)
    cmd = np.zeros(4)
    cmd[tendon] = 2.0
    cmd[(tendon + 2) % 4] = -2.0
    run(plant, 0.5, cmd=cmd, base=FREE_FALL)  # gravity-free: the bend is constant-curvature
    run(plant, 2.0, base=FREE_FALL)
    tr = plant.truth()
    assert math.degrees(tr.theta_rad) > 5.0
    assert math.cos(tr.phi_rad - math.radians(phi_deg)) > math.cos(math.radians(0.5))
    bends = tr.joint_bend_rad
    assert bends.max() - bends.min() < 1e-3 * bends.max() + 1e-9  # constant curvature
    dl = 0.4 - tr.path_length_m
    eq3 = tr.theta_rad * 0.025 * np.cos(tr.phi_rad - np.arange(4) * math.pi / 2)
    assert np.abs(dl - eq3).max() < 0.03 * tr.theta_rad * 0.025


def test_imu_at_rest_level_straight() -> None:
    """Req. 8: accel z ~ +8192 counts (1 g), x, y ~ 0, gyro ~ 0, for both IMUs."""
    plant = make_plant(seed=3)
    tr = plant.truth()
    assert np.allclose(tr.imu_ee_specific_force_m_s2, [0.0, 0.0, 9.81], atol=1e-12)
    assert np.allclose(tr.imu_base_specific_force_m_s2, [0.0, 0.0, 9.81], atol=1e-12)
    assert np.allclose(tr.imu_ee_rate_rad_s, 0.0) and np.allclose(tr.imu_base_rate_rad_s, 0.0)
    for read in (plant.read_imu_ee, plant.read_imu_base):
        acc, gyr = [], []
        for _ in range(300):
            plant.step(0.001, np.zeros(4))
            a, g = read()
            assert a.dtype == np.int16 and g.dtype == np.int16 and a.shape == (3,)
            acc.append(a)
            gyr.append(g)
        acc_m = np.mean(acc, axis=0)
        assert acc_m[2] == pytest.approx(8192 * 9.81 / 9.80665, abs=60)
        assert np.abs(acc_m[:2]).max() < 60
        assert np.abs(np.mean(gyr, axis=0)).max() < 30


def test_ee_imu_frame_matches_truth_orientation() -> None:
    """The EE IMU's gravity reading agrees with the true EE attitude (S_E = E * Rx(pi))."""
    plant = make_plant(payload_kg=0.1, tendon_initial_stretch_m=[0.002] * 4,
                       joint_damping_nms_per_rad=0.3)
    run(plant, 0.4, cmd=[3.0, 1.0, -3.0, -1.0], base=pitched(0.4))
    run(plant, 3.0)
    tr = plant.truth()
    rot_ws = tr.ee_rot_w @ np.diag([1.0, -1.0, -1.0])
    expected = rot_ws.T @ np.array([0.0, 0.0, 9.81])
    assert tr.imu_ee_specific_force_m_s2 == pytest.approx(expected, abs=0.05)
    assert math.degrees(tr.theta_rad) > 10.0


def test_ee_imu_under_base_rotation() -> None:
    """A base spinning about z_W: both gyros read the rate (in their frames), straight arm."""
    from sim_board.base_motion import BaseState

    plant = make_plant()
    base = BaseState(omega_v_rad_s=(0.0, 0.0, 0.5))
    plant.step(0.001, np.zeros(4), base)
    tr = plant.truth()
    assert tr.imu_base_rate_rad_s == pytest.approx([0.0, 0.0, 0.5], abs=1e-9)
    assert tr.imu_ee_rate_rad_s == pytest.approx([0.0, 0.0, 0.5], abs=1e-9)


def test_linearised_sensor_geometry_stays_close_to_exact() -> None:
    """Between re-linearisations, tendon lengths and the EE IMU attitude stay near exact."""
    from sim_board.reference import scripted_command

    plant = make_plant(payload_kg=0.26, tendon_initial_stretch_m=[0.0015] * 4)
    worst_len = worst_rot = 0.0
    for k in range(1500):
        plant.step(0.001, scripted_command(k * 0.001))
        if k % 7:
            continue
        tr = plant.truth()
        lin = np.array(plant._aux[:4])  # the lengths the tension law used
        worst_len = max(worst_len, float(np.abs(lin - tr.path_length_m).max()))
        # the EE IMU's attitude exp([dth]x) R(q0) against the exact forward kinematics
        d = np.array(plant._aux[7:10])
        th = float(np.linalg.norm(d))
        k_ = np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])
        r_d = np.eye(3) + (math.sin(th) / th if th else 1.0) * k_ + (
            (1 - math.cos(th)) / th**2 if th else 0.5) * k_ @ k_
        r_lin = r_d @ np.array(plant._rot_se0).T @ np.diag([1.0, -1.0, -1.0])
        err = r_lin.T @ tr.ee_rot_b
        worst_rot = max(worst_rot, math.acos(min(1.0, (np.trace(err) - 1) / 2)))
    assert plant.n_relinearizations > 5
    assert worst_len < 1e-5
    assert worst_rot < 2e-3
