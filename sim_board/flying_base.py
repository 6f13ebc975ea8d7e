"""The flying base as the board steps it: quadrotor + flight controller + the arm's coupling.

`FlyingBase.step(dt, plant)` is called by `EmulatedBoard.advance_plant` once per plant step
(`aecom-board --base flying`): every `arm_update_period_s` it reads the arm's mass
distribution from the plant, every FC period it runs the controller toward the current
set-point, then it advances the rigid body and returns the arm's `BaseState`.

Set-points (PX4 offboard semantics): a MAVLink SET_POSITION_TARGET_LOCAL_NED
(`set_offboard`, from `sim_board.mavlink_fc`) while one arrived within `offboard_timeout_s`;
else the flight path given at start (`--flight-path`, deterministic in board time); else hold
the position where the last source ended (at start: the take-off point).
"""

from __future__ import annotations

from typing import Any

from sim_board.base_motion import BaseState
from sim_board.flight_controller import FlightPath, GeometricController, Setpoint
from sim_board.quadrotor import Quadrotor, arm_mass_of_model, arm_mass_of_plant, ned_to_enu
from sim_board.uav_params import UavConfig, load_uav_config

Vec3 = tuple[float, float, float]


def joint_model(plant: Any) -> Any:
    """The plant's joint model (the PRB arm with its state `_z`), or None for a plant without
    one."""
    model = getattr(plant, "model", None)
    if getattr(plant, "_z", None) is None or model is None or not hasattr(model, "kinematics"):
        return None
    return model


class FlyingBase:
    """The UAV under the arm, in the board's simulated time (the Python reference; the compiled
    one, `sim_board.base_c.CFlyingBase`, steps the same floats)."""

    #: which implementation this is (`aecom-board --base-impl`)
    impl = "py"
    quad_class: type[Quadrotor] = Quadrotor
    fc_class: type[GeometricController] = GeometricController

    def __init__(self, plant: Any, cfg: UavConfig | None = None, *,
                 path: FlightPath | None = None) -> None:
        self.cfg = cfg or load_uav_config()
        u = self.cfg.uav
        self.quad = self.quad_class(u, arm_mass_of_plant(plant), (0.0, 0.0, -u.start_height_m))
        self.quad.hover_trim()
        self.fc = self.fc_class(self.cfg.fc, self.quad)
        self.fc.arm = self.quad.arm
        self.path = path
        self.hold = Setpoint(self.quad.position_v_ned())
        self.offboard: Setpoint | None = None
        self.offboard_t_s = -1e9
        self.source = "path" if path is not None else "hold"
        self.time_s = 0.0
        self._n = 0
        self._dt = -1.0
        self._fc_every = 1
        self._arm_every = 1
        self._fc_dt = 0.0
        self._feed_every = 1
        self._arm_key: tuple[list[float], float] | None = None
        self.state: BaseState = self.quad.base_state()

    def _rates(self, dt_s: float) -> None:
        self._dt = dt_s
        self._fc_every = max(1, round(1.0 / (self.cfg.fc.rate_hz * dt_s)))
        self._fc_dt = self._fc_every * dt_s
        self._arm_every = max(1, round(self.cfg.uav.arm_update_period_s / dt_s))
        self._feed_every = max(1, round(self.cfg.uav.base_feed_period_s / dt_s))

    def set_offboard(self, sp: Setpoint) -> None:
        """An offboard set-point now (PX4: SET_POSITION_TARGET_LOCAL_NED)."""
        self.offboard = sp
        self.offboard_t_s = self.time_s

    def set_push(self, force_enu_n: Vec3) -> None:
        """A push on the EE (world ENU, N), e.g. the board's disturbance."""
        self.quad.ext_force_ned = ned_to_enu(force_enu_n)

    def setpoint(self) -> Setpoint:
        """Where the FC is flying now."""
        t = self.time_s
        if self.offboard is not None and t - self.offboard_t_s <= self.cfg.fc.offboard_timeout_s:
            self.source = "offboard"
            return self.offboard
        if self.offboard is not None:  # offboard lost: hold here (PX4's failsafe)
            self.offboard = None
            self.hold = Setpoint(self.quad.position_v_ned(), yaw_rad=self.hold.yaw_rad)
            self.path = None
        if self.path is not None:
            self.source = "path"
            return self.path.setpoint(t)
        self.source = "hold"
        return self.hold

    def _update_arm(self, plant: Any) -> None:
        """Reads the arm's mass distribution again if a joint moved more than 1 mrad (or the
        payload changed) since the last read (scalar: it runs every arm update period)."""
        model = joint_model(plant)
        if model is None:
            arm = arm_mass_of_plant(plant)
        else:
            q = self._moved_q(plant, model)
            if q is None:
                return
            arm = arm_mass_of_model(model, q)
        self.quad.set_arm(arm)
        self.fc.arm = arm

    def _moved_q(self, plant: Any, model: Any) -> list[float] | None:
        """The joint angles if one moved more than 1 mrad (or the payload changed) since the
        last read (then recorded as read), else None."""
        q: list[float] = plant._z[: model.ndof].tolist()
        payload = float(model.payload_kg)
        key = self._arm_key
        if key is not None and key[1] == payload and self._still(q, key[0]):
            return None
        self._arm_key = (q, payload)
        return q

    @staticmethod
    def _still(q: list[float], q_read: list[float]) -> bool:
        """``max |q - q_read| < 1 mrad``, scanned without building the list (a NaN: the max as
        before decides)."""
        for a, b in zip(q, q_read, strict=True):
            d = abs(a - b)
            if not d < 1e-3:
                if d != d:
                    return max([abs(a - b) for a, b in zip(q, q_read, strict=True)]) < 1e-3
                return False
        return True

    def step(self, dt_s: float, plant: Any) -> BaseState | None:
        """One plant step of the base; returns the arm's BaseState on the steps that feed it
        (every `base_feed_period_s`), else None (the plant keeps the last)."""
        if dt_s != self._dt:
            self._rates(dt_s)
        n = self._n
        if n % self._arm_every == 0 and n:
            self._update_arm(plant)
        if n % self._fc_every == 0:
            self.fc.update(self.setpoint(), self._fc_dt)
        self._n = n + 1
        self.quad.step(dt_s)
        self.time_s += dt_s
        if n % self._feed_every == 0:
            self.state = self.quad.base_state()
            return self.state
        return None
