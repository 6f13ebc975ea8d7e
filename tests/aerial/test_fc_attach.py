"""attach_fc's wiring on a daemon: pose into set_uav_pose, heartbeat loss -> hold, flag,
resume. The daemon here is a stand-in with the Daemon's public surface that attach_fc uses."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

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
        self.state_listeners: list[Any] = []
        self.telemetry_driven = True

    def set_uav_pose(self, p: Any, q: Any) -> None:
        self.poses.append((p, q))

    def emit(self, name: str, payload: dict[str, Any]) -> None:
        self.events.append((name, payload))

    async def set_run_mode(self, mode: str) -> None:
        self.modes.append(mode)
        self.run_mode = mode


class St:
    def __init__(self, t: float) -> None:
        self.time_s = t


def test_attach_fc_holds_flags_and_resumes() -> None:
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
        await run(3.5, alive=False)
        await asyncio.sleep(0)
        await run(1.0)
        await asyncio.sleep(0)
        link.close()
        fc.close()
        return d

    d = asyncio.run(main())
    assert d.poses, "the pose reached set_uav_pose"
    names = [e[0] for e in d.events]
    assert names == ["fc_lost", "fc_regained"]
    assert d.modes == ["hold", "run"]
    assert d.events[1][1]["resume"] == "run"
