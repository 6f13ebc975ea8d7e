"""Parameters of the flying base: `sim_board/uav_params.toml` -> `UavConfig` (uav, fc, link).

Every key of the TOML is a field here and the other way round; a missing or unknown key, or a
value of the wrong kind or out of range, is a ValueError naming it (the board's CLI turns it
into its one-line error).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

DEFAULT_UAV_PARAMS_PATH = Path(__file__).with_name("uav_params.toml")

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class QuadParams:
    """The quadrotor's body and rotors (`[uav]`)."""

    mass_kg: float
    inertia_kg_m2: Vec3
    rotor_arm_m: float
    thrust_coeff_n_s2: float
    drag_coeff_nm_s2: float
    rotor_speed_max_rad_s: float
    rotor_speed_min_rad_s: float
    rotor_time_constant_s: float
    arm_update_period_s: float
    base_feed_period_s: float
    start_height_m: float

    @property
    def thrust_max_n(self) -> float:
        """Largest thrust of one rotor."""
        return self.thrust_coeff_n_s2 * self.rotor_speed_max_rad_s ** 2

    @property
    def thrust_min_n(self) -> float:
        """Idle thrust of one rotor."""
        return self.thrust_coeff_n_s2 * self.rotor_speed_min_rad_s ** 2


@dataclass(frozen=True)
class FcGains:
    """The flight controller's gains (`[fc]`), per unit mass / inertia."""

    rate_hz: float
    k_p_per_s2: Vec3
    k_v_per_s: Vec3
    k_i_per_s3: Vec3
    i_limit_m_s2: float
    k_r_per_s2: Vec3
    k_w_per_s: Vec3
    k_ir_per_s3: Vec3
    ir_limit_rad_s2: float
    arm_feedforward: float
    max_tilt_rad: float
    offboard_timeout_s: float


@dataclass(frozen=True)
class LinkParams:
    """The simulated FC's MAVLink streams (`[link]`)."""

    system_id: int
    component_id: int
    heartbeat_hz: float
    attitude_quaternion_hz: float
    local_position_ned_hz: float
    highres_imu_hz: float
    timesync_hz: float
    latency_s: float
    position_noise_m: float
    velocity_noise_m_s: float
    attitude_noise_rad: float
    gyro_noise_rad_s: float
    accel_noise_m_s2: float


@dataclass(frozen=True)
class UavConfig:
    """The whole file."""

    uav: QuadParams
    fc: FcGains
    link: LinkParams


#: field -> (lo, hi) accepted; vectors are checked per component
_RANGES: dict[str, tuple[float, float]] = {
    "mass_kg": (0.05, 50.0), "inertia_kg_m2": (1e-5, 10.0), "rotor_arm_m": (0.02, 2.0),
    "thrust_coeff_n_s2": (1e-9, 1e-2), "drag_coeff_nm_s2": (0.0, 1e-3),
    "rotor_speed_max_rad_s": (1.0, 1e5), "rotor_speed_min_rad_s": (0.0, 1e5),
    "rotor_time_constant_s": (1e-4, 1.0), "arm_update_period_s": (1e-4, 0.1),
    "base_feed_period_s": (1e-5, 0.1),
    "start_height_m": (-1e4, 1e4),
    "rate_hz": (1.0, 10000.0), "k_p_per_s2": (0.0, 1e4), "k_v_per_s": (0.0, 1e3),
    "k_i_per_s3": (0.0, 1e4), "i_limit_m_s2": (0.0, 100.0), "k_r_per_s2": (0.0, 1e5),
    "k_w_per_s": (0.0, 1e4), "k_ir_per_s3": (0.0, 1e5), "ir_limit_rad_s2": (0.0, 1e4),
    "arm_feedforward": (0.0, 2.0), "max_tilt_rad": (0.01, 1.5),
    "offboard_timeout_s": (0.01, 3600.0),
    "system_id": (1, 255), "component_id": (1, 255), "heartbeat_hz": (0.1, 100.0),
    "attitude_quaternion_hz": (0.1, 1000.0), "local_position_ned_hz": (0.1, 1000.0),
    "highres_imu_hz": (0.1, 1000.0), "timesync_hz": (0.0, 100.0), "latency_s": (0.0, 1.0),
    "position_noise_m": (0.0, 1.0), "velocity_noise_m_s": (0.0, 1.0),
    "attitude_noise_rad": (0.0, 0.5), "gyro_noise_rad_s": (0.0, 1.0),
    "accel_noise_m_s2": (0.0, 10.0),
}


def _value(section: str, name: str, raw: Any, typ: Any) -> Any:
    lo, hi = _RANGES[name]
    where = f"[{section}] {name}"

    def num(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            raise ValueError(f"{where}: {x!r} is not a finite number")
        if not lo <= x <= hi:
            raise ValueError(f"{where}: {x!r} is outside {lo:g}..{hi:g}")
        return float(x)

    if typ in ("Vec3", Vec3):
        if not isinstance(raw, list) or len(raw) != 3:
            raise ValueError(f"{where}: needs 3 numbers")
        a, b, c = (num(x) for x in raw)
        return (a, b, c)
    if typ in ("int", int):
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ValueError(f"{where}: {raw!r} is not an integer")
        num(raw)
        return int(raw)
    return num(raw)


def _section(cls: type[Any], name: str, table: Any) -> Any:
    if not isinstance(table, dict):
        raise ValueError(f"[{name}] is missing")
    known = {f.name: f.type for f in fields(cls)}
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ValueError(f"[{name}] {unknown[0]}: unknown key")
    missing = sorted(set(known) - set(table))
    if missing:
        raise ValueError(f"[{name}] {missing[0]}: missing")
    return cls(**{k: _value(name, k, table[k], t) for k, t in known.items()})


def load_uav_config(path: Path | str | None = None) -> UavConfig:
    """Reads and checks a UAV parameter file (default: the shipped one)."""
    p = Path(path) if path is not None else DEFAULT_UAV_PARAMS_PATH
    try:
        with p.open("rb") as fh:
            raw = tomllib.load(fh)
    except OSError as e:
        raise ValueError(f"{p}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{p}: {e}") from None
    extra = sorted(set(raw) - {"uav", "fc", "link"})
    if extra:
        raise ValueError(f"{p}: unknown section [{extra[0]}]")
    try:
        cfg = UavConfig(_section(QuadParams, "uav", raw.get("uav")),
                        _section(FcGains, "fc", raw.get("fc")),
                        _section(LinkParams, "link", raw.get("link")))
    except ValueError as e:
        raise ValueError(f"{p}: {e}") from None
    if cfg.uav.rotor_speed_min_rad_s >= cfg.uav.rotor_speed_max_rad_s:
        raise ValueError(f"{p}: [uav] rotor_speed_min_rad_s must be below the maximum")
    return cfg
