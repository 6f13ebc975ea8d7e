"""True parameters of the emulated arm, loaded from ``plant_params.toml``.

One frozen dataclass, one file. The TOML sections are only for reading; every key
is unique and maps onto one field. Unknown, missing or ill-typed keys raise a
``ValueError`` that names the key (and the closest valid one).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DEFAULT_PARAMS_PATH = Path(__file__).with_name("plant_params.toml")

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]


@dataclass(frozen=True)
class PlantParams:
    """Physical, sensor and integrator parameters of the simulated board (SI units)."""

    # geometry
    n_segments: int
    segment_length_m: float
    disk_radius_m: float
    joint_gap_m: float
    d_base_m: float
    payload_com_offset_m: float
    # mass
    arm_mass_kg: float
    payload_kg: float
    payload_max_kg: float
    gravity_m_s2: float
    # joints
    joint_stiffness_nm_per_rad: float
    joint_damping_nms_per_rad: float
    joint_limit_rad: float
    joint_limit_stiffness_nm_per_rad: float
    # tendons
    tendon_stiffness_n_per_m: float
    tendon_damping_ns_per_m: float
    tendon_initial_stretch_m: Vec4
    friction_coefficient: float
    base_routing_wrap_rad: float
    tendon_route_model: int
    tendon_proximal_fraction: float
    tendon_breakaway_n: float
    creep_primary_m_per_n: float
    creep_primary_time_s: float
    creep_secondary_strain_rate_per_s: float
    creep_reference_tension_n: float
    creep_secondary_exponent: float
    spool_layer_growth_m_per_rad: float
    spool_slip_per_n: float
    # motors
    pulley_radius_m: float
    motor_stall_torque_nm: float
    motor_no_load_speed_rad_s: float
    motor_time_constant_s: float
    encoder_counts_per_rev: int
    # torque sensor
    torque_adc_zero_counts: float
    torque_adc_counts_per_nm: float
    torque_sensor_offset_nm: Vec4
    torque_sensor_gain: Vec4
    torque_sensor_noise_nm: float
    # imu
    imu_accel_lsb_per_g: float
    imu_gyro_lsb_per_dps: float
    imu_accel_noise_m_s2: float
    imu_gyro_noise_rad_s: float
    imu_accel_bias_rw_m_s2_sqrt_s: float
    imu_gyro_bias_rw_rad_s_sqrt_s: float
    imu_ee_accel_bias_m_s2: Vec3
    imu_ee_gyro_bias_rad_s: Vec3
    imu_base_accel_bias_m_s2: Vec3
    imu_base_gyro_bias_rad_s: Vec3
    # integrator
    max_substep_s: float
    integrator_theta: float
    relinearize_threshold_rad: float
    relinearize_max_interval_s: float

    @property
    def arm_length_m(self) -> float:
        """Straight backbone length l (eq. 3)."""
        return self.n_segments * self.segment_length_m

    @property
    def stall_tension_n(self) -> float:
        """Tension at which the motor stalls: stall torque / pulley radius."""
        return self.motor_stall_torque_nm / self.pulley_radius_m

    def replace(self, **overrides: Any) -> PlantParams:
        """Copy with some fields changed (validated like ``load_plant_params``)."""
        data = dataclasses.asdict(self)
        for key, value in overrides.items():
            _check_key(key)
            data[key] = value
        return _build(data, "overrides")


_FIELDS: dict[str, dataclasses.Field[Any]] = {f.name: f for f in dataclasses.fields(PlantParams)}
_VECTOR_LEN = {"Vec3": 3, "Vec4": 4}


def _check_key(key: str) -> None:
    if key not in _FIELDS:
        close = difflib.get_close_matches(key, list(_FIELDS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"unknown plant parameter {key!r}{hint}")


def _coerce(key: str, value: Any, source: str) -> Any:
    kind = str(_FIELDS[key].type)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"plant parameter {key!r} from {source} must be an int, got {value!r}")
        return value
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(
                f"plant parameter {key!r} from {source} must be a number, got {value!r}"
            )
        out = float(value)
        if not math.isfinite(out):
            raise ValueError(f"plant parameter {key!r} from {source} must be finite")
        return out
    n = _VECTOR_LEN[kind]
    try:
        items = list(value)
    except TypeError:
        raise ValueError(
            f"plant parameter {key!r} from {source} must be a list of {n} numbers"
        ) from None
    if len(items) != n or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x))
        for x in items
    ):
        raise ValueError(f"plant parameter {key!r} from {source} must be a list of {n} numbers")
    return tuple(float(x) for x in items)


def _build(data: dict[str, Any], source: str) -> PlantParams:
    missing = [k for k in _FIELDS if k not in data]
    if missing:
        raise ValueError(f"plant parameters missing from {source}: {', '.join(missing)}")
    values = {k: _coerce(k, data[k], source) for k in _FIELDS}
    params = PlantParams(**values)
    _validate(params)
    return params


def _validate(p: PlantParams) -> None:
    positive = [
        "segment_length_m", "disk_radius_m", "joint_gap_m", "arm_mass_kg", "gravity_m_s2",
        "joint_stiffness_nm_per_rad", "tendon_stiffness_n_per_m", "pulley_radius_m",
        "motor_stall_torque_nm", "motor_no_load_speed_rad_s", "motor_time_constant_s",
        "torque_adc_counts_per_nm", "imu_accel_lsb_per_g", "imu_gyro_lsb_per_dps",
        "max_substep_s", "relinearize_threshold_rad", "relinearize_max_interval_s",
        "joint_limit_rad", "creep_reference_tension_n",
    ]
    for key in positive:
        if getattr(p, key) <= 0.0:
            raise ValueError(f"plant parameter {key!r} must be > 0, got {getattr(p, key)!r}")
    non_negative = [
        "d_base_m", "payload_com_offset_m", "payload_kg", "payload_max_kg",
        "joint_damping_nms_per_rad", "joint_limit_stiffness_nm_per_rad",
        "tendon_damping_ns_per_m", "friction_coefficient", "base_routing_wrap_rad",
        "torque_sensor_noise_nm", "imu_accel_noise_m_s2", "imu_gyro_noise_rad_s",
        "imu_accel_bias_rw_m_s2_sqrt_s", "imu_gyro_bias_rw_rad_s_sqrt_s",
        "tendon_breakaway_n", "creep_primary_m_per_n", "creep_primary_time_s",
        "creep_secondary_strain_rate_per_s", "creep_secondary_exponent",
        "spool_layer_growth_m_per_rad", "spool_slip_per_n",
    ]
    for key in non_negative:
        if getattr(p, key) < 0.0:
            raise ValueError(f"plant parameter {key!r} must be >= 0, got {getattr(p, key)!r}")
    if p.n_segments < 1:
        raise ValueError("plant parameter 'n_segments' must be >= 1")
    if p.encoder_counts_per_rev < 1:
        raise ValueError("plant parameter 'encoder_counts_per_rev' must be >= 1")
    if not 0.5 <= p.integrator_theta <= 1.0:
        raise ValueError("plant parameter 'integrator_theta' must be in [0.5, 1]")
    if p.tendon_route_model not in (0, 1):
        raise ValueError("plant parameter 'tendon_route_model' must be 0 (lumped) or 1 (route)")
    if not 0.0 < p.tendon_proximal_fraction < 1.0:
        raise ValueError("plant parameter 'tendon_proximal_fraction' must be in (0, 1)")
    if p.payload_kg > p.payload_max_kg:
        raise ValueError("plant parameter 'payload_kg' exceeds 'payload_max_kg'")


@dataclass(frozen=True)
class ParamRange:
    """The plausible range of one uncertain parameter (each component of a vector) and where
    it comes from (a source, or "assumption")."""

    lo: float
    hi: float
    source: str


#: the key of a section's sub-table of ranges: ``range.KEY = {lo = .., hi = .., source = ".."}``
RANGE_TABLE = "range"


def _read_range(key: str, value: Any, src: Path) -> ParamRange:
    _check_key(key)
    if not isinstance(value, dict) or set(value) != {"lo", "hi", "source"}:
        raise ValueError(f"range of {key!r} in {src} must be {{lo, hi, source}}")
    lo, hi, source = value["lo"], value["hi"], value["source"]
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
               for x in (lo, hi)) or not lo <= hi:
        raise ValueError(f"range of {key!r} in {src} needs finite lo <= hi")
    if not isinstance(source, str) or not source.strip():
        raise ValueError(f"range of {key!r} in {src} needs a source (or \"assumption\")")
    if str(_FIELDS[key].type) == "int":
        raise ValueError(f"range of {key!r} in {src}: integer parameters are not ranged")
    return ParamRange(float(lo), float(hi), source)


def _read_toml(src: Path) -> tuple[dict[str, Any], dict[str, ParamRange]]:
    with src.open("rb") as fh:
        raw = tomllib.load(fh)
    data: dict[str, Any] = {}
    ranges: dict[str, ParamRange] = {}
    for section, table in raw.items():
        if not isinstance(table, dict):
            _check_key(section)
            data[section] = table
            continue
        for key, value in table.items():
            if key == RANGE_TABLE and isinstance(value, dict):
                for rkey, rvalue in value.items():
                    ranges[rkey] = _read_range(rkey, rvalue, src)
                continue
            _check_key(key)
            if key in data:
                raise ValueError(f"plant parameter {key!r} given twice in {src}")
            data[key] = value
    return data, ranges


def load_param_ranges(path: Path | None = None) -> dict[str, ParamRange]:
    """The ranges of the uncertain parameters in the TOML file (default: the packaged one);
    every default must lie inside its range."""
    src = DEFAULT_PARAMS_PATH if path is None else Path(path)
    data, ranges = _read_toml(src)
    params = _build(data, str(src))
    for key, r in ranges.items():
        value = getattr(params, key)
        for x in value if isinstance(value, tuple) else (value,):
            if not r.lo <= x <= r.hi:
                raise ValueError(f"default of {key!r} ({x}) outside its range [{r.lo}, {r.hi}]")
    return ranges


def load_plant_params(path: Path | None = None, **overrides: Any) -> PlantParams:
    """Load the TOML parameter file (default: the packaged one) and apply overrides.

    ``load_plant_params(payload_kg=0.26)`` changes one value; an unknown key (in the
    file or in the overrides) raises ``ValueError`` naming it.
    """
    src = DEFAULT_PARAMS_PATH if path is None else Path(path)
    data, _ = _read_toml(src)
    for key, value in overrides.items():
        _check_key(key)
        data[key] = value
    return _build(data, str(src) if not overrides else f"{src} + overrides")
