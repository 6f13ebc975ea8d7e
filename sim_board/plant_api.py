"""What the emulated board needs from a plant, and which plant it builds.

`EmulatedBoard` (and so `aecom-board`) talks to its plant only through `Plant`: one step of the
world under the four motor commands (and the UAV's state), the raw sensor registers the HAL
hands the firmware, the ground truth for the truth file, and the faults that act on the
physics. `sim_board.plant.ArmPlant` (the 5-gimbal arm) is the shipped one.

Another plant is one module with a factory `(PlantParams, seed) -> Plant`; the board takes it
as `EmulatedBoard(plant_factory=...)` / `make_board(..., plant_factory=...)`, the CLI as
`aecom-board --plant MODULE:FACTORY` (or a name of `PLANTS`, where a plant is registered: the
second file). Nothing else changes: tests/sim/sample_plant.py is such a plant, and
tests/sim/test_plant_api.py runs it and counts the files.

The board's calibration page (the nominal torque ADC and encoder constants the firmware gets)
comes from `Plant.params`, so a plant's sensors must follow its `PlantParams`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from sim_board.base_motion import BaseState
from sim_board.plant_params import PlantParams

FloatArray = NDArray[np.float64]


class PlantTruth(Protocol):
    """The part of a plant's ground truth the truth file records (`protocol.truth`). SI units,
    quaternions [w, x, y, z], tendons T1..T4."""

    @property
    def theta_rad(self) -> float: ...
    @property
    def phi_rad(self) -> float: ...
    @property
    def ee_pos_b_m(self) -> FloatArray: ...
    @property
    def ee_quat_b_wxyz(self) -> FloatArray: ...
    @property
    def ee_pos_w_m(self) -> FloatArray: ...
    @property
    def ee_quat_w_wxyz(self) -> FloatArray: ...
    @property
    def joint_angles_rad(self) -> FloatArray: ...
    @property
    def tension_n(self) -> FloatArray: ...
    @property
    def slack(self) -> NDArray[np.bool_]: ...
    @property
    def payload_kg(self) -> float: ...


class Plant(Protocol):
    """The simulated hardware behind the HAL. Indices 0..3 are T1..T4 / M1..M4."""

    @property
    def params(self) -> PlantParams:
        """The plant's parameters (the board's calibration page is taken from them)."""
        ...

    def step(self, dt_s: float, motor_velocity_cmd_rad_s: Sequence[float],
             base: BaseState | None = None) -> None:
        """Advance `dt_s` under the motor speed commands (rad/s, > 0 winds the tendon in);
        `base` is the UAV's state (None: keep the last)."""

    def read_torque_adc_counts(self) -> list[int]:
        """The four torque sensors as 12-bit ADC counts."""
        ...

    def read_encoder_counts(self) -> list[int]:
        """The four motor encoders, multi-turn counts."""
        ...

    def read_imu_ee_raw(self) -> list[int]:
        """The EE IMU's registers [ax, ay, az, gx, gy, gz]."""
        ...

    def read_imu_base_raw(self) -> list[int]:
        """The base IMU's registers [ax, ay, az, gx, gy, gz]."""
        ...

    def truth(self) -> PlantTruth:
        """Ground truth now (the paper's VICON)."""
        ...

    def set_payload(self, mass_kg: float) -> None:
        """The EE payload (ValueError outside the plant's range)."""

    def snap_tendon(self, i: int) -> None:
        """Tendon i breaks for good."""

    def stall_motor(self, i: int, stalled: bool = True) -> None:
        """Motor i sticks (or is freed)."""

    def set_disturbance(self, force_n: Sequence[float] | None = None, *,
                        frame: Literal["B", "W"] = "B") -> None:
        """An external force on the EE, N, in the base (B) or world (W) frame."""

    def clear_disturbance(self) -> None:
        """No external force."""


#: builds a plant from its parameters and the board's seed
PlantFactory = Callable[[PlantParams, int], Plant]

#: registered plants: name -> "module:factory"
PLANTS: dict[str, str] = {"arm": "sim_board.plant:ArmPlant"}
DEFAULT_PLANT = "arm"


def load_plant_factory(spec: str = DEFAULT_PLANT) -> PlantFactory:
    """A name of `PLANTS` or "module:factory" -> the factory; ValueError saying what is wrong."""
    target = PLANTS.get(spec, spec)
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"plant {spec!r}: not one of {', '.join(PLANTS)} "
                         "nor MODULE:FACTORY")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise ValueError(f"plant {spec!r}: cannot import {module_name}: {e}") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ValueError(f"plant {spec!r}: {module_name} has no callable {attr!r}")
    plant_factory: PlantFactory = factory
    return plant_factory
