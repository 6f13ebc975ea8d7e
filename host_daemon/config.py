"""The daemon's configuration: `default_config.toml` merged with a user file (tomllib)."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from protocol import messages as m

DEFAULT_CONFIG_PATH = Path(__file__).with_name("default_config.toml")


class ConfigError(ValueError):
    """A bad configuration file or value (the message names the key)."""


@dataclass(frozen=True)
class ArmConfig:
    length_m: float
    disk_radius_m: float
    pulley_radius_m: float
    base_offset_m: float


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float
    controller: str
    error_form: str


@dataclass(frozen=True)
class FilterConfig:
    k_p: float
    k_i: float


@dataclass(frozen=True)
class CascadedConfig:
    k_cp: float
    k_ci: float
    bias_torque_nm: float
    max_torque_nm: float
    integral_limit_nm: float


@dataclass(frozen=True)
class OpenLoopConfig:
    k_lambda_m: float
    k_position: float


@dataclass(frozen=True)
class ConfigPiConfig:
    k_cp: float
    k_ci: float
    integral_limit: float


@dataclass(frozen=True)
class BoardConfig:
    inner_gain: float
    torque_ceiling_nm: float
    pretension_floor_nm: float
    velocity_limit_rad_s: float
    slew_limit_rad_s2: float
    watchdog_timeout_ms: int

    def set_parameters(self, telemetry_rate_hz: int) -> m.SetParameters:
        """The SET_PARAMETERS message in raw catalogue units (validated at encode)."""
        s = m.SetParameters.SCALE
        return m.SetParameters(
            inner_gain=round(self.inner_gain / s["inner_gain"]),
            torque_ceiling=round(self.torque_ceiling_nm / s["torque_ceiling"]),
            pretension_floor=round(self.pretension_floor_nm / s["pretension_floor"]),
            velocity_limit=round(self.velocity_limit_rad_s / s["velocity_limit"]),
            slew_limit=round(self.slew_limit_rad_s2 / s["slew_limit"]),
            telemetry_rate_hz=telemetry_rate_hz,
            watchdog_timeout_ms=self.watchdog_timeout_ms)


@dataclass(frozen=True)
class InitConfig:
    torque_tolerance_nm: float
    level_tolerance_deg: float
    settle_s: float
    timeout_s: float


@dataclass(frozen=True)
class DaemonConfig:
    arm: ArmConfig
    loop: LoopConfig
    filter: FilterConfig
    cascaded: CascadedConfig
    open_loop: OpenLoopConfig
    config_pi: ConfigPiConfig
    board: BoardConfig
    init: InitConfig


CONTROLLERS = ("cascaded", "open_loop", "config_pi")


def _section(cls: type[Any], name: str, raw: dict[str, Any], source: str) -> Any:
    table = raw.get(name)
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: missing section [{name}]")
    names = {f.name: f.type for f in fields(cls)}
    unknown = set(table) - set(names)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {sorted(unknown)} in [{name}]")
    missing = set(names) - set(table)
    if missing:
        raise ConfigError(f"{source}: missing key(s) {sorted(missing)} in [{name}]")
    values: dict[str, Any] = {}
    for key, typ in names.items():
        v = table[key]
        if typ in ("float", float):
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ConfigError(f"{source}: [{name}] {key} must be a number, got {v!r}")
            v = float(v)
            if v < 0:
                raise ConfigError(f"{source}: [{name}] {key} must be >= 0, got {v}")
        elif typ in ("int", int):
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"{source}: [{name}] {key} must be an integer, got {v!r}")
        elif typ in ("str", str) and not isinstance(v, str):
            raise ConfigError(f"{source}: [{name}] {key} must be a string, got {v!r}")
        values[key] = v
    return cls(**values)


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in override.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(path: Path | None = None) -> DaemonConfig:
    """The defaults, overridden by `path` (any subset of keys)."""
    with DEFAULT_CONFIG_PATH.open("rb") as fh:
        raw = tomllib.load(fh)
    source = str(DEFAULT_CONFIG_PATH)
    if path is not None:
        try:
            with path.open("rb") as fh:
                user = tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(f"config file {path} does not exist") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"config file {path}: {e}") from None
        unknown = set(user) - set(raw)
        if unknown:
            raise ConfigError(f"{path}: unknown section(s) {sorted(unknown)}")
        raw = _merge(raw, user)
        source = str(path)
    cfg = DaemonConfig(
        arm=_section(ArmConfig, "arm", raw, source),
        loop=_section(LoopConfig, "loop", raw, source),
        filter=_section(FilterConfig, "filter", raw, source),
        cascaded=_section(CascadedConfig, "cascaded", raw, source),
        open_loop=_section(OpenLoopConfig, "open_loop", raw, source),
        config_pi=_section(ConfigPiConfig, "config_pi", raw, source),
        board=_section(BoardConfig, "board", raw, source),
        init=_section(InitConfig, "init", raw, source),
    )
    if not 1 <= cfg.loop.rate_hz <= 1000:
        raise ConfigError(f"{source}: [loop] rate_hz must be within 1..1000")
    if cfg.loop.error_form not in ("projection", "rotation"):
        raise ConfigError(f"{source}: [loop] error_form must be 'projection' or 'rotation'")
    if cfg.loop.controller not in CONTROLLERS:
        raise ConfigError(f"{source}: [loop] controller must be one of {CONTROLLERS}")
    if cfg.arm.length_m <= 0 or cfg.arm.disk_radius_m <= 0 or cfg.arm.pulley_radius_m <= 0:
        raise ConfigError(f"{source}: [arm] lengths must be > 0")
    return cfg
