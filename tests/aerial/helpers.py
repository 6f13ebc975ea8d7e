"""Shared pieces of the aerial tests: an arm of known shape, a quadrotor with its FC."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sim_board.flight_controller import GeometricController
from sim_board.geometry import ArmModel
from sim_board.plant_params import load_plant_params
from sim_board.quadrotor import ArmMass, Quadrotor, arm_mass_from_points
from sim_board.uav_params import UavConfig, load_uav_config

PARAMS = load_plant_params()


def arm_at(theta_rad: float, payload_kg: float) -> ArmMass:
    """The arm bent uniformly (every gimbal theta/n toward T1, +x) with a payload."""
    m = ArmModel(PARAMS)
    m.payload_kg = payload_kg
    q = np.zeros(m.ndof)
    q[1::2] = theta_rad / m.n
    k = m.kinematics(q)
    return arm_mass_from_points([*m.body_mass.tolist(), payload_kg],
                                np.vstack([k.body_com, k.payload_pos]), k.tip_pos.tolist(),
                                PARAMS.d_base_m)


def flying(payload_kg: float = 0.26, theta_rad: float = 0.0, cfg: UavConfig | None = None,
           **fc: float) -> tuple[Quadrotor, GeometricController]:
    """A quadrotor in trimmed hover at 1 m with its FC (fc: overrides of [fc])."""
    cfg = cfg or load_uav_config()
    quad = Quadrotor(cfg.uav, arm_at(theta_rad, payload_kg), (0.0, 0.0, -1.0))
    quad.hover_trim()
    ctl = GeometricController(dataclasses.replace(cfg.fc, **fc), quad)
    ctl.arm = quad.arm
    return quad, ctl


def tilt_rad(quad: Quadrotor) -> float:
    """Angle between the body's z and the vertical."""
    return math.acos(max(-1.0, min(1.0, quad.rot[2][2])))
