"""Targets for the outer loop as functions of time: hold, swings, point to point.

A target is a configuration (theta, phi) of the EE: bending angle and direction (eq. 11).
Swings are given as EE pitch (bending toward +-x_B, tendons T1/T3) and roll (toward +-y_B,
T2/T4), converted with theta = hypot(pitch, roll), phi = atan2(roll, pitch), exact on each
axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def config_from_pitch_roll(pitch_rad: float, roll_rad: float) -> tuple[float, float]:
    """EE pitch (toward +x_B) and roll (toward +y_B) to (theta, phi)."""
    theta = math.hypot(pitch_rad, roll_rad)
    return theta, (math.atan2(roll_rad, pitch_rad) if theta > 0.0 else 0.0)


class Target:
    """Desired configuration at time t (seconds since the target was set)."""

    duration_s: float = math.inf

    def at(self, t_s: float) -> tuple[float, float]:
        raise NotImplementedError


@dataclass
class Hold(Target):
    theta_rad: float = 0.0
    phi_rad: float = 0.0

    def at(self, t_s: float) -> tuple[float, float]:
        return self.theta_rad, self.phi_rad


@dataclass
class Swing(Target):
    """Single-axis swing: angle(t) = A sin(w t) with peak rate A w = rate (Fig. 10, 12)."""

    axis: str = "pitch"
    amplitude_rad: float = math.radians(90)
    rate_rad_s: float = 0.52
    cycles: float = 1.0

    def __post_init__(self) -> None:
        if self.axis not in ("pitch", "roll"):
            raise ValueError("swing axis must be 'pitch' or 'roll'")
        if self.amplitude_rad <= 0 or self.rate_rad_s <= 0:
            raise ValueError("swing amplitude and rate must be > 0")
        self.omega = self.rate_rad_s / self.amplitude_rad
        self.duration_s = self.cycles * 2 * math.pi / self.omega

    def angle(self, t_s: float) -> float:
        return self.amplitude_rad * math.sin(self.omega * min(t_s, self.duration_s))

    def at(self, t_s: float) -> tuple[float, float]:
        a = self.angle(t_s)
        return config_from_pitch_roll(a, 0.0) if self.axis == "pitch" else \
            config_from_pitch_roll(0.0, a)


@dataclass
class DualSwing(Target):
    """Dual-axis swing: pitch = A sin(w t), roll = A sin(w t + phase) (phase pi/2: a cone of
    half-angle A once established), with peak rate A w = rate."""

    amplitude_rad: float = math.radians(50)
    rate_rad_s: float = 0.52
    cycles: float = 1.0
    phase_rad: float = math.pi / 2

    def __post_init__(self) -> None:
        if self.amplitude_rad <= 0 or self.rate_rad_s <= 0:
            raise ValueError("swing amplitude and rate must be > 0")
        self.omega = self.rate_rad_s / self.amplitude_rad
        self.duration_s = self.cycles * 2 * math.pi / self.omega

    def pitch_roll(self, t_s: float) -> tuple[float, float]:
        t = min(t_s, self.duration_s)
        ramp = min(1.0, t * self.omega / (math.pi / 2))  # grow into the cone over 1/4 cycle
        return (self.amplitude_rad * math.sin(self.omega * t),
                ramp * self.amplitude_rad * math.sin(self.omega * t + self.phase_rad))

    def at(self, t_s: float) -> tuple[float, float]:
        return config_from_pitch_roll(*self.pitch_roll(t_s))


@dataclass
class PointToPoint(Target):
    """From one configuration to another along a minimum-jerk profile, in the base-plane
    plane of theta * [cos phi, sin phi] (so the path never jumps through phi)."""

    start: tuple[float, float] = (0.0, 0.0)
    goal: tuple[float, float] = (0.0, 0.0)
    move_s: float = 2.0

    def __post_init__(self) -> None:
        if self.move_s <= 0:
            raise ValueError("move_s must be > 0")
        self.duration_s = self.move_s

    def at(self, t_s: float) -> tuple[float, float]:
        s = min(1.0, max(0.0, t_s / self.move_s))
        s = s * s * s * (10 - 15 * s + 6 * s * s)
        (t0, p0), (t1, p1) = self.start, self.goal
        x = (1 - s) * t0 * math.cos(p0) + s * t1 * math.cos(p1)
        y = (1 - s) * t0 * math.sin(p0) + s * t1 * math.sin(p1)
        theta = math.hypot(x, y)
        return theta, (math.atan2(y, x) if theta > 1e-12 else p1)
