"""Command vocabulary: schemas, typed parsing, clear refusals (no broker needed)."""

from __future__ import annotations

import json
from typing import Any

import pytest
from jsonschema import Draft202012Validator

from host_daemon import controllers
from host_daemon.commands import (
    COMMAND_KINDS,
    COMMAND_SCHEMAS,
    MAX_PAYLOAD_BYTES,
    CommandError,
    ConfigTarget,
    ControllerCommand,
    ControllerKind,
    DualSwingTrajectory,
    GainsCommand,
    Mode,
    ModeCommand,
    PointToPointTrajectory,
    PositionTarget,
    SwingTrajectory,
    parse_command,
)
from host_daemon.modes import RunMode
from host_daemon.policy import RUN_MODES


def parse(kind: str, doc: Any) -> Any:
    return parse_command(kind, json.dumps(doc).encode())


def refused(kind: str, payload: Any) -> CommandError:
    raw = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
    with pytest.raises(CommandError) as info:
        parse_command(kind, raw)
    return info.value


def test_schemas_are_valid_draft_2020_12() -> None:
    assert COMMAND_KINDS == ("target", "mode", "controller", "gains", "uav_pose")
    for kind, schema in COMMAND_SCHEMAS.items():
        Draft202012Validator.check_schema(schema)
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert schema["title"] == kind


VALID = [
    ("target", {"config": {"theta_deg": 0, "phi_deg": 180}}, ConfigTarget(0.0, 180.0)),
    ("target", {"config": {"theta_deg": 90, "phi_deg": -180}}, ConfigTarget(90.0, -180.0)),
    ("target", {"position_m": {"x": -0.5, "y": 0.1, "z": 0.5}}, PositionTarget(-0.5, 0.1, 0.5)),
    (
        "target",
        {
            "trajectory": {
                "kind": "swing",
                "axis": "roll",
                "amplitude_deg": 90,
                "rate_rad_s": 0.52,
                "cycles": 100,
            }
        },
        SwingTrajectory("roll", 90.0, 0.52, 100),
    ),
    (
        "target",
        {"trajectory": {"kind": "swing", "axis": "pitch", "amplitude_deg": 0, "rate_rad_s": 3}},
        SwingTrajectory("pitch", 0.0, 3.0, 1),
    ),
    (
        "target",
        {"trajectory": {"kind": "dual_swing", "amplitude_deg": 50, "rate_rad_s": 0.01}},
        DualSwingTrajectory(50.0, 0.01, 1, 90.0),
    ),
    (
        "target",
        {
            "trajectory": {
                "kind": "point_to_point",
                "to": {"theta_deg": 80, "phi_deg": 45},
                "rate_rad_s": 1,
            }
        },
        PointToPointTrajectory(80.0, 45.0, 1.0),
    ),
    ("mode", {"mode": "estop"}, ModeCommand(Mode.ESTOP)),
    ("controller", {"controller": "config_pi"}, ControllerCommand(ControllerKind.CONFIG_PI)),
    ("gains", {"k_tp": 0}, GainsCommand(k_tp=0.0)),
    ("gains", {"k_cp": 1.5, "k_ci": 2, "k_tp": 3, "k_lambda": 4}, GainsCommand(1.5, 2.0, 3.0, 4.0)),
]


@pytest.mark.parametrize(("kind", "doc", "expected"), VALID)
def test_valid_commands_parse_to_typed_dataclasses(kind: str, doc: Any, expected: Any) -> None:
    cmd = parse(kind, doc)
    assert cmd == expected
    assert type(cmd).kind == kind
    assert parse(kind, expected.to_payload()) == expected  # round trip


def test_all_modes_and_controllers() -> None:
    for mode in Mode:
        assert parse("mode", {"mode": mode.value}) == ModeCommand(mode)
    for c in ControllerKind:
        assert parse("controller", {"controller": c.value}) == ControllerCommand(c)
    # the vocabularies are the daemon's own: its run modes and its controller registry
    assert {m.value for m in Mode} == set(RUN_MODES) and Mode is RunMode
    assert {c.value for c in ControllerKind} == set(controllers.names())
    assert {"cascaded", "open_loop", "config_pi"} <= set(controllers.names())


def test_gains_changed_and_radians() -> None:
    assert GainsCommand(k_ci=2.0).changed() == {"k_ci": 2.0}
    t = ConfigTarget(90.0, -180.0)
    assert t.theta_rad == pytest.approx(1.5707963) and t.phi_rad == pytest.approx(-3.1415926)


