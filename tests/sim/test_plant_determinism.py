"""Req. 7: the same seed gives bit-for-bit identical runs; another seed other noise."""

from __future__ import annotations

import numpy as np

from sim_board.base_motion import BaseMotion
from sim_board.plant import ArmPlant

from .conftest import make_plant


def record(plant: ArmPlant, motion: BaseMotion, n: int = 600) -> dict[str, np.ndarray]:
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("q", "t", "adc", "enc", "ee", "base")}
    for k in range(n):
        t = k * 0.001
        cmd = [2.0 * np.sin(3 * t), 1.0, -2.0 * np.sin(3 * t), -1.0]
        plant.step(0.001, cmd, motion.state(t))
        tr = plant.truth()
        rows["q"].append(tr.joint_angles_rad)
        rows["t"].append(tr.tension_n)
        rows["adc"].append(plant.read_torque_adc())
        rows["enc"].append(plant.read_encoders())
        rows["ee"].append(np.concatenate(plant.read_imu_ee()))
        rows["base"].append(np.concatenate(plant.read_imu_base()))
    return {k: np.array(v) for k, v in rows.items()}


def test_same_seed_is_bit_identical_and_other_seed_differs() -> None:
    kw = {"payload_kg": 0.26, "tendon_initial_stretch_m": [0.002] * 4}
    a = record(make_plant(seed=7, **kw), BaseMotion.hover(seed=11))
    b = record(make_plant(seed=7, **kw), BaseMotion.hover(seed=11))
    c = record(make_plant(seed=8, **kw), BaseMotion.hover(seed=11))
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    # physics is noise-free: another sensor seed gives the same trajectory ...
    assert np.array_equal(a["q"], c["q"])
    # ... but different sensor noise
    for key in ("adc", "ee", "base"):
        assert not np.array_equal(a[key], c[key]), key
    assert np.abs(a["q"]).max() > 0.01  # the arm actually moved


def test_reading_one_sensor_does_not_change_another() -> None:
    p1, p2 = make_plant(seed=5), make_plant(seed=5)
    for _ in range(50):
        p1.step(0.001, [0.0] * 4)
        p2.step(0.001, [0.0] * 4)
        p2.read_imu_ee()
        p2.read_imu_base()
        assert np.array_equal(p1.read_torque_adc(), p2.read_torque_adc())


def test_list_reads_equal_array_reads() -> None:
    a, b = make_plant(seed=9), make_plant(seed=9)
    for k in range(30):
        cmd = [1.0, -0.5, 0.2 * k, 0.0]
        a.step(0.001, cmd)
        b.step(0.001, cmd)
        assert a.read_torque_adc().tolist() == b.read_torque_adc_counts()
        assert a.read_encoders().tolist() == b.read_encoder_counts()
        acc, gyr = a.read_imu_ee()
        assert [*acc.tolist(), *gyr.tolist()] == b.read_imu_ee_raw()
        acc, gyr = a.read_imu_base()
        assert [*acc.tolist(), *gyr.tolist()] == b.read_imu_base_raw()
