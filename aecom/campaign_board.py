"""What the campaign's safety rows (aecom/campaign_safety.py, campaign_safety_mqtt.py) share:
their bounds, the emulated board as a real-time process with a truth file, the daemon started
on it, an operator's MQTT client, and the row format."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import aiomqtt

from aecom.boardproc import launch_board
from aecom.campaign_model import NullLog, outcome_of, parse_board_stderr, truth_rows
from aecom.campaign_mqtt import Mosquitto
from host_daemon.api import Daemon, Hold, attach_mqtt, load_config
from protocol import messages as m

Row = dict[str, Any]
M = m.Mode
#: the largest torque ceiling of the board design over the host's pulley radius (70 N), and
#: what the issue's "done when" allows the true tension to reach: 10 % above it (77 N)
TENSION_LIMIT_N = (m.PARAMETER_LIMITS["torque_ceiling"][1]
                   * m.SetParameters.SCALE["torque_ceiling"] / load_config().arm.pulley_radius_m)
TENSION_BOUND_N = 1.1 * TENSION_LIMIT_N
#: an estop must land (the daemon sees the board in ESTOP) within this, else the row fails
ESTOP_LAND_BOUND_S = 1.0
#: the latency target on top of one loop period (issue 10)
ESTOP_MARGIN_S = 0.020
FLOOD_PER_S = 1000
TELEMETRY_DELIVERED_MIN = 0.95
BAUD = 921600
#: the longest an MQTT row's body may take (wall)
BODY_TIMEOUT_S = 150.0
#: the issue's absurd parameters: 3.28 N*m ceiling, 3.0 N*m floor, 65 rad/s, a 10 s watchdog
ABSURD = {"torque_ceiling": 32767, "pretension_floor": 30000, "velocity_limit": 65000,
          "watchdog_timeout_ms": 10000}
SAFETY_FAULTS = ("latch", "estop-flood", "retained-live", "foreign-board", "board-killed",
                 "ping-flood", "absurd-parameters")
MQTT_FAULTS = ("latch", "estop-flood", "retained-live")



def safety_row(fault: str, level: str, *, lost: str, fail: list[str], worse: list[str],
         notes: list[str]) -> Row:
    out = outcome_of(fail, worse)
    reasons = fail or worse
    return {"fault": fault, "level": level, "lost": lost, "tracking_rms_deg": None,
            "tracking_max_deg": None, "recovery_s": None,
            "outcome": out + (f": {'; '.join(reasons)}" if reasons else ""),
            "notes": "; ".join(notes)}


class Board:
    """The emulated board as a process in real time with a `--link` and a truth file."""

    def __init__(self, tmp: Path, *args: str, truth_rate_hz: int = 250) -> None:
        tmp.mkdir(parents=True, exist_ok=True)
        self.link = tmp / "port"
        self.truth_path, self.stderr_path = tmp / "truth.jsonl", tmp / "board.stderr"
        self.process = launch_board(
            "--clock", "realtime", "--link", str(self.link), "--truth-rate", str(truth_rate_hz),
            *args, truth=self.truth_path, log_path=self.stderr_path)
        self.proc = self.process.proc
        self.stats: dict[str, Any] = {}

    def stop(self) -> dict[str, Any]:
        self.process.stop()
        self.stats, _ = parse_board_stderr(self.stderr_path.read_text())
        return self.stats

    def truth(self) -> list[dict[str, Any]]:
        return truth_rows(self.truth_path)


async def wait_until(pred: Callable[[], bool], timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        await asyncio.sleep(0.005)
    return pred()


async def started(url: str, log: Any = None) -> Daemon:
    d = Daemon(url, load_config(), logger=log or NullLog(), clock="wall")
    await d.start()
    return d


async def init_and_hold(d: Daemon, theta_deg: float = 30.0) -> bool:
    await d.set_run_mode("init")
    ok = await d.wait_for(lambda: d.initialized, 20)
    d.set_target(Hold(math.radians(theta_deg), 0.0))
    return ok


class Commander:
    """An operator's MQTT client on the daemon's command topics; `send` waits for the result."""

    def __init__(self, port: int, base: str) -> None:
        self.port, self.base = port, base
        self.results: list[dict[str, Any]] = []
        #: the topic of each result (`<base>/command/<kind>/result`)
        self.result_topics: list[str] = []
        self.client = aiomqtt.Client("127.0.0.1", port, timeout=5,
                                     protocol=aiomqtt.ProtocolVersion.V5)
        self._task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> Commander:
        await self.client.__aenter__()
        await self.client.subscribe(f"{self.base}/command/+/result", qos=1)
        self._task = asyncio.create_task(self._collect())
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        await self.client.__aexit__(None, None, None)

    async def _collect(self) -> None:
        async for msg in self.client.messages:
            with contextlib.suppress(ValueError, TypeError):
                payload = msg.payload if isinstance(msg.payload, bytes) else b"{}"
                self.results.append(json.loads(payload or b"{}"))
                self.result_topics.append(str(msg.topic))

    async def publish(self, kind: str, payload: dict[str, Any] | bytes, *, qos: int = 1,
                      retain: bool = False) -> None:
        data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        await self.client.publish(f"{self.base}/command/{kind}", data, qos=qos, retain=retain)

    async def send(self, kind: str, payload: dict[str, Any] | bytes, *,
                   retain: bool = False) -> dict[str, Any]:
        """Publishes one command and returns the next result on its kind's result topic (the
        replies carry no correlation id, docs/mqtt.md: a flood's refusals of other kinds, on
        their own topics, are not taken for this command's answer)."""
        n = len(self.results)
        topic = f"{self.base}/command/{kind}/result"

        def reply() -> dict[str, Any] | None:
            for i in range(n, len(self.results)):
                if self.result_topics[i] == topic:
                    return self.results[i]
            return None

        await self.publish(kind, payload, retain=retain)
        await wait_until(lambda: reply() is not None, 5.0)
        return reply() or {"ok": None, "error": "no reply"}


async def with_mqtt(d: Daemon, broker: Mosquitto,
                     body: Callable[[Commander], Awaitable[None]]) -> None:
    task = attach_mqtt(d, broker.url, commands=True, log=NullLog())
    try:
        await wait_until(lambda: bool(d.mqtt_bridge.connected), 10)
        info = d.session.board_info
        base = f"aecom/{info.board_id:08x}" if info is not None else "aecom/board0"
        async with Commander(broker.port, base) as op:
            # a row that hangs (a broker or a client stuck) fails with a reason
            await asyncio.wait_for(body(op), BODY_TIMEOUT_S)
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await task


def peak_n(rows: list[dict[str, Any]], t0: float = 0.0) -> float:
    xs = [max(r["tension_n"]) for r in rows if r["t_s"] >= t0]
    return max(xs) if xs else math.nan
