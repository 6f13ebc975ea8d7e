"""Sensor models: torque sensors on a 12-bit ADC and MPU-6050-class IMUs (eq. 4).

All randomness comes from ``numpy.random.Generator`` streams handed in by the
plant (one stream per sensor, so reading one sensor never changes the noise of
another). Normals are drawn in blocks and consumed one by one, which keeps a
reading at a few microseconds while staying bit-for-bit reproducible.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim_board.plant_params import PlantParams

STANDARD_GRAVITY_M_S2 = 9.80665
INT16_MIN = -32768
INT16_MAX = 32767
ADC_MAX_COUNTS = 4095


class NormalStream:
    """Standard-normal samples from a Generator, drawn in blocks."""

    def __init__(self, rng: np.random.Generator, block: int = 4096) -> None:
        self._rng = rng
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def take(self) -> float:
        """Next N(0, 1) sample."""
        i = self._i
        if i >= len(self._buf):
            self._buf = self._rng.standard_normal(self._block).tolist()
            i = 0
        self._i = i + 1
        return self._buf[i]

    def take_n(self, k: int) -> list[float]:
        """Next ``k`` N(0, 1) samples (the same sequence as ``k`` calls of ``take``)."""
        i = self._i
        j = i + k
        if j > len(self._buf):
            rest = self._buf[i:]
            self._buf = self._rng.standard_normal(self._block).tolist()
            self._i = k - len(rest)
            return rest + self._buf[: self._i]
        self._i = j
        return self._buf[i:j]


class TorqueAdc:
    """Torque sensor + 12-bit ADC: counts = zero + k * (gain * tau + offset + noise).

    Tendons only pull, so zero torque sits near the bottom of the scale
    (``zero_counts``) with room for negative offsets; the result is rounded and
    clipped to 0..4095 like a saturating ADC.
    """

    def __init__(
        self,
        zero_counts: float,
        counts_per_nm: float,
        offset_nm: tuple[float, ...],
        gain: tuple[float, ...],
        noise_nm: float,
        noise: NormalStream,
    ) -> None:
        self.zero_counts = zero_counts
        self.counts_per_nm = counts_per_nm
        self.offset_nm = list(offset_nm)
        self.gain = list(gain)
        self.noise_nm = noise_nm
        self._noise = noise
        k = counts_per_nm
        self._a = [k * g for g in self.gain]
        self._b = [zero_counts + 0.5 + k * o for o in self.offset_nm]
        self._c = k

    def measure_nm(self, torque_nm: list[float]) -> list[float]:
        """Sensor output in N*m before the ADC (gain, offset and noise applied)."""
        noise = self._noise.take_n(len(torque_nm))
        sigma = self.noise_nm
        gain, off = self.gain, self.offset_nm
        return [gain[i] * torque_nm[i] + off[i] + sigma * noise[i] for i in range(len(noise))]

    def read(self, torque_nm: list[float], scale: float = 1.0) -> NDArray[np.int64]:
        """12-bit counts for the true torques ``scale * torque_nm`` as an int64 array."""
        return np.array(self.read_counts(torque_nm, scale), dtype=np.int64)

    def read_counts(self, torque_nm: list[float], scale: float = 1.0) -> list[int]:
        """12-bit counts for the true torques ``scale * torque_nm`` (round to nearest, clip).

        Same arithmetic as ``measure_nm`` followed by the ADC, folded into one pass.
        """
        w = self._noise.take_n(4)
        a0, a1, a2, a3 = self._a
        b0, b1, b2, b3 = self._b
        c = self._c * self.noise_nm
        t = [scale * x for x in torque_nm]
        out = [
            math.floor(b0 + a0 * t[0] + c * w[0]),
            math.floor(b1 + a1 * t[1] + c * w[1]),
            math.floor(b2 + a2 * t[2] + c * w[2]),
            math.floor(b3 + a3 * t[3] + c * w[3]),
        ]
        return [0 if x < 0 else (ADC_MAX_COUNTS if x > ADC_MAX_COUNTS else x) for x in out]


class ImuModel:
    """eq. 4: w_m = w + b_g + mu_g, a_m = R^T(a - g) + b_a + mu_a, then int16 like an MPU-6050.

    The biases follow a random walk advanced by the time elapsed since the last
    reading. Raw counts: accel ``lsb_per_g`` per 9.80665 m/s^2, gyro ``lsb_per_dps``
    per deg/s, both clipped to the int16 range.
    """

    def __init__(
        self,
        accel_bias_m_s2: tuple[float, float, float],
        gyro_bias_rad_s: tuple[float, float, float],
        accel_noise_m_s2: float,
        gyro_noise_rad_s: float,
        accel_bias_rw: float,
        gyro_bias_rw: float,
        accel_lsb_per_g: float,
        gyro_lsb_per_dps: float,
        noise: NormalStream,
    ) -> None:
        self.accel_bias = list(accel_bias_m_s2)
        self.gyro_bias = list(gyro_bias_rad_s)
        self.accel_noise = accel_noise_m_s2
        self.gyro_noise = gyro_noise_rad_s
        self.accel_rw = accel_bias_rw
        self.gyro_rw = gyro_bias_rw
        self.accel_scale = accel_lsb_per_g / STANDARD_GRAVITY_M_S2
        self.gyro_scale = gyro_lsb_per_dps * 180.0 / math.pi
        self._noise = noise
        self._last_t: float | None = None

    def _advance_bias(self, t_s: float) -> None:
        """Random-walk step of the biases, taken once >= 1 ms of time has elapsed."""
        last = self._last_t
        if last is None:
            self._last_t = t_s
            return
        dt = t_s - last
        if dt < 1e-3:
            return
        self._last_t = t_s
        w = self._noise.take_n(6)
        sa = self.accel_rw * math.sqrt(dt)
        sg = self.gyro_rw * math.sqrt(dt)
        ab, gb = self.accel_bias, self.gyro_bias
        ab[0] += sa * w[0]
        ab[1] += sa * w[1]
        ab[2] += sa * w[2]
        gb[0] += sg * w[3]
        gb[1] += sg * w[4]
        gb[2] += sg * w[5]

    def measure(
        self, t_s: float, specific_force_m_s2: list[float], rate_rad_s: list[float]
    ) -> tuple[list[float], list[float]]:
        """Measured (accel m/s^2, gyro rad/s) in SI, before quantisation."""
        self._advance_bias(t_s)
        w = self._noise.take_n(6)
        sa, sg = self.accel_noise, self.gyro_noise
        ab, gb = self.accel_bias, self.gyro_bias
        f, r = specific_force_m_s2, rate_rad_s
        acc = [f[0] + ab[0] + sa * w[0], f[1] + ab[1] + sa * w[1], f[2] + ab[2] + sa * w[2]]
        gyr = [r[0] + gb[0] + sg * w[3], r[1] + gb[1] + sg * w[4], r[2] + gb[2] + sg * w[5]]
        return acc, gyr

    def read(
        self, t_s: float, specific_force_m_s2: list[float], rate_rad_s: list[float]
    ) -> tuple[NDArray[np.int16], NDArray[np.int16]]:
        """Raw int16 (accel, gyro) registers as two int16 arrays."""
        out = np.array(self.read_raw(t_s, specific_force_m_s2, rate_rad_s), dtype=np.int16)
        return out[:3], out[3:]

    def read_raw(
        self, t_s: float, specific_force_m_s2: list[float], rate_rad_s: list[float]
    ) -> list[int]:
        """[ax, ay, az, gx, gy, gz] registers: round to nearest, saturate at the int16 range.

        The same arithmetic as ``measure`` followed by the quantiser, in one pass.
        """
        self._advance_bias(t_s)
        w = self._noise.take_n(6)
        sa, sg = self.accel_noise, self.gyro_noise
        ka, kg = self.accel_scale, self.gyro_scale
        ab, gb = self.accel_bias, self.gyro_bias
        f, r = specific_force_m_s2, rate_rad_s
        fl = math.floor
        raw = [
            fl(ka * (f[0] + ab[0] + sa * w[0]) + 0.5),
            fl(ka * (f[1] + ab[1] + sa * w[1]) + 0.5),
            fl(ka * (f[2] + ab[2] + sa * w[2]) + 0.5),
            fl(kg * (r[0] + gb[0] + sg * w[3]) + 0.5),
            fl(kg * (r[1] + gb[1] + sg * w[4]) + 0.5),
            fl(kg * (r[2] + gb[2] + sg * w[5]) + 0.5),
        ]
        return [INT16_MIN if c < INT16_MIN else (INT16_MAX if c > INT16_MAX else c) for c in raw]


def make_sensors(p: PlantParams, seed: int) -> tuple[TorqueAdc, ImuModel, ImuModel]:
    """The torque ADC and the EE and base IMUs of a plant, each on its own stream spawned
    from ``SeedSequence(seed)`` (reading one never changes another's noise)."""
    s_torque, s_ee, s_base = np.random.SeedSequence(seed).spawn(3)
    adc = TorqueAdc(p.torque_adc_zero_counts, p.torque_adc_counts_per_nm,
                    p.torque_sensor_offset_nm, p.torque_sensor_gain, p.torque_sensor_noise_nm,
                    NormalStream(np.random.default_rng(s_torque)))

    def imu(accel_bias: tuple[float, float, float], gyro_bias: tuple[float, float, float],
            seq: np.random.SeedSequence) -> ImuModel:
        return ImuModel(accel_bias, gyro_bias, p.imu_accel_noise_m_s2, p.imu_gyro_noise_rad_s,
                        p.imu_accel_bias_rw_m_s2_sqrt_s, p.imu_gyro_bias_rw_rad_s_sqrt_s,
                        p.imu_accel_lsb_per_g, p.imu_gyro_lsb_per_dps,
                        NormalStream(np.random.default_rng(seq)))

    return (adc, imu(p.imu_ee_accel_bias_m_s2, p.imu_ee_gyro_bias_rad_s, s_ee),
            imu(p.imu_base_accel_bias_m_s2, p.imu_base_gyro_bias_rad_s, s_base))
