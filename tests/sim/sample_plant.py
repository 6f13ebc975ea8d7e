"""A trivially simple plant (the sample of issue 11: "swapping the plant touches at most 2
files"): four independent tendons, each a linear spring wound by its motor, and a rigid arm
whose bend follows the tension difference of each antagonistic pair. Its sensors follow the
board's `PlantParams` (so the firmware's calibration page fits them) and carry a one-count
dither (so the firmware's stuck-sensor checks see a live sensor).

`aecom-board --plant tests.sim.sample_plant:SpringPlant` runs it (from the repository root).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from sim_board.base_motion import BaseState
from sim_board.plant_params import PlantParams

#: tendon stiffness, N per m of tendon wound in beyond slack
STIFFNESS_N_PER_M = 2000.0
#: bend per N of tension difference in a pair, rad/N
BEND_RAD_PER_N = 0.02
ARM_LENGTH_M = 0.4


@dataclass(frozen=True)
class SpringTruth:
    theta_rad: float
    phi_rad: float
    ee_pos_b_m: NDArray[np.float64]
    ee_quat_b_wxyz: NDArray[np.float64]
    ee_pos_w_m: NDArray[np.float64]
    ee_quat_w_wxyz: NDArray[np.float64]
    joint_angles_rad: NDArray[np.float64]
    tension_n: NDArray[np.float64]
    slack: NDArray[np.bool_]
    payload_kg: float


class SpringPlant:
    """Four springs and a bend: what `sim_board.plant_api.Plant` asks, and nothing more."""

    def __init__(self, params: PlantParams, seed: int = 0) -> None:
        self.params = params
        self.wound_m = [0.0] * 4
        self.motor_angle_rad = [0.0] * 4
        self.payload_kg = 0.0
        self.snapped = [False] * 4
        self.stalled = [False] * 4
        self.force_n = (0.0, 0.0, 0.0)
        self.steps = seed  # the dither's phase
        self.imu_reads = [0, 0]  # EE, base

    def tensions_n(self) -> list[float]:
        return [0.0 if self.snapped[i] else STIFFNESS_N_PER_M * max(0.0, self.wound_m[i])
                for i in range(4)]

    def step(self, dt_s: float, motor_velocity_cmd_rad_s: Sequence[float],
             base: BaseState | None = None) -> None:
        r = self.params.pulley_radius_m
        for i, w in enumerate(motor_velocity_cmd_rad_s):
            if not self.stalled[i]:
                self.motor_angle_rad[i] += w * dt_s
                self.wound_m[i] += w * dt_s * r
        self.steps += 1

    def _dither(self) -> int:
        return self.steps & 1

    def read_torque_adc_counts(self) -> list[int]:
        p = self.params
        return [min(4095, max(0, round(p.torque_adc_zero_counts + p.torque_adc_counts_per_nm
                                       * t * p.pulley_radius_m) + self._dither()))
                for t in self.tensions_n()]

    def read_encoder_counts(self) -> list[int]:
        k = self.params.encoder_counts_per_rev / (2 * math.pi)
        return [math.floor(a * k) for a in self.motor_angle_rad]

    def _imu(self, k: int) -> list[int]:
        self.imu_reads[k] += 1  # read at the telemetry rate: the dither follows the reads
        g = round(self.params.imu_accel_lsb_per_g)
        d = self.imu_reads[k] & 1
        return [d, 0, g, 0, d, 0]

    def read_imu_ee_raw(self) -> list[int]:
        return self._imu(0)

    def read_imu_base_raw(self) -> list[int]:
        return self._imu(1)

    def bend(self) -> tuple[float, float]:
        """(theta, phi) of the EE from the pair differences T1-T3 (x) and T2-T4 (y)."""
        t = self.tensions_n()
        bx, by = BEND_RAD_PER_N * (t[0] - t[2]), BEND_RAD_PER_N * (t[1] - t[3])
        return math.hypot(bx, by), math.atan2(by, bx)

    def truth(self) -> SpringTruth:
        theta, phi = self.bend()
        pos = ARM_LENGTH_M * np.array([math.sin(theta) * math.cos(phi),
                                       math.sin(theta) * math.sin(phi), math.cos(theta)])
        quat = np.array([math.cos(theta / 2), -math.sin(phi) * math.sin(theta / 2),
                         math.cos(phi) * math.sin(theta / 2), 0.0])
        t = np.array(self.tensions_n())
        return SpringTruth(theta, phi, pos, quat, pos.copy(), quat.copy(),
                           np.array([theta, phi]), t, t <= 0.0, self.payload_kg)

    def set_payload(self, mass_kg: float) -> None:
        if not 0.0 <= mass_kg <= self.params.payload_max_kg:
            raise ValueError(f"payload must be in [0, {self.params.payload_max_kg}] kg")
        self.payload_kg = mass_kg

    def snap_tendon(self, i: int) -> None:
        self.snapped[i] = True

    def stall_motor(self, i: int, stalled: bool = True) -> None:
        self.stalled[i] = stalled

    def set_disturbance(self, force_n: Sequence[float] | None = None, *,
                        frame: Literal["B", "W"] = "B") -> None:
        f = force_n or (0.0, 0.0, 0.0)
        self.force_n = (float(f[0]), float(f[1]), float(f[2]))

    def clear_disturbance(self) -> None:
        self.force_n = (0.0, 0.0, 0.0)
