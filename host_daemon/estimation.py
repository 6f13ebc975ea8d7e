"""Attitude estimation on the host: the eq. 5-8 complementary (Mahony) filter.

One :class:`MahonyFilter` runs per IMU (EE and base) on every telemetry sample, so
the update is written in plain Python floats (no numpy per update: for 3-vectors
numpy's call overhead costs ~30x more than the arithmetic).

Conventions: quaternions ``[w, x, y, z]`` of ``R_W^S`` (sensor S to world W, ENU,
z up); the accelerometer measures specific force ``R^T (a - g)``, so at rest it
reads ``+|g|`` along the sensor's "up". Angles in radians, rates in rad/s.

The update order, integral handling and normalisation follow
``ahrs.filters.Mahony.updateIMU`` (ahrs 0.4), which is an independent
implementation of the same equations; ``tests/host_daemon/test_estimation.py`` checks the
two agree to 1e-9. Two deliberate differences in the default mode (``ahrs_compat=False``),
both on degenerate samples (see ``docs/estimation.md``):

* gyro exactly zero: ahrs returns q unchanged (no correction, no integral update).
  A zero gyro is a valid reading (a still sensor, quantised to 0 counts), so here
  the accelerometer correction and the integral term are still applied;
* accelerometer exactly zero (free fall, or a dead sensor): ahrs integrates the
  raw gyro without its bias estimate. Here the gyro is still corrected by the
  integral term (the bias estimate stays valid); only the new error is skipped.

``ahrs_compat=True`` reproduces ahrs on those samples as well.

:class:`ConfigEstimator` (two filters plus the eq. 9-11 configuration, with an
optional yaw alignment through the no-twist constraint) is the host's default
configuration estimator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from host_daemon import kinematics as kin
from protocol import messages as m

__all__ = [
    "ConfigEstimator",
    "MahonyFilter",
    "euler_roll_pitch",
    "euler_rpy",
    "quat_normalize",
    "tilt_quaternion",
]

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

_ACCEL_SCALE: float = float(m.Telemetry.SCALE["ee_accel"])  # m/s^2 per count
_GYRO_SCALE: float = float(m.Telemetry.SCALE["ee_gyro"])  # rad/s per count
_BASE_ACCEL_SCALE: float = float(m.Telemetry.SCALE["base_accel"])
_BASE_GYRO_SCALE: float = float(m.Telemetry.SCALE["base_gyro"])


def quat_normalize(q: Sequence[float]) -> Quat:
    """Unit quaternion of ``q`` ([w, x, y, z]); raises ValueError on a zero quaternion."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError("quaternion must be finite and non-zero")
    return (w / n, x / n, y / n, z / n)


def tilt_quaternion(accel: Sequence[float]) -> Quat:
    """Attitude with zero yaw whose gravity direction matches a specific-force sample.

    ``q = Ry(pitch) Rx(roll)`` with ``roll = atan2(a_y, a_z)``,
    ``pitch = atan2(-a_x, hypot(a_y, a_z))``, so ``R(q)^T e_z = a / |a|`` (the
    quantity eq. 5 compares the accelerometer with). Raises ValueError for a zero
    sample.
    """
    ax, ay, az = (float(c) for c in accel)
    if ax == 0.0 and ay == 0.0 and az == 0.0:
        raise ValueError("cannot take the tilt of a zero accelerometer sample")
    roll = math.atan2(ay, az)
    pitch = math.atan2(-ax, math.hypot(ay, az))
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    return (cp * cr, cp * sr, sp * cr, -sp * sr)


