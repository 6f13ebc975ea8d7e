"""Recording of daemon runs as MCAP with ROS 2 message schemas (Foxglove, `ros2 bag play`).

One telemetry frame of the daemon becomes, at the board's time stamp:

- `/aecom/imu/ee`, `/aecom/imu/base` (`sensor_msgs/msg/Imu`): raw counts in SI (catalogue
  scales), orientation of the Mahony filters;
- `/aecom/ee_pose` (`geometry_msgs/msg/PoseStamped`, frame B): eq. 12 and the
  constant-curvature rotation; `/aecom/ee_pose_world` (frame W): eq. 1-2;
- `/tf` (`tf2_msgs/msg/TFMessage`): W->V, V->B, B->E, E->imu_ee, V->imu_base;
- `/aecom/tendons` (`aecom_msgs/msg/TendonState`): torques, motor angles and speeds, slack
  bits, flags, mode;
- `/aecom/controller` (`aecom_msgs/msg/ControllerState`): theta, phi, targets, the eq. 17-19
  error, controller, run mode;

plus `/aecom/events` (`std_msgs/msg/String`, one JSON object per daemon event) and, from the
emulated board's truth file, `/aecom/truth` (`aecom_msgs/msg/GroundTruth`) and
`/aecom/truth/ee_pose` (`geometry_msgs/msg/PoseStamped`, frame B).

Crash safety: the file is chunked (`chunk_size`, default 128 KiB, and at least every
`flush_interval_s` of wall time) and every chunk goes to the operating system as soon as it is
complete, so a recorder killed with SIGKILL leaves a file readable up to its last complete
chunk (`aecom.replay.load_recording` reads it; `recover` rewrites it into a complete MCAP that
any reader opens). `close()` writes the summary and the rosbag2 `metadata.yaml`.

Clock: log times and header stamps are the board's clock in nanoseconds, the clock of the
truth file's `t_s`: `ArmState.time_s` plus (the telemetry's `board_time_us` - `time_s`) at the
first frame the recorder sees (0 with a daemon that keeps `time_s` on the board clock).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, cast

from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import EncoderFunction, serialize_dynamic

from host_daemon.kinematics import ERROR_FORMS, ee_pose_world, rotation_b_e
from host_daemon.ros2msgs import (
    _DICT_BUILDERS,
    _FAST_ENCODERS,
    FRAME_B,
    Q_IDENTITY,
    TOPICS,
    Snapshot,
    _Frame,
    _pose_msg,
    quat_from_rot,
    seconds_to_ns,
    stamp,
)
from host_daemon.sample import CycleSample, imu_si

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

__all__ = ["TOPICS", "Recorder", "ScanResult", "Snapshot", "imu_si", "iter_messages",
           "quat_from_rot", "recover", "resolve_paths"]

# ------------------------------------------------------------------------------------------------
# the file underneath: every write goes to the OS at once (records are written whole)
# ------------------------------------------------------------------------------------------------

class _SyncFile:
    """Unbuffered binary file for the MCAP writer: each write() reaches the kernel before it
    returns, so a SIGKILL loses at most the record being written (and the chunk in memory)."""

    def __init__(self, path: Path, fsync: bool) -> None:
        self._f = io.FileIO(path, "wb")
        self._fsync = fsync
        self.written = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        total = len(view)
        while view:
            n = self._f.write(view)
            if n is None:  # pragma: no cover - only for non-blocking files
                continue
            view = view[n:]
        self.written += total
        if self._fsync and total:
            os.fsync(self._f.fileno())
        return total

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        if self._fsync:
            os.fsync(self._f.fileno())

    def seekable(self) -> bool:
        return False

    def close(self) -> None:
        self._f.close()


_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}


def _rosbag2_metadata(mcap_name: str, counts: Mapping[str, int], t0_ns: int | None,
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
            "        offered_qos_profiles: []",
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


# ------------------------------------------------------------------------------------------------
# the recorder
# ------------------------------------------------------------------------------------------------

class Recorder:
    """Writes one run as MCAP (ROS 2 profile, CDR messages, ros2msg schemas).

    `path` ending in `.mcap`: a bare MCAP file. Anything else: a rosbag2 directory (created;
    must not hold a recording) with `metadata.yaml` and `<dirname>_0.mcap`, which
    `ros2 bag play DIR`, `rosbags` and Foxglove open.
    """

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = 128 * 1024,
                 flush_interval_s: float = 1.0, compression: str = "zstd",
                 arm_length_m: float = 0.40, base_offset_m: float = 0.05,
                 every_n: int = 1, fsync: bool = False, fast_cdr: bool = True) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}")
        if chunk_size < 1024:
            raise ValueError("chunk_size must be >= 1024 bytes")
        if every_n < 1:
            raise ValueError("every_n must be >= 1")
        self.mcap_path, self.bag_dir = resolve_paths(path)
        self.path = self.bag_dir or self.mcap_path
        if self.bag_dir is not None:
            self.bag_dir.mkdir(parents=True, exist_ok=True)
            if (self.bag_dir / "metadata.yaml").exists() or self.mcap_path.exists():
                raise FileExistsError(f"{self.bag_dir} already holds a recording")
        self.arm_length_m = float(arm_length_m)
        self.base_offset_m = float(base_offset_m)
        self.every_n = int(every_n)
        self.flush_interval_s = float(flush_interval_s)
        self._file = _SyncFile(self.mcap_path, fsync)
        self._w = McapWriter(cast(IO[Any], self._file), chunk_size=chunk_size,
                             compression=_COMPRESSION[compression])
        self._w.start(profile="ros2", library="aecom host_daemon.recording")
        #: schema name -> schema id, and -> the generic (dict) CDR encoder
        self._schemas: dict[str, int] = {}
        self._encoders: dict[str, EncoderFunction] = {}
        self.counts: dict[str, int] = {}
        self.t_first_ns: int | None = None
        self.t_last_ns: int | None = None
        self.frames_seen = 0
        self.closed = False
        self._last_written = self._file.written
        self._last_flush = time.monotonic()
        self._now_ns = 0
        self._detach: list[Callable[[], None]] = []
        self._t_offset_s: float | None = None
        #: set when writing failed while attached (e.g. a full disk); recording then stops
        self.error: Exception | None = None
        self.fast_cdr = bool(fast_cdr)
        self._channels: dict[str, int] = {}
        for topic in TOPICS:
            if not topic.startswith("/aecom/truth"):
                self._channel(topic)
        if self.bag_dir is not None:
            self._write_metadata()

    # -------------------------------------------------------------------------- low level
    def _schema(self, topic: str) -> int:
        """The id of a topic's schema (ros2msg encoding), registered on first use."""
        name, text = TOPICS[topic]
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._w.register_schema(name, SchemaEncoding.ROS2, text.encode())
            self._schemas[name] = sid
        return sid

    def _channel(self, topic: str) -> int:
        """The channel of a topic (CDR messages), registered on first use."""
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._w.register_channel(topic=topic, message_encoding=MessageEncoding.CDR,
                                           schema_id=self._schema(topic))
            self._channels[topic] = cid
        return cid

    def _encoder(self, topic: str) -> EncoderFunction:
        name, text = TOPICS[topic]
        enc = self._encoders.get(name)
        if enc is None:
            enc = self._encoders[name] = serialize_dynamic(name, text)[name]
        return enc

    def write(self, topic: str, msg: Mapping[str, Any], t_ns: int) -> None:
        """One message (a dict in the topic's schema) at log time t_ns."""
        if self.closed:
            raise ValueError("the recorder is closed")
        self._channel(topic)
        self._add(topic, self._encoder(topic)(msg), t_ns)

    def _maybe_flush(self) -> None:
        """A chunk closed by size went out already; close a partial one after the interval."""
        now = time.monotonic()
        if self._file.written != self._last_written:
            self._last_written = self._file.written
            self._last_flush = now
        elif now - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Closes the chunk in progress and hands it to the OS."""
        self._w.flush()  # type: ignore[no-untyped-call]
        self._last_written = self._file.written
        self._last_flush = time.monotonic()

    # -------------------------------------------------------------------------- frames
    def record(self, snap: Snapshot) -> None:
        """All per-frame topics of one telemetry frame."""
        self.frames_seen += 1
        if (self.frames_seen - 1) % self.every_n:
            return
        st = snap.state
        t = seconds_to_ns(st.time_s if snap.board_time_s is None else snap.board_time_s)
        self._now_ns = t
        # poses: R_B^E (the constant-curvature rotation), T_W^E = T_W^V T_V^B T_B^E (eq. 1-2)
        r_b_e = rotation_b_e(st.theta_rad, st.phi_rad)
        t_w_e = ee_pose_world(snap.uav_position_m, snap.uav_quat_wxyz, self.base_offset_m,
                              st.theta_rad, st.phi_rad, self.arm_length_m)
        if snap.error is not None:  # what the controller used
            e_x, e_y = snap.error
        elif math.isnan(snap.theta_d) or math.isnan(snap.phi_d):
            e_x = e_y = math.nan
        else:
            e_x, e_y = ERROR_FORMS[snap.error_form](st.theta_rad, st.phi_rad, snap.theta_d,
                                                    snap.phi_d)
        f = _Frame(t=t, snap=snap, q_b_e=quat_from_rot(r_b_e),
                   p_w_e=(float(t_w_e[0, 3]), float(t_w_e[1, 3]), float(t_w_e[2, 3])),
                   q_w_e=quat_from_rot(t_w_e[:3, :3]), e_x=e_x, e_y=e_y,
                   base_offset_m=self.base_offset_m)
        if self.fast_cdr:
            for topic, enc in _FAST_ENCODERS:
                self._add(topic, enc(f), t)
        else:
            for topic, to_dict in _DICT_BUILDERS:
                self.write(topic, to_dict(f), t)
        self._maybe_flush()

    def _add(self, topic: str, data: bytes, t_ns: int) -> None:
        """One already CDR-encoded message on a registered per-frame topic."""
        if self.closed:
            raise ValueError("the recorder is closed")
        n = self.counts.get(topic, 0)
        self._w.add_message(
            channel_id=self._channels[topic], log_time=t_ns, data=data, publish_time=t_ns,
            sequence=n)
        self.counts[topic] = n + 1
        if self.t_first_ns is None or t_ns < self.t_first_ns:
            self.t_first_ns = t_ns
        if self.t_last_ns is None or t_ns > self.t_last_ns:
            self.t_last_ns = t_ns

    def record_event(self, name: str, payload: Mapping[str, Any],
                     t_s: float | None = None) -> None:
        """One daemon event as JSON on /aecom/events, at t_s (default: the last frame's)."""
        t = self._now_ns if t_s is None else seconds_to_ns(t_s)
        text = json.dumps({"event": name, "t_s": t / 1e9, "payload": dict(payload)},
                          default=str, sort_keys=True)
        self.write("/aecom/events", {"data": text}, t)
        self._maybe_flush()

    def record_truth(self, rec: Mapping[str, Any]) -> None:
        """One line of the board's truth file (`aecom-board --truth`) at its board time t_s."""
        t = seconds_to_ns(float(rec["t_s"]))
        hdr = {"stamp": stamp(t), "frame_id": FRAME_B}
        q_b = [float(x) for x in rec.get("ee_quat_b_wxyz", Q_IDENTITY)]
        p_b = [float(x) for x in rec.get("ee_pos_b_m", (0.0, 0.0, 0.0))]
        self.write("/aecom/truth", {
            "header": hdr, "t_s": float(rec["t_s"]), "theta": float(rec.get("theta_rad", 0.0)),
            "phi": float(rec.get("phi_rad", 0.0)), "ee_pos_b_m": p_b, "ee_quat_b_wxyz": q_b,
            "ee_pos_w_m": [float(x) for x in rec.get("ee_pos_w_m", (0.0, 0.0, 0.0))],
            "ee_quat_w_wxyz": [float(x) for x in rec.get("ee_quat_w_wxyz", Q_IDENTITY)],
            "joint_angles_rad": [float(x) for x in rec.get("joint_angles_rad", ())],
            "tension_n": [float(x) for x in rec.get("tension_n", (0.0,) * 4)],
            "slack": [bool(x) for x in rec.get("slack", (False,) * 4)],
            "payload_kg": float(rec.get("payload_kg", 0.0)),
            "mode": int(rec.get("mode", 0)) & 0xFF, "resets": int(rec.get("resets", 0))}, t)
        self.write("/aecom/truth/ee_pose", _pose_msg(t, FRAME_B, p_b, q_b), t)
        if rec.get("uav_pos_w_m") is not None:  # a flying base: its true W -> V as V_truth
            from host_daemon.ros2msgs import FRAME_W, _tf

            self.write("/tf", {"transforms": [_tf(t, FRAME_W, "V_truth", rec["uav_pos_w_m"],
                                                  rec["uav_quat_w_wxyz"])]}, t)

    def add_truth_file(self, path: str | os.PathLike[str]) -> int:
        """Merges a truth file (JSON lines) in; a torn last line is skipped. Returns the count."""
        n = 0
        with open(path, encoding="utf-8") as f:
            for line in f:
                line = line.strip()
                if not line:
                    continue
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(rec, dict) and "t_s" in rec:
                    self.record_truth(rec)
                    n += 1
        self.flush()
        return n

    # -------------------------------------------------------------------------- the daemon
    def attach(self, daemon: Any) -> None:
        """Records `daemon` from now on: a subscriber to its `CycleSample`s (one Snapshot per
        telemetry frame: the raw IMU in SI, the board time, the target and the error its
        controller used) and an event listener."""
        arm = daemon.cfg.arm
        self.arm_length_m = float(arm.length_m)
        self.base_offset_m = float(arm.base_offset_m)

        def failed(exc: Exception) -> None:
            # a recorder must never take the control loop down: stop recording, say so once
            self.error = exc
            with contextlib.suppress(Exception):
                daemon.log.error("recording_failed", path=str(self.path), error=repr(exc))

        def on_sample(sample: CycleSample) -> None:
            if self.closed or self.error is not None:
                return
            try:
                self.record(self.snapshot_of(sample))
            except Exception as exc:
                failed(exc)

        def on_event(name: str, payload: dict[str, Any]) -> None:
            if self.closed or self.error is not None:
                return
            try:
                self.record_event(name, payload)
            except Exception as exc:
                failed(exc)

        unsubscribe = daemon.subscribe(on_sample)
        daemon.event_listeners.append(on_event)

        def undo() -> None:
            unsubscribe()
            with contextlib.suppress(ValueError):
                daemon.event_listeners.remove(on_event)

        self._detach.append(undo)

    def snapshot_of(self, sample: CycleSample) -> Snapshot:
        """The Snapshot of one of the daemon's samples, on the recording's clock: the board's
        (`board_time_us`), continued by the daemon's unwrapped clock."""
        st = sample.state
        if self._t_offset_s is None:
            self._t_offset_s = int(sample.telemetry.board_time_us) * 1e-6 - st.time_s
        return Snapshot.of(sample, board_time_s=st.time_s + self._t_offset_s)

    def detach(self) -> None:
        while self._detach:
            self._detach.pop()()

    # -------------------------------------------------------------------------- the end
    def _write_metadata(self) -> None:
        assert self.bag_dir is not None
        text = _rosbag2_metadata(self.mcap_path.name, self.counts, self.t_first_ns,
                                 self.t_last_ns)
        tmp = self.bag_dir / "metadata.yaml.tmp"
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(self.bag_dir / "metadata.yaml")

    def close(self) -> None:
        """Detaches, writes the last chunk, the summary and footer, and metadata.yaml."""
        if self.closed:
            return
        self.detach()
        self.closed = True
        try:
            self._w.finish()  # type: ignore[no-untyped-call]
        except Exception:
            if self.error is None:
                raise
            # writing had failed already (and was reported): the file ends at its last chunk
        finally:
            with contextlib.suppress(OSError):
                self._file.close()
        if self.bag_dir is not None:
            self._write_metadata()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------------------------------
# reading back, tolerant of a truncated file
# ------------------------------------------------------------------------------------------------

@dataclass
class ScanResult:
    """What `iter_records` found: whether the file ended properly, and why it stopped."""

    complete: bool = False
    chunks: int = 0
    messages: int = 0
    error: str = ""
    #: byte offset after the last record read whole
    good_bytes: int = 0
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)


