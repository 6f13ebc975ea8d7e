"""Turns a recording (`host_daemon.recording`) back into arrays and the paper's figures.

    python -m aecom.replay out/run.mcap --out figures/      # or a rosbag2 directory
    aecom replay out/run.mcap --out figures/                # the same, from the aecom CLI

`load_recording(path)` reads the MCAP chunk by chunk with the `mcap` stream reader (each chunk
decompressed and CRC-checked whole before any of its messages is used) and decodes the CDR
messages with the schemas stored in the file (`mcap_ros2`'s decoder). A file cut short (a
recorder killed with SIGKILL, a full disk) is read up to its last complete chunk; the arrays
say so in `meta.complete` / `meta.error`.

Arrays (times `*.t` in seconds of the board clock, the log time of each message):

- `controller.{t, time_s, theta, phi, theta_d, phi_d, e_x, e_y, ee_roll, ee_pitch}` (N,),
  `controller.{controller, run_mode}` (str), `controller.initialized` (bool): /aecom/controller
- `tendons.{t, board_time_us, telemetry_seq, status_flags, fault_flags, mode}` (N,),
  `tendons.{torque_nm, motor_angle_rad, motor_velocity_rad_s}` (N, 4), `tendons.slack`
  (N, 4) bool: /aecom/tendons
- `imu_ee.{accel, gyro}` (N, 3), `imu_ee.quat_wxyz` (N, 4), the same for `imu_base`
- `ee_pose.{position, quat_wxyz}` (N, 3) / (N, 4), the same for `ee_pose_world`
- `truth.{t, t_s, theta, phi, payload_kg, mode, resets}` (N,), `truth.{ee_pos_b_m,
  ee_pos_w_m}` (N, 3), `truth.{ee_quat_b_wxyz, ee_quat_w_wxyz, tension_n}` (N, 4),
  `truth.slack` (N, 4) bool: /aecom/truth
- `events.{t, name, json}` (N,): /aecom/events
- `meta.{complete, error, chunks, messages}` and `meta.count.<topic>` (0-d): the file
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap_ros2.decoder import DecoderFactory

from host_daemon.api import ScanResult, iter_messages, resolve_paths
from protocol import argtypes

Arrays = dict[str, np.ndarray]


def _xyz(v: Any) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _wxyz(q: Any) -> list[float]:
    return [float(q.w), float(q.x), float(q.y), float(q.z)]


def _imu(msg: Any) -> dict[str, Any]:
    return {"accel": _xyz(msg.linear_acceleration), "gyro": _xyz(msg.angular_velocity),
            "quat_wxyz": _wxyz(msg.orientation)}


def _pose(msg: Any) -> dict[str, Any]:
    return {"position": _xyz(msg.pose.position), "quat_wxyz": _wxyz(msg.pose.orientation)}


def _fields(*names: str) -> Callable[[Any], dict[str, Any]]:
    def get(msg: Any) -> dict[str, Any]:
        return {n: (list(v) if isinstance(v, (list, tuple, np.ndarray)) else v)
                for n in names for v in (getattr(msg, n),)}
    return get


def _event(msg: Any) -> dict[str, Any]:
    text = str(msg.data)
    try:
        name = str(json.loads(text).get("event", ""))
    except (ValueError, AttributeError):
        name = ""
    return {"name": name, "json": text}


#: topic -> (array prefix, extractor)
EXTRACTORS: dict[str, tuple[str, Callable[[Any], dict[str, Any]]]] = {
    "/aecom/controller": ("controller", _fields(
        "time_s", "theta", "phi", "theta_d", "phi_d", "e_x", "e_y", "ee_roll", "ee_pitch",
        "controller", "run_mode", "initialized")),
    "/aecom/tendons": ("tendons", _fields(
        "board_time_us", "telemetry_seq", "torque_nm", "motor_angle_rad",
        "motor_velocity_rad_s", "slack", "status_flags", "fault_flags", "mode")),
    "/aecom/imu/ee": ("imu_ee", _imu),
    "/aecom/imu/base": ("imu_base", _imu),
    "/aecom/ee_pose": ("ee_pose", _pose),
    "/aecom/ee_pose_world": ("ee_pose_world", _pose),
    "/aecom/truth": ("truth", _fields(
        "t_s", "theta", "phi", "ee_pos_b_m", "ee_quat_b_wxyz", "ee_pos_w_m", "ee_quat_w_wxyz",
        "tension_n", "slack", "payload_kg", "mode", "resets")),
    "/aecom/events": ("events", _event),
}


def load_recording(path: str | os.PathLike[str]) -> Arrays:
    """The recording at `path` (a `.mcap` file or a rosbag2 directory) as numpy arrays; a
    truncated file is read up to its last complete chunk (`meta.complete` is then False)."""
    mcap_path, _ = resolve_paths(path)
    if not mcap_path.exists():
        raise FileNotFoundError(f"no recording at {path} (looked for {mcap_path})")
    factory = DecoderFactory()
    decoders: dict[int, Callable[[bytes], Any]] = {}
    rows: dict[str, dict[str, list[Any]]] = {}
    counts: dict[str, int] = {}
    res = ScanResult()
    for schema, channel, message in iter_messages(mcap_path, res):
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        ext = EXTRACTORS.get(channel.topic)
        if ext is None or schema is None:
            continue
        dec = decoders.get(schema.id)
        if dec is None:
            found = factory.decoder_for(channel.message_encoding, schema)
            if found is None:
                continue
            dec = decoders[schema.id] = found
        prefix, get = ext
        values = get(dec(message.data))
        cols = rows.setdefault(prefix, {"t": []})
        cols["t"].append(message.log_time * 1e-9)
        for k, v in values.items():
            cols.setdefault(k, []).append(v)
    out: Arrays = {}
    for prefix, cols in rows.items():
        order = np.argsort(np.asarray(cols["t"]), kind="stable")
        for k, v in cols.items():
            arr = np.asarray(v)
            if arr.dtype.kind in "US":
                arr = arr.astype(str)
            out[f"{prefix}.{k}"] = arr[order]
    out["meta.complete"] = np.asarray(res.complete)
    out["meta.error"] = np.asarray(res.error)
    out["meta.chunks"] = np.asarray(res.chunks)
    out["meta.messages"] = np.asarray(res.messages)
    for topic, n in counts.items():
        out[f"meta.count.{topic}"] = np.asarray(n)
    return out


def topic_counts(rec: Arrays) -> dict[str, int]:
    """Messages per topic of a loaded recording."""
    pre = "meta.count."
    return {k[len(pre):]: int(v) for k, v in rec.items() if k.startswith(pre)}


def default_out_dir(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    return p.parent / f"{p.stem if p.suffix == '.mcap' else p.name}_figures"


def build_parser() -> argparse.ArgumentParser:
    """`python -m aecom.replay`'s parser."""
    ap = argtypes.ArgumentParser(prog="python -m aecom.replay",
                                 description="figures from an aecom recording")
    ap.add_argument("file", type=argtypes.existing_path,
                    help="a .mcap file or a rosbag2 directory")
    ap.add_argument("--out", type=argtypes.new_dir,
                    help="output folder (default: FILE_figures next to it)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(list(argv) if argv is not None else None)
    except SystemExit as e:  # a usage error (printed, one line) or --help: the code, returned
        return e.code if isinstance(e.code, int) else 2
    from aecom.figures import make_figures

    try:
        rec = load_recording(args.file)
    except (FileNotFoundError, OSError) as e:
        print(f"aecom replay: {e}", file=sys.stderr)
        return 2
    out = args.out if args.out is not None else default_out_dir(args.file)
    written = make_figures(rec, out)
    state = "complete" if bool(rec["meta.complete"]) else (
        f"truncated, read up to its last complete chunk ({rec['meta.error']})")
    print(f"{args.file}: {int(rec['meta.messages'])} messages in {int(rec['meta.chunks'])} "
          f"chunks, {state}")
    for p in written:
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
