"""The outer loop: the paper's proposed cascaded controller and its two baselines.

All three take the configuration error of eq. 17-19 (`kinematics.config_error`, the
physically consistent projection form, or by default `kinematics.config_error_rotation`, its
rotation-vector form that stays monotonic past 90 deg; `[loop] error_form`) mapped onto the
tendons (`kinematics.error_to_tendons`, E_lambda):

- `CascadedController` (eq. 23, the board's inner loop doing eq. 24-25): an outer PI gives a
  torque difference per antagonistic pair; the board tracks the resulting tendon torques.
- `OpenLoopController` (eq. 20): tendon length changes dL = k_lambda E_lambda computed from
  the target alone (relative to the straight arm), reached by a P loop on the motor encoders:
  no configuration feedback.
- `ConfigPiController` (eq. 21): motor velocities from a PI on the measured configuration
  error, torque-blind.

The mapping of the cascaded PI output onto tendons that can only pull (a design decision the
paper leaves open): per pair (T1, T3) and (T2, T4), with u the pair's PI output,
T_a = bias + u, T_b = bias - u; when the slack side would fall below the pretension floor, both
are lifted so that the slack side sits at the floor and the difference 2u is kept; both are
then capped at max_torque. The common mode never drops below the floor, so no tendon is ever
asked to go slack, and the difference (what bends the arm) is what the PI sets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from host_daemon import controllers
from host_daemon.controllers import Controller, ControllerSpec, Vec4
from host_daemon.kinematics import (
    ERROR_FORMS,
    config_from_tendon_lengths,
    error_to_tendons,
)
from host_daemon.rules import TORQUE_MAX_NM, Rule
from protocol import messages as m

__all__ = [
    "SLACK_MASK",
    "ArmState",
    "CascadedConfig",
    "CascadedController",
    "ConfigPiConfig",
    "ConfigPiController",
    "Controller",
    "OpenLoopConfig",
    "OpenLoopController",
    "slack_bits",
    "split_pair",
    "tendon_model_config",
]

#: the four tendons' slack bits of Telemetry.status_flags
SLACK_MASK = int(m.StatusFlag.SLACK_T1 | m.StatusFlag.SLACK_T2 | m.StatusFlag.SLACK_T3
                 | m.StatusFlag.SLACK_T4)
_SLACK_FLAGS = (m.StatusFlag.SLACK_T1, m.StatusFlag.SLACK_T2, m.StatusFlag.SLACK_T3,
                m.StatusFlag.SLACK_T4)
_NAN2 = (math.nan, math.nan)


def slack_bits(status_flags: int) -> tuple[bool, bool, bool, bool]:
    """Tendon i slack (m.StatusFlag.SLACK_T1..T4) of a telemetry's status flags."""
    f = status_flags
    return (bool(f & _SLACK_FLAGS[0]), bool(f & _SLACK_FLAGS[1]), bool(f & _SLACK_FLAGS[2]),
            bool(f & _SLACK_FLAGS[3]))


@dataclass(frozen=True)
class CascadedConfig:
    k_cp: float
    k_ci: float
    bias_torque_nm: float
    max_torque_nm: float
    integral_limit_nm: float


@dataclass(frozen=True)
class OpenLoopConfig:
    k_lambda_m: float
    k_position: float


@dataclass(frozen=True)
class ConfigPiConfig:
    k_cp: float
    k_ci: float
    integral_limit: float


@dataclass
class ArmState:
    """What the outer loop knows at one cycle (SI)."""

    time_s: float = 0.0
    theta_rad: float = 0.0
    phi_rad: float = 0.0
    torque_nm: Vec4 = (0.0, 0.0, 0.0, 0.0)
    motor_angle_rad: Vec4 = (0.0, 0.0, 0.0, 0.0)
    motor_velocity_rad_s: Vec4 = (0.0, 0.0, 0.0, 0.0)
    mode: int = 0
    status_flags: int = 0
    fault_flags: int = 0
    ee_pos_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ee_roll_rad: float = 0.0
    ee_pitch_rad: float = 0.0
    telemetry_seq: int = 0
    samples: int = 0

    @property
    def slack(self) -> bool:
        return bool(self.status_flags & SLACK_MASK)


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def split_pair(u: float, bias: float, floor: float, ceiling: float) -> tuple[float, float]:
    """(T_a, T_b) for one antagonistic pair: difference 2u around `bias`, both >= floor."""
    a, b = bias + u, bias - u
    low = min(a, b)
    if low < floor:
        a += floor - low
        b += floor - low
    return _clamp(a, floor, ceiling), _clamp(b, floor, ceiling)


