"""The simulated FC's MAVLink 2 stream into host_daemon.fc_link over UDP loopback."""

from __future__ import annotations

import math
import socket

import pytest

from host_daemon.fc_link import FcLink, open_connection
from sim_board.board import EmulatedBoard
from sim_board.mavlink_fc import MavlinkFc, open_mavlink
from sim_board.uav_params import load_uav_config

S = math.sqrt(0.5)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Rig:
    """A flying board with its MAVLink FC, and a daemon-side FcLink listening for it."""

    def __init__(self, clock: str = "receive", seed: int = 0) -> None:
        port = free_udp_port()
        self.poses: list[tuple[float, tuple[float, ...], tuple[float, ...]]] = []
        self.events: list[str] = []
        self.link = FcLink(conn=open_connection(f"udp:127.0.0.1:{port}"), clock=clock,
                           on_pose=lambda p, q: self.poses.append((self.board.time_s, p, q)),
                           on_lost=lambda: self.events.append("lost"),
                           on_regained=lambda: self.events.append("regained"))
        self.board = EmulatedBoard(seed=seed, lockstep=True)
        self.board.plant.set_payload(0.26)
        cfg = load_uav_config()
        self.base = self.board.fly(cfg)
        self.fc = MavlinkFc(self.base, open_mavlink(f"udpout:127.0.0.1:{port}", 1, 1),
                            cfg.link, seed=seed)

    def run(self, seconds: float, fc_alive: bool = True) -> None:
        for _ in range(round(seconds * self.board.tick_rate_hz)):
            self.board.step(1)
            if fc_alive:
                self.fc.step(self.board.time_s)
            self.link._readable()
            self.link.on_board_time(self.board.time_s)

    def close(self) -> None:
        self.link.close()
        self.fc.close()


@pytest.fixture
def rig():  # type: ignore[no-untyped-def]
    r = Rig()
    yield r
    r.close()


def test_stream_rates_and_rep103_pose(rig: Rig) -> None:
    rig.run(1.0)
    c = rig.link.counts
    # PX4 onboard-mode rates over 1 s (first sample at t = 0 is included)
    assert 49 <= c["ATTITUDE_QUATERNION"] <= 51
    assert 29 <= c["LOCAL_POSITION_NED"] <= 31
    assert 49 <= c["HIGHRES_IMU"] <= 51
    assert c["HEARTBEAT"] == 2  # at t = 0 and t = 1 s
    p = rig.link.position_enu_m
    q = rig.link.quat_enu_flu_wxyz
    assert p is not None and q is not None
    # hovering 1 m up, nose north: ENU z up, yaw +90 deg
    assert p == pytest.approx((0.0, 0.0, 1.0), abs=0.015)
    assert abs(q[0] * S + q[3] * S) == pytest.approx(1.0, abs=1e-3)
    # the accelerometer at V reads +g up in FLU
    assert rig.link.imu_accel_flu_m_s2 is not None
    assert rig.link.imu_accel_flu_m_s2[2] == pytest.approx(9.81, abs=0.15)
    assert rig.poses, "on_pose was called"


def test_a_ground_station_heartbeat_is_ignored(rig: Rig) -> None:
    port = rig.link.conn.port.getsockname()[1]
    gcs = open_mavlink(f"udpout:127.0.0.1:{port}", 255, 190)
    try:
        rig.run(0.1)
        before = rig.link.heartbeats
        gcs.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
        gcs.mav.attitude_quaternion_send(0, 0.0, 1.0, 0.0, 0.0, 0, 0, 0, [0, 0, 0, 0])
        rig.run(0.01)
        assert rig.link.heartbeats == before
        assert rig.link.ignored_foreign >= 2
    finally:
        gcs.close()


def test_heartbeat_loss_and_recovery_in_board_time() -> None:
    r = Rig(clock="board")
    try:
        r.run(1.5)
        assert not r.link.lost
        r.run(3.6, fc_alive=False)  # the FC goes silent: 3 s without its heartbeat
        assert r.events == ["lost"] and r.link.lost
        r.run(1.1)  # its next heartbeat
        assert r.events == ["lost", "regained"] and not r.link.lost
    finally:
        r.close()


def test_offboard_setpoint_is_followed(rig: Rig) -> None:
    rig.run(0.2)
    rig.link.send_position_target((0.3, 0.0, 1.2))  # ENU: 0.3 m east, 1.2 m up
    for _ in range(60):  # stream it at 10 Hz, as offboard requires, for 6 s
        rig.run(0.1)
        rig.link.send_position_target((0.3, 0.0, 1.2))
    assert rig.fc.setpoints >= 50 and rig.base.source == "offboard"
    p = rig.base.quad.position_v_ned()
    assert p == pytest.approx((0.0, 0.3, -1.2), abs=0.02)
    # the stream stops: PX4 holds after the offboard timeout
    rig.run(1.5)
    assert rig.base.source == "hold"


def test_board_clock_consumption_repeats_bit_for_bit() -> None:
    runs = []
    for _ in range(2):
        r = Rig(clock="board", seed=7)
        try:
            r.run(1.0)
            runs.append(list(r.poses))
        finally:
            r.close()
    assert len(runs[0]) > 40
    assert runs[0] == runs[1]
