"""The retained last will: "offline" when the daemon process dies or freezes."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from .conftest import Broker
from .helpers import Observer

ROOT = Path(__file__).resolve().parents[2]
KEEPALIVE = 1
# mosquitto 2.0 sweeps keepalives only every ~5 s, so a silent death is noticed after
# 1.5 x keepalive plus up to one sweep; a closed socket (SIGKILL) is noticed at once.
SWEEP_S = 6.5


@pytest.fixture
def daemon_proc(broker: Broker) -> Iterator[subprocess.Popen[str]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.host_mqtt.bridge_proc", broker.url, "dead", str(KEEPALIVE)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
        assert proc.stdout is not None
        proc.stdout.close()


async def _wait_connected(proc: subprocess.Popen[str]) -> None:
    assert proc.stdout is not None
    line = await asyncio.wait_for(asyncio.to_thread(proc.stdout.readline), timeout=10)
    assert line.strip() == "CONNECTED", f"bridge process said {line!r}"


async def _availability_after(obs: Observer, since: float, timeout: float) -> float:
    msgs = await obs.wait_for(
        lambda m: any(x.payload == b"offline" and x.t >= since for x in m), timeout
    )
    return next(x.t for x in msgs if x.payload == b"offline" and x.t >= since) - since


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["killed", "frozen"])
async def test_last_will_fires_when_daemon_dies(
    broker: Broker, daemon_proc: subprocess.Popen[str], sig: signal.Signals
) -> None:
    """SIGKILL closes the socket (the broker notices at once); SIGSTOP leaves it open,
    so only the keepalive timeout (1.5 x keepalive) can reveal the dead daemon."""
    bound = KEEPALIVE * 1.5 + (SWEEP_S if sig == signal.SIGSTOP else 0.5)
    async with Observer(broker.port, ["aecom/dead/availability"]) as obs:
        await _wait_connected(daemon_proc)
        await obs.wait_for(lambda m: any(x.payload == b"online" for x in m))
        t0 = time.monotonic()
        os.kill(daemon_proc.pid, sig)
        latency = await _availability_after(obs, t0, bound)
    assert latency <= bound
    async with Observer(broker.port, ["aecom/dead/availability"]) as late:
        msgs = await late.wait_for(lambda m: len(m) >= 1)
    assert msgs[0].payload == b"offline" and msgs[0].retain
