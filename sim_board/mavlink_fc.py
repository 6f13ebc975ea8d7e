"""The simulated flight controller's MAVLink 2 link (pymavlink), as PX4 SITL's onboard link.

`aecom-board --base flying --fc-url udpout:127.0.0.1:14540` sends, like PX4 SITL's onboard
(offboard API) instance, to UDP port 14540 from an ephemeral port and answers whoever sends
to that port. Streams and rates are those of PX4's "onboard" MAVLink mode
(PX4-Autopilot src/modules/mavlink/mavlink_main.cpp, `configure_streams_to_default`,
MAVLINK_MODE_ONBOARD): ATTITUDE_QUATERNION 50 Hz, LOCAL_POSITION_NED 30 Hz, HIGHRES_IMU 50 Hz,
TIMESYNC 10 Hz, and HEARTBEAT at 1 Hz (every PX4 link). All in NED/FRD as PX4.

EKF-like output: each message carries the true state `latency_s` ago plus white noise
(`[link]` of uav_params.toml), stamped with the FC's clock. The FC's clock is the board's
simulated clock (time_boot_ms = board time), so in lockstep the stream is a function of board
time alone: it is sent from the runner right after the tick and before that tick's telemetry
leaves on the serial port, which is what lets the daemon consume it deterministically
(host_daemon.fc_link, "board" clock).

It follows SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, PX4's type_mask semantics)
addressed to it (or broadcast) as PX4 does in offboard mode; without a new one for
`offboard_timeout_s` it holds position. It answers TIMESYNC requests (tc1 = 0) with its clock
in ns. Set-points arrive when they arrive: in lockstep, a path that must repeat bit for bit
goes in by `--flight-path` instead.
"""

from __future__ import annotations

import argparse
import math
import os
import random
from collections import deque
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # pymavlink: MAVLink 2 framing (read at import)

from pymavlink import mavutil

from protocol.argtypes import MAVLINK_NET_SCHEMES, check_mavlink_url, validator
from sim_board.flight_controller import Setpoint
from sim_board.flying_base import FlyingBase
from sim_board.uav_params import LinkParams

NET_SCHEMES = MAVLINK_NET_SCHEMES
MAV_FRAME_LOCAL_NED = 1
IGNORE_POS, IGNORE_VEL, IGNORE_ACC, IGNORE_YAW = 0b111, 0b111000, 0b111000000, 1 << 10
#: PX4 custom_mode (main mode << 16 | sub mode << 24): OFFBOARD, AUTO.LOITER (hold)
PX4_MODE = {"offboard": 6 << 16, "path": 6 << 16, "hold": (4 << 16) | (3 << 24)}


@validator("a pymavlink connection string: udp|udpin|udpout|tcp|tcpin:HOST:PORT or "
           "/dev/DEVICE[,BAUD]")
def mavlink_url(text: str) -> str:
    """--fc-url: a pymavlink connection string (opened later)."""
    why = check_mavlink_url(text)
    if why:
        raise argparse.ArgumentTypeError(why)
    return text


def open_mavlink(url: str, system_id: int, component_id: int) -> Any:
    """A pymavlink connection (MAVLink 2, common dialect); OSError/ValueError if it fails."""
    why = check_mavlink_url(url)
    if why:
        raise ValueError(why)
    kw: dict[str, Any] = {"source_system": system_id, "source_component": component_id,
                          "dialect": "common", "autoreconnect": False}
    if url.startswith("/"):
        path, _, baud = url.partition(",")
        return mavutil.mavlink_connection(path, baud=int(baud or 921600), **kw)
    return mavutil.mavlink_connection(url, **kw)


def read_messages(conn: Any, limit: int = 64) -> list[Any]:
    """Every whole message waiting on a non-blocking pymavlink connection."""
    out: list[Any] = []
    for _ in range(limit):
        data = conn.recv(4096)
        if not data:
            break
        got = conn.mav.parse_buffer(bytes(data) if isinstance(data, bytearray) else data)
        if got:
            out.extend(got)
    return out


