"""Command vocabulary of the host daemon's MQTT command topics.

Every command arrives as a JSON object on ``<base>/command/<kind>``; ``kind`` is one of
:data:`COMMAND_KINDS`. Each kind has one JSON Schema (Draft 2020-12) in
:data:`COMMAND_SCHEMAS`; the schemas are the contract and ``docs/mqtt.md`` embeds them
verbatim (a test checks that it does). :func:`parse_command` turns a raw payload into a
typed, frozen dataclass or raises :class:`CommandError` with a message that names the
problem (not JSON, too large, unknown topic, or the schema violation with its JSON path).

Beyond the schema, the parser rejects what JSON Schema cannot see: duplicate keys
(``{"mode": "run", "mode": "estop"}``), non-finite numbers (``NaN``, ``Infinity``,
``1e400``) and payloads over :data:`MAX_PAYLOAD_BYTES`.

Units follow the paper's conventions at the interface (degrees for configuration
angles, as in the figures; metres in the arm base frame ``B``; rad/s for rates). The
control side converts to radians.

Run ``python -m host_daemon.commands`` to print the schema section of ``docs/mqtt.md``.
The controller vocabulary is the registry's (`host_daemon.controllers`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from types import MappingProxyType
from typing import Any, ClassVar, Final, Literal

from jsonschema import Draft202012Validator
from jsonschema.exceptions import ValidationError, best_match

import host_daemon.control  # noqa: F401  (registers the built-in controllers)
from host_daemon import controllers
from host_daemon.modes import RunMode

__all__ = ["COMMAND_KINDS", "COMMAND_SCHEMAS", "CONTROLLER_SCHEMA", "GAINS_SCHEMA",
           "MAX_PAYLOAD_BYTES", "MODE_SCHEMA", "TARGET_SCHEMA", "UAV_POSE_SCHEMA", "Command",
           "CommandError", "ConfigTarget", "ControllerCommand", "ControllerKind",
           "DualSwingTrajectory", "GainsCommand", "Mode", "ModeCommand", "PointToPointTrajectory",
           "PositionTarget", "SwingTrajectory", "TargetCommand", "UavPoseCommand",
           "parse_command", "schema_json", "schemas_markdown"]

MAX_PAYLOAD_BYTES: Final = 4096
"""Largest accepted command payload (4 KiB); anything larger is refused unparsed."""

_DRAFT: Final = "https://json-schema.org/draft/2020-12/schema"


#: operating modes the daemon can be asked to enter: the daemon's own run modes
Mode = RunMode

#: the registered controllers (host_daemon.controllers) when this module was imported, as an
#: enum; a controller registered later parses too (ControllerCommand.controller is its name)
ControllerKind = StrEnum(  # type: ignore[misc]
    "ControllerKind", [(n.upper(), n) for n in controllers.names()])


def _controller_description() -> str:
    *rest, last = [f"{s.name} ({s.description})" for s in controllers.specs()]
    return f"Select the manipulator controller: {', '.join(rest)} or {last}."


# --------------------------------------------------------------------------------------
# Schemas (plain dicts: exported as-is for the docs; never mutate them)
# --------------------------------------------------------------------------------------

_CONFIG_OBJECT: dict[str, Any] = {
    "type": "object",
    "description": "Arm configuration: bending angle theta and bending direction phi.",
    "properties": {
        "theta_deg": {"type": "number", "minimum": 0, "maximum": 90},
        "phi_deg": {"type": "number", "minimum": -180, "maximum": 180},
    },
    "required": ["theta_deg", "phi_deg"],
    "additionalProperties": False,
}

_COORD: dict[str, Any] = {"type": "number", "minimum": -0.5, "maximum": 0.5}

TARGET_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "$id": "urn:aecom:host:command:target",
    "title": "target",
    "description": (
        "New set-point for the manipulator: exactly one of a configuration, an "
        "end-effector position in the arm base frame B, or a trajectory."
    ),
    "type": "object",
    "properties": {
        "config": _CONFIG_OBJECT,
        "position_m": {
            "type": "object",
            "description": "End-effector position in the arm base frame B, metres.",
            "properties": {"x": _COORD, "y": _COORD, "z": _COORD},
            "required": ["x", "y", "z"],
            "additionalProperties": False,
        },
        "trajectory": {
            "type": "object",
            "description": (
                "Generated trajectory. swing: one axis, +-amplitude_deg. dual_swing: "
                "pitch and roll together, roll lagging pitch by phase_deg. "
                "point_to_point: move to the configuration 'to' at most at rate_rad_s."
            ),
            "properties": {
                "kind": {"enum": ["swing", "dual_swing", "point_to_point"]},
                "rate_rad_s": {"type": "number", "minimum": 0.01, "maximum": 3},
            },
            "required": ["kind", "rate_rad_s"],
            "allOf": [
                {
                    "if": {"properties": {"kind": {"const": "swing"}}, "required": ["kind"]},
                    "then": {
                        "properties": {
                            "axis": {"enum": ["pitch", "roll"]},
                            "amplitude_deg": {"type": "number", "minimum": 0, "maximum": 90},
                            "cycles": {"type": "integer", "minimum": 1, "maximum": 100},
                        },
                        "required": ["axis", "amplitude_deg"],
                    },
                },
                {
                    "if": {"properties": {"kind": {"const": "dual_swing"}}, "required": ["kind"]},
                    "then": {
                        "properties": {
                            "amplitude_deg": {"type": "number", "minimum": 0, "maximum": 90},
                            "cycles": {"type": "integer", "minimum": 1, "maximum": 100},
                            "phase_deg": {"type": "number", "minimum": 0, "maximum": 360},
                        },
                        "required": ["amplitude_deg"],
                    },
                },
                {
                    "if": {
                        "properties": {"kind": {"const": "point_to_point"}},
                        "required": ["kind"],
                    },
                    "then": {
                        "properties": {"to": _CONFIG_OBJECT},
                        "required": ["to"],
                    },
                },
            ],
            "unevaluatedProperties": False,
        },
    },
    "minProperties": 1,
    "maxProperties": 1,
    "additionalProperties": False,
}

MODE_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "$id": "urn:aecom:host:command:mode",
    "title": "mode",
    "description": (
        "Request a mode change of the daemon (and through it, the board). estop goes to "
        "ESTOP at once from any mode, ahead of every queued command. A board in FAULT or "
        "ESTOP stays there until clear_fault (idle, init, run and hold are refused); "
        "clear_fault is refused while a fault's cause persists; LOCKOUT refuses everything "
        "but estop until the board is power-cycled."
    ),
    "type": "object",
    "properties": {"mode": {"enum": [m.value for m in Mode]}},
    "required": ["mode"],
    "additionalProperties": False,
}

CONTROLLER_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "$id": "urn:aecom:host:command:controller",
    "title": "controller",
    "description": _controller_description(),
    "type": "object",
    "properties": {"controller": {"enum": list(controllers.names())}},
    "required": ["controller"],
    "additionalProperties": False,
}

_GAIN: dict[str, Any] = {"type": "number", "minimum": 0}

GAINS_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "$id": "urn:aecom:host:command:gains",
    "title": "gains",
    "description": (
        "Change controller gains; any non-empty subset. k_cp, k_ci: configuration PI "
        "(eq. 21/23); k_tp: torque-error P (eq. 25); k_lambda: tendon-length scaling of "
        "the open-loop controller (eq. 20). Omitted gains keep their value."
    ),
    "type": "object",
    "properties": {"k_cp": _GAIN, "k_ci": _GAIN, "k_tp": _GAIN, "k_lambda": _GAIN},
    "minProperties": 1,
    "additionalProperties": False,
}

_WORLD_COORD: dict[str, Any] = {"type": "number", "minimum": -10000, "maximum": 10000}
_QUAT_COMPONENT: dict[str, Any] = {"type": "number", "minimum": -1, "maximum": 1}

UAV_POSE_SCHEMA: Final[dict[str, Any]] = {
    "$schema": _DRAFT,
    "$id": "urn:aecom:host:command:uav_pose",
    "title": "uav_pose",
    "description": (
        "The UAV's pose in the world frame W (eq. 1-2: T_V^W, e.g. from VICON or the flight "
        "controller): position in metres and attitude as a unit quaternion [w, x, y, z]. "
        "Used to publish the EE pose in W."
    ),
    "type": "object",
    "properties": {
        "position_m": {
            "type": "object",
            "properties": {"x": _WORLD_COORD, "y": _WORLD_COORD, "z": _WORLD_COORD},
            "required": ["x", "y", "z"],
            "additionalProperties": False,
        },
        "quat_wxyz": {"type": "array", "items": _QUAT_COMPONENT, "minItems": 4, "maxItems": 4},
    },
    "required": ["position_m", "quat_wxyz"],
    "additionalProperties": False,
}

COMMAND_SCHEMAS: Final[Mapping[str, dict[str, Any]]] = MappingProxyType(
    {
        "target": TARGET_SCHEMA,
        "mode": MODE_SCHEMA,
        "controller": CONTROLLER_SCHEMA,
        "gains": GAINS_SCHEMA,
        "uav_pose": UAV_POSE_SCHEMA,
    }
)
"""One JSON Schema per command topic kind, in documentation order."""

COMMAND_KINDS: Final[tuple[str, ...]] = tuple(COMMAND_SCHEMAS)


def _refresh_controller_schema() -> None:  # the validators read the schema live
    CONTROLLER_SCHEMA["description"] = _controller_description()
    CONTROLLER_SCHEMA["properties"]["controller"]["enum"] = list(controllers.names())


controllers.on_change(_refresh_controller_schema)

for _schema in COMMAND_SCHEMAS.values():
    Draft202012Validator.check_schema(_schema)
_VALIDATORS: Final[Mapping[str, Draft202012Validator]] = {
    kind: Draft202012Validator(schema) for kind, schema in COMMAND_SCHEMAS.items()
}

# --------------------------------------------------------------------------------------
# Typed commands
# --------------------------------------------------------------------------------------


class CommandError(ValueError):
    """A command payload was refused; ``str(exc)`` is the message sent back."""

    def __init__(self, kind: str, reason: str, path: str | None = None) -> None:
        self.kind = kind
        self.reason = reason
        self.path = path
        where = f" at {path}" if path else ""
        super().__init__(f"{kind}: {reason}{where}" if kind else reason + where)


@dataclass(frozen=True, slots=True)
class ConfigTarget:
    """Go to configuration (theta, phi), degrees."""

    kind: ClassVar[str] = "target"
    theta_deg: float
    phi_deg: float

    @property
    def theta_rad(self) -> float:
        return math.radians(self.theta_deg)

    @property
    def phi_rad(self) -> float:
        return math.radians(self.phi_deg)

    def to_payload(self) -> dict[str, Any]:
        return {"config": {"theta_deg": self.theta_deg, "phi_deg": self.phi_deg}}


@dataclass(frozen=True, slots=True)
class PositionTarget:
    """Put the end effector at (x, y, z) in the arm base frame B, metres."""

    kind: ClassVar[str] = "target"
    x: float
    y: float
    z: float

    def to_payload(self) -> dict[str, Any]:
        return {"position_m": {"x": self.x, "y": self.y, "z": self.z}}


@dataclass(frozen=True, slots=True)
class SwingTrajectory:
    """Swing one axis between -amplitude and +amplitude (paper Sec. V-C, Fig. 12)."""

    kind: ClassVar[str] = "target"
    axis: Literal["pitch", "roll"]
    amplitude_deg: float
    rate_rad_s: float
    cycles: int = 1

    def to_payload(self) -> dict[str, Any]:
        return {
            "trajectory": {
                "kind": "swing",
                "axis": self.axis,
                "amplitude_deg": self.amplitude_deg,
                "rate_rad_s": self.rate_rad_s,
                "cycles": self.cycles,
            }
        }


@dataclass(frozen=True, slots=True)
class DualSwingTrajectory:
    """Swing pitch and roll together, roll lagging by ``phase_deg`` (Fig. 10)."""

    kind: ClassVar[str] = "target"
    amplitude_deg: float
    rate_rad_s: float
    cycles: int = 1
    phase_deg: float = 90.0

    def to_payload(self) -> dict[str, Any]:
        return {
            "trajectory": {
                "kind": "dual_swing",
                "amplitude_deg": self.amplitude_deg,
                "rate_rad_s": self.rate_rad_s,
                "cycles": self.cycles,
                "phase_deg": self.phase_deg,
            }
        }


@dataclass(frozen=True, slots=True)
class PointToPointTrajectory:
    """Move to configuration ``to`` with the angular rate limited to ``rate_rad_s``."""

    kind: ClassVar[str] = "target"
    theta_deg: float
    phi_deg: float
    rate_rad_s: float

    def to_payload(self) -> dict[str, Any]:
        return {
            "trajectory": {
                "kind": "point_to_point",
                "to": {"theta_deg": self.theta_deg, "phi_deg": self.phi_deg},
                "rate_rad_s": self.rate_rad_s,
            }
        }


@dataclass(frozen=True, slots=True)
class ModeCommand:
    kind: ClassVar[str] = "mode"
    mode: Mode

    def to_payload(self) -> dict[str, Any]:
        return {"mode": self.mode.value}


@dataclass(frozen=True, slots=True)
class ControllerCommand:
    """Select a registered controller by name (a `ControllerKind` member equals its name)."""

    kind: ClassVar[str] = "controller"
    controller: str

    def to_payload(self) -> dict[str, Any]:
        return {"controller": str(self.controller)}


@dataclass(frozen=True, slots=True)
class GainsCommand:
    """Gains to change; ``None`` means keep the current value."""

    kind: ClassVar[str] = "gains"
    k_cp: float | None = None
    k_ci: float | None = None
    k_tp: float | None = None
    k_lambda: float | None = None

    def changed(self) -> dict[str, float]:
        """The gains this command sets, by name."""
        values = {
            "k_cp": self.k_cp,
            "k_ci": self.k_ci,
            "k_tp": self.k_tp,
            "k_lambda": self.k_lambda,
        }
        return {name: v for name, v in values.items() if v is not None}

    def to_payload(self) -> dict[str, Any]:
        return dict(self.changed())


@dataclass(frozen=True, slots=True)
class UavPoseCommand:
    """The UAV pose in W (eq. 1-2); the quaternion is normalised on parsing."""

    kind: ClassVar[str] = "uav_pose"
    position_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]

    def to_payload(self) -> dict[str, Any]:
        x, y, z = self.position_m
        return {"position_m": {"x": x, "y": y, "z": z}, "quat_wxyz": list(self.quat_wxyz)}


TargetCommand = (
    ConfigTarget | PositionTarget | SwingTrajectory | DualSwingTrajectory | PointToPointTrajectory
)
Command = TargetCommand | ModeCommand | ControllerCommand | GainsCommand | UavPoseCommand

# --------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name} is not allowed")


def _parse_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text} is out of the float range")
    return value


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _json_path(error: ValidationError) -> str:
    path = "$"
    for part in error.absolute_path:
        path += f"[{part}]" if isinstance(part, int) else f".{part}"
    return path


def _describe(error: ValidationError) -> str:
    if error.validator == "maxProperties" and error.schema is TARGET_SCHEMA:
        keys = ", ".join(sorted(error.instance)) if isinstance(error.instance, dict) else ""
        return f"exactly one of config, position_m, trajectory is allowed (got {keys})"
    if error.validator == "minProperties" and error.schema is TARGET_SCHEMA:
        return "exactly one of config, position_m, trajectory is required"
    if error.validator == "minProperties" and error.schema is GAINS_SCHEMA:
        return "at least one of k_cp, k_ci, k_tp, k_lambda is required"
    # jsonschema words these with Python reprs (True, None, 'x'); show JSON instead
    shown = json.dumps(error.instance)
    if error.validator == "type":
        return f"{shown} is not of type {error.validator_value!r}"
    if error.validator == "enum":
        return f"{shown} is not one of {json.dumps(error.validator_value)}"
    return error.message


def _select_error(validator: Draft202012Validator, doc: Any) -> ValidationError | None:
    errors = list(validator.iter_errors(doc))
    # A failing if/then branch also makes unevaluatedProperties flag every property of
    # that branch; report the branch's own (more precise) error when there is one.
    precise = [e for e in errors if e.validator != "unevaluatedProperties"]
    selected: ValidationError | None = best_match(precise or errors)
    return selected


def parse_command(kind: str, payload: bytes) -> Command:
    """Parse and validate the payload received on ``<base>/command/<kind>``.

    Raises :class:`CommandError` naming the problem; never anything else.
    """
    validator = _VALIDATORS.get(kind)
    if validator is None:
        raise CommandError(
            kind, f"unknown command topic {kind!r} (known: {', '.join(COMMAND_KINDS)})"
        )
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise CommandError(
            kind, f"payload too large: {len(payload)} bytes > {MAX_PAYLOAD_BYTES} bytes"
        )
    try:
        text = payload.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CommandError(kind, f"payload is not UTF-8 text: {exc.reason}") from None
    try:
        doc = json.loads(
            text,
            object_pairs_hook=_no_duplicates,
            parse_constant=_reject_constant,
            parse_float=_parse_float,
        )
    except RecursionError:
        raise CommandError(kind, "not JSON: nested too deeply") from None
    except json.JSONDecodeError as exc:
        raise CommandError(
            kind, f"not JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})"
        ) from None
    except ValueError as exc:
        raise CommandError(kind, f"not JSON: {exc}") from None
    error = _select_error(validator, doc)
    if error is not None:
        raise CommandError(kind, _describe(error), _json_path(error))
    return _build(kind, doc)


def _num(value: Any) -> float:
    return float(value)


def _build(kind: str, doc: dict[str, Any]) -> Command:
    if kind == "mode":
        return ModeCommand(Mode(doc["mode"]))
    if kind == "controller":
        return ControllerCommand(doc["controller"])
    if kind == "gains":
        return GainsCommand(**{name: _num(value) for name, value in doc.items()})
    if kind == "uav_pose":
        p = doc["position_m"]
        q = [_num(v) for v in doc["quat_wxyz"]]
        norm = math.sqrt(sum(v * v for v in q))
        if norm < 0.5:
            raise CommandError(kind, f"quat_wxyz has norm {norm:.3g}: not a unit quaternion",
                               "$.quat_wxyz")
        return UavPoseCommand((_num(p["x"]), _num(p["y"]), _num(p["z"])),
                              (q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm))
    # target: the schema guarantees exactly one of the three keys
    if "config" in doc:
        c = doc["config"]
        return ConfigTarget(_num(c["theta_deg"]), _num(c["phi_deg"]))
    if "position_m" in doc:
        p = doc["position_m"]
        return PositionTarget(_num(p["x"]), _num(p["y"]), _num(p["z"]))
    t = doc["trajectory"]
    rate = _num(t["rate_rad_s"])
    if t["kind"] == "swing":
        return SwingTrajectory(t["axis"], _num(t["amplitude_deg"]), rate, int(t.get("cycles", 1)))
    if t["kind"] == "dual_swing":
        return DualSwingTrajectory(
            _num(t["amplitude_deg"]),
            rate,
            int(t.get("cycles", 1)),
            _num(t.get("phase_deg", 90.0)),
        )
    to = t["to"]
    return PointToPointTrajectory(_num(to["theta_deg"]), _num(to["phi_deg"]), rate)


# --------------------------------------------------------------------------------------
# Documentation helpers
# --------------------------------------------------------------------------------------


def schema_json(kind: str) -> str:
    """The schema of ``kind`` as the pretty-printed JSON that ``docs/mqtt.md`` embeds."""
    return json.dumps(COMMAND_SCHEMAS[kind], indent=2)


def schemas_markdown() -> str:
    """The schema section of ``docs/mqtt.md`` (one fenced block per command kind)."""
    parts: list[str] = []
    for kind in COMMAND_KINDS:
        parts.append(f"### `{kind}`\n\n<!-- schema:{kind} -->\n```json\n{schema_json(kind)}\n```\n")
    return "\n".join(parts)


if __name__ == "__main__":  # pragma: no cover
    print(schemas_markdown())
