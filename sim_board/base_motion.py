"""Motion of the UAV (the arm's base): ``BaseState`` per step, ``BaseMotion`` profiles.

Attitudes are ZYX Euler angles (yaw psi about z_W, then pitch theta about y, then
roll phi about x) of the FLU body frame V in the ENU world W; the state handed to
the plant carries the quaternion [w, x, y, z] of R_W^V, the body rates and body
angular acceleration in V, and the linear acceleration of the V origin in W.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class BaseState:
    """UAV state at one instant (defaults: level hover at the origin)."""

    quat_wv_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    omega_v_rad_s: Vec3 = (0.0, 0.0, 0.0)
    omega_dot_v_rad_s2: Vec3 = (0.0, 0.0, 0.0)
    accel_w_m_s2: Vec3 = (0.0, 0.0, 0.0)
    pos_w_m: Vec3 = (0.0, 0.0, 0.0)


def euler_zyx_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion [w, x, y, z] of Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_rates_to_body(
    angles: Sequence[float], rates: Sequence[float]
) -> Vec3:
    """Body angular velocity (in V) from ZYX Euler angles and their time derivatives."""
    roll, pitch, _ = angles
    droll, dpitch, dyaw = rates
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    return (
        droll - dyaw * sp,
        dpitch * cr + dyaw * cp * sr,
        -dpitch * sr + dyaw * cp * cr,
    )


AttitudeFn = Callable[[float], tuple[float, float, float]]
PositionFn = Callable[[float], tuple[float, float, float]]
# (t) -> (values, first derivatives, second derivatives), each a 3-tuple
Profile = Callable[[float], tuple[Vec3, Vec3, Vec3]]


def _differentiated(fn: AttitudeFn, eps: float) -> Profile:
    """Value, rate and acceleration of a plain function by central differences."""

    def prof(t: float) -> tuple[Vec3, Vec3, Vec3]:
        a0, ap, am = fn(t), fn(t + eps), fn(t - eps)
        d1 = tuple((ap[i] - am[i]) / (2.0 * eps) for i in range(3))
        d2 = tuple((ap[i] - 2.0 * a0[i] + am[i]) / (eps * eps) for i in range(3))
        return (a0[0], a0[1], a0[2]), (d1[0], d1[1], d1[2]), (d2[0], d2[1], d2[2])

    return prof


def _zero_profile(value: Vec3) -> Profile:
    zero: Vec3 = (0.0, 0.0, 0.0)
    return lambda t: (value, zero, zero)


class BaseMotion:
    """A UAV attitude (and position) profile; ``state(t)`` returns the ``BaseState``.

    Built from functions of time (rates and accelerations by central differences of
    step ``eps_s``) or, in the factories, from analytic profiles. Body rates and
    accelerations follow from the ZYX Euler angles and their first two derivatives.
    """

    def __init__(
        self,
        attitude_fn: AttitudeFn | None = None,
        position_fn: PositionFn | None = None,
        eps_s: float = 1e-3,
        *,
        attitude_profile: Profile | None = None,
        position_profile: Profile | None = None,
    ) -> None:
        if attitude_profile is None:
            if attitude_fn is None:
                raise ValueError("give attitude_fn or attitude_profile")
            attitude_profile = _differentiated(attitude_fn, eps_s)
        if position_profile is None:
            position_profile = (
                _zero_profile((0.0, 0.0, 0.0)) if position_fn is None
                else _differentiated(position_fn, eps_s)
            )
        self._att = attitude_profile
        self._pos = position_profile

    def state(self, t_s: float) -> BaseState:
        """Base state at time ``t_s``."""
        (roll, pitch, yaw), (dr, dp, dy), (ddr, ddp, ddy) = self._att(t_s)
        pos, _, acc = self._pos(t_s)
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        w = (dr - dy * sp, dp * cr + dy * cp * sr, -dp * sr + dy * cp * cr)
        wdot = (
            ddr - ddy * sp - dy * dp * cp,
            ddp * cr - dp * dr * sr + ddy * cp * sr - dy * dp * sp * sr + dy * dr * cp * cr,
            -ddp * sr - dp * dr * cr + ddy * cp * cr - dy * dp * sp * cr - dy * dr * cp * sr,
        )
        return BaseState(
            quat_wv_wxyz=euler_zyx_to_quat(roll, pitch, yaw),
            omega_v_rad_s=w,
            omega_dot_v_rad_s2=wdot,
            accel_w_m_s2=acc,
            pos_w_m=pos,
        )

    # ------------------------------------------------------------------ factories
    @classmethod
    def level(cls, height_m: float = 0.0) -> BaseMotion:
        """Perfectly level, still hover."""
        return cls(attitude_profile=_zero_profile((0.0, 0.0, 0.0)),
                   position_profile=_zero_profile((0.0, 0.0, height_m)))

    @classmethod
    def hover(
        cls,
        seed: int,
        sway_amplitude_rad: float = 0.02,
        sway_frequency_hz: float = 0.3,
        position_amplitude_m: float = 0.02,
        height_m: float = 1.0,
        n_components: int = 3,
    ) -> BaseMotion:
        """Level hover with a small random sway: sums of sinusoids with random phases.

        Each of roll, pitch, x, y, z is a sum of ``n_components`` sines with
        frequencies drawn in [0.5, 1.5] * ``sway_frequency_hz`` (the UAV position
        loop's typical bandwidth), so rates and accelerations are smooth (analytic).
        """
        rng = np.random.default_rng(seed)
        freq = rng.uniform(0.5, 1.5, size=(5, n_components)) * sway_frequency_hz
        phase = rng.uniform(0.0, 2.0 * math.pi, size=(5, n_components))
        scale = 1.0 / math.sqrt(n_components)
        comps = [
            list(zip(w_row, ph_row, strict=True))
            for w_row, ph_row in zip((2.0 * math.pi * freq).tolist(), phase.tolist(), strict=True)
        ]
        amp = [sway_amplitude_rad * scale] * 2 + [position_amplitude_m * scale] * 2 + [
            0.5 * position_amplitude_m * scale]

        def chan(j: int, t: float) -> tuple[float, float, float]:
            v = d = dd = 0.0
            for w, ph in comps[j]:
                s, c = math.sin(w * t + ph), math.cos(w * t + ph)
                v += s
                d += w * c
                dd -= w * w * s
            a = amp[j]
            return a * v, a * d, a * dd

        def att(t: float) -> tuple[Vec3, Vec3, Vec3]:
            r, p = chan(0, t), chan(1, t)
            return (r[0], p[0], 0.0), (r[1], p[1], 0.0), (r[2], p[2], 0.0)

        def pos(t: float) -> tuple[Vec3, Vec3, Vec3]:
            x, y, z = chan(2, t), chan(3, t), chan(4, t)
            return (x[0], y[0], height_m + z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2])

        return cls(attitude_profile=att, position_profile=pos)

    @classmethod
    def scripted(
        cls,
        times_s: Sequence[float],
        roll_pitch_yaw_rad: Sequence[Sequence[float]],
        height_m: float = 0.0,
    ) -> BaseMotion:
        """Attitude through the given knots, smoothstep-blended (zero rate at each knot).

        Before the first knot and after the last the attitude is held.
        """
        ts = [float(t) for t in times_s]
        knots = [tuple(float(a) for a in k) for k in roll_pitch_yaw_rad]
        if len(ts) != len(knots) or len(ts) < 1:
            raise ValueError("times_s and roll_pitch_yaw_rad must have the same, nonzero length")
        if any(len(k) != 3 for k in knots):
            raise ValueError("each knot must be (roll, pitch, yaw)")
        if any(b <= a for a, b in itertools.pairwise(ts)):
            raise ValueError("times_s must be strictly increasing")
        zero: Vec3 = (0.0, 0.0, 0.0)

        def att(t: float) -> tuple[Vec3, Vec3, Vec3]:
            if t <= ts[0]:
                k = knots[0]
                return (k[0], k[1], k[2]), zero, zero
            for j in range(1, len(ts)):
                if t < ts[j]:
                    span = ts[j] - ts[j - 1]
                    u = (t - ts[j - 1]) / span
                    s = u * u * (3.0 - 2.0 * u)
                    ds = 6.0 * u * (1.0 - u) / span
                    dds = (6.0 - 12.0 * u) / (span * span)
                    a, b = knots[j - 1], knots[j]
                    dk = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
                    return (
                        (a[0] + s * dk[0], a[1] + s * dk[1], a[2] + s * dk[2]),
                        (ds * dk[0], ds * dk[1], ds * dk[2]),
                        (dds * dk[0], dds * dk[1], dds * dk[2]),
                    )
            k = knots[-1]
            return (k[0], k[1], k[2]), zero, zero

        return cls(attitude_profile=att, position_profile=_zero_profile((0.0, 0.0, height_m)))


class PushDisturbance:
    """A person pushing the arm (paper Sec. V-A): a smooth random force for ``duration_s``.

    ``force_at(t)`` returns the force in W (N) to hand to ``ArmPlant.set_disturbance``;
    zero outside [start_s, start_s + duration_s], with 1 s ramps at both ends.
    """

    def __init__(
        self,
        seed: int,
        start_s: float = 0.0,
        duration_s: float = 30.0,
        amplitude_n: float = 1.5,
        frequency_hz: float = 0.4,
        n_components: int = 4,
    ) -> None:
        rng = np.random.default_rng(seed)
        self._w = (2.0 * math.pi * frequency_hz * rng.uniform(0.3, 1.7, (3, n_components))).tolist()
        self._ph = rng.uniform(0.0, 2.0 * math.pi, (3, n_components)).tolist()
        self._amp = amplitude_n / math.sqrt(n_components)
        self.start_s = start_s
        self.duration_s = duration_s

    def force_at(self, t_s: float) -> tuple[float, float, float]:
        """Push force (W frame, N) at time ``t_s``."""
        u = t_s - self.start_s
        if u <= 0.0 or u >= self.duration_s:
            return (0.0, 0.0, 0.0)
        env = min(1.0, u, self.duration_s - u)
        out = [
            env * self._amp * sum(
                math.sin(w * t_s + p) for w, p in zip(self._w[j], self._ph[j], strict=True)
            )
            for j in range(3)
        ]
        return (out[0], out[1], out[2])
