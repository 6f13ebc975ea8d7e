"""One typed event per telemetry frame: `CycleSample`, published by the daemon to any number of
subscribers (`Daemon.subscribe`). The recorder, the series of a scenario run, the MQTT bridge's
state and the loop statistics read it instead of wrapping the session's callbacks."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

from host_daemon.control import ArmState, slack_bits
from host_daemon.kinematics import ee_pose_world
from protocol import messages as m
from protocol.base import Message

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_ACCEL = float(m.Telemetry.SCALE["ee_accel"])
_GYRO = float(m.Telemetry.SCALE["ee_gyro"])
_BASE_ACCEL = float(m.Telemetry.SCALE["base_accel"])
_BASE_GYRO = float(m.Telemetry.SCALE["base_gyro"])


class ImuSI(NamedTuple):
    """Both IMUs of one telemetry frame in SI (catalogue scales): rad/s and m/s^2."""

    ee_gyro_rad_s: Vec3
    ee_accel_m_s2: Vec3
    base_gyro_rad_s: Vec3
    base_accel_m_s2: Vec3


def imu_si(t: m.Telemetry) -> ImuSI:
    """The one place raw IMU counts become SI (the filters and the recorder read this)."""
    g, a, bg, ba = t.ee_gyro, t.ee_accel, t.base_gyro, t.base_accel
    return ImuSI((_GYRO * g[0], _GYRO * g[1], _GYRO * g[2]),
                 (_ACCEL * a[0], _ACCEL * a[1], _ACCEL * a[2]),
                 (_BASE_GYRO * bg[0], _BASE_GYRO * bg[1], _BASE_GYRO * bg[2]),
                 (_BASE_ACCEL * ba[0], _BASE_ACCEL * ba[1], _BASE_ACCEL * ba[2]))


@dataclass(frozen=True, slots=True)
class CycleSample:
    """What the daemon knew and did at one telemetry frame (SI; angles in rad)."""

    #: the frame as it came, its frame sequence number, the host's receive time (monotonic s)
    telemetry: m.Telemetry
    seq: int
    rx_time_s: float
    #: the board's clock, unwrapped (= state.time_s)
    board_time_s: float
    #: the estimate after this frame (a copy: the daemon's own state moves on)
    state: ArmState
    imu: ImuSI
    #: the filters' attitudes R_W^S, [w, x, y, z]
    q_ee_wxyz: Quat
    q_base_wxyz: Quat
    run_mode: str
    controller: str
    initialized: bool
    #: the target (theta_d, phi_d) of the run mode (INIT: level; RUN: the trajectory), None
    #: when the daemon steers toward none
    target: tuple[float, float] | None
    #: the configuration error (e_x, e_y) the controller used in answer to this frame, in its
    #: [loop] error_form; None when the controller did not run for it
    error: tuple[float, float] | None
    #: the frame sent in answer (TORQUE_SETPOINT, VELOCITY_COMMAND or HEARTBEAT); None when no
    #: cycle answered this frame as it came (wall clock: a later deadline answers it)
    command: Message | None
    uav_position_m: Vec3
    uav_quat_wxyz: Quat
    #: t_V^B = [0, 0, -base_offset_m] and the arm length of the daemon's model (eq. 2, 12)
    base_offset_m: float
    arm_length_m: float

    @property
    def slack(self) -> tuple[bool, bool, bool, bool]:
        """Tendon i slack (m.StatusFlag.SLACK_T1..T4)."""
        return slack_bits(self.telemetry.status_flags)

    @property
    def target_or_nan(self) -> tuple[float, float]:
        return self.target if self.target is not None else (math.nan, math.nan)

    @property
    def error_or_nan(self) -> tuple[float, float]:
        return self.error if self.error is not None else (math.nan, math.nan)

    def ee_pose_w(self) -> Any:
        """T_E^W = T_V^W T_B^V T_E^B (eq. 1-2) of this frame, 4x4."""
        st = self.state
        return ee_pose_world(self.uav_position_m, self.uav_quat_wxyz, self.base_offset_m,
                             st.theta_rad, st.phi_rad, self.arm_length_m)


Subscriber = Callable[[CycleSample], None]
