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

from dataclasses import dataclass, field

from host_daemon.config import CascadedConfig, ConfigPiConfig, OpenLoopConfig
from host_daemon.kinematics import (
    ERROR_FORMS,
    config_from_tendon_lengths,
    error_to_tendons,
)
from protocol import messages as m

Vec4 = tuple[float, float, float, float]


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
        return bool(self.status_flags & 0b1111)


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

    def reset(self, state: ArmState) -> None:
        self.integral = [0.0, 0.0]

    def update(self, state: ArmState, theta_d: float, phi_d: float, dt_s: float) -> Vec4:
        e_x, e_y = ERROR_FORMS[self.error_form](state.theta_rad, state.phi_rad, theta_d, phi_d)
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

    def reset(self, state: ArmState) -> None:
        """The motor angles now are the straight, pretensioned arm (after initialization)."""
        self.zero = state.motor_angle_rad

    def target_motor_angles(self, theta_d: float, phi_d: float) -> Vec4:
        e_x, e_y = ERROR_FORMS[self.error_form](0.0, 0.0, theta_d, phi_d)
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

    def reset(self, state: ArmState) -> None:
        self.integral = [0.0, 0.0, 0.0, 0.0]

    def update(self, state: ArmState, theta_d: float, phi_d: float, dt_s: float) -> Vec4:
        e_x, e_y = ERROR_FORMS[self.error_form](state.theta_rad, state.phi_rad, theta_d, phi_d)
        e = error_to_tendons(e_x, e_y)
        c = self.cfg
        vmax = self.velocity_limit_rad_s
        out = []
        for i in range(4):
            self.integral[i] = _clamp(self.integral[i] + e[i] * dt_s, -c.integral_limit,
                                      c.integral_limit)
            out.append(_clamp(c.k_cp * e[i] + c.k_ci * self.integral[i], -vmax, vmax))
        return (out[0], out[1], out[2], out[3])


Controller = CascadedController | OpenLoopController | ConfigPiController


def tendon_model_config(state: ArmState, zero: Vec4, pulley_radius_m: float,
                        disk_radius_m: float) -> tuple[float, float]:
    """The conventional tendon-length model (eq. 3) from the encoders: the comparison model of
    Sec. V-D (what the arm's shape would be if tendon lengths told the truth)."""
    dl = [pulley_radius_m * (state.motor_angle_rad[i] - zero[i]) for i in range(4)]
    return config_from_tendon_lengths(dl, disk_radius_m)