def euler_rpy(q: Sequence[float]) -> Vec3:
    """ZYX Euler angles (roll, pitch, yaw) of ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    w, x, y, z = (float(c) for c in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def euler_roll_pitch(q: Sequence[float]) -> tuple[float, float]:
    """ZYX roll and pitch of a unit quaternion (the angles eq. 9 builds the normals from)."""
    r, p, _ = euler_rpy(q)
    return (r, p)


class MahonyFilter:
    """eq. 5-8: gyro integration corrected by the accelerometer's gravity error (PI).

    Per sample (``dt`` s, gyro ``w`` rad/s, accel ``a``):

    * eq. 5: ``h = R(q)^T e_z``, ``e = a/|a| x h``, ``e_i += e dt``;
    * eq. 6: ``w_c = w + k_p e + k_i e_i``;
    * eq. 7-8: ``q += 0.5 q (x) [0, w_c] dt``, then ``q /= |q|``.

    ``integral`` is ``e_i`` (rad); ``k_i e_i`` is minus the gyro bias estimate
    (ahrs' ``b`` equals ``-k_i e_i``). ``init_from_accel`` replaces ``q0`` by the tilt
    of the first accelerometer sample (zero yaw) before that sample's update.
    """

    __slots__ = (
        "_ahrs_compat",
        "_ix",
        "_iy",
        "_iz",
        "_w",
        "_x",
        "_y",
        "_z",
        "init_pending",
        "k_i",
        "k_p",
    )

    def __init__(
        self,
        k_p: float = 1.0,
        k_i: float = 0.3,
        q0: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
        *,
        init_from_accel: bool = False,
        ahrs_compat: bool = False,
    ) -> None:
        if not (k_p >= 0.0 and k_i >= 0.0):
            raise ValueError("k_p and k_i must be >= 0")
        self.k_p = float(k_p)
        self.k_i = float(k_i)
        self._w, self._x, self._y, self._z = quat_normalize(q0)
        self._ix = self._iy = self._iz = 0.0
        self.init_pending = bool(init_from_accel)
        self._ahrs_compat = bool(ahrs_compat)

    @property
    def q(self) -> Quat:
        """Current estimate ``[w, x, y, z]`` of ``R_W^S``."""
        return (self._w, self._x, self._y, self._z)

    @q.setter
    def q(self, value: Sequence[float]) -> None:
        self._w, self._x, self._y, self._z = quat_normalize(value)

    @property
    def integral(self) -> Vec3:
        """Integrated gravity error ``e_i`` of eq. 5 (rad)."""
        return (self._ix, self._iy, self._iz)

    @integral.setter
    def integral(self, value: Sequence[float]) -> None:
        self._ix, self._iy, self._iz = (float(c) for c in value)

    @property
    def gyro_bias(self) -> Vec3:
        """Gyro bias estimate ``-k_i e_i`` (rad/s; ahrs' ``b``)."""
        k = self.k_i
        return (-k * self._ix, -k * self._iy, -k * self._iz)

    def reset(self, q0: Sequence[float] = (1.0, 0.0, 0.0, 0.0)) -> None:
        """Restart from ``q0`` with a zero integral."""
        self._w, self._x, self._y, self._z = quat_normalize(q0)
        self._ix = self._iy = self._iz = 0.0

    def update_imu(self, gyro_rad_s: Sequence[float], accel_m_s2: Sequence[float],
                   dt_s: float) -> Quat:
        """One eq. 5-8 step; returns the new ``[w, x, y, z]``."""
        gx, gy, gz = gyro_rad_s
        ax, ay, az = accel_m_s2
        if self.init_pending and (ax != 0.0 or ay != 0.0 or az != 0.0):
            self._w, self._x, self._y, self._z = tilt_quaternion((ax, ay, az))
            self.init_pending = False
        qw, qx, qy, qz = self._w, self._x, self._y, self._z
        if self._ahrs_compat and gx == 0.0 and gy == 0.0 and gz == 0.0:
            return (qw, qx, qy, qz)
        a2 = ax * ax + ay * ay + az * az
        if a2 > 0.0:
            inv = 1.0 / math.sqrt(a2)
            ax *= inv
            ay *= inv
            az *= inv
            # eq. 5: h = R^T e_z (gravity direction in the sensor), e = a x h
            hx = 2.0 * (qx * qz - qw * qy)
            hy = 2.0 * (qw * qx + qy * qz)
            hz = 1.0 - 2.0 * (qx * qx + qy * qy)
            ex = ay * hz - az * hy
            ey = az * hx - ax * hz
            ez = ax * hy - ay * hx
            ix = self._ix + ex * dt_s
            iy = self._iy + ey * dt_s
            iz = self._iz + ez * dt_s
            self._ix, self._iy, self._iz = ix, iy, iz
            kp, ki = self.k_p, self.k_i
            # eq. 6
            gx += ki * ix + kp * ex
            gy += ki * iy + kp * ey
            gz += ki * iz + kp * ez
        elif not self._ahrs_compat:
            ki = self.k_i
            gx += ki * self._ix
            gy += ki * self._iy
            gz += ki * self._iz
        # eq. 7-8: q += 0.5 q (x) [0, w] dt, normalised
        h = 0.5 * dt_s
        nw = qw + h * (-qx * gx - qy * gy - qz * gz)
        nx = qx + h * (qw * gx + qy * gz - qz * gy)
        ny = qy + h * (qw * gy - qx * gz + qz * gx)
        nz = qz + h * (qw * gz + qx * gy - qy * gx)
        inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        qw, qx, qy, qz = nw * inv, nx * inv, ny * inv, nz * inv
        self._w, self._x, self._y, self._z = qw, qx, qy, qz
        return (qw, qx, qy, qz)

    def from_raw(self, gyro_counts: Sequence[int], accel_counts: Sequence[int],
                 dt: float, *, base: bool = False) -> Quat:
        """``update_imu`` on raw int16 MPU-6050 counts, scaled by the message catalogue.

        ``base`` selects the ``base_*`` scales instead of the ``ee_*`` ones (equal today).
        """
        gs = _BASE_GYRO_SCALE if base else _GYRO_SCALE
        acs = _BASE_ACCEL_SCALE if base else _ACCEL_SCALE
        g0, g1, g2 = gyro_counts
        a0, a1, a2 = accel_counts
        return self.update_imu(
            (gs * g0, gs * g1, gs * g2), (acs * a0, acs * a1, acs * a2), dt
        )


ConfigMethod = Literal["no_twist", "attitudes", "tilts"]


#: the share of the gap to the flight controller's attitude the base filter closes per FC
#: sample (`ConfigEstimator.set_base_attitude`): at PX4's 50 Hz ATTITUDE_QUATERNION a time
#: constant of about 0.4 s, long beside the FC's ~10 ms latency, short beside gyro drift
FC_ATTITUDE_BLEND = 0.05


class ConfigEstimator:
    """Both IMU filters plus the eq. 9-11 configuration (theta, phi) of the arm.

    ``method``:

    * ``"no_twist"`` (default): full quaternions (``kinematics.config_from_attitudes``)
      after rotating the EE filter's free yaw toward the value that makes ``R_B^E``
      twist-free (the joint shafts forbid twist; with ``cardan_segments`` = n the
      small twist of n cardan joints at the last estimate is expected instead,
      ``kinematics.cardan_twist``). The yaw is corrected with rate
      ``yaw_gain`` (1/s) times the constraint's sensitivity squared, so it is
      left to the gyros where the constraint says nothing (arm horizontal and straight);
    * ``"attitudes"``: full quaternions, independent filters (their yaws drift apart);
    * ``"tilts"``: the paper's roll/pitch plane normals (eq. 9-11).

    Both filters start at identity (the paper: both IMUs share one inertial frame in
    the initial placement), or from the first accelerometer samples if
    ``init_from_accel``.
    """

    def __init__(
        self,
        k_p: float = 1.0,
        k_i: float = 0.3,
        *,
        method: ConfigMethod = "no_twist",
        yaw_gain: float = 2.0,
        cardan_segments: int | None = 5,
        init_from_accel: bool = False,
    ) -> None:
        if method not in ("no_twist", "attitudes", "tilts"):
            raise ValueError(f"unknown method {method!r}")
        self.method: ConfigMethod = method
        self.yaw_gain = float(yaw_gain)
        self.cardan_segments = cardan_segments
        self._twist_cache = (0.0, 0.0, 0.0)
        self.ee = MahonyFilter(k_p, k_i, init_from_accel=init_from_accel)
        self.base = MahonyFilter(k_p, k_i, init_from_accel=init_from_accel)
        self.theta = 0.0
        self.phi = 0.0
        #: attitudes taken from an external source (the flight controller) so far
        self.external_base_samples = 0

    def set_base_attitude(self, q_wv: Sequence[float]) -> None:
        """The base attitude ``R_W^V`` from an external source (`aecom-daemon --fc`: the
        flight controller's EKF, ENU/FLU) as the base IMU filter's reference: the first sample
        sets it; every later one pulls the filter's estimate toward it by
        ``FC_ATTITUDE_BLEND`` (a complementary filter: the base IMU's gyro carries the fast
        motion, the FC corrects the slow drift and the yaw). Overwriting the estimate with
        every sample fed the FC's ~10 ms of latency into the configuration (the base's rate
        times the delay, against an EE filter that is current) and made a hovering UAV with
        500 g at 90 deg oscillate at about 1 Hz (results_aerial/, lift500_hover).

        The first sample also turns the EE filter's world frame by the same rotation
        (``q_fc q_base^-1`` on the left), so ``R_V^E`` and the configuration are unchanged by
        the switch: the filters' W (the initial placement's) becomes the FC's ENU."""
        q = quat_normalize(q_wv)
        if not self.external_base_samples:
            turn = kin.quat_mul(q, kin.quat_conj(self.base.q))
            self.ee.q = kin.quat_mul(turn, self.ee.q)
            self.base.q = q
        else:
            qb = self.base.q
            if sum(a * b for a, b in zip(qb, q, strict=True)) < 0.0:
                q = (-q[0], -q[1], -q[2], -q[3])  # the same rotation, on qb's side
            a = FC_ATTITUDE_BLEND
            self.base.q = quat_normalize([(1.0 - a) * x + a * y
                                          for x, y in zip(qb, q, strict=True)])
        self.external_base_samples += 1

    def update_raw(self, ee_gyro: Sequence[int], ee_accel: Sequence[int],
                   base_gyro: Sequence[int], base_accel: Sequence[int],
                   dt: float) -> tuple[float, float]:
        """Feed one telemetry sample (raw counts) to both filters; returns (theta, phi)."""
        self.ee.from_raw(ee_gyro, ee_accel, dt)
        self.base.from_raw(base_gyro, base_accel, dt, base=True)
        return self._config(dt)

    def update(self, ee_gyro: Sequence[float], ee_accel: Sequence[float],
               base_gyro: Sequence[float], base_accel: Sequence[float],
               dt: float) -> tuple[float, float]:
        """As ``update_raw`` with SI samples (rad/s, m/s^2)."""
        self.ee.update_imu(ee_gyro, ee_accel, dt)
        self.base.update_imu(base_gyro, base_accel, dt)
        return self._config(dt)

    def _twist(self, theta: float, phi: float) -> float:
        """Expected cardan twist at (theta, phi), recomputed after a 1 mrad change."""
        n = self.cardan_segments
        if not n:
            return 0.0
        th0, ph0, tw = self._twist_cache
        if abs(theta - th0) + abs(phi - ph0) > 1e-3:
            tw = kin.cardan_twist(theta, phi, n)
            self._twist_cache = (theta, phi, tw)
        return tw

    def _config(self, dt: float) -> tuple[float, float]:
        qb, qe = self.base.q, self.ee.q
        if self.method == "tilts":
            rb, pb = euler_roll_pitch(qb)
            re, pe = euler_roll_pitch(qe)
            th, ph = kin.config_from_tilts(rb, pb, re, pe)
        else:
            if self.method == "no_twist":
                twist = self._twist(self.theta, self.phi)
                psi, sens = kin.no_twist_yaw(qb, qe, twist)
                step = self.yaw_gain * sens * sens * dt
                if step > 1.0:
                    step = 1.0
                if step > 0.0:
                    qe = kin.quat_mul(kin.quat_about_z(step * psi), qe)
                    self.ee.q = qe
            th, ph = kin.config_from_attitudes(qb, qe)
        self.theta, self.phi = th, ph
        return th, ph