INVALID = [
    # (kind, payload, text that must appear in the message, JSON path or None)
    (
        "target",
        {"config": {"theta_deg": 90.5, "phi_deg": 0}},
        "maximum of 90",
        "$.config.theta_deg",
    ),
    ("target", {"config": {"theta_deg": -1, "phi_deg": 0}}, "minimum of 0", "$.config.theta_deg"),
    ("target", {"config": {"theta_deg": 1, "phi_deg": 181}}, "maximum of 180", "$.config.phi_deg"),
    ("target", {"config": {"theta_deg": 1}}, "'phi_deg' is a required", "$.config"),
    (
        "target",
        {"config": {"theta_deg": 1, "phi_deg": 0, "psi": 0}},
        "'psi' was unexpected",
        "$.config",
    ),
    ("target", {"position_m": {"x": 0, "y": -0.51, "z": 0}}, "minimum of -0.5", "$.position_m.y"),
    ("target", {"position_m": {"x": 0, "y": 0}}, "'z' is a required", "$.position_m"),
    ("target", {}, "exactly one of config, position_m, trajectory is required", "$"),
    (
        "target",
        {"config": {"theta_deg": 1, "phi_deg": 0}, "position_m": {"x": 0, "y": 0, "z": 0}},
        "exactly one of config, position_m, trajectory is allowed",
        "$",
    ),
    ("target", {"pose": {}}, "'pose' was unexpected", "$"),
    (
        "target",
        {"trajectory": {"kind": "swing", "axis": "yaw", "amplitude_deg": 1, "rate_rad_s": 1}},
        '"yaw" is not one of ["pitch", "roll"]',
        "$.trajectory.axis",
    ),
    (
        "target",
        {"trajectory": {"kind": "swing", "amplitude_deg": 1, "rate_rad_s": 1}},
        "'axis' is a required",
        "$.trajectory",
    ),
    (
        "target",
        {"trajectory": {"kind": "swing", "axis": "roll", "amplitude_deg": 91, "rate_rad_s": 1}},
        "maximum of 90",
        "$.trajectory.amplitude_deg",
    ),
    (
        "target",
        {"trajectory": {"kind": "swing", "axis": "roll", "amplitude_deg": 1, "rate_rad_s": 0}},
        "minimum of 0.01",
        "$.trajectory.rate_rad_s",
    ),
    (
        "target",
        {"trajectory": {"kind": "swing", "axis": "roll", "amplitude_deg": 1, "rate_rad_s": 3.5}},
        "maximum of 3",
        "$.trajectory.rate_rad_s",
    ),
    (
        "target",
        {
            "trajectory": {
                "kind": "swing",
                "axis": "roll",
                "amplitude_deg": 1,
                "rate_rad_s": 1,
                "cycles": 101,
            }
        },
        "maximum of 100",
        "$.trajectory.cycles",
    ),
    (
        "target",
        {
            "trajectory": {
                "kind": "swing",
                "axis": "roll",
                "amplitude_deg": 1,
                "rate_rad_s": 1,
                "cycles": 1.5,
            }
        },
        "not of type 'integer'",
        "$.trajectory.cycles",
    ),
    (
        "target",
        {"trajectory": {"kind": "dual_swing", "axis": "roll", "amplitude_deg": 1, "rate_rad_s": 1}},
        "'axis' was unexpected",
        "$.trajectory",
    ),
    (
        "target",
        {"trajectory": {"kind": "point_to_point", "rate_rad_s": 1}},
        "'to' is a required",
        "$.trajectory",
    ),
    (
        "target",
        {"trajectory": {"kind": "orbit", "rate_rad_s": 1}},
        "is not one of",
        "$.trajectory.kind",
    ),
    (
        "target",
        {"trajectory": {"amplitude_deg": 1, "rate_rad_s": 1}},
        "'kind' is a required",
        "$.trajectory",
    ),
    ("mode", {"mode": "fly"}, '"fly" is not one of', "$.mode"),
    ("mode", {"mode": "run", "force": True}, "'force' was unexpected", "$"),
    ("mode", {}, "'mode' is a required", "$"),
    ("mode", ["run"], "is not of type 'object'", "$"),
    ("controller", {"controller": "pid"}, "is not one of", "$.controller"),
    ("gains", {}, "at least one of k_cp, k_ci, k_tp, k_lambda is required", "$"),
    ("gains", {"k_cp": -0.1}, "minimum of 0", "$.k_cp"),
    ("gains", {"k_cp": "1"}, "is not of type 'number'", "$.k_cp"),
    ("gains", {"k_cp": True}, "true is not of type 'number'", "$.k_cp"),
    ("gains", {"k_p": 1}, "'k_p' was unexpected", "$"),
]


@pytest.mark.parametrize(("kind", "payload", "text", "path"), INVALID)
def test_schema_violations_name_the_problem_and_path(
    kind: str, payload: Any, text: str, path: str | None
) -> None:
    err = refused(kind, payload)
    assert text in str(err), str(err)
    assert err.path == path
    assert str(err).startswith(f"{kind}: ")
    if path:
        assert str(err).endswith(f"at {path}")


@pytest.mark.parametrize(
    ("payload", "text"),
    [
        (b"", "not JSON"),
        (b"{mode: run}", "not JSON"),
        (b'{"mode": "run"', "not JSON"),
        (b'{"mode": "run", "mode": "estop"}', "duplicate key 'mode'"),
        (b'{"k_cp": NaN}', "non-finite"),
        (b'{"k_cp": Infinity}', "non-finite"),
        (b'{"k_cp": 1e400}', "out of the float range"),
        (b"\xff\xfe", "not UTF-8"),
        (b"[" * 3000, "not JSON"),
    ],
)
def test_not_json(payload: bytes, text: str) -> None:
    err = refused("gains" if b"k_cp" in payload else "mode", payload)
    assert text in str(err)


def test_too_large_is_refused_before_parsing() -> None:
    doc = json.dumps({"mode": "run"}).encode()
    assert parse_command("mode", doc + b" " * (MAX_PAYLOAD_BYTES - len(doc))) == ModeCommand(
        Mode.RUN
    )
    err = refused("mode", doc + b" " * (MAX_PAYLOAD_BYTES + 1 - len(doc)))
    assert "too large" in str(err) and "4097 bytes > 4096" in str(err)


def test_unknown_kind() -> None:
    err = refused("launch", {"mode": "run"})
    assert "unknown command topic 'launch'" in str(err)
    assert "target, mode, controller, gains" in str(err)


def test_command_error_is_a_value_error() -> None:
    assert issubclass(CommandError, ValueError)
