"""Integrator accuracy against a fine-step RK4 reference of the same (unlinearised) model."""

from __future__ import annotations

from sim_board.plant_params import load_plant_params
from sim_board.reference import accuracy_check

# Tolerances: joint angles 1e-3 rad (0.06 deg), tensions 0.1 N (0.5 mN*m at the torque sensor,
# half its noise). Measured (defaults): 3.8e-4 rad and 0.030 N over 0.5 s, the same maxima over
# 1 s (0.032 N): the first 0.5 s hold the whole bend (0.30 rad) and the peak tension (16 N), so
# the test runs 0.5 s (it ran 1 s: 2x the time for the same bounds). Backward Euler: 1.5e-3 rad
# over 0.5 s (3.1e-3 over 1 s). The RK4 reference at 200 us agrees with one at 500 us to 1e-11 rad.
DURATION_S = 0.5
MAX_JOINT_ERROR_RAD = 1e-3
MAX_TENSION_ERROR_N = 0.1
#: the reference integrates the lumped tendon law (one spring, friction toward the tip); the
#: route model (sim_board.tendon: stick-slip, creep, spool) is checked in test_tendon_route.py
LUMPED = {"tendon_route_model": 0}


def test_fast_integrator_matches_fine_step_reference() -> None:
    params = load_plant_params(payload_kg=0.26, tendon_initial_stretch_m=[0.0015] * 4,
                               **LUMPED)
    res = accuracy_check(params, duration_s=DURATION_S, ref_step_s=2e-4, pitch_rad=0.5)
    assert res["max_joint_angle_rad"] > 0.15  # the motion is not trivial
    assert res["max_tension_n"] > 14.0
    assert res["max_joint_angle_error_rad"] < MAX_JOINT_ERROR_RAD
    assert res["max_tension_error_n"] < MAX_TENSION_ERROR_N


def test_backward_euler_is_measurably_worse() -> None:
    """The check can fail: theta = 1 (backward Euler) over-damps and breaks the tolerance."""
    params = load_plant_params(
        payload_kg=0.26, tendon_initial_stretch_m=[0.0015] * 4, integrator_theta=1.0,
        **LUMPED)
    res = accuracy_check(params, duration_s=DURATION_S, ref_step_s=2e-4, pitch_rad=0.5)
    assert res["max_joint_angle_error_rad"] > MAX_JOINT_ERROR_RAD
