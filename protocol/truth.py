"""The ground-truth file of the emulated board (`aecom-board --truth`): one schema for its writer
(`sim_board.runner.truth_record`) and its readers (the launcher's series, the recording, the
campaign, the tests).

It lives in `protocol` because that is the one package both rooms may import (sim_board writes
the file, aecom and host_daemon read it, neither imports the other), and like the wire format it
is a contract between the two sides. `protocol` takes only the stdlib, so this module is plain
Python: a TypedDict, a table of the keys with their units, a line writer and a line reader; the
host side turns the records into numpy arrays (`aecom.series.load_truth`).

A real board has no truth file: it is the simulator's VICON, written beside the serial link,
never carried over it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from typing import Any, TypedDict, cast

#: the file's format version (a new key is compatible; a renamed or re-united one is not)
TRUTH_SCHEMA_VERSION = 1


class TruthRecord(TypedDict):
    """One line of the truth file. SI units; quaternions [w, x, y, z]; tendons T1..T4."""

    t_s: float
    theta_rad: float
    phi_rad: float
    ee_pos_b_m: list[float]
    ee_quat_b_wxyz: list[float]
    ee_pos_w_m: list[float]
    ee_quat_w_wxyz: list[float]
    joint_angles_rad: list[float]
    tension_n: list[float]
    slack: list[bool]
    payload_kg: float
    mode: int
    resets: int
    uav_pos_w_m: list[float] | None
    uav_quat_w_wxyz: list[float] | None
    uav_rotor_thrust_n: list[float] | None


#: key -> (unit, what it is); the keys in the order the writer puts them
TRUTH_FIELDS: dict[str, tuple[str, str]] = {
    "t_s": ("s", "board time"),
    "theta_rad": ("rad", "bending angle of the EE normal from the base z axis (eq. 12-13)"),
    "phi_rad": ("rad", "direction of the bend in the base plane, atan2"),
    "ee_pos_b_m": ("m", "EE position in the base frame B, (3,)"),
    "ee_quat_b_wxyz": ("1", "EE orientation in B, (4,)"),
    "ee_pos_w_m": ("m", "EE position in the world frame W, (3,)"),
    "ee_quat_w_wxyz": ("1", "EE orientation in W, (4,)"),
    "joint_angles_rad": ("rad", "the plant's joint angles, plant-specific length"),
    "tension_n": ("N", "true tendon tension at the motor, (4,)"),
    "slack": ("bool", "tendon slack, (4,)"),
    "payload_kg": ("kg", "payload at the EE"),
    "mode": ("protocol.messages.Mode", "the firmware's mode"),
    "resets": ("count", "MCU resets since the board started"),
    # the flying base (`aecom-board --base flying`); null with a fixed base, absent in older files
    "uav_pos_w_m": ("m", "UAV (frame V, its FC) position in W = ENU, (3,) or null"),
    "uav_quat_w_wxyz": ("1", "UAV attitude q_W^V, V = FLU (REP-103), (4,) or null"),
    "uav_rotor_thrust_n": ("N", "the four rotors' thrusts, PX4 quad_x order M1..M4, or null"),
}
#: keys a reader fills with None when a line lacks them (written before they existed)
TRUTH_OPTIONAL_KEYS = ("uav_pos_w_m", "uav_quat_w_wxyz", "uav_rotor_thrust_n")
TRUTH_KEYS = tuple(TRUTH_FIELDS)
assert set(TRUTH_KEYS) == set(TruthRecord.__annotations__), "TRUTH_FIELDS and TruthRecord differ"


def truth_line(record: TruthRecord) -> str:
    """The record as one line of the file (no newline)."""
    return json.dumps(record)


def parse_truth_line(line: str) -> TruthRecord | None:
    """One line -> its record; None for a blank or torn line (a board stopped mid-write).
    ValueError for a complete line that is not a truth record (a key missing)."""
    line = line.strip()
    if not line:
        return None
    try:
        raw: Any = json.loads(line)
    except json.JSONDecodeError:
        return None
    if not isinstance(raw, dict):
        raise ValueError(f"truth line is not an object: {line[:60]!r}")
    for k in TRUTH_OPTIONAL_KEYS:
        raw.setdefault(k, None)
    missing = [k for k in TRUTH_KEYS if k not in raw]
    if missing:
        raise ValueError(f"truth line without {', '.join(missing)}: {line[:60]!r}")
    return cast(TruthRecord, raw)


def iter_truth(path: str | os.PathLike[str]) -> Iterator[TruthRecord]:
    """The records of a truth file in order, torn lines skipped; nothing if it does not exist."""
    try:
        f = open(path, encoding="utf-8")  # noqa: SIM115 (closed by the with below)
    except FileNotFoundError:
        return
    with f:
        for line in f:
            rec = parse_truth_line(line)
            if rec is not None:
                yield rec


def read_truth(path: str | os.PathLike[str]) -> list[TruthRecord]:
    """Every record of a truth file ([] if there is none: a real board writes none)."""
    return list(iter_truth(path))
