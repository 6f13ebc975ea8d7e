"""Faults and run-time inputs: tendon snap, motor stall, disturbance, payload."""

from __future__ import annotations

import math

import numpy as np
import pytest

from .conftest import make_plant, pitched, run


def test_snapped_tendon_never_pulls_again() -> None:
    plant = make_plant(tendon_initial_stretch_m=[0.002] * 4)
    plant.snap_tendon(0)
    assert plant.truth().tension_n[0] == 0.0
    for _ in range(1000):
        plant.step(0.001, [10.0, 0.0, 0.0, 0.0])
        assert plant.truth().tension_n[0] == 0.0 if _ % 100 == 0 else True
    tr = plant.truth()
    assert tr.snapped[0] and tr.slack[0] and tr.tension_n[0] == 0.0
    assert tr.phi_rad == pytest.approx(math.pi, abs=0.05)  # T3 pulls the arm its way
    with pytest.raises(ValueError):
        plant.snap_tendon(4)


def test_stalled_motor_holds_its_angle() -> None:
    plant = make_plant(tendon_initial_stretch_m=[0.002] * 4)
    run(plant, 0.1, cmd=[5.0, 0, 0, 0])
    plant.stall_motor(0)
    angle = plant.truth().motor_angle_rad[0]
    enc = plant.read_encoders()[0]
    run(plant, 0.5, cmd=[5.0, 0, -5.0, 0])
    tr = plant.truth()
    assert tr.motor_angle_rad[0] == angle and tr.motor_speed_rad_s[0] == 0.0
    assert plant.read_encoders()[0] == enc and tr.motor_stalled[0]
    plant.stall_motor(0, stalled=False)
    run(plant, 0.2, cmd=[5.0, 0, 0, 0])
    assert plant.truth().motor_angle_rad[0] > angle + 0.5


def test_encoder_counts() -> None:
    plant = make_plant()
    run(plant, 1.0, cmd=[-math.pi, -math.pi, 0.0, 0.0])  # paying out into slack: no load
    enc = plant.read_encoders()
    angles = plant.truth().motor_angle_rad
    assert np.array_equal(enc, np.floor(angles * 4096 / (2 * math.pi)).astype(int))
    # half a turn minus the 20 ms first-order lag
    assert enc[0] == enc[1] and -2048 * (1 - 0.02) - 3 < enc[0] < -2048 * (1 - 0.02) + 3
    assert enc[2] == 0


def test_push_disturbance_bends_the_arm_and_it_recovers() -> None:
    plant = make_plant(tendon_initial_stretch_m=[0.002] * 4, joint_damping_nms_per_rad=0.1)
    plant.set_disturbance(force_n=[1.0, 0.0, 0.0], frame="B", duration_s=2.0)
    run(plant, 1.9)
    tr = plant.truth()
    assert tr.ee_pos_b_m[0] > 0.01 and abs(tr.ee_pos_b_m[1]) < 1e-9
    assert tr.tension_n[2] > tr.tension_n[0] + 1.0  # the outer tendon T3 takes the load
    run(plant, 3.0)  # the push has expired
    assert math.degrees(plant.truth().theta_rad) < 0.2


def test_disturbance_in_world_frame_and_on_a_body() -> None:
    plant = make_plant(tendon_initial_stretch_m=[0.002] * 4, joint_damping_nms_per_rad=0.1)
    plant.set_disturbance(force_n=[0.0, 2.0, 0.0], frame="W", body=2)  # +y_W = -y_B (level)
    run(plant, 2.0)
    tr = plant.truth()
    assert tr.ee_pos_b_m[1] < -0.01 and abs(tr.ee_pos_b_m[0]) < 1e-9
    assert tr.joint_angles_rad[0] > 0.05  # alpha > 0 tilts toward -y_B
    plant.clear_disturbance()
    run(plant, 3.0)
    assert math.degrees(plant.truth().theta_rad) < 0.2


def test_payload_is_validated_and_bends_a_horizontal_arm_more() -> None:
    plant = make_plant(tendon_initial_stretch_m=[0.002] * 4, joint_damping_nms_per_rad=0.3)
    with pytest.raises(ValueError):
        plant.set_payload(0.6)
    with pytest.raises(ValueError):
        plant.set_payload(-0.1)
    run(plant, 3.0, base=pitched(math.pi / 2))
    light = plant.truth().ee_pos_b_m[0]  # gravity is along +x_B
    plant.set_payload(0.26)
    run(plant, 3.0)
    assert plant.truth().ee_pos_b_m[0] > light + 0.02
    assert plant.truth().payload_kg == 0.26


def test_long_steps_are_sub_stepped() -> None:
    a = make_plant(tendon_initial_stretch_m=[0.002] * 4)
    b = make_plant(tendon_initial_stretch_m=[0.002] * 4)
    for _ in range(100):
        a.step(0.004, [2.0, 0.0, -2.0, 0.0])
    for _ in range(400):
        b.step(0.001, [2.0, 0.0, -2.0, 0.0])
    assert a.time_s == pytest.approx(0.4) and b.time_s == pytest.approx(0.4)
    assert np.allclose(a.truth().joint_angles_rad, b.truth().joint_angles_rad, atol=1e-12)
