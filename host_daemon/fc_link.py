"""The flight-controller link: the UAV's pose and attitude over MAVLink 2 (`aecom-daemon --fc`).

`FcLink` opens a pymavlink connection string (`udp:127.0.0.1:14540` listens as MAVSDK /
MAVROS do for PX4 SITL's onboard link; `udpout:HOST:PORT`, `tcp:HOST:PORT`, a serial device
`/dev/ttyUSB1[,BAUD]`), reads it in the asyncio loop (`add_reader`), keeps only the messages of
the flight controller's system and component (default 1/1, PX4's MAV_SYS_ID and autopilot
component: a ground station's HEARTBEAT on the same link, 255/190, is ignored and counted),
and converts PX4's NED/FRD to ENU/FLU (REP-103; `protocol.frames`, shared with the simulated
flight controller):

    p_ENU = (p_E, p_N, -p_D),  w_FLU = (w_x, -w_y, -w_z),
    q_ENU^FLU = q(R_ENU^NED) * q_NED^FRD * q(R_FRD^FLU),  q(R_ENU^NED) = (0, 1/sqrt2, 1/sqrt2, 0),
    q(R_FRD^FLU) = (0, 1, 0, 0);  the arm's base B: q_W^B = q_ENU^FLU * (0, 1, 0, 0).

With an attitude (ATTITUDE_QUATERNION) and a position (LOCAL_POSITION_NED) it calls
`on_pose(position_enu_m, quat_enu_flu_wxyz)` (`Daemon.set_uav_pose`: the UAV pose of eq. 1-2),
and with every attitude `on_attitude(quat_enu_flu_wxyz)` (`Daemon.set_base_attitude`: the
estimator's base attitude R_W^V, which replaces the base IMU filter's; see
`ConfigEstimator.set_base_attitude`).

Clocks (the FC's and the board's are not synchronised):
- "receive" (a real link): a sample is applied when it is read, and its time is the
  receive time (time.monotonic()); PX4's EKF2 output predictor stamps its estimate at the
  current time, so the age is the link's latency (a few ms on UDP or a 921600 serial line).
  TIMESYNC requests from the FC are answered (as MAVROS does) so PX4 can estimate the offset;
  the daemon itself does not use the FC's timestamps on a real link.
- "board" (lockstep with the simulated FC, whose clock is the board's): samples are kept by
  their time_boot_ms and applied from the daemon's per-telemetry listener, the newest with a
  stamp <= board time - `holdoff_s`. The simulated FC sends a tick's samples before that
  tick's telemetry, and the daemon reads a telemetry frame only after answering the previous
  one, so a sample older than two telemetry periods has always been read: with a hold-off of
  at least that (default 20 ms), which sample goes with which frame depends on board time
  alone and a lockstep run repeats bit for bit.

Heartbeat loss: no HEARTBEAT from the FC for `heartbeat_timeout_s` (3 missed at PX4's 1 Hz;
wall time on a real link, board time in lockstep) calls `on_lost`; the next one `on_regained`.
`attach_fc` wires that to the daemon: hold the arm (a running arm goes to HOLD: its world pose
is no longer known), flag it (an `fc_lost` event; `fc_regained` after), and resume the run
mode it had when the heartbeat comes back.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import os
import time
from collections import deque
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # pymavlink: MAVLink 2 framing (read at import)

from pymavlink import mavutil

from protocol.argtypes import MAVLINK_NET_SCHEMES, check_mavlink_url, validator
from protocol.frames import (
    enu_yaw_to_ned,
    frd_to_flu,
    ned_to_enu,
    quat_enu_flu_to_base,
    quat_ned_frd_to_enu_flu,
)

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
#: the conversions, from protocol.frames (one copy for both ends of the link)
__all__ = ["FcLink", "attach_fc", "check_fc_url", "enu_yaw_to_ned", "fc_url", "frd_to_flu",
           "ned_to_enu", "open_connection", "quat_enu_flu_to_base", "quat_ned_frd_to_enu_flu"]
NET_SCHEMES = MAVLINK_NET_SCHEMES
MAV_TYPE_GCS = 6
MAV_FRAME_LOCAL_NED = 1
#: SET_POSITION_TARGET_LOCAL_NED type_mask: use position, velocity, yaw (ignore accel, rate)
MASK_POS_VEL_YAW = 0b111000000 | (1 << 11)


# ------------------------------------------------------------------------------------------
# the URL
# ------------------------------------------------------------------------------------------
def check_fc_url(text: str) -> str | None:
    """Why `text` is not a connection string for `--fc` (which may listen: udp, udpin and
    tcpin without a host), or None."""
    return check_mavlink_url(text, hostless=("udp", "udpin", "tcpin"))


@validator("a pymavlink connection string: udp|udpin|udpout|tcp|tcpin:HOST:PORT or "
           "/dev/DEVICE[,BAUD]")
def fc_url(text: str) -> str:
    """--fc: a pymavlink connection string (opened when the daemon starts)."""
    why = check_fc_url(text)
    if why:
        raise argparse.ArgumentTypeError(why)
    return text


def open_connection(url: str, system_id: int = 255, component_id: int = 191) -> Any:
    """A non-blocking pymavlink connection (MAVLink 2, common dialect); this end's ids are
    an onboard computer's (255/191, MAV_COMP_ID_ONBOARD_COMPUTER...: 191 is MAVROS')."""
    why = check_fc_url(url)
    if why:
        raise ValueError(why)
    kw: dict[str, Any] = {"source_system": system_id, "source_component": component_id,
                          "dialect": "common", "autoreconnect": False}
    if url.startswith("/"):
        path, _, baud = url.partition(",")
        return mavutil.mavlink_connection(path, baud=int(baud or 921600), **kw)
    return mavutil.mavlink_connection(url, **kw)


# ------------------------------------------------------------------------------------------
# the link
# ------------------------------------------------------------------------------------------
class FcLink:
    """The UAV's state from one flight controller over MAVLink, in ENU/FLU."""

    def __init__(self, url: str | None = None, *, conn: Any = None, system_id: int = 1,
                 component_id: int = 1, clock: str = "receive", holdoff_s: float = 0.02,
                 heartbeat_timeout_s: float = 3.0,
                 on_pose: Callable[[Vec3, Quat], None] | None = None,
                 on_attitude: Callable[[Quat], None] | None = None,
                 on_lost: Callable[[], None] | None = None,
                 on_regained: Callable[[], None] | None = None) -> None:
        if clock not in ("receive", "board"):
            raise ValueError("clock must be receive or board")
        if conn is None:
            if url is None:
                raise ValueError("give url or conn")
            conn = open_connection(url)
        self.url = url
        self.conn = conn
        self.ids = (system_id, component_id)
        self.clock = clock
        self.holdoff_s = holdoff_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.on_pose, self.on_lost, self.on_regained = on_pose, on_lost, on_regained
        #: called with q_ENU^FLU of every applied attitude (the estimator's base attitude)
        self.on_attitude = on_attitude
        #: the latest applied state (ENU/FLU), None until known
        self.position_enu_m: Vec3 | None = None
        self.velocity_enu_m_s: Vec3 | None = None
        self.quat_enu_flu_wxyz: Quat | None = None
        self.rates_flu_rad_s: Vec3 | None = None
        #: HIGHRES_IMU, FLU: specific force and rates
        self.imu_accel_flu_m_s2: Vec3 | None = None
        self.imu_gyro_flu_rad_s: Vec3 | None = None
        self.stamp_s = -math.inf  # FC time of the applied attitude
        self.lost = False
        self.heartbeats = 0
        self.ignored_foreign = 0
        self.counts: dict[str, int] = {}
        self._last_hb_rx = time.monotonic()
        self._last_hb_stamp_s = 0.0
        self._latest_stamp_s = 0.0
        self._att: deque[tuple[float, Quat, Vec3]] = deque(maxlen=256)
        self._pos: deque[tuple[float, Vec3, Vec3]] = deque(maxlen=256)
        self._reader_fd: int | None = None
        self._watch: asyncio.Task[None] | None = None

    # -- conversions of what the link carries -----------------------------------------------
    @property
    def base_quat_wb_wxyz(self) -> Quat | None:
        """The arm base's attitude q_W^B (the base attitude the arm's kinematics need)."""
        q = self.quat_enu_flu_wxyz
        return None if q is None else quat_enu_flu_to_base(q)

    def feed(self, msg: Any, rx_time: float | None = None) -> None:
        """One received message (the reader calls this; tests may too)."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        kind = msg.get_type()
        if src != self.ids:
            self.ignored_foreign += 1
            return
        rx = time.monotonic() if rx_time is None else rx_time
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if kind == "HEARTBEAT":
            if msg.type == MAV_TYPE_GCS:
                self.ignored_foreign += 1
                return
            self.heartbeats += 1
            self._last_hb_rx = rx
            # a HEARTBEAT has no time: date it by the FC's newest stamp (sent before it)
            self._last_hb_stamp_s = self._latest_stamp_s
            if self.lost:
                self.lost = False
                if self.on_regained:
                    self.on_regained()
        elif kind == "ATTITUDE_QUATERNION":
            stamp = msg.time_boot_ms * 1e-3
            self._latest_stamp_s = max(self._latest_stamp_s, stamp)
            q = quat_ned_frd_to_enu_flu((msg.q1, msg.q2, msg.q3, msg.q4))
            w = frd_to_flu((msg.rollspeed, msg.pitchspeed, msg.yawspeed))
            if self.clock == "receive":
                self._apply_att(stamp, q, w)
            else:
                self._att.append((stamp, q, w))
        elif kind == "LOCAL_POSITION_NED":
            stamp = msg.time_boot_ms * 1e-3
            self._latest_stamp_s = max(self._latest_stamp_s, stamp)
            p = ned_to_enu((msg.x, msg.y, msg.z))
            v = ned_to_enu((msg.vx, msg.vy, msg.vz))
            if self.clock == "receive":
                self._apply_pos(p, v)
            else:
                self._pos.append((stamp, p, v))
        elif kind == "HIGHRES_IMU":
            self.imu_accel_flu_m_s2 = frd_to_flu((msg.xacc, msg.yacc, msg.zacc))
            self.imu_gyro_flu_rad_s = frd_to_flu((msg.xgyro, msg.ygyro, msg.zgyro))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            with contextlib.suppress(OSError):
                self.conn.mav.timesync_send(time.monotonic_ns(), msg.ts1)

    def _apply_att(self, stamp: float, q: Quat, w: Vec3) -> None:
        self.stamp_s, self.quat_enu_flu_wxyz, self.rates_flu_rad_s = stamp, q, w
        if self.on_attitude:
            self.on_attitude(q)
        self._publish()

    def _apply_pos(self, p: Vec3, v: Vec3) -> None:
        self.position_enu_m, self.velocity_enu_m_s = p, v
        self._publish()

    def _publish(self) -> None:
        if self.on_pose and self.position_enu_m is not None and \
                self.quat_enu_flu_wxyz is not None:
            self.on_pose(self.position_enu_m, self.quat_enu_flu_wxyz)

    # -- clocks ---------------------------------------------------------------------------
    def on_board_time(self, t_s: float) -> None:
        """"board" clock: the daemon has a telemetry frame of board time t_s; apply the newest
        samples stamped <= t_s - holdoff_s, and check the heartbeat in board time."""
        if self.clock != "board":
            return
        limit = t_s - self.holdoff_s + 1e-9
        att = None
        while self._att and self._att[0][0] <= limit:
            att = self._att.popleft()
        pos = None
        while self._pos and self._pos[0][0] <= limit:
            pos = self._pos.popleft()
        if pos is not None:
            self.position_enu_m, self.velocity_enu_m_s = pos[1], pos[2]
        if att is not None:
            self.stamp_s, self.quat_enu_flu_wxyz, self.rates_flu_rad_s = att
            if self.on_attitude:
                self.on_attitude(att[1])
        if att is not None or pos is not None:
            self._publish()
        if self.heartbeats and not self.lost and \
                t_s - self._last_hb_stamp_s > self.heartbeat_timeout_s:
            self._set_lost()

    def check_heartbeat(self, now: float | None = None) -> None:
        """"receive" clock: the heartbeat against wall time (called by the watch task)."""
        if self.clock != "receive" or self.lost:
            return
        now = time.monotonic() if now is None else now
        if now - self._last_hb_rx > self.heartbeat_timeout_s:
            self._set_lost()

    def _set_lost(self) -> None:
        self.lost = True
        if self.on_lost:
            self.on_lost()

    # -- commands to the FC ------------------------------------------------------------------
    def send_position_target(self, position_enu_m: Vec3, velocity_enu_m_s: Vec3 = (0, 0, 0),
                             yaw_enu_rad: float = 0.5 * math.pi, time_boot_ms: int = 0) -> None:
        """SET_POSITION_TARGET_LOCAL_NED to the FC (PX4 offboard; world ENU in, NED out).
        yaw_enu_rad = pi/2 (the default) faces north, NED yaw 0."""
        p, v = ned_to_enu(position_enu_m), ned_to_enu(velocity_enu_m_s)
        self.conn.mav.set_position_target_local_ned_send(
            time_boot_ms, self.ids[0], self.ids[1], MAV_FRAME_LOCAL_NED, MASK_POS_VEL_YAW,
            p[0], p[1], p[2], v[0], v[1], v[2], 0.0, 0.0, 0.0, enu_yaw_to_ned(yaw_enu_rad), 0.0)

    # -- asyncio ---------------------------------------------------------------------------
    def _readable(self) -> None:
        rx = time.monotonic()
        for _ in range(64):
            try:
                data = self.conn.recv(4096)
            except OSError:
                return
            if not data:
                return
            for msg in self.conn.mav.parse_buffer(bytes(data)) or ():
                self.feed(msg, rx)

    async def _watch_heartbeat(self) -> None:
        while True:
            await asyncio.sleep(0.25)
            self.check_heartbeat()

    def start(self) -> None:
        """Reads the link in the running loop from now on."""
        loop = asyncio.get_running_loop()
        self._last_hb_rx = time.monotonic()
        self._reader_fd = self.conn.fd
        loop.add_reader(self.conn.fd, self._readable)
        self._watch = loop.create_task(self._watch_heartbeat())

    def close(self) -> None:
        if self._reader_fd is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(self._reader_fd)
            self._reader_fd = None
        if self._watch is not None:
            self._watch.cancel()
            self._watch = None
        with contextlib.suppress(Exception):
            self.conn.close()


def attach_fc(daemon: Any, url: str, *, log: Any = None, conn: Any = None,
              clock: str | None = None) -> FcLink:
    """Wires an FcLink to a started Daemon: its pose into `daemon.set_uav_pose`, its attitude
    into `daemon.set_base_attitude` (the estimator's base attitude: the FC's EKF instead of
    the base IMU's filter, which a flying base's accelerations mislead), the "board" clock
    through `daemon.state_listeners` when the daemon is telemetry-driven (lockstep),
    heartbeat loss -> hold the arm, an `fc_lost` event, resume on `fc_regained`."""
    if clock is None:
        clock = "board" if daemon.telemetry_driven else "receive"
    held: dict[str, str] = {}
    tasks: set[asyncio.Task[Any]] = set()

    async def change(mode: str) -> None:
        try:
            await daemon.set_run_mode(mode)
        except Exception as e:  # a latched board, a NACK: say so, keep the link
            if log is not None:
                log.warning("fc_link_mode_change_failed", mode=mode, error=str(e))

    def spawn(mode: str) -> None:
        task = asyncio.ensure_future(change(mode))
        tasks.add(task)
        task.add_done_callback(tasks.discard)

    def lost() -> None:
        was = daemon.run_mode
        daemon.emit("fc_lost", {"url": url, "run_mode": was})
        if was in ("run", "init"):
            held["mode"] = was
            spawn("hold")

    def regained() -> None:
        mode = held.pop("mode", None)
        daemon.emit("fc_regained", {"url": url, "resume": mode})
        if mode is not None and daemon.run_mode == "hold":
            spawn(mode)

    link = FcLink(url, conn=conn, clock=clock, on_pose=daemon.set_uav_pose,
                  on_attitude=getattr(daemon, "set_base_attitude", None), on_lost=lost,
                  on_regained=regained)
    if clock == "board":
        daemon.state_listeners.append(lambda st: link.on_board_time(st.time_s))
    link.start()
    return link