def iter_messages(mcap_path: str | os.PathLike[str], result: ScanResult | None = None
                  ) -> Iterable[tuple[Schema | None, Channel, Message]]:
    """The messages of an MCAP file in file order, chunk by chunk (each chunk is decompressed
    and CRC-checked whole before any of its messages is yielded). Stops quietly at the first
    record that cannot be read (a truncated or torn tail) and notes why in `result`."""
    res = result if result is not None else ScanResult()
    with open(mcap_path, "rb") as f:
        reader = StreamReader(cast(IO[bytes], f), emit_chunks=True, validate_crcs=True)
        footer = False
        try:
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    inner = breakup_chunk(rec, validate_crc=True)
                    res.chunks += 1
                else:
                    inner = [rec]
                res.good_bytes = f.tell()
                for r in inner:
                    if isinstance(r, Schema):
                        res.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        res.channels[r.id] = r
                    elif isinstance(r, Message):
                        ch = res.channels.get(r.channel_id)
                        if ch is None:
                            continue
                        res.messages += 1
                        yield (res.schemas.get(ch.schema_id), ch, r)
                    elif isinstance(r, Footer):
                        footer = True
            res.complete = footer  # the footer and the closing magic were read
        except Exception as exc:  # a torn tail: EndOfFile, CRC, decompression, struct errors
            res.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def recover(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> ScanResult:
    """Rewrites a recording cut short (e.g. by SIGKILL) into a complete one: every message of
    its complete chunks, with summary and footer (and metadata.yaml for a directory `dst`), so
    readers that need the summary (rosbags, `ros2 bag play`) open it. `src` and `dst` are
    recording paths (a `.mcap` file or a rosbag2 directory)."""
    src_mcap, _ = resolve_paths(src)
    dst_mcap, dst_dir = resolve_paths(dst)
    if dst_dir is not None:
        dst_dir.mkdir(parents=True, exist_ok=True)
    res = ScanResult()
    counts: dict[str, int] = {}
    t0: int | None = None
    t1: int | None = None
    with open(dst_mcap, "wb") as out:
        w = McapWriter(out, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="host_daemon.recording.recover")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for schema, ch, msg in iter_messages(src_mcap, res):
            if ch.id not in channel_ids:
                sid = 0
                if schema is not None:
                    if schema.id not in schema_ids:
                        schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding,
                                                                  schema.data)
                    sid = schema_ids[schema.id]
                channel_ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid,
                                                        ch.metadata)
            w.add_message(channel_ids[ch.id], msg.log_time, msg.data, msg.publish_time,
                          msg.sequence)
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
            t0 = msg.log_time if t0 is None else min(t0, msg.log_time)
            t1 = msg.log_time if t1 is None else max(t1, msg.log_time)
        w.finish()  # type: ignore[no-untyped-call]
    if dst_dir is not None:
        (dst_dir / "metadata.yaml").write_text(
            _rosbag2_metadata(dst_mcap.name, counts, t0, t1), encoding="utf-8")
    return res
