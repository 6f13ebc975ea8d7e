"""eq. 5-8 filter against ahrs, convergence, and configuration estimation in the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ahrs.filters import Mahony
from hypothesis import given
from hypothesis import strategies as st

from host_daemon import kinematics as kin
from host_daemon.estimation import (
    ConfigEstimator,
    MahonyFilter,
    euler_roll_pitch,
    euler_rpy,
    tilt_quaternion,
)
from protocol import messages as m
from sim_board.base_motion import euler_zyx_to_quat
from sim_board.plant import ArmPlant, load_plant_params

G = 9.81


def _random_sequence(
    rng: np.random.Generator, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Gyro (rad/s) and accel (m/s^2) samples of a tumbling, shaken sensor."""
    gyr = rng.normal(0.0, 0.8, size=(n, 3)) + rng.normal(0.0, 0.05, size=3)
    acc = rng.normal(0.0, 2.0, size=(n, 3)) + np.array([0.0, 0.0, G])
    return gyr, acc


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("compat", [False, True])
def test_matches_ahrs_on_long_random_sequences(seed: int, compat: bool) -> None:
    """Every component of q agrees with ahrs.filters.Mahony to 1e-9 at every step."""
    rng = np.random.default_rng(seed)
    k_p, k_i = float(rng.uniform(0.2, 3.0)), float(rng.uniform(0.0, 1.0))
    freq = float(rng.choice([200.0, 500.0, 1000.0]))
    gyr, acc = _random_sequence(rng, 3000)
    ref = Mahony(frequency=freq, k_P=k_p, k_I=k_i)
    ours = MahonyFilter(k_p, k_i, ahrs_compat=compat)
    q_ref = np.array([1.0, 0.0, 0.0, 0.0])
    worst = 0.0
    for g, a in zip(gyr, acc, strict=True):
        q_ref = ref.updateIMU(q_ref, g, a)
        q = ours.update_imu(g.tolist(), a.tolist(), 1.0 / freq)
        worst = max(worst, float(np.abs(np.asarray(q) - q_ref).max()))
    assert worst < 1e-9
    # the integral state is ahrs' bias estimate, b = -k_i e_i
    assert np.allclose(ours.gyro_bias, ref.b, atol=1e-9)
    # the run did move the attitude (the comparison is not trivial)
    assert abs(q_ref[0]) < 0.999


