"""The read side of the emulated arm (`sim_board.plant.ArmPlant`): its sensor registers (torque
ADC, encoders, the two IMUs of eq. 4) and its ground truth (`GroundTruth`, the paper's VICON).

`PlantReadout` is a mixin of `ArmPlant`: it holds no state of its own and reads the plant's
(declared below, set by `ArmPlant.__init__` and its stepping), so the mechanics and the
readout live in two files of the same object, with the same arithmetic as before the split.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_board.base_motion import BaseState
from sim_board.geometry import (
    N_TENDONS,
    ArmModel,
    configuration_of,
    joint_bend_angles,
    rot_to_quat,
)
from sim_board.plant_params import PlantParams
from sim_board.sensors import ImuModel, TorqueAdc
from sim_board.tendon import TendonRoute

FloatArray = NDArray[np.float64]
RX_PI = np.diag([1.0, -1.0, -1.0])  # R_V^B and the EE IMU mounting rotation


@dataclass(frozen=True)
class GroundTruth:
    """The simulator's VICON: true state and true (noise-free) sensor signals. SI units.

    Joint angles are ``[alpha_0, beta_0, alpha_1, ...]`` (Rx(alpha) @ Ry(beta) per gimbal).
    Tendon arrays are indexed 0..3 = T1..T4. ``tension_n`` is at the motor (what the
    torque sensor sees); ``joint_tension_n[i, k]`` is what reaches gimbal k after
    friction (with the route model: of the tension entering the arm after the routing).
    ``slack``: some part of the route carries no tension (spool side or arm side).
    ``wound_length_m``: tendon length actually wound onto the spool since t = 0 (layering and
    slip included; the host's eq. 3 assumes ``r_pulley * motor angle``); ``creep_m``: creep
    elongation so far (both zero with the lumped model, ``tendon_route_model = 0``).
    """

    time_s: float
    joint_angles_rad: FloatArray
    joint_rates_rad_s: FloatArray
    joint_bend_rad: FloatArray
    theta_rad: float
    phi_rad: float
    ee_pos_b_m: FloatArray
    ee_rot_b: FloatArray
    ee_quat_b_wxyz: FloatArray
    ee_pos_w_m: FloatArray
    ee_rot_w: FloatArray
    ee_quat_w_wxyz: FloatArray
    base_pos_w_m: FloatArray
    base_quat_w_wxyz: FloatArray
    tension_n: FloatArray
    joint_tension_n: FloatArray
    path_length_m: FloatArray
    free_length_m: FloatArray
    slack: NDArray[np.bool_]
    snapped: NDArray[np.bool_]
    motor_angle_rad: FloatArray
    motor_speed_rad_s: FloatArray
    motor_torque_nm: FloatArray
    motor_stalled: NDArray[np.bool_]
    payload_kg: float
    imu_ee_specific_force_m_s2: FloatArray
    imu_ee_rate_rad_s: FloatArray
    imu_base_specific_force_m_s2: FloatArray
    imu_base_rate_rad_s: FloatArray
    arm_tension_n: FloatArray
    wound_length_m: FloatArray
    creep_m: FloatArray


@dataclass(frozen=True, slots=True)
class TruthPose:
    """The part of `GroundTruth` the truth file holds (`PlantReadout.truth_pose`)."""

    theta_rad: float
    phi_rad: float
    joint_angles_rad: FloatArray
    ee_pos_b_m: FloatArray
    ee_quat_b_wxyz: FloatArray
    ee_pos_w_m: FloatArray
    ee_quat_w_wxyz: FloatArray
    tension_n: FloatArray
    slack: NDArray[np.bool_]
    payload_kg: float


class PlantReadout:
    """Sensors and ground truth of `ArmPlant` (a mixin: the state is the plant's)."""

    params: PlantParams
    model: ArmModel
    _n2: int
    _z: FloatArray
    _aux: list[float]
    _time_s: float
    _payload_kg: float
    _torque_adc: TorqueAdc
    _imu_ee: ImuModel
    _imu_base: ImuModel
    _rp: float
    _enc_scale: float
    _l0: list[float]
    _theta_m: list[float]
    _omega_m: list[float]
    _tension: list[float]
    _taut: list[bool]
    _stalled: list[bool]
    _snapped: list[bool]
    _base: BaseState
    _base_rot_wv: list[list[float]]
    _base_rotating: bool
    _g_b: list[float]
    _w_b: list[float]
    _dw_b: list[float]
    _f_base_v: list[float]
    _w_base_v: list[float]
    _rot_se0: list[list[float]]
    _route: TendonRoute | None
    _t_arm: list[float]

    # ================================================================== sensors
    def read_torque_adc(self) -> NDArray[np.int64]:
        """Torque sensors (tension * pulley radius) as 12-bit ADC counts, shape (4,)."""
        return np.array(self._torque_adc.read_counts(self._tension, self._rp), dtype=np.int64)

    def read_encoders(self) -> NDArray[np.int64]:
        """Motor encoder counts (multi-turn, floor of angle * cpr / 2 pi), shape (4,)."""
        return np.array(self.read_encoder_counts(), dtype=np.int64)

    # plain-list variants (same values, same noise stream): cheaper for the HAL, which wants lists
    def read_torque_adc_counts(self) -> list[int]:
        """``read_torque_adc`` as a list of 4 ints."""
        return self._torque_adc.read_counts(self._tension, self._rp)

    def read_encoder_counts(self) -> list[int]:
        """``read_encoders`` as a list of 4 ints."""
        k = self._enc_scale
        fl = math.floor
        a = self._theta_m
        return [fl(a[0] * k), fl(a[1] * k), fl(a[2] * k), fl(a[3] * k)]

    def read_imu_ee_raw(self) -> list[int]:
        """``read_imu_ee`` as [ax, ay, az, gx, gy, gz] ints."""
        f, w = self._imu_ee_true()
        return self._imu_ee.read_raw(self._time_s, f, w)

    def read_imu_base_raw(self) -> list[int]:
        """``read_imu_base`` as [ax, ay, az, gx, gy, gz] ints."""
        return self._imu_base.read_raw(self._time_s, self._f_base_v, self._w_base_v)

    def _imu_ee_true(self) -> tuple[list[float], list[float]]:
        """True specific force and rate of the EE IMU, in its frame S_E (eq. 4 inputs).

        f_B = a_rel + 2 w x v_rel + dw x r + w x (w x r) - (g - a_V), r = p_tip - o_V;
        rotated into S_E with R_S^B(q) = R_S^B(q0) exp([dth]x)^T, dth = J_w (q - q0).
        """
        a = self._aux
        gb = self._g_b
        wx, wy, wz = self._w_b
        fx, fy, fz = a[20] - gb[0], a[21] - gb[1], a[22] - gb[2]
        if self._base_rotating:
            px, py = a[4], a[5]
            rz = a[6] + self.params.d_base_m  # o_V = (0, 0, -d_base)
            vx, vy, vz = a[14], a[15], a[16]
            dwx, dwy, dwz = self._dw_b
            ux, uy, uz = wy * rz - wz * py, wz * px - wx * rz, wx * py - wy * px
            fx += 2 * (wy * vz - wz * vy) + dwy * rz - dwz * py + wy * uz - wz * uy
            fy += 2 * (wz * vx - wx * vz) + dwz * px - dwx * rz + wz * ux - wx * uz
            fz += 2 * (wx * vy - wy * vx) + dwx * py - dwy * px + wx * uy - wy * ux
        ox, oy, oz = wx + a[17], wy + a[18], wz + a[19]
        dx, dy, dz = a[7], a[8], a[9]
        th2 = dx * dx + dy * dy + dz * dz
        if th2 < 1e-16:
            sa, sb = 1.0, 0.5
        else:
            th = math.sqrt(th2)
            sa = math.sin(th) / th
            sb = (1.0 - math.cos(th)) / th2
        # exp([d]x)^T v = v - sa (d x v) + sb d x (d x v)
        cx, cy, cz = dy * fz - dz * fy, dz * fx - dx * fz, dx * fy - dy * fx
        ex, ey, ez = dy * cz - dz * cy, dz * cx - dx * cz, dx * cy - dy * cx
        fx, fy, fz = fx - sa * cx + sb * ex, fy - sa * cy + sb * ey, fz - sa * cz + sb * ez
        cx, cy, cz = dy * oz - dz * oy, dz * ox - dx * oz, dx * oy - dy * ox
        ex, ey, ez = dy * cz - dz * cy, dz * cx - dx * cz, dx * cy - dy * cx
        ox, oy, oz = ox - sa * cx + sb * ex, oy - sa * cy + sb * ey, oz - sa * cz + sb * ez
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._rot_se0
        return (
            [r00 * fx + r01 * fy + r02 * fz, r10 * fx + r11 * fy + r12 * fz,
             r20 * fx + r21 * fy + r22 * fz],
            [r00 * ox + r01 * oy + r02 * oz, r10 * ox + r11 * oy + r12 * oz,
             r20 * ox + r21 * oy + r22 * oz],
        )

    def read_imu_ee(self) -> tuple[NDArray[np.int16], NDArray[np.int16]]:
        """EE IMU raw registers (accel, gyro), int16, in the IMU frame S_E."""
        f, w = self._imu_ee_true()
        return self._imu_ee.read(self._time_s, f, w)

    def read_imu_base(self) -> tuple[NDArray[np.int16], NDArray[np.int16]]:
        """Base (UAV) IMU raw registers (accel, gyro), int16, in V."""
        return self._imu_base.read(self._time_s, self._f_base_v, self._w_base_v)

    def read_imu_ee_si(self) -> tuple[FloatArray, FloatArray]:
        """EE IMU measurement in SI (m/s^2, rad/s) before quantisation (uses the same noise)."""
        f, w = self._imu_ee_true()
        acc, gyr = self._imu_ee.measure(self._time_s, f, w)
        return np.array(acc), np.array(gyr)

    # ================================================================== truth
    def truth_pose(self) -> TruthPose:
        """What the truth file holds (`sim_board.runner.truth_record`): the fields of `truth()`
        it needs, by the same arithmetic (bit for bit), without the rest (tendon geometry,
        joint tensions, IMU forces): the file's line is written at 50 Hz in the hot loop."""
        q = self._z[:self._n2].copy()
        kin = self.model.kinematics(q)
        rot_be = kin.rot[-1].copy()
        theta, phi = configuration_of(rot_be)
        rot_wv = np.array(self._base_rot_wv)
        rot_wb = rot_wv @ RX_PI
        pos_wv = np.array(self._base.pos_w_m, dtype=float)
        pos_wb = pos_wv + rot_wv @ np.array([0.0, 0.0, -self.params.d_base_m])
        return TruthPose(theta, phi, q, kin.tip_pos.copy(), rot_to_quat(rot_be),
                         pos_wb + rot_wb @ kin.tip_pos, rot_to_quat(rot_wb @ rot_be),
                         np.array(self._tension), np.array([not t for t in self._taut]),
                         self._payload_kg)

    def truth(self) -> GroundTruth:
        """Ground truth (exact forward kinematics at the current state)."""
        m = self.model
        n2 = self._n2
        q = self._z[:n2].copy()
        v = self._z[n2:2 * n2].copy()
        kin = m.kinematics(q)
        rot_be = kin.rot[-1].copy()
        theta, phi = configuration_of(rot_be)
        base = self._base
        rot_wv = np.array(self._base_rot_wv)
        rot_wb = rot_wv @ RX_PI
        pos_wv = np.array(base.pos_w_m, dtype=float)
        pos_wb = pos_wv + rot_wv @ np.array([0.0, 0.0, -self.params.d_base_m])
        rot_we = rot_wb @ rot_be
        tg = m.tendons(q)
        tension = np.array(self._tension)
        f_ee, w_ee = self._imu_ee_true()
        route = self._route
        if route is None:
            joint_tension = tension[:, None] * m.friction_attenuation(q)[None, :]
            free = np.array([self._l0[i] - self._rp * self._theta_m[i] for i in range(4)])
            wound = self._rp * np.array(self._theta_m)
            creep = np.zeros(N_TENDONS)
        else:
            wraps = m.joint_wraps(q)
            sign = [-1.0 if d == 0 else 1.0 for d in route.dirn]
            joint_tension = np.array([[route.t_arm[i] * math.exp(sign[i] * route.mu * w)
                                       for w in wraps] for i in range(N_TENDONS)])
            stretch = [route.sp[i] + self._aux[i] - route.md[i] for i in range(N_TENDONS)]
            free = tg.length_m - np.array(stretch)
            wound = np.array(route.wound_m)
            creep = np.array(route.creep_p) + np.array(route.creep_s)
        return GroundTruth(
            time_s=self._time_s,
            joint_angles_rad=q,
            joint_rates_rad_s=v,
            joint_bend_rad=joint_bend_angles(q),
            theta_rad=theta,
            phi_rad=phi,
            ee_pos_b_m=kin.tip_pos.copy(),
            ee_rot_b=rot_be,
            ee_quat_b_wxyz=rot_to_quat(rot_be),
            ee_pos_w_m=pos_wb + rot_wb @ kin.tip_pos,
            ee_rot_w=rot_we,
            ee_quat_w_wxyz=rot_to_quat(rot_we),
            base_pos_w_m=pos_wv,
            base_quat_w_wxyz=rot_to_quat(rot_wv),
            tension_n=tension,
            joint_tension_n=joint_tension,
            path_length_m=tg.length_m,
            free_length_m=free,
            slack=np.array([not t for t in self._taut]),
            snapped=np.array(self._snapped),
            motor_angle_rad=np.array(self._theta_m),
            motor_speed_rad_s=np.array(self._omega_m),
            motor_torque_nm=tension * self._rp,
            motor_stalled=np.array(self._stalled),
            payload_kg=self._payload_kg,
            imu_ee_specific_force_m_s2=np.array(f_ee),
            imu_ee_rate_rad_s=np.array(w_ee),
            imu_base_specific_force_m_s2=np.array(self._f_base_v),
            imu_base_rate_rad_s=np.array(self._w_base_v),
            arm_tension_n=np.array(self._t_arm),
            wound_length_m=wound,
            creep_m=creep,
        )
