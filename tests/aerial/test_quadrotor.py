"""The quadrotor base: sanity of the rigid body, hover, and the arm's static coupling."""

from __future__ import annotations

import dataclasses
import math

import pytest

from sim_board.plant import ArmPlant
from sim_board.quadrotor import GRAVITY_M_S2, Quadrotor, arm_mass_of_plant
from sim_board.uav_params import load_uav_config
from tests.aerial.helpers import PARAMS, arm_at

#: tolerance of the static moment against issue 15's first-principles figures (their
#: constant-curvature arc vs the PRB chain's joints at mid-segment)
COUPLING_TOL = 0.02


def test_static_coupling_260g_at_90deg() -> None:
    m = arm_at(math.pi / 2, 0.26).static_moment_nm()
    # FRD: the load sits forward (+x), its weight pitches the nose down (-y moment)
    assert abs(m[0]) < 1e-12 and abs(m[2]) < 1e-12
    assert -m[1] == pytest.approx(0.75, rel=COUPLING_TOL)


def test_static_coupling_500g_at_90deg() -> None:
    assert -arm_at(math.pi / 2, 0.5).static_moment_nm()[1] == pytest.approx(1.39,
                                                                              rel=COUPLING_TOL)


def test_com_shift_and_thrust_split_at_90deg() -> None:
    quad = Quadrotor(load_uav_config().uav, arm_at(math.pi / 2, 0.26))
    assert quad.c_b[0] == pytest.approx(0.071, abs=0.002)  # issue 15: 71 mm
    quad.hover_trim()
    front = quad.thrust_n[0] + quad.thrust_n[2]
    rear = quad.thrust_n[1] + quad.thrust_n[3]
    assert front == pytest.approx(8.6, abs=0.1) and rear == pytest.approx(2.0, abs=0.1)


def test_hover_trim_holds_still_and_thrust_is_weight() -> None:
    quad = Quadrotor(load_uav_config().uav, arm_at(math.pi / 3, 0.26), (0.0, 0.0, -1.0))
    quad.hover_trim()
    assert sum(quad.thrust_n) == pytest.approx(quad.mass_kg * GRAVITY_M_S2, rel=1e-12)
    for _ in range(2000):
        quad.step(0.001)
    p = quad.position_v_ned()
    assert max(abs(p[0]), abs(p[1]), abs(p[2] + 1.0)) < 1e-9
    assert max(abs(w) for w in quad.w_b) < 1e-9


def test_arm_mass_of_the_plant_matches_the_model() -> None:
    plant = ArmPlant(seed=0)
    plant.set_payload(0.26)
    arm = arm_mass_of_plant(plant)
    straight = arm_at(0.0, 0.26)
    assert arm.mass_kg == pytest.approx(straight.mass_kg)
    assert arm.moment_kg_m == pytest.approx(straight.moment_kg_m, abs=1e-9)


def _free_body() -> Quadrotor:
    """No gravity, rotors off: a torque-free rigid body with an off-centre arm."""
    u = dataclasses.replace(load_uav_config().uav, rotor_speed_min_rad_s=0.0)
    quad = Quadrotor(u, arm_at(math.pi / 2, 0.26))
    quad.g = 0.0
    quad.rotor_w = [0.0] * 4
    quad.rotor_cmd = [0.0] * 4
    quad.w_b = [1.5, -0.7, 2.0]
    quad.v_c = [0.3, -0.2, 0.1]
    return quad


def test_torque_free_body_keeps_energy_and_momentum() -> None:
    quad = _free_body()
    e0 = quad.kinetic_energy_j()
    h0 = quad.angular_momentum_ned()
    p0 = [quad.mass_kg * v for v in quad.v_c]
    for _ in range(3000):
        quad.step(0.001)
    assert quad.kinetic_energy_j() == pytest.approx(e0, rel=1e-4)
    h = quad.angular_momentum_ned()
    assert math.dist(h, h0) < 1e-4 * math.hypot(*h0)
    assert [quad.mass_kg * v for v in quad.v_c] == pytest.approx(p0, abs=1e-12)


def test_free_fall_without_thrust() -> None:
    u = dataclasses.replace(load_uav_config().uav, rotor_speed_min_rad_s=0.0)
    quad = Quadrotor(u, arm_at(0.0, 0.0))
    quad.rotor_w = [0.0] * 4
    for _ in range(1000):
        quad.step(0.001)
    assert quad.v_c[2] == pytest.approx(GRAVITY_M_S2, rel=1e-9)
    assert quad.specific_force_frd() == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_rotor_lag_and_saturation() -> None:
    u = load_uav_config().uav
    quad = Quadrotor(u)
    quad.hover_trim()
    w0 = quad.rotor_w[0]
    quad.command_thrusts([100.0] * 4)  # far above the rotor's 8 N
    quad.step(u.rotor_time_constant_s)
    # one time constant: 63 % of the way to the (saturated) command
    frac = (quad.rotor_w[0] - w0) / (u.rotor_speed_max_rad_s - w0)
    assert frac == pytest.approx(1 - math.exp(-1), rel=1e-9)
    for _ in range(1000):
        quad.step(0.001)
    assert quad.thrust_n[0] == pytest.approx(u.thrust_max_n, rel=1e-6)


# -- the scalar paths (docs/simulator.md, "Cost") give the same bits as the vector forms --------
def test_scalar_arm_mass_is_the_array_path_bit_for_bit() -> None:
    import numpy as np

    from sim_board.geometry import ArmModel
    from sim_board.quadrotor import arm_mass_from_points, arm_mass_of_model

    model = ArmModel(PARAMS, payload_kg=0.26)
    q = np.random.default_rng(7).uniform(-0.4, 0.4, model.ndof)
    kin = model.kinematics(q)
    ref = arm_mass_from_points([*model.body_mass.tolist(), 0.26],
                               np.vstack([kin.body_com, kin.payload_pos]), kin.tip_pos.tolist(),
                               PARAMS.d_base_m)
    assert arm_mass_of_model(model, q.tolist()) == ref  # exact, not approx


def test_rotation_follows_the_attitude_and_base_state_is_a_base_state() -> None:
    from sim_board.base_motion import BaseState
    from sim_board.quadrotor import quat_to_rot

    quad = Quadrotor(load_uav_config().uav, arm_at(math.pi / 3, 0.26), (0.0, 0.0, -1.0))
    quad.hover_trim()
    quad.rotor_cmd = [400.0, 300.0, 420.0, 310.0]
    for _ in range(50):
        quad.step(0.001)
        assert quad.rot == quat_to_rot(quad.q)
    s = quad.base_state()
    assert isinstance(s, BaseState)
    assert s == BaseState(s.quat_wv_wxyz, s.omega_v_rad_s, s.omega_dot_v_rad_s2,
                          s.accel_w_m_s2, s.pos_w_m)
    assert s.omega_v_rad_s != (0.0, 0.0, 0.0)