class MavlinkFc:
    """Publishes a FlyingBase's state and takes its offboard set-points; `step(t)` per tick."""

    def __init__(self, base: FlyingBase, conn: Any, cfg: LinkParams, seed: int = 0) -> None:
        self.base = base
        self.conn = conn
        self.cfg = cfg
        self.rng = random.Random(seed ^ 0xFC0001)
        self._hist: deque[tuple[float, Any, Any, Any, Any, Any]] = deque(
            maxlen=max(4, int(cfg.latency_s * 2000) + 8))
        # the time-stamped streams first: a receiver dates a HEARTBEAT (which carries no
        # time) by the FC stamps it has seen with it
        rates = {"attitude": cfg.attitude_quaternion_hz, "position": cfg.local_position_ned_hz,
                 "imu": cfg.highres_imu_hz, "timesync": cfg.timesync_hz,
                 "heartbeat": cfg.heartbeat_hz}
        self._names = [k for k, v in rates.items() if v > 0]
        self._period_s = [1.0 / rates[k] for k in self._names]
        self._due_s = [0.0] * len(self._names)
        self.sent: dict[str, int] = dict.fromkeys(self._names, 0)
        self.setpoints = 0
        self.ignored = 0

    def _noise(self, sigma: float) -> float:
        return self.rng.gauss(0.0, sigma) if sigma > 0 else 0.0

    def step(self, t_s: float) -> None:
        """After a board tick at board time t_s: record, publish what is due, take input."""
        q = self.base.quad
        self._hist.append((t_s, q.position_v_ned(), q.velocity_v_ned(), q.q, tuple(q.w_b),
                           q.specific_force_frd()))
        due = self._due_s
        for i, name in enumerate(self._names):
            if t_s + 1e-9 >= due[i]:
                self._send(name, t_s)
                due[i] = max(due[i] + self._period_s[i], t_s)
        for msg in read_messages(self.conn):
            self.handle(msg, t_s)

    def _sample(self, t_s: float) -> tuple[float, Any, Any, Any, Any, Any]:
        want = t_s - self.cfg.latency_s
        best = self._hist[0]
        for h in self._hist:
            if h[0] <= want + 1e-9:
                best = h
            else:
                break
        return best

    def _send(self, what: str, t_s: float) -> None:
        mav, c = self.conn.mav, self.cfg
        ms = round(t_s * 1000) & 0xFFFFFFFF
        _, pos, vel, quat, w, f = self._sample(t_s)
        n = self._noise
        if what == "heartbeat":
            base_mode = (mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                         | mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_QUADROTOR,
                               mavutil.mavlink.MAV_AUTOPILOT_PX4, base_mode,
                               PX4_MODE.get(self.base.source, 0),
                               mavutil.mavlink.MAV_STATE_ACTIVE)
        elif what == "attitude":
            a = c.attitude_noise_rad
            qw, qx, qy, qz = (quat[0], quat[1] + 0.5 * n(a), quat[2] + 0.5 * n(a),
                              quat[3] + 0.5 * n(a))
            k = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            g = c.gyro_noise_rad_s
            mav.attitude_quaternion_send(ms, qw * k, qx * k, qy * k, qz * k, w[0] + n(g),
                                         w[1] + n(g), w[2] + n(g), [0.0, 0.0, 0.0, 0.0])
        elif what == "position":
            p, v = c.position_noise_m, c.velocity_noise_m_s
            mav.local_position_ned_send(ms, pos[0] + n(p), pos[1] + n(p), pos[2] + n(p),
                                        vel[0] + n(v), vel[1] + n(v), vel[2] + n(v))
        elif what == "imu":
            a, g = c.accel_noise_m_s2, c.gyro_noise_rad_s
            mav.highres_imu_send(round(t_s * 1e6), f[0] + n(a), f[1] + n(a), f[2] + n(a),
                                 w[0] + n(g), w[1] + n(g), w[2] + n(g), 0.0, 0.0, 0.0,
                                 1013.25, 0.0, -pos[2], 25.0, 0b111111, 0)
        elif what == "timesync":
            mav.timesync_send(0, round(t_s * 1e9))
        self.sent[what] += 1

    def handle(self, msg: Any, t_s: float) -> None:
        """One received message (a set-point, a TIMESYNC request; the rest is ignored)."""
        kind = msg.get_type()
        c = self.cfg
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_system not in (0, c.system_id) or \
                    msg.target_component not in (0, c.component_id) or \
                    msg.coordinate_frame != MAV_FRAME_LOCAL_NED:
                self.ignored += 1
                return
            mask = msg.type_mask
            base = self.base
            here = base.quad.position_v_ned()
            pos = here if mask & IGNORE_POS else (msg.x, msg.y, msg.z)
            vel = (0.0, 0.0, 0.0) if mask & IGNORE_VEL else (msg.vx, msg.vy, msg.vz)
            acc = (0.0, 0.0, 0.0) if mask & IGNORE_ACC else (msg.afx, msg.afy, msg.afz)
            yaw = base.setpoint().yaw_rad if mask & IGNORE_YAW else msg.yaw
            vals = (*pos, *vel, *acc, yaw)
            if not all(math.isfinite(v) for v in vals):
                self.ignored += 1
                return
            base.set_offboard(Setpoint(pos, vel, acc, yaw))
            self.setpoints += 1
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.conn.mav.timesync_send(round(t_s * 1e9), msg.ts1)

    def close(self) -> None:
        self.conn.close()