@dataclass
class CascadedController:
    """Eq. 23 outer PI on E_lambda, output as desired tendon torques for the board's eq. 25."""

    cfg: CascadedConfig
    floor_nm: float
    error_form: str = "rotation"
    board_mode: int = int(m.Mode.TORQUE)
    integral: list[float] = field(default_factory=lambda: [0.0, 0.0])
    error: tuple[float, float] = _NAN2

    def reset(self, state: ArmState) -> None:
        self.integral = [0.0, 0.0]

    def update(self, state: ArmState, theta_d: float, phi_d: float, dt_s: float) -> Vec4:
        e_x, e_y = self.error = ERROR_FORMS[self.error_form](state.theta_rad, state.phi_rad,
                                                             theta_d, phi_d)
        # the pairs (T1, T3) and (T2, T4) are antagonistic: E_lambda[2] = -E_lambda[0] and
        # E_lambda[3] = -E_lambda[1], so the pair outputs follow T1's and T2's components
        e_tendon = error_to_tendons(e_x, e_y)
        ex_t1, ey_t2 = e_tendon[0], e_tendon[1]
        c = self.cfg
        out = []
        for k, e in enumerate((ex_t1, ey_t2)):
            u_p = c.k_cp * e
            new_i = self.integral[k] + e * dt_s
            u = u_p + c.k_ci * new_i
            limit = c.max_torque_nm - c.bias_torque_nm
            # anti-windup: integrate only while the output is inside its range (or unwinding),
            # and bound the integral's own contribution
            if abs(u) <= limit or (u > 0) != (e > 0):
                self.integral[k] = _clamp(new_i, -c.integral_limit_nm / max(c.k_ci, 1e-9),
                                          c.integral_limit_nm / max(c.k_ci, 1e-9))
            out.append(_clamp(u_p + c.k_ci * self.integral[k], -limit, limit))
        t1, t3 = split_pair(out[0], c.bias_torque_nm, self.floor_nm, c.max_torque_nm)
        t2, t4 = split_pair(out[1], c.bias_torque_nm, self.floor_nm, c.max_torque_nm)
        return (t1, t2, t3, t4)


@dataclass
class OpenLoopController:
    """Eq. 20: dL = k_lambda E_lambda(target vs. straight), motors position-controlled."""

    cfg: OpenLoopConfig
    pulley_radius_m: float
    disk_radius_m: float
    velocity_limit_rad_s: float
    error_form: str = "rotation"
    board_mode: int = int(m.Mode.VELOCITY)
    zero: Vec4 = (0.0, 0.0, 0.0, 0.0)
    error: tuple[float, float] = _NAN2

    def reset(self, state: ArmState) -> None:
        """The motor angles now are the straight, pretensioned arm (after initialization)."""
        self.zero = state.motor_angle_rad

    def target_motor_angles(self, theta_d: float, phi_d: float) -> Vec4:
        """The motor angles of eq. 20 for the target; `error` is the error used (the target
        against the straight arm: open loop, no configuration feedback)."""
        e_x, e_y = self.error = ERROR_FORMS[self.error_form](0.0, 0.0, theta_d, phi_d)
        e = error_to_tendons(e_x, e_y)
        k = self.cfg.k_lambda_m
        r = self.pulley_radius_m
        z = self.zero
        return (z[0] + k * e[0] / r, z[1] + k * e[1] / r, z[2] + k * e[2] / r,
                z[3] + k * e[3] / r)

    def update(self, state: ArmState, theta_d: float, phi_d: float, dt_s: float) -> Vec4:
        target = self.target_motor_angles(theta_d, phi_d)
        kp, vmax = self.cfg.k_position, self.velocity_limit_rad_s
        a = state.motor_angle_rad
        return (_clamp(kp * (target[0] - a[0]), -vmax, vmax),
                _clamp(kp * (target[1] - a[1]), -vmax, vmax),
                _clamp(kp * (target[2] - a[2]), -vmax, vmax),
                _clamp(kp * (target[3] - a[3]), -vmax, vmax))


