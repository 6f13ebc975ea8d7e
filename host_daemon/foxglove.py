"""The live view: a Foxglove WebSocket server (foxglove-sdk) fed by the daemon's `CycleSample`s.

    aecom-daemon --port /dev/ttyACM0 --foxglove            # ws://127.0.0.1:8765
    aecom-daemon --port ... --foxglove 0.0.0.0:8765        # reachable from the lab's network

Open Foxglove (app or app.foxglove.dev) -> "Open connection" -> `ws://HOST:8765`.

Channels: the recorder's (`host_daemon.ros2msgs.TOPICS`: the same topics, ROS 2 schema names,
`ros2msg` schema text and CDR bytes as a recording, so a layout made on a live arm opens a
recording and back), `/tf_static` (sent again every second and to each new subscriber, since
a WebSocket has no latching) and, live only (`LIVE_ONLY`):

- `/aecom/arm` (`foxglove.SceneUpdate`, JSON): the arm drawn from the estimated configuration
  (theta, phi) in the base frame: the 5 backbone segments and the 6 disks of the constant-
  curvature model (eq. 12, `segment_poses`), and the target (theta_d, phi_d) beside it as a
  translucent ghost.

Ground truth is not the daemon's to serve (it never passes through it): `aecom run`'s scenario
process, which owns the emulated board's truth file, calls `log_truth` on its own server and
the truth topics (`/aecom/truth`, `/aecom/truth/ee_pose`) appear then.

Cost: a message is encoded only for a channel a client subscribes to; without clients a frame
costs a few `has_sinks` calls. The SDK's server runs on its own threads; `log` never blocks the
loop (a slow client loses messages, the SDK's backlog is bounded).
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import foxglove

from host_daemon.kinematics import forward_kinematics, rotation_b_e
from host_daemon.ros2msgs import (
    _FAST_ENCODERS,
    DEFAULT_FRAMES,
    TOPICS,
    Frames,
    Snapshot,
    frame_of,
    quat_from_rot,
    seconds_to_ns,
    static_tf_list,
    tf_message_cdr,
    truth_messages,
)
from host_daemon.sample import CycleSample

__all__ = ["DEFAULT_ADDRESS", "LIVE_ONLY", "N_SEGMENTS", "LiveView", "arm_scene",
           "parse_address", "segment_poses"]

DEFAULT_ADDRESS = "127.0.0.1:8765"
#: the arm's segments (5 x 80 mm, docs/simulator.md); the model has N_SEGMENTS + 1 disks
N_SEGMENTS = 5
#: channels of the live view that a recording does not have: topic -> (schema name, encoding)
LIVE_ONLY: dict[str, tuple[str, str]] = {"/aecom/arm": ("foxglove.SceneUpdate", "json")}
SCENE_RATE_HZ = 30.0
STATIC_TF_PERIOD_S = 1.0
#: messages queued per client before the oldest are dropped (~0.5 s of every channel)
MESSAGE_BACKLOG = 1024
_BACKBONE_DIAMETER_M = 0.006
_DISK_THICKNESS_M = 0.004
_DISK_MARGIN_M = 0.008
_PER_FRAME_TOPICS = ("/tf_static", *(topic for topic, _ in _FAST_ENCODERS))
_SCENE_SCHEMA = {"title": "foxglove.SceneUpdate", "type": "object",
                 "description": "An update to the entities of a 3D scene (Foxglove schema)"}

Pose = tuple[tuple[float, float, float], tuple[float, float, float, float]]


def parse_address(text: str | None) -> tuple[str, int]:
    """(host, port) of `[HOST:]PORT` (None: the default 127.0.0.1:8765)."""
    host, _, port = (text or DEFAULT_ADDRESS).rpartition(":")
    return (host.strip("[]") or "127.0.0.1"), int(port)


def segment_poses(theta: float, phi: float, length_m: float, n: int = N_SEGMENTS
                  ) -> list[Pose]:
    """The pose in B of disk k = 0..n along the constant-curvature arc (position, [w, x, y, z]):
    at arc fraction s = k/n the arm is the arc of bend theta*s and length l*s (eq. 12), its
    frame R_B^E(theta*s, phi)."""
    out: list[Pose] = []
    for k in range(n + 1):
        s = k / n
        out.append((forward_kinematics(theta * s, phi, length_m * s),
                    quat_from_rot(rotation_b_e(theta * s, phi))))
    return out


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _pose_json(p: tuple[float, float, float], q: tuple[float, float, float, float]
               ) -> dict[str, Any]:
    return {"position": {"x": p[0], "y": p[1], "z": p[2]},
            "orientation": {"x": q[1], "y": q[2], "z": q[3], "w": q[0]}}


def _cylinder(p: tuple[float, float, float], q: tuple[float, float, float, float],
              diameter: float, height: float, rgba: tuple[float, ...]) -> dict[str, Any]:
    return {"pose": _pose_json(p, q), "size": {"x": diameter, "y": diameter, "z": height},
            "bottom_scale": 1.0, "top_scale": 1.0,
            "color": dict(zip("rgba", rgba, strict=True))}


def _entity(t_ns: int, frame: str, eid: str, cylinders: list[dict[str, Any]]
            ) -> dict[str, Any]:
    return {"timestamp": _stamp(t_ns), "frame_id": frame, "id": eid,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": True, "metadata": [],
            "arrows": [], "cubes": [], "spheres": [], "cylinders": cylinders, "lines": [],
            "triangles": [], "texts": [], "models": []}


def arm_entities(prefix: str, t_ns: int, frame: str, theta: float, phi: float,
                 length_m: float, disk_radius_m: float, rgba: tuple[float, ...]
                 ) -> list[dict[str, Any]]:
    """`<prefix>/disks` (disk k at arc fraction k/n) and `<prefix>/backbone` (segment k between
    disks k-1 and k, drawn at its middle along the local tangent z)."""
    disks = segment_poses(theta, phi, length_m)
    d_disk = 2 * (disk_radius_m + _DISK_MARGIN_M)
    mids = segment_poses(theta, phi, length_m, 2 * N_SEGMENTS)[1::2]
    seg_len = length_m / N_SEGMENTS
    return [
        _entity(t_ns, frame, f"{prefix}/disks",
                [_cylinder(p, q, d_disk, _DISK_THICKNESS_M, rgba) for p, q in disks]),
        _entity(t_ns, frame, f"{prefix}/backbone",
                [_cylinder(p, q, _BACKBONE_DIAMETER_M, seg_len, rgba) for p, q in mids]),
    ]


def arm_scene(t_ns: int, frame: str, theta: float, phi: float, length_m: float,
              disk_radius_m: float, target: tuple[float, float] | None = None
              ) -> dict[str, Any]:
    """The `/aecom/arm` SceneUpdate (JSON): the estimate, and the target as a ghost (removed
    when there is none)."""
    ents = arm_entities("arm", t_ns, frame, theta, phi, length_m, disk_radius_m,
                        (0.85, 0.55, 0.15, 1.0))
    deletions: list[dict[str, Any]] = []
    if target is not None and math.isfinite(target[0]) and math.isfinite(target[1]):
        ents += arm_entities("target", t_ns, frame, target[0], target[1], length_m,
                             disk_radius_m, (0.2, 0.6, 1.0, 0.35))
    else:
        deletions = [{"timestamp": _stamp(t_ns), "type": 0, "id": f"target/{part}"}
                     for part in ("disks", "backbone")]
    return {"deletions": deletions, "entities": ents}


class LiveView:
    """A Foxglove WebSocket server for one daemon (`attach`) and, on `aecom run`'s side,
    its ground truth (`log_truth`). `port=0` picks a free port (`self.port` tells)."""

    #: where --foxglove without a value serves
    DEFAULT_ADDRESS = DEFAULT_ADDRESS

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, *,
                 frames: Frames = DEFAULT_FRAMES, arm_length_m: float = 0.40,
                 base_offset_m: float = 0.05, disk_radius_m: float = 0.025,
                 scene_rate_hz: float = SCENE_RATE_HZ, wall_clock: bool = True,
                 name: str = "aecom") -> None:
        self.frames = frames
        self.arm_length_m = float(arm_length_m)
        self.base_offset_m = float(base_offset_m)
        self.disk_radius_m = float(disk_radius_m)
        self.scene_period_s = 1.0 / scene_rate_hz
        self.wall_clock = wall_clock
        self._ctx = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        for topic in TOPICS:
            if not topic.startswith("/aecom/truth"):
                self._channel(topic)
        self._scene = foxglove.Channel(
            "/aecom/arm", message_encoding="json", context=self._ctx,
            schema=foxglove.Schema(name=LIVE_ONLY["/aecom/arm"][0], encoding="jsonschema",
                                   data=json.dumps(_SCENE_SCHEMA).encode()))
        self._server = foxglove.start_server(name=name, host=host, port=port,
                                             context=self._ctx,
                                             message_backlog_size=MESSAGE_BACKLOG)
        self.host = host
        self.port = int(self._server.port)
        #: the board clock's UTC epoch once anchored (as the recorder's log_time_offset_ns)
        self.log_time_offset_ns = 0
        self._t_offset_s: float | None = None
        self._last_scene_s = -math.inf
        self._last_static = -math.inf
        self._static_had_sinks = False
        self._now_ns = 0
        self._detach: list[Callable[[], None]] = []
        self.frames_sent = 0
        self.error: Exception | None = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _channel(self, topic: str) -> foxglove.Channel:
        ch = self._channels.get(topic)
        if ch is None:
            name, text = TOPICS[topic]
            ch = self._channels[topic] = foxglove.Channel(
                topic, message_encoding="cdr", context=self._ctx,
                schema=foxglove.Schema(name=name, encoding="ros2msg", data=text.encode()))
        return ch

    def channels(self) -> dict[str, tuple[str, str, str]]:
        """topic -> (schema name, schema encoding, message encoding) of every channel now."""
        out = {}
        for topic, ch in {**self._channels, "/aecom/arm": self._scene}.items():
            schema = ch.schema()
            assert schema is not None
            out[topic] = (schema.name, schema.encoding, ch.message_encoding)
        return out

    def has_clients(self) -> bool:
        """Whether any client subscribes to any per-frame channel now."""
        return self._scene.has_sinks() or any(
            self._channels[t].has_sinks() for t in _PER_FRAME_TOPICS)

    # -------------------------------------------------------------------------- frames
    def log_time_ns(self, board_time_s: float) -> int:
        return seconds_to_ns(board_time_s) + self.log_time_offset_ns

    def publish(self, snap: Snapshot, target: tuple[float, float] | None = None) -> None:
        """Every per-frame channel a client listens to, for one frame."""
        st = snap.state
        board_s = st.time_s if snap.board_time_s is None else snap.board_time_s
        t = self.log_time_ns(board_s)
        self._now_ns = t
        self.frames_sent += 1
        static = self._channels["/tf_static"]
        if static.has_sinks():
            now = time.monotonic()
            if not self._static_had_sinks or now - self._last_static >= STATIC_TF_PERIOD_S:
                self._last_static = now
                static.log(tf_message_cdr(t, static_tf_list(self.base_offset_m, self.frames)),
                           log_time=t)
            self._static_had_sinks = True
        else:
            self._static_had_sinks = False
        wanted = [(topic, enc) for topic, enc in _FAST_ENCODERS
                  if self._channels[topic].has_sinks()]
        if wanted:
            f = frame_of(snap, t, self.arm_length_m, self.base_offset_m, self.frames)
            for topic, enc in wanted:
                self._channels[topic].log(enc(f), log_time=t)
        if self._scene.has_sinks() and board_s - self._last_scene_s >= self.scene_period_s:
            self._last_scene_s = board_s
            if target is None and math.isfinite(snap.theta_d) and math.isfinite(snap.phi_d):
                target = (snap.theta_d, snap.phi_d)
            self._scene.log(arm_scene(t, self.frames.base, st.theta_rad, st.phi_rad,
                                      self.arm_length_m, self.disk_radius_m, target),
                            log_time=t)

    def log_event(self, name: str, payload: Mapping[str, Any]) -> None:
        """A daemon event on /aecom/events (std_msgs/String, JSON text), at the last frame."""
        ch = self._channels["/aecom/events"]
        if ch.has_sinks():
            t = self._now_ns or time.time_ns()
            text = json.dumps({"event": name, "t_s": (t - self.log_time_offset_ns) / 1e9,
                               "payload": dict(payload)}, default=str, sort_keys=True)
            ch.log(_string_cdr(text), log_time=t)

    def log_truth(self, rec: Mapping[str, Any]) -> None:
        """One line of the emulated board's truth file on /aecom/truth and
        /aecom/truth/ee_pose (their channels appear with the first line)."""
        t = self.log_time_ns(float(rec["t_s"]))
        for topic, msg in truth_messages(rec, t, self.frames):
            ch = self._channel(topic)
            if ch.has_sinks():
                ch.log(_encoder(topic)(msg), log_time=t)

    # -------------------------------------------------------------------------- the daemon
    def attach(self, daemon: Any) -> None:
        """Serves `daemon` from now on (its arm model and frames; every sample and event)."""
        arm = daemon.cfg.arm
        self.arm_length_m = float(arm.length_m)
        self.base_offset_m = float(arm.base_offset_m)
        self.disk_radius_m = float(arm.disk_radius_m)
        frames = getattr(daemon.cfg, "frames", None)
        if frames is not None and self.frames == DEFAULT_FRAMES:
            self.frames = Frames(**{k: getattr(frames, k) for k in Frames.__dataclass_fields__})

        def on_sample(sample: CycleSample) -> None:
            if self.error is not None:
                return
            try:
                if self._t_offset_s is not None and not self.has_clients():
                    self._static_had_sinks = False
                    return
                self.publish(self.snapshot_of(sample), sample.target)
            except Exception as exc:  # the live view must never take the loop down
                self.error = exc
                with contextlib.suppress(Exception):
                    daemon.log.error("liveview_failed", error=repr(exc))

        def on_event(name: str, payload: dict[str, Any]) -> None:
            if self.error is None:
                with contextlib.suppress(Exception):
                    self.log_event(name, payload)

        unsubscribe = daemon.subscribe(on_sample)
        daemon.event_listeners.append(on_event)

        def undo() -> None:
            unsubscribe()
            with contextlib.suppress(ValueError):
                daemon.event_listeners.remove(on_event)

        self._detach.append(undo)

    def snapshot_of(self, sample: CycleSample) -> Snapshot:
        """As `Recorder.snapshot_of`: the board's clock, anchored to the wall clock at the
        first frame (the same log times as a recording of the same run, give or take the
        moment each anchored)."""
        st = sample.state
        if self._t_offset_s is None:
            self._t_offset_s = int(sample.telemetry.board_time_us) * 1e-6 - st.time_s
            if self.wall_clock:
                first = st.time_s + self._t_offset_s
                self.log_time_offset_ns = max(0, time.time_ns() - seconds_to_ns(first))
        return Snapshot.of(sample, board_time_s=st.time_s + self._t_offset_s)

    def close(self) -> None:
        """Detaches and stops the server."""
        while self._detach:
            self._detach.pop()()
        with contextlib.suppress(Exception):
            self._server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_ENCODERS: dict[str, Callable[[Any], bytes]] = {}


def _encoder(topic: str) -> Callable[[Any], bytes]:
    """mcap_ros2's generic CDR encoder of a topic's schema (the truth and event messages)."""
    from mcap_ros2._dynamic import serialize_dynamic

    name, text = TOPICS[topic]
    enc = _ENCODERS.get(name)
    if enc is None:
        enc = _ENCODERS[name] = serialize_dynamic(name, text)[name]
    return enc


def _string_cdr(text: str) -> bytes:
    return _encoder("/aecom/events")({"data": text})
