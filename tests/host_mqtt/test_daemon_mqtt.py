"""The whole daemon with MQTT: board on a pty, real broker; state out, commands in."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from pathlib import Path
from typing import Any

import structlog

from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.integration import attach_mqtt
from host_daemon.trajectory import Hold, Swing
from tests.host_daemon.conftest import start_board
from tests.host_mqtt.conftest import Broker
from tests.host_mqtt.helpers import Observer


async def test_daemon_publishes_state_and_takes_valid_commands(tmp_path: Path,
                                                               broker: Broker) -> None:
    board = start_board(tmp_path)
    daemon = Daemon(board.url, load_config(), logger=structlog.get_logger("t"))
    task: asyncio.Task[Any] | None = None
    try:
        info = await daemon.start()
        base = f"aecom/{info.board_id:08x}"
        async with Observer(broker.port, [f"{base}/#"]) as obs:
            task = attach_mqtt(daemon, broker.url, commands=True,
                               log=structlog.get_logger("mqtt"))
            await obs.wait_for(lambda ms: any(m.topic == f"{base}/state" for m in ms), 10)
            state = obs.on(f"{base}/state")[-1].json()
            assert {"theta_deg", "torque_nm", "run_mode", "link"} <= set(state)
            assert obs.on(f"{base}/availability")[-1].payload == b"online"

            await obs.publish(f"{base}/command/target",
                              json.dumps({"config": {"theta_deg": 30, "phi_deg": 90}}))
            await obs.wait_for(lambda ms: any(m.topic == f"{base}/command/target/result"
                                              for m in ms))
            assert obs.on(f"{base}/command/target/result")[-1].json() == {"ok": True}
            assert isinstance(daemon.target, Hold)
            assert daemon.target.theta_rad == math.radians(30)

            await obs.publish(f"{base}/command/target", json.dumps(
                {"trajectory": {"kind": "swing", "axis": "roll", "amplitude_deg": 40,
                                "rate_rad_s": 0.52, "cycles": 2}}))
            await obs.wait_for(lambda ms: len(obs.on(f"{base}/command/target/result")) >= 2)
            assert isinstance(daemon.target, Swing) and daemon.target.axis == "roll"

            # refused: out of range, and a position the arm cannot reach
            await obs.publish(f"{base}/command/target",
                              json.dumps({"config": {"theta_deg": 120, "phi_deg": 0}}))
            await obs.publish(f"{base}/command/target",
                              json.dumps({"position_m": {"x": 0.4, "y": 0.0, "z": 0.0}}))
            await obs.wait_for(lambda ms: len(obs.on(f"{base}/command/target/result")) >= 4)
            results = [m.json() for m in obs.on(f"{base}/command/target/result")[2:]]
            assert [r["ok"] for r in results] == [False, False]
            assert "theta_deg" in results[0]["error"]
            assert isinstance(daemon.target, Swing)

            await obs.publish(f"{base}/command/uav_pose", json.dumps(
                {"position_m": {"x": 1.0, "y": 2.0, "z": 3.0}, "quat_wxyz": [1, 0, 0, 0]}))
            await obs.wait_for(lambda ms: any(m.topic == f"{base}/command/uav_pose/result"
                                              for m in ms))
            assert daemon.uav_position_m == (1.0, 2.0, 3.0)
            # hanging straight below a level UAV: the EE is d_base + l below it
            pose = daemon.ee_pose_world()
            assert pose[2, 3] < 3.0 - 0.4

            await obs.publish(f"{base}/command/mode", json.dumps({"mode": "init"}))
            await obs.wait_for(lambda ms: any(m.topic == f"{base}/event/run_mode" for m in ms),
                               10)
            assert daemon.run_mode == "init"
    finally:
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        await daemon.stop()
        board.stop()
