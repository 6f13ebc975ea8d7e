"""The daemon's configuration: `default_config.toml` merged with a user file (tomllib)."""

from __future__ import annotations

import argparse
import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from protocol import messages as m
from protocol.argtypes import validator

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
ERROR_FORMS = ("projection", "rotation")


@dataclass(frozen=True)
class Rule:
    """What one config key accepts: a type, a range (or choices), a unit; for [board] keys the
    SET_PARAMETERS field whose hardware limit (protocol.messages.PARAMETER_LIMITS) bounds it."""

    kind: type
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    unit: str = ""
    choices: tuple[str, ...] = ()
    field: str | None = None

    def span(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]{u}"


def _hw(field_name: str, unit: str) -> Rule:
    """A [board] key bounded by the board design's hardware limit of `field_name`."""
    lo, hi = m.PARAMETER_LIMITS[field_name]
    s = m.SetParameters.SCALE[field_name]
    kind = int if s == 1.0 else float
    return Rule(kind, lo * s, hi * s, unit=unit, field=field_name)


#: the largest tendon torque this board design allows, N*m (the torque ceiling's limit)
TORQUE_MAX_NM = m.PARAMETER_LIMITS["torque_ceiling"][1] * m.SetParameters.SCALE["torque_ceiling"]

#: section -> key -> rule. Every key of the config dataclasses (and default_config.toml) has
#: one; tests/cli/test_coverage.py fails on a key without it.
RULES: dict[str, dict[str, Rule]] = {
    "arm": {"length_m": Rule(float, 0, 2.0, lo_open=True, unit="m"),
            "disk_radius_m": Rule(float, 0, 0.2, lo_open=True, unit="m"),
            "pulley_radius_m": Rule(float, 0, 0.05, lo_open=True, unit="m"),
            "base_offset_m": Rule(float, 0, 1.0, unit="m")},
    "loop": {"rate_hz": Rule(float, 1, 1000, unit="Hz"),
             "controller": Rule(str, choices=CONTROLLERS),
             "error_form": Rule(str, choices=ERROR_FORMS)},
    "filter": {"k_p": Rule(float, 0, 100), "k_i": Rule(float, 0, 10)},
    "cascaded": {"k_cp": Rule(float, 0, 100), "k_ci": Rule(float, 0, 100),
                 "bias_torque_nm": Rule(float, 0, TORQUE_MAX_NM, unit="N*m"),
                 "max_torque_nm": Rule(float, 0, TORQUE_MAX_NM, lo_open=True, unit="N*m"),
                 "integral_limit_nm": Rule(float, 0, TORQUE_MAX_NM, unit="N*m")},
    "open_loop": {"k_lambda_m": Rule(float, 0, 1.0, unit="m"),
                  "k_position": Rule(float, 0, 1000, unit="1/s")},
    "config_pi": {"k_cp": Rule(float, 0, 1000), "k_ci": Rule(float, 0, 1000),
                  "integral_limit": Rule(float, 0, 100)},
    "board": {"inner_gain": _hw("inner_gain", "(rad/s)/(N*m)"),
              "torque_ceiling_nm": _hw("torque_ceiling", "N*m"),
              "pretension_floor_nm": _hw("pretension_floor", "N*m"),
              "velocity_limit_rad_s": _hw("velocity_limit", "rad/s"),
              "slew_limit_rad_s2": _hw("slew_limit", "rad/s^2"),
              "watchdog_timeout_ms": _hw("watchdog_timeout_ms", "ms")},
    "init": {"torque_tolerance_nm": Rule(float, 0, TORQUE_MAX_NM, lo_open=True, unit="N*m"),
             "level_tolerance_deg": Rule(float, 0, 90, lo_open=True, unit="deg"),
             "settle_s": Rule(float, 0, 60, unit="s"),
             "timeout_s": Rule(float, 0, 600, lo_open=True, unit="s")},
}

SECTIONS: dict[str, type[Any]] = {
    "arm": ArmConfig, "loop": LoopConfig, "filter": FilterConfig, "cascaded": CascadedConfig,
    "open_loop": OpenLoopConfig, "config_pi": ConfigPiConfig, "board": BoardConfig,
    "init": InitConfig}