def _with_zero_samples(
    rng: np.random.Generator, n: int, which: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    gyr, acc = _random_sequence(rng, n)
    zero = rng.random(n) < 0.1
    if which == "gyro":
        gyr[zero] = 0.0
    else:
        acc[zero] = 0.0
    return gyr, acc, zero


def test_zero_gyro_compat_mode_equals_ahrs_and_default_still_corrects() -> None:
    """ahrs returns q unchanged for a zero gyro; ours (default) still applies eq. 5-6.

    Compat mode must equal ahrs step by step. The default mode is compared, where
    ahrs is defined, against ahrs fed a gyro of 1e-150 rad/s instead of 0 (the same
    arithmetic, numerically identical), and it must differ from plain ahrs.
    """
    rng = np.random.default_rng(7)
    gyr, acc, zero = _with_zero_samples(rng, 2000, "gyro")
    dt = 1e-3
    ref_hold, ref_corr = Mahony(frequency=1000.0, k_P=1.5, k_I=0.4), Mahony(
        frequency=1000.0, k_P=1.5, k_I=0.4)
    compat = MahonyFilter(1.5, 0.4, ahrs_compat=True)
    default = MahonyFilter(1.5, 0.4)
    q_hold = np.array([1.0, 0.0, 0.0, 0.0])
    q_corr = q_hold.copy()
    worst_c = worst_d = 0.0
    for g, a, z in zip(gyr, acc, zero, strict=True):
        q_hold = ref_hold.updateIMU(q_hold, g, a)
        g_tiny = np.array([1e-150, 0.0, 0.0]) if z else g
        q_corr = ref_corr.updateIMU(q_corr, g_tiny, a)
        q_c, q_d = np.asarray(compat.update_imu(g, a, dt)), np.asarray(default.update_imu(g, a, dt))
        worst_c = max(worst_c, float(np.abs(q_c - q_hold).max()))
        worst_d = max(worst_d, float(np.abs(q_d - q_corr).max()))
    assert zero.sum() > 100
    assert worst_c < 1e-9
    assert worst_d < 1e-9
    assert float(np.abs(np.asarray(default.q) - q_hold).max()) > 1e-4  # behaviours differ

    # a still sensor that reads exactly 0 on the gyro converges to the accelerometer tilt
    f = MahonyFilter(2.0, 0.0)
    for _ in range(5000):
        f.update_imu((0.0, 0.0, 0.0), (0.0, G * math.sin(0.3), G * math.cos(0.3)), dt)
    assert euler_roll_pitch(f.q)[0] == pytest.approx(0.3, abs=1e-4)


def test_zero_accel_keeps_bias_compensation() -> None:
    """Zero accel: compat = ahrs (raw gyro); default integrates gyro + k_i e_i, e_i frozen."""
    rng = np.random.default_rng(11)
    gyr, acc, zero = _with_zero_samples(rng, 2000, "accel")
    dt = 2e-3
    ref = Mahony(frequency=500.0, k_P=1.0, k_I=0.5)
    compat = MahonyFilter(1.0, 0.5, ahrs_compat=True)
    default = MahonyFilter(1.0, 0.5)
    q_ref = np.array([1.0, 0.0, 0.0, 0.0])
    worst = 0.0
    for g, a, z in zip(gyr, acc, zero, strict=True):
        q_ref = ref.updateIMU(q_ref, g, a)
        worst = max(worst, float(np.abs(np.asarray(compat.update_imu(g, a, dt)) - q_ref).max()))
        if z:
            # default mode on this sample = ahrs' zero-accel step with the bias removed
            step = Mahony(frequency=500.0, k_P=1.0, k_I=0.5)
            q_before, e_before, bias = default.q, default.integral, np.array(default.gyro_bias)
            expected = step.updateIMU(np.array(q_before), g - bias, a)
            got = default.update_imu(g, a, dt)
            assert np.allclose(got, expected, atol=1e-12)
            assert default.integral == e_before
            assert float(np.abs(bias).max()) > 0.0
        else:
            default.update_imu(g, a, dt)
    assert zero.sum() > 100 and worst < 1e-9


def test_converges_to_true_tilt_and_gyro_bias_on_static_data() -> None:
    """Static sensor with gyro bias and noise: roll/pitch within 0.1 deg, x/y bias found."""
    rng = np.random.default_rng(5)
    roll, pitch = 0.4, -0.25
    q_true = euler_zyx_to_quat(roll, pitch, 0.7)
    rot = kin.quat_to_rot(q_true)
    f_true = rot.T @ np.array([0.0, 0.0, G])
    bias = np.array([0.01, -0.008, 0.005])
    f = MahonyFilter(1.0, 0.3)
    dt = 1e-3
    for _ in range(40000):
        g = bias + rng.normal(0.0, 6e-4, 3)
        a = f_true + rng.normal(0.0, 0.025, 3)
        f.update_imu(g.tolist(), a.tolist(), dt)
    r, p = euler_roll_pitch(f.q)
    assert math.degrees(abs(r - roll)) < 0.1
    assert math.degrees(abs(p - pitch)) < 0.1
    # the bias component perpendicular to gravity is observable, the vertical one is not
    z_s = f_true / np.linalg.norm(f_true)
    b_est = np.array(f.gyro_bias)
    perp = lambda v: v - (v @ z_s) * z_s  # noqa: E731
    assert np.linalg.norm(perp(b_est) - perp(bias)) < 1e-3


def test_init_from_accel_and_from_raw_use_the_catalogue_scales() -> None:
    """init_from_accel starts at the accelerometer tilt; from_raw = update_imu on scaled counts."""
    acc_counts, gyr_counts = (1200, -800, 7900), (15, -3, 40)
    sa, sg = m.Telemetry.SCALE["ee_accel"], m.Telemetry.SCALE["ee_gyro"]
    a = [sa * c for c in acc_counts]
    g = [sg * c for c in gyr_counts]
    f1 = MahonyFilter(1.0, 0.3, init_from_accel=True)
    f2 = MahonyFilter(1.0, 0.3, q0=tilt_quaternion(a))
    q1 = f1.from_raw(gyr_counts, acc_counts, 1e-3)
    q2 = f2.update_imu(g, a, 1e-3)
    assert q1 == pytest.approx(q2, abs=1e-15)
    assert not f1.init_pending
    r, p = euler_roll_pitch(q1)
    assert r == pytest.approx(math.atan2(a[1], a[2]), abs=1e-3)
    assert p == pytest.approx(math.atan2(-a[0], math.hypot(a[1], a[2])), abs=1e-3)


@given(
    st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0),
)
def test_tilt_quaternion_points_gravity_along_the_sample(ax: float, ay: float, az: float) -> None:
    """R(q)^T e_z = a / |a| with zero yaw."""
    n = math.sqrt(ax * ax + ay * ay + az * az)
    if n < 1e-3:
        return
    q = tilt_quaternion((ax, ay, az))
    h = kin.quat_to_rot(q).T @ np.array([0.0, 0.0, 1.0])
    assert np.allclose(h, np.array([ax, ay, az]) / n, atol=1e-12)
    assert abs(euler_rpy(q)[2]) < 1e-9 or abs(abs(euler_rpy(q)[1]) - math.pi / 2) < 1e-6


