"""Recording of daemon runs as MCAP with ROS 2 message schemas (Foxglove, `ros2 bag play`).

One telemetry frame of the daemon becomes, at the board's time stamp:

- `/aecom/imu/ee`, `/aecom/imu/base` (`sensor_msgs/msg/Imu`): raw counts in SI (catalogue
  scales), orientation of the Mahony filters;
- `/aecom/ee_pose` (`geometry_msgs/msg/PoseStamped`, frame B): eq. 12 and the
  constant-curvature rotation; `/aecom/ee_pose_world` (frame W): eq. 1-2;
- `/tf` (`tf2_msgs/msg/TFMessage`): the moving transforms W->V and B->E; `/tf_static` once
  (at the first frame, offered transient_local as `ros2 bag` records it): V->B, E->imu_ee,
  V->imu_base. Frame ids are `Frames` (the config's [frames]; default W, V, B, E);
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
first frame the recorder sees (0 with a daemon that keeps `time_s` on the board clock). A
recorder attached to a daemon (`wall_clock=True`) anchors that clock to the wall clock: every
log time and stamp is shifted by `log_time_offset_ns` = the UTC time of the first frame minus
its board time, so Foxglove and `ros2 bag info` show the date of the run, not 1970; the
offset is in the `aecom.clock` metadata record (`aecom.replay.load_recording` subtracts it).

Metadata records: `aecom` at the start (the stack's version, its git revision when it runs
from a checkout, the recorder's start time, and what the caller passes: the daemon's
configuration as TOML, the seed, the command line) and `aecom.clock` at the first frame.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, cast

from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import EncoderFunction, serialize_dynamic

from host_daemon.mcap_fast import FastMessages
from host_daemon.recording_meta import (
    META_CLOCK,
    META_RUN,
    resolve_paths,
    rosbag2_metadata,
    run_metadata,
    utc_iso,
)
from host_daemon.ros2msgs import (
    _DICT_BUILDERS,
    _FAST_ENCODERS,
    DEFAULT_FRAMES,
    TOPICS,
    Frames,
    Snapshot,
    frame_of,
    qos_yaml,
    quat_from_rot,
    seconds_to_ns,
    static_tf_list,
    tf_message_cdr,
    truth_messages,
)
from host_daemon.sample import CycleSample, imu_si

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

__all__ = ["TOPICS", "Frames", "Recorder", "ScanResult", "Snapshot", "imu_si",
           "iter_messages", "quat_from_rot", "recover", "resolve_paths", "run_metadata"]

#: metadata record names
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
                 every_n: int = 1, fsync: bool = False, fast_cdr: bool = True,
                 frames: Frames = DEFAULT_FRAMES, wall_clock: bool = True,
                 metadata: Mapping[str, str] | None = None) -> None:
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
        self._messages = FastMessages(self._w, chunk_size)
        self._w.add_metadata(META_RUN, dict(metadata) if metadata is not None
                             else run_metadata())
        self.frames = frames
        #: anchor the board clock to the wall clock at the first attached frame
        self.wall_clock = bool(wall_clock)
        #: added to every log time and stamp (the board clock's UTC epoch; 0: not anchored)
        self.log_time_offset_ns = 0
        self._static_written = False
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
        #: the attached daemon's (or a hand-set) board clock at its first frame, s
        self.first_board_time_s: float | None = None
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
            cid = self._w.register_channel(
                topic=topic, message_encoding=MessageEncoding.CDR,
                schema_id=self._schema(topic),
                metadata={"offered_qos_profiles": qos_yaml(topic)})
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
        t = self.log_time_ns(st.time_s if snap.board_time_s is None else snap.board_time_s)
        self._now_ns = t
        if not self._static_written:
            self._static_written = True
            self._add("/tf_static", tf_message_cdr(
                t, static_tf_list(self.base_offset_m, self.frames)), t)
        f = frame_of(snap, t, self.arm_length_m, self.base_offset_m, self.frames)
        if self.fast_cdr:
            for topic, enc in _FAST_ENCODERS:
                self._add(topic, enc(f), t)
        else:
            for topic, to_dict in _DICT_BUILDERS:
                self.write(topic, to_dict(f), t)
        self._maybe_flush()

    def log_time_ns(self, board_time_s: float) -> int:
        """The log time (and stamp) of a board time: ns, shifted to the wall clock once the
        recorder has anchored it."""
        return seconds_to_ns(board_time_s) + self.log_time_offset_ns

    def anchor(self, board_time_s: float, wall_ns: int | None = None) -> None:
        """Anchors the board clock: `board_time_s` happened at `wall_ns` (default: now, UTC).
        Writes the `aecom.clock` record; a second call is ignored."""
        if self.first_board_time_s is not None:
            return
        self.first_board_time_s = board_time_s
        wall = time.time_ns() if wall_ns is None else int(wall_ns)
        if self.wall_clock:
            self.log_time_offset_ns = max(0, wall - seconds_to_ns(board_time_s))
        self._w.add_metadata(META_CLOCK, {
            "first_frame_utc": utc_iso(wall), "first_frame_unix_ns": str(wall),
            "first_frame_board_time_s": repr(board_time_s),
            "log_time_offset_ns": str(self.log_time_offset_ns),
            "log_time": ("board clock + log_time_offset_ns (the UTC time of the first frame "
                         "minus its board time)") if self.wall_clock else "board clock"})

    def _add(self, topic: str, data: bytes, t_ns: int) -> None:
        """One already CDR-encoded message on a registered per-frame topic."""
        if self.closed:
            raise ValueError("the recorder is closed")
        n = self.counts.get(topic, 0)
        self._messages.add(self._channels[topic], t_ns, data, n)
        self.counts[topic] = n + 1
        if self.t_first_ns is None or t_ns < self.t_first_ns:
            self.t_first_ns = t_ns
        if self.t_last_ns is None or t_ns > self.t_last_ns:
            self.t_last_ns = t_ns

    def record_event(self, name: str, payload: Mapping[str, Any],
                     t_s: float | None = None) -> None:
        """One daemon event as JSON on /aecom/events, at t_s (default: the last frame's)."""
        if t_s is not None:
            t = self.log_time_ns(t_s)
        elif self._static_written or not (self.wall_clock and self._detach):
            t = self._now_ns
        else:  # before the first frame of a daemon: the wall clock
            t = time.time_ns()
        board_s = (t - self.log_time_offset_ns) / 1e9
        text = json.dumps({"event": name, "t_s": board_s, "payload": dict(payload)},
                          default=str, sort_keys=True)
        self.write("/aecom/events", {"data": text}, t)
        self._maybe_flush()

    def record_truth(self, rec: Mapping[str, Any]) -> None:
        """One line of the board's truth file (`aecom-board --truth`) at its board time t_s."""
        t = self.log_time_ns(float(rec["t_s"]))
        for topic, msg in truth_messages(rec, t, self.frames):
            self.write(topic, msg, t)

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
        frames = getattr(daemon.cfg, "frames", None)
        if frames is not None and self.frames == DEFAULT_FRAMES:
            self.frames = Frames(**{k: getattr(frames, k) for k in Frames.__dataclass_fields__})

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
            self.anchor(st.time_s + self._t_offset_s)
        return Snapshot.of(sample, board_time_s=st.time_s + self._t_offset_s)

    def detach(self) -> None:
        while self._detach:
            self._detach.pop()()

    # -------------------------------------------------------------------------- the end
    def _write_metadata(self) -> None:
        assert self.bag_dir is not None
        text = rosbag2_metadata(self.mcap_path.name, self.counts, self.t_first_ns,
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
    #: the file's metadata records, name -> key -> value
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def log_time_offset_ns(self) -> int:
        """What the recorder added to the board clock (`aecom.clock`; 0 if none)."""
        try:
            return int(self.metadata.get(META_CLOCK, {}).get("log_time_offset_ns", 0))
        except ValueError:
            return 0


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
                    elif isinstance(r, Metadata):
                        res.metadata[r.name] = dict(r.metadata)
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
        copied: set[str] = set()
        for schema, ch, msg in iter_messages(src_mcap, res):
            for name in res.metadata.keys() - copied:  # read ahead of the messages they precede
                w.add_metadata(name, res.metadata[name])
                copied.add(name)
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
        for name in res.metadata.keys() - copied:
            w.add_metadata(name, res.metadata[name])
        w.finish()  # type: ignore[no-untyped-call]
    if dst_dir is not None:
        (dst_dir / "metadata.yaml").write_text(
            rosbag2_metadata(dst_mcap.name, counts, t0, t1), encoding="utf-8")
    return res
