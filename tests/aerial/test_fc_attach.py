"""attach_fc's wiring on a daemon: pose into set_uav_pose, attitude into set_base_attitude
(the estimator's base attitude), heartbeat loss -> hold, flag, resume. The daemon here is a
stand-in with the Daemon's public surface that attach_fc uses."""

from __future__ import annotations

import asyncio
import math
import socket
from typing import Any

import pytest

from host_daemon import kinematics as kin
from host_daemon.estimation import FC_ATTITUDE_BLEND, ConfigEstimator
from host_daemon.fc_link import attach_fc
from sim_board.board import EmulatedBoard
from sim_board.mavlink_fc import MavlinkFc, open_mavlink
from sim_board.uav_params import load_uav_config


class StandInDaemon:
    def __init__(self) -> None:
        self.run_mode = "run"
        self.modes: list[str] = []
        self.events: list[tuple[str, dict[str, Any]]] = []
        self.poses: list[Any] = []
        self.attitudes: list[Any] = []
        self.state_listeners: list[Any] = []
        self.telemetry_driven = True

    def set_uav_pose(self, p: Any, q: Any) -> None:
        self.poses.append((p, q))

    def set_base_attitude(self, q: Any) -> None:
        self.attitudes.append(q)

    def emit(self, name: str, payload: dict[str, Any]) -> None:
        self.events.append((name, payload))

    async def set_run_mode(self, mode: str) -> None:
        self.modes.append(mode)
        self.run_mode = mode


class St:
    def __init__(self, t: float) -> None:
        self.time_s = t


def test_attach_fc_holds_flags_and_resumes() -> None:
    truth: list[Any] = []

    async def main() -> StandInDaemon:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        d = StandInDaemon()
        link = attach_fc(d, f"udp:127.0.0.1:{port}")
        assert link.clock == "board"  # a telemetry-driven daemon: the board clock
        board = EmulatedBoard(lockstep=True)
        cfg = load_uav_config()
        fc = MavlinkFc(board.fly(cfg), open_mavlink(f"udpout:127.0.0.1:{port}", 1, 1), cfg.link)

        async def run(seconds: float, alive: bool = True) -> None:
            for _ in range(round(seconds * 1000)):
                board.step(1)
                if alive:
                    fc.step(board.time_s)
                if board.ticks % 10 == 0:  # a 100 Hz telemetry, read by the loop
                    await asyncio.sleep(0)
                    for listener in d.state_listeners:
                        listener(St(board.time_s))

        await run(1.2)
        truth.append(board.flying_base.quad.base_state().quat_wv_wxyz)
        await run(3.5, alive=False)
        await asyncio.sleep(0)
        await run(1.0)
        await asyncio.sleep(0)
        link.close()
        fc.close()
        return d

    d = asyncio.run(main())
    assert d.poses, "the pose reached set_uav_pose"
    # every applied attitude reached the estimator, the same as the pose's; the FC's
    # attitude is the true one (20 ms hold-off, 10 ms latency, 2 mrad noise: hovering)
    assert len(d.attitudes) >= 50
    assert [p[1] for p in d.poses if p[1] in d.attitudes]
    dot = abs(sum(a * b for a, b in zip(d.attitudes[-1], truth[0], strict=True)))
    assert 2.0 * math.acos(min(1.0, dot)) < 0.01
    names = [e[0] for e in d.events]
    assert names == ["fc_lost", "fc_regained"]
    assert d.modes == ["hold", "run"]
    assert d.events[1][1]["resume"] == "run"


def _angle(a: Any, b: Any) -> float:
    dot = abs(sum(x * y for x, y in zip(a, b, strict=True)))
    return 2.0 * math.acos(min(1.0, dot))


def test_the_fc_attitude_steers_the_base_filter_and_keeps_the_configuration() -> None:
    est = ConfigEstimator(method="attitudes")
    # the filters' own W (the initial placement): base tilted, EE bent 0.6 rad toward +y
    qb = kin.quat_mul(kin.quat_about_z(0.3), (math.cos(0.05), math.sin(0.05), 0.0, 0.0))
    qe = kin.quat_mul(qb, (math.cos(0.3), 0.0, 0.0, 0.0))
    qe = kin.quat_mul(qe, (math.cos(0.3), math.sin(0.3), 0.0, 0.0))
    est.base.q, est.ee.q = qb, qe
    before = kin.config_from_attitudes(est.base.q, est.ee.q)
    # the FC: the same attitude in ENU, whose yaw differs from the filters' W by 1.2 rad
    q_fc = kin.quat_mul(kin.quat_about_z(1.2), qb)
    est.set_base_attitude(q_fc)
    assert _angle(est.base.q, q_fc) < 1e-12
    assert kin.config_from_attitudes(est.base.q, est.ee.q) == pytest.approx(before, abs=1e-9)
    # later samples pull the base filter toward the FC's attitude (a complementary filter,
    # FC_ATTITUDE_BLEND per sample), never jump to it; the EE filter is not turned again
    ee = est.ee.q
    q2 = kin.quat_mul(q_fc, (math.cos(0.05), 0.0, math.sin(0.05), 0.0))  # 0.1 rad away
    est.set_base_attitude(q2)
    assert est.ee.q == ee
    gap = _angle(est.base.q, q2)
    assert gap == pytest.approx(0.1 * (1 - FC_ATTITUDE_BLEND), rel=1e-3)
    for _ in range(200):  # 4 s at 50 Hz: the gap closes
        est.set_base_attitude(q2)
    assert _angle(est.base.q, q2) < 1e-5
    assert est.external_base_samples == 202
    assert kin.config_from_attitudes(est.base.q, est.ee.q) != pytest.approx(before, abs=1e-3)