@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_euler_round_trip(roll: float, pitch: float, yaw: float) -> None:
    """euler_rpy inverts the simulator's ZYX convention."""
    r, p, y = euler_rpy(euler_zyx_to_quat(roll, pitch, yaw))
    assert (r, p, y) == pytest.approx((roll, pitch, yaw), abs=1e-9)


def test_tilt_quaternion_rejects_zero() -> None:
    with pytest.raises(ValueError):
        tilt_quaternion((0.0, 0.0, 0.0))


# ============================================================================ simulator
def _run_bent_arm(
    cmd: list[float],
    methods: tuple[str, ...],
    hold_s: float,
    yaw_kick_at_s: float | None = None,
) -> tuple[dict[str, tuple[float, float]], tuple[float, float]]:
    """Bend the arm (0.26 kg payload, level hover) for 0.6 s, hold; estimate from raw IMU data."""
    params = load_plant_params(payload_kg=0.26, tendon_initial_stretch_m=[0.0015] * 4)
    plant = ArmPlant(params, seed=1)
    ests = {name: ConfigEstimator(1.0, 0.3, method=name) for name in methods}  # type: ignore[arg-type]
    dt = 1e-3
    zero = [0.0] * 4
    n = round((0.6 + hold_s) / dt)
    for i in range(n):
        t = i * dt
        plant.step(dt, cmd if t < 0.6 else zero)
        ae, ge = plant.read_imu_ee()
        ab, gb = plant.read_imu_base()
        ae_l, ge_l, ab_l, gb_l = ae.tolist(), ge.tolist(), ab.tolist(), gb.tolist()
        for e in ests.values():
            e.update_raw(ge_l, ae_l, gb_l, ab_l, dt)
        if yaw_kick_at_s is not None and i == round(yaw_kick_at_s / dt):
            for e in ests.values():  # the two filters' yaws disagree by 20 deg (drift)
                e.ee.q = kin.quat_mul(kin.quat_about_z(math.radians(20.0)), e.ee.q)
    tr = plant.truth()
    return {k: (e.theta, e.phi) for k, e in ests.items()}, (tr.theta_rad, tr.phi_rad)


def _errors_deg(est: tuple[float, float], true: tuple[float, float]) -> tuple[float, float]:
    return (
        math.degrees(abs(est[0] - true[0])),
        math.degrees(abs(math.remainder(est[1] - true[1], 2 * math.pi))),
    )


def test_config_from_simulated_imus_diagonal_bend() -> None:
    """Static diagonal bend (theta ~28 deg, phi ~45 deg), 0.26 kg, after 10 s of filtering.

    Measured at 10 s (seed 1; theta / phi error): no_twist +0.26 / +0.09 deg, attitudes
    +0.26 / -1.4 deg (yaw drift, growing: 6.7 deg by 40 s), tilts -0.47 / +2.8 deg (the
    roll/pitch normals' model error). The theta floor is the accelerometer biases.
    """
    res, true = _run_bent_arm([3.0, 3.0, -3.0, -3.0], ("no_twist", "attitudes", "tilts"), 10.0)
    assert math.degrees(true[0]) > 20.0
    dth, dph = _errors_deg(res["no_twist"], true)
    assert dth < 1.0 and dph < 0.75
    dth, _ = _errors_deg(res["attitudes"], true)
    assert dth < 1.0
    dth, dph = _errors_deg(res["tilts"], true)
    assert dth < 1.0 and dph > 1.5  # eq. 9-10 are not exact off the x/y axes


def test_config_from_simulated_imus_single_axis_bend_tilts_ok() -> None:
    """T1 bend (phi = 0): the paper's roll/pitch normals are exact here, all methods < 1 deg."""
    res, true = _run_bent_arm([3.0, 0.0, -3.0, 0.0], ("no_twist", "tilts"), 8.0)
    assert math.degrees(true[0]) > 15.0
    for name in ("no_twist", "tilts"):
        dth, dph = _errors_deg(res[name], true)
        assert dth < 1.0 and dph < 1.5, name


def test_no_twist_alignment_removes_relative_yaw_drift() -> None:
    """A 20 deg yaw disagreement between the filters: no_twist recovers, attitudes does not."""
    res, true = _run_bent_arm([3.0, 3.0, -3.0, -3.0], ("no_twist", "attitudes"), 8.0,
                              yaw_kick_at_s=4.0)
    dth, dph = _errors_deg(res["no_twist"], true)
    assert dth < 1.0 and dph < 1.5
    _, dph_att = _errors_deg(res["attitudes"], true)
    assert dph_att > 15.0
