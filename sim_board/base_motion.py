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


class BaseMotion:
    """A UAV attitude (and position) profile; ``state(t)`` returns the ``BaseState``.

    Rates and accelerations come from central differences of the profile (step
    ``eps_s``), so any smooth function can be used.
    """

    def __init__(
        self,
        attitude_fn: AttitudeFn,
        position_fn: PositionFn | None = None,
        eps_s: float = 1e-4,
    ) -> None:
        self._att = attitude_fn
        self._pos = position_fn
        self._eps = eps_s

    def _omega(self, t: float) -> Vec3:
        e = self._eps
        a0 = self._att(t)
        ap = self._att(t + e)
        am = self._att(t - e)
        rates = [(ap[i] - am[i]) / (2.0 * e) for i in range(3)]
        return euler_rates_to_body(a0, rates)

    def state(self, t_s: float) -> BaseState:
        """Base state at time ``t_s``."""
        e = self._eps
        roll, pitch, yaw = self._att(t_s)
        w0 = self._omega(t_s)
        wp = self._omega(t_s + e)
        wm = self._omega(t_s - e)
        wdot = tuple((wp[i] - wm[i]) / (2.0 * e) for i in range(3))
        if self._pos is None:
            pos: Vec3 = (0.0, 0.0, 0.0)
            acc: Vec3 = (0.0, 0.0, 0.0)
        else:
            p0 = self._pos(t_s)
            pp = self._pos(t_s + 10 * e)
            pm = self._pos(t_s - 10 * e)
            pos = (p0[0], p0[1], p0[2])
            acc = (
                (pp[0] - 2 * p0[0] + pm[0]) / (10 * e) ** 2,
                (pp[1] - 2 * p0[1] + pm[1]) / (10 * e) ** 2,
                (pp[2] - 2 * p0[2] + pm[2]) / (10 * e) ** 2,
            )
        return BaseState(
            quat_wv_wxyz=euler_zyx_to_quat(roll, pitch, yaw),
            omega_v_rad_s=w0,
            omega_dot_v_rad_s2=(wdot[0], wdot[1], wdot[2]),
            accel_w_m_s2=acc,
            pos_w_m=pos,
        )

    # ------------------------------------------------------------------ factories
    @classmethod
    def level(cls, height_m: float = 0.0) -> BaseMotion:
        """Perfectly level, still hover."""
        return cls(lambda t: (0.0, 0.0, 0.0), lambda t: (0.0, 0.0, height_m))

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
        loop's typical bandwidth), so rates and accelerations are smooth.
        """
        rng = np.random.default_rng(seed)
        freq = rng.uniform(0.5, 1.5, size=(5, n_components)) * sway_frequency_hz
        phase = rng.uniform(0.0, 2.0 * math.pi, size=(5, n_components))
        scale = 1.0 / math.sqrt(n_components)
        w_list = (2.0 * math.pi * freq).tolist()
        ph_list = phase.tolist()

        def chan(j: int, t: float) -> float:
            return scale * sum(
                math.sin(w * t + ph) for w, ph in zip(w_list[j], ph_list[j], strict=True)
            )

        def att(t: float) -> tuple[float, float, float]:
            return (sway_amplitude_rad * chan(0, t), sway_amplitude_rad * chan(1, t), 0.0)

        def pos(t: float) -> tuple[float, float, float]:
            a = position_amplitude_m
            return (a * chan(2, t), a * chan(3, t), height_m + 0.5 * a * chan(4, t))

        return cls(att, pos)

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

        def att(t: float) -> tuple[float, float, float]:
            if t <= ts[0]:
                k = knots[0]
                return (k[0], k[1], k[2])
            for j in range(1, len(ts)):
                if t < ts[j]:
                    u = (t - ts[j - 1]) / (ts[j] - ts[j - 1])
                    s = u * u * (3.0 - 2.0 * u)
                    a, b = knots[j - 1], knots[j]
                    return (
                        a[0] + s * (b[0] - a[0]),
                        a[1] + s * (b[1] - a[1]),
                        a[2] + s * (b[2] - a[2]),
                    )
            k = knots[-1]
            return (k[0], k[1], k[2])

        return cls(att, lambda t: (0.0, 0.0, height_m))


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
