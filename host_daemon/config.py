"""The daemon's configuration: `default_config.toml` merged with a user file (tomllib)."""

from __future__ import annotations

import argparse
import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from host_daemon import controllers
from host_daemon.control import CascadedConfig, ConfigPiConfig, OpenLoopConfig
from host_daemon.rules import TORQUE_MAX_NM, Rule, hw_rule
from protocol import messages as m
from protocol.argtypes import validator

__all__ = ["CONTROLLERS", "DEFAULT_CONFIG_PATH", "ERROR_FORMS", "RULES", "SECTIONS",
           "TORQUE_MAX_NM", "ArmConfig", "BoardConfig", "CascadedConfig", "ConfigError",
           "ConfigPiConfig", "DaemonConfig", "FilterConfig", "InitConfig", "LoopConfig",
           "OpenLoopConfig", "Rule", "check_value", "config_path", "load_config", "mqtt_url"]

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
    """The whole configuration. The controllers' sections (one per registered controller,
    `host_daemon.controllers`) are in `controllers` and read as attributes too
    (`cfg.cascaded`)."""

    arm: ArmConfig
    loop: LoopConfig
    filter: FilterConfig
    board: BoardConfig
    init: InitConfig
    controllers: Mapping[str, Any] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        if name != "controllers" and not name.startswith("__"):
            sections = self.__dict__.get("controllers", {})
            if name in sections:
                return sections[name]
        raise AttributeError(name)

    def with_section(self, name: str, section: Any) -> DaemonConfig:
        """A copy with controller section `name` replaced."""
        return DaemonConfig(self.arm, self.loop, self.filter, self.board, self.init,
                            {**self.controllers, name: section})


#: the registered controllers' names (a live view: a controller registered later is in it)
CONTROLLERS = controllers.NAMES
ERROR_FORMS = ("projection", "rotation")

#: the sections that are not a controller's, in file order: the controllers' sit between
#: [filter] and [board]
_FIXED_BEFORE: dict[str, type[Any]] = {"arm": ArmConfig, "loop": LoopConfig,
                                       "filter": FilterConfig}
_FIXED_AFTER: dict[str, type[Any]] = {"board": BoardConfig, "init": InitConfig}

_FIXED_RULES: dict[str, dict[str, Rule]] = {
    "arm": {"length_m": Rule(float, 0, 2.0, lo_open=True, unit="m"),
            "disk_radius_m": Rule(float, 0, 0.2, lo_open=True, unit="m"),
            "pulley_radius_m": Rule(float, 0, 0.05, lo_open=True, unit="m"),
            "base_offset_m": Rule(float, 0, 1.0, unit="m")},
    "loop": {"rate_hz": Rule(float, 1, 1000, unit="Hz"),
             "controller": Rule(str),  # choices: the registry's names, at lookup
             "error_form": Rule(str, choices=ERROR_FORMS)},
    "filter": {"k_p": Rule(float, 0, 100), "k_i": Rule(float, 0, 10)},
    "board": {"inner_gain": hw_rule("inner_gain", "(rad/s)/(N*m)"),
              "torque_ceiling_nm": hw_rule("torque_ceiling", "N*m"),
              "pretension_floor_nm": hw_rule("pretension_floor", "N*m"),
              "velocity_limit_rad_s": hw_rule("velocity_limit", "rad/s"),
              "slew_limit_rad_s2": hw_rule("slew_limit", "rad/s^2"),
              "watchdog_timeout_ms": hw_rule("watchdog_timeout_ms", "ms")},
    "init": {"torque_tolerance_nm": Rule(float, 0, TORQUE_MAX_NM, lo_open=True, unit="N*m"),
             "level_tolerance_deg": Rule(float, 0, 90, lo_open=True, unit="deg"),
             "settle_s": Rule(float, 0, 60, unit="s"),
             "timeout_s": Rule(float, 0, 600, lo_open=True, unit="s")},
}


class _Sections(Mapping[str, type[Any]]):
    """section -> its dataclass: the fixed ones and one per registered controller (live)."""

    def _all(self) -> dict[str, type[Any]]:
        return {**_FIXED_BEFORE, **{s.name: s.config_cls for s in controllers.specs()},
                **_FIXED_AFTER}

    def __getitem__(self, name: str) -> type[Any]:
        return self._all()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())


class _Rules(Mapping[str, Mapping[str, Rule]]):
    """section -> key -> rule (live, as `_Sections`)."""

    def __getitem__(self, name: str) -> Mapping[str, Rule]:
        if name == "loop":
            return {**_FIXED_RULES["loop"], "controller": Rule(str, choices=controllers.names())}
        if name in _FIXED_RULES:
            return _FIXED_RULES[name]
        for spec in controllers.specs():
            if spec.name == name:
                return spec.rules
        raise KeyError(name)

    def __iter__(self) -> Iterator[str]:
        return iter(SECTIONS)

    def __len__(self) -> int:
        return len(SECTIONS)


#: section -> dataclass of the section, in file order
SECTIONS: Mapping[str, type[Any]] = _Sections()
#: section -> key -> rule. Every key of the config dataclasses (and default_config.toml) has
#: one; tests/cli/test_coverage.py fails on a key without it. The controllers' sections come
#: from their registry entries.
RULES: Mapping[str, Mapping[str, Rule]] = _Rules()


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
    for spec in controllers.specs():  # a registered controller's own defaults
        if spec.name not in raw and spec.defaults:
            raw[spec.name] = dict(spec.defaults)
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
        unknown = set(user) - set(raw) - set(SECTIONS)
        if unknown:
            raise ConfigError(f"{path}: unknown section(s) {sorted(unknown)}")
        raw = _merge(raw, user)
        source = str(path)
    sections = {name: _section(cls, name, raw, source) for name, cls in SECTIONS.items()}
    ctl = {spec.name: sections.pop(spec.name) for spec in controllers.specs()}
    cfg = DaemonConfig(**sections, controllers=ctl)
    b = cfg.board
    if b.pretension_floor_nm > b.torque_ceiling_nm:
        raise ConfigError(f"{source}: [board] pretension_floor_nm = {b.pretension_floor_nm} "
                          f"is above torque_ceiling_nm = {b.torque_ceiling_nm}")
    for spec in controllers.specs():
        problems = spec.checks(ctl[spec.name], cfg)
        if problems:
            raise ConfigError(f"{source}: {problems[0]}")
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
