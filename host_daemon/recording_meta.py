"""What a recording says about itself: the `aecom` and `aecom.clock` MCAP metadata records
(version, git revision, times), the rosbag2 `metadata.yaml`, and where a recording's files are
(`resolve_paths`). Split out of `host_daemon.recording`."""

from __future__ import annotations

import datetime
import os
import subprocess
import time
from collections.abc import Mapping
from pathlib import Path

from host_daemon.ros2msgs import TOPICS, qos_yaml

__all__ = ["META_CLOCK", "META_RUN", "resolve_paths", "rosbag2_metadata", "run_metadata",
           "utc_iso"]

#: metadata record names
META_RUN = "aecom"
META_CLOCK = "aecom.clock"


def _git_revision() -> str:
    """The checkout's commit (+ "-dirty"), "" when not run from a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return rev + ("-dirty" if dirty else "")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("aecom-stack")
    except PackageNotFoundError:
        return ""


def utc_iso(t_ns: int) -> str:
    return datetime.datetime.fromtimestamp(t_ns / 1e9, datetime.UTC).isoformat(
        timespec="microseconds").replace("+00:00", "Z")


def run_metadata(**extra: object) -> dict[str, str]:
    """The `aecom` metadata record: version, git revision, start time, and `extra` (str()ed;
    None values left out)."""
    now = time.time_ns()
    out = {"version": _version(), "git_revision": _git_revision(),
           "recorder_started_utc": utc_iso(now)}
    out.update({k: str(v) for k, v in extra.items() if v is not None})
    return out

def rosbag2_metadata(mcap_name: str, counts: Mapping[str, int], t0_ns: int | None,
                      t1_ns: int | None) -> str:
    """rosbag2 `metadata.yaml` (version 9, storage `mcap`), written by hand (no YAML library)."""
    total = sum(counts.values())
    start = t0_ns or 0
    duration = (t1_ns - t0_ns) if (t0_ns is not None and t1_ns is not None) else 0
    lines = [
        "rosbag2_bagfile_information:",
        "  version: 9",
        "  storage_identifier: mcap",
        "  duration:",
        f"    nanoseconds: {duration}",
        "  starting_time:",
        f"    nanoseconds_since_epoch: {start}",
        f"  message_count: {total}",
        "  topics_with_message_count:",
    ]
    for topic, n in counts.items():
        typ = TOPICS[topic][0] if topic in TOPICS else ""
        lines += [
            "    - topic_metadata:",
            f"        name: {topic}",
            f"        type: {typ}",
            "        serialization_format: cdr",
            "        offered_qos_profiles:",
            qos_yaml(topic, indent=10),
            "        type_description_hash: ''",
            f"      message_count: {n}",
        ]
    if not counts:
        lines[-1] = "  topics_with_message_count: []"
    lines += [
        "  compression_format: ''",
        "  compression_mode: ''",
        "  relative_file_paths:",
        f"    - {mcap_name}",
        "  files:",
        f"    - path: {mcap_name}",
        "      starting_time:",
        f"        nanoseconds_since_epoch: {start}",
        "      duration:",
        f"        nanoseconds: {duration}",
        f"      message_count: {total}",
        "  custom_data: ~",
        "  ros_distro: ''",
    ]
    return "\n".join(lines) + "\n"


def resolve_paths(path: str | os.PathLike[str]) -> tuple[Path, Path | None]:
    """(the .mcap file, the rosbag2 directory or None) of a recording path: a bare `.mcap`
    file, or a directory holding `metadata.yaml` and `<name>_0.mcap`."""
    p = Path(path)
    if p.suffix == ".mcap" and not p.is_dir():
        return p, None
    return p / f"{p.name}_0.mcap", p


