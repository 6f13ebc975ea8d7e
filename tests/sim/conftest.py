"""Shared helpers for the plant tests."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sim_board.base_motion import BaseState, euler_zyx_to_quat
from sim_board.plant import ArmPlant, load_plant_params

ZERO4 = np.zeros(4)


def make_plant(seed: int = 0, **overrides: Any) -> ArmPlant:
    """A plant from the default parameters with some overrides."""
    return ArmPlant(load_plant_params(**overrides), seed=seed)


def run(
    plant: ArmPlant, duration_s: float, cmd: Any = ZERO4, base: BaseState | None = None
) -> None:
    """Step the plant at 1 kHz for ``duration_s`` with a constant command."""
    for _ in range(round(duration_s / 0.001)):
        plant.step(0.001, cmd, base)


def pitched(pitch_rad: float) -> BaseState:
    """A still base pitched about y_W."""
    return BaseState(quat_wv_wxyz=euler_zyx_to_quat(0.0, pitch_rad, 0.0))


FREE_FALL = BaseState(accel_w_m_s2=(0.0, 0.0, -9.81))  # g_eff = 0: a gravity-free arm


@pytest.fixture
def plant() -> ArmPlant:
    return make_plant(seed=1, tendon_initial_stretch_m=[0.0015] * 4)