def check_value(section: str, key: str, v: Any, source: str) -> Any:
    """`v` checked against RULES[section][key] (ConfigError naming the key, the value and the
    bound); returns it as the rule's type."""
    rule = RULES[section][key]
    where = f"{source}: [{section}] {key}"
    if rule.kind is str:
        if not isinstance(v, str):
            raise ConfigError(f"{where} must be a string, got {v!r}")
        if rule.choices and v not in rule.choices:
            raise ConfigError(f"{where} must be one of {', '.join(rule.choices)}, got {v!r}")
        return v
    if rule.kind is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{where} must be an integer, got {v!r}")
    elif isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(f"{where} must be a number, got {v!r}")
    if not math.isfinite(v):
        raise ConfigError(f"{where} must be a finite number within {rule.span()}, got {v}")
    if rule.field is not None:
        lo, hi = m.PARAMETER_LIMITS[rule.field]
        raw = round(v / m.SetParameters.SCALE[rule.field])
        if not lo <= raw <= hi:
            raise ConfigError(
                f"{where} = {v} is beyond the board's hardware limit {rule.span()} "
                f"(SET_PARAMETERS {rule.field} {lo}..{hi} raw, protocol PARAMETER_LIMITS)")
    elif v < rule.lo or v > rule.hi or (rule.lo_open and v == rule.lo):
        raise ConfigError(f"{where} must be within {rule.span()}, got {v}")
    return rule.kind(v)


def _section(cls: type[Any], name: str, raw: dict[str, Any], source: str) -> Any:
    table = raw.get(name)
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: missing section [{name}]")
    names = [f.name for f in fields(cls)]
    unknown = set(table) - set(names)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {sorted(unknown)} in [{name}]; "
                          f"known: {', '.join(names)}")
    missing = set(names) - set(table)
    if missing:
        raise ConfigError(f"{source}: missing key(s) {sorted(missing)} in [{name}]")
    return cls(**{key: check_value(name, key, table[key], source) for key in names})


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
        except IsADirectoryError:
            raise ConfigError(f"config file {path} is a directory") from None
        except OSError as e:
            raise ConfigError(f"config file {path}: {e.strerror}") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"config file {path}: {e}") from None
        unknown = set(user) - set(raw)
        if unknown:
            raise ConfigError(f"{path}: unknown section(s) {sorted(unknown)}")
        raw = _merge(raw, user)
        source = str(path)
    sections = {name: _section(cls, name, raw, source) for name, cls in SECTIONS.items()}
    cfg = DaemonConfig(**sections)
    b, c = cfg.board, cfg.cascaded
    if b.pretension_floor_nm > b.torque_ceiling_nm:
        raise ConfigError(f"{source}: [board] pretension_floor_nm = {b.pretension_floor_nm} "
                          f"is above torque_ceiling_nm = {b.torque_ceiling_nm}")
    if c.max_torque_nm > b.torque_ceiling_nm:
        raise ConfigError(f"{source}: [cascaded] max_torque_nm = {c.max_torque_nm} is above "
                          f"[board] torque_ceiling_nm = {b.torque_ceiling_nm}")
    if c.bias_torque_nm > c.max_torque_nm:
        raise ConfigError(f"{source}: [cascaded] bias_torque_nm = {c.bias_torque_nm} is above "
                          f"max_torque_nm = {c.max_torque_nm}")
    return cfg


@validator("a daemon config TOML that loads and passes every check")
def config_path(text: str) -> Path:
    """argparse type: a config file, loaded and checked now (before any port is opened)."""
    path = Path(text)
    try:
        load_config(path)
    except ConfigError as e:
        raise argparse.ArgumentTypeError(str(e).replace("\n", " ")) from None
    return path


@validator("an MQTT broker URL mqtt://[user@]host[:port] or mqtts://...")
def mqtt_url(text: str) -> str:
    """argparse type: a broker URL parsed now (before the board session is opened)."""
    from host_daemon.mqtt import MqttConfigError, MqttSettings

    try:
        MqttSettings.from_url(text)
    except MqttConfigError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text