@dataclass
class ConfigPiController:
    """Eq. 21: v = k_cp E_lambda + k_ci int E_lambda, straight to the motors."""

    cfg: ConfigPiConfig
    velocity_limit_rad_s: float
    error_form: str = "rotation"
    board_mode: int = int(m.Mode.VELOCITY)
    integral: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    error: tuple[float, float] = _NAN2

    def reset(self, state: ArmState) -> None:
        self.integral = [0.0, 0.0, 0.0, 0.0]

    def update(self, state: ArmState, theta_d: float, phi_d: float, dt_s: float) -> Vec4:
        e_x, e_y = self.error = ERROR_FORMS[self.error_form](state.theta_rad, state.phi_rad,
                                                             theta_d, phi_d)
        e = error_to_tendons(e_x, e_y)
        c = self.cfg
        vmax = self.velocity_limit_rad_s
        out = []
        for i in range(4):
            self.integral[i] = _clamp(self.integral[i] + e[i] * dt_s, -c.integral_limit,
                                      c.integral_limit)
            out.append(_clamp(c.k_cp * e[i] + c.k_ci * self.integral[i], -vmax, vmax))
        return (out[0], out[1], out[2], out[3])


def tendon_model_config(state: ArmState, zero: Vec4, pulley_radius_m: float,
                        disk_radius_m: float) -> tuple[float, float]:
    """The conventional tendon-length model (eq. 3) from the encoders: the comparison model of
    Sec. V-D (what the arm's shape would be if tendon lengths told the truth)."""
    dl = [pulley_radius_m * (state.motor_angle_rad[i] - zero[i]) for i in range(4)]
    return config_from_tendon_lengths(dl, disk_radius_m)



# ------------------------------------------------------------------------------------------------
# the built-in controllers in the registry (host_daemon.controllers)
# ------------------------------------------------------------------------------------------------

def _cascaded_checks(c: CascadedConfig, cfg: Any) -> list[str]:
    b = cfg.board
    out = []
    if c.max_torque_nm > b.torque_ceiling_nm:
        out.append(f"[cascaded] max_torque_nm = {c.max_torque_nm} is above "
                   f"[board] torque_ceiling_nm = {b.torque_ceiling_nm}")
    elif c.bias_torque_nm > c.max_torque_nm:
        out.append(f"[cascaded] bias_torque_nm = {c.bias_torque_nm} is above "
                   f"max_torque_nm = {c.max_torque_nm}")
    return out


controllers.register(ControllerSpec(
    "cascaded", "eq. 23 + eq. 25", CascadedConfig,
    {"k_cp": Rule(float, 0, 100), "k_ci": Rule(float, 0, 100),
     "bias_torque_nm": Rule(float, 0, TORQUE_MAX_NM, unit="N*m"),
     "max_torque_nm": Rule(float, 0, TORQUE_MAX_NM, lo_open=True, unit="N*m"),
     "integral_limit_nm": Rule(float, 0, TORQUE_MAX_NM, unit="N*m")},
    lambda c: CascadedController(c.controllers["cascaded"], c.board.pretension_floor_nm,
                                 c.loop.error_form),
    gains={"k_cp": "k_cp", "k_ci": "k_ci"}, checks=_cascaded_checks))
controllers.register(ControllerSpec(
    "open_loop", "eq. 20", OpenLoopConfig,
    {"k_lambda_m": Rule(float, 0, 1.0, unit="m"), "k_position": Rule(float, 0, 1000, unit="1/s")},
    lambda c: OpenLoopController(c.controllers["open_loop"], c.arm.pulley_radius_m,
                                 c.arm.disk_radius_m, c.board.velocity_limit_rad_s,
                                 c.loop.error_form),
    gains={"k_lambda": "k_lambda_m"}))
controllers.register(ControllerSpec(
    "config_pi", "eq. 21", ConfigPiConfig,
    {"k_cp": Rule(float, 0, 1000), "k_ci": Rule(float, 0, 1000),
     "integral_limit": Rule(float, 0, 100)},
    lambda c: ConfigPiController(c.controllers["config_pi"], c.board.velocity_limit_rad_s,
                                 c.loop.error_form),
    gains={"k_cp": "k_cp", "k_ci": "k_ci"}))
