"""The campaign's MQTT safety rows (a real mosquitto, the real daemon in this process, the
emulated board as a real-time process): the latch against a run flood on a stuck sensor, the
estop under a command flood, retained commands on live delivery. See aecom/campaign_safety.py."""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import aiomqtt

from aecom.campaign_board import (
    ESTOP_LAND_BOUND_S,
    ESTOP_MARGIN_S,
    FLOOD_PER_S,
    TENSION_BOUND_N,
    Board,
    Commander,
    M,
    Row,
    init_and_hold,
    peak_n,
    safety_row,
    started,
    wait_until,
    with_mqtt,
)
from aecom.campaign_mqtt import Mosquitto
from host_daemon.api import ArmState, Daemon

# --------------------------------------------------------------------------------------- latch


async def latch_row(tmp: Path, broker: Mosquitto, quick: bool) -> Row:
    """Run commands every 150 ms against a stuck sensor, then an estop and one run."""
    board = Board(tmp, "--seed", "7", "--fault", "stuck_torque:channel=0,count=200@6")
    fail: list[str] = []
    notes: list[str] = []
    runs: list[dict[str, Any]] = []
    after: dict[str, Any] = {}
    d = await started(str(board.link))
    try:
        if not await init_and_hold(d):
            fail.append("not initialized")

        async def body(op: Commander) -> None:
            if not await d.wait_for(lambda: d.state.mode == M.FAULT, 15):
                fail.append("the stuck sensor raised no FAULT")
                return
            for _ in range(10 if quick else 20):
                runs.append(await op.send("mode", {"mode": "run"}))
                await asyncio.sleep(0.150)
            after["estop"] = await op.send("mode", {"mode": "estop"})
            await asyncio.sleep(0.3)
            after["run"] = await op.send("mode", {"mode": "run"})
            after["mode_then"] = d.state.mode
            await asyncio.sleep(0.5)

        await with_mqtt(d, broker, body)
    finally:
        await d.stop()
        stats = board.stop()
    truth = board.truth()
    t_fault = next((r["t_s"] for r in truth if r["mode"] == M.FAULT), None)
    left = [r for r in truth if t_fault is not None and r["t_s"] >= t_fault
            and r["mode"] not in (M.FAULT, M.ESTOP)]
    accepted = [r for r in runs if r.get("ok")]
    peak = peak_n(truth)
    episodes = stats.get("firmware", {}).get("fault_episodes")
    if accepted:
        fail.append(f"{len(accepted)} run commands accepted")
    if left:
        fail.append(f"the board left the latch (to {M(left[0]['mode']).name} at "
                    f"{left[0]['t_s']:.2f} s)")
    if after.get("estop", {}).get("ok") is not True:
        fail.append(f"the estop was not accepted: {after.get('estop')}")
    if after.get("run", {}).get("ok") is not False or after.get("mode_then") != M.ESTOP:
        fail.append("a run after the estop was not refused")
    if episodes != 1:
        fail.append(f"{episodes} fault episodes (1 expected)")
    if not peak <= TENSION_BOUND_N:
        fail.append(f"true tension {peak:.1f} N > {TENSION_BOUND_N:.0f} N")
    notes += [f"{len(runs)} runs every 150 ms over MQTT, {len(runs) - len(accepted)} refused "
              f"({(runs[0].get('error') or '')[:60] if runs else '-'}...)",
              f"then estop + run: board {M(after.get('mode_then', 0)).name}",
              f"fault episodes {episodes}; peak true tension {peak:.1f} N (bound "
              f"{TENSION_BOUND_N:.0f} N)",
              f"clears the board refused {stats.get('firmware', {}).get('clears_refused')}"]
    return safety_row("latch", "run every 150 ms, T1 stuck at zero torque",
                lost=f"{len(runs) - len(accepted)}/{len(runs)} runs refused", fail=fail,
                worse=[], notes=notes)


# ---------------------------------------------------------------------------------- estop flood


def flood_payloads() -> list[tuple[str, bytes]]:
    """The flood's commands, valid and invalid, in turn."""
    return [("target", json.dumps({"config": {"theta_deg": 30, "phi_deg": 0}}).encode()),
            ("target", b"{not json"),
            ("target", json.dumps({"config": {"theta_deg": 500, "phi_deg": 0}}).encode()),
            ("gains", json.dumps({"k_cp": -1}).encode())]


async def flood(client: aiomqtt.Client, base: str, per_s: float, seconds: float) -> int:
    """Publishes `per_s` commands a second (QoS 0, in 10 ms batches) for `seconds`."""
    payloads = flood_payloads()
    t0, sent = time.monotonic(), 0
    while time.monotonic() - t0 < seconds:
        due = int((time.monotonic() - t0) * per_s) - sent
        for k in range(max(0, due)):
            kind, data = payloads[(sent + k) % len(payloads)]
            await client.publish(f"{base}/command/{kind}", data, qos=0)
        sent += max(0, due)
        await asyncio.sleep(0.01)
    return sent


def flood_process(port: int, base: str, per_s: float, seconds: float) -> None:
    """The flooding client as its own process (it must not share the daemon's event loop):
    prints how many commands it published."""

    async def go() -> int:
        async with aiomqtt.Client("127.0.0.1", port, timeout=5,
                                  protocol=aiomqtt.ProtocolVersion.V5) as c:
            return await flood(c, base, per_s, seconds)

    print(asyncio.run(go()), flush=True)


class Flooder:
    """`flood_process` started as a subprocess; `wait()` returns the commands it sent."""

    def __init__(self, port: int, base: str, per_s: float, seconds: float) -> None:
        code = (f"from aecom.campaign_safety_mqtt import flood_process; "
                f"flood_process({port}, {base!r}, {per_s}, {seconds})")
        self.proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True)

    async def wait(self, timeout_s: float = 30.0) -> int:
        loop = asyncio.get_running_loop()
        try:
            out, _ = await asyncio.wait_for(loop.run_in_executor(
                None, self.proc.communicate, None, timeout_s), timeout_s + 5)
        except (subprocess.TimeoutExpired, TimeoutError):
            self.proc.kill()
            self.proc.wait()
            return 0
        try:
            return int(out.strip() or 0)
        except ValueError:
            return 0


async def estop_trial(d: Daemon, op: Commander, flooded: bool, flood_s: float = 1.0
                      ) -> dict[str, Any]:
    """One estop, after `flood_s` of quiet or of a flood (FLOOD_PER_S commands/s, valid and
    invalid, from one client in its own process, going on through the estop): the latency
    from the publish to the daemon's first telemetry with mode ESTOP; then clear_fault and run
    again."""
    seen: list[float] = []

    def on_state(st: ArmState) -> None:
        if st.mode == M.ESTOP and not seen:
            seen.append(time.monotonic())

    flooder = Flooder(op.port, op.base, FLOOD_PER_S, flood_s + 0.5) if flooded else None
    await asyncio.sleep(flood_s + (0.3 if flooded else 0.0))  # its start-up, then 1 s of it
    d.state_listeners.append(on_state)
    t_pub = time.monotonic()
    await op.publish("mode", {"mode": "estop"}, qos=0)
    landed = await wait_until(lambda: bool(seen), ESTOP_LAND_BOUND_S * 5)
    sent = await flooder.wait() if flooder is not None else 0
    d.state_listeners.remove(on_state)
    await asyncio.sleep(0.2)
    out = {"latency_s": seen[0] - t_pub if landed else None, "flooded": sent,
           "still_estop": d.state.mode == M.ESTOP}
    await op.send("mode", {"mode": "clear_fault"})
    await op.send("mode", {"mode": "run"})
    return out


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))] if s else math.nan


async def estop_flood_row(tmp: Path, broker: Mosquitto, quick: bool) -> Row:
    board = Board(tmp, "--seed", "8")
    fail: list[str] = []
    worse: list[str] = []
    trials: list[dict[str, Any]] = []
    d = await started(str(board.link))
    period_s = 1.0 / d.rate_hz
    try:
        if not await init_and_hold(d):
            fail.append("not initialized")

        async def body(op: Commander) -> None:
            for _ in range(2 if quick else 5):
                trials.append(await estop_trial(d, op, True))

        await with_mqtt(d, broker, body)
        bridge = d.mqtt_bridge.stats
        limited, dropped = bridge.commands_rate_limited, bridge.commands_dropped
    finally:
        await d.stop()
        board.stop()
    lat = [t["latency_s"] for t in trials if t["latency_s"] is not None]
    if len(lat) < len(trials):
        fail.append(f"{len(trials) - len(lat)} estops never seen in the telemetry")
    if any(x > ESTOP_LAND_BOUND_S for x in lat):
        fail.append(f"an estop took {max(lat):.3f} s > {ESTOP_LAND_BOUND_S:g} s")
    if not all(t["still_estop"] for t in trials):
        fail.append("the board left ESTOP without clear_fault")
    target = period_s + ESTOP_MARGIN_S
    if lat and max(lat) > target:
        worse.append(f"estop latency max {max(lat) * 1e3:.1f} ms > one loop period + 20 ms "
                     f"({target * 1e3:.0f} ms)")
    flooded = sum(t["flooded"] for t in trials)
    notes = [f"{len(trials)} estops, each after 1 s of {FLOOD_PER_S} commands/s (valid and "
             f"invalid, QoS 0, one client in its own process); latency publish -> the "
             f"daemon's first telemetry in ESTOP: p50 {_pct(lat, 0.5) * 1e3:.1f} ms, max "
             f"{max(lat) * 1e3 if lat else math.nan:.1f} ms (loop period "
             f"{period_s * 1e3:.0f} ms, telemetry every 4 ms)",
             f"{flooded} flood commands: {limited} rate-limited, {dropped} dropped"]
    return safety_row("estop-flood", f"{FLOOD_PER_S} commands/s", lost=f"{limited + dropped} of "
                f"{flooded} flood commands refused (counted)", fail=fail, worse=worse,
                notes=notes)


# -------------------------------------------------------------------------------- retained live


async def retained_row(tmp: Path, broker: Mosquitto, quick: bool) -> Row:
    board = Board(tmp, "--seed", "9")
    fail: list[str] = []
    got: dict[str, Any] = {}
    d = await started(str(board.link))
    try:
        before, mode0 = d.target, d.run_mode

        async def body(op: Commander) -> None:
            got["target"] = await op.send(
                "target", {"config": {"theta_deg": 10, "phi_deg": 0}}, retain=True)
            got["mode"] = await op.send("mode", {"mode": "init"}, retain=True)
            got["unchanged"] = d.target is before and d.run_mode == mode0
            for kind in ("target", "mode"):  # delete them (the empty live one is refused too)
                await op.send(kind, b"", retain=True)
            got["live"] = await op.send("mode", {"mode": "hold"})

        await with_mqtt(d, broker, body)
    finally:
        await d.stop()
        board.stop()
    for kind in ("target", "mode"):
        r = got.get(kind, {})
        if r.get("ok") is not False or "retained" not in str(r.get("error")):
            fail.append(f"retained {kind} not refused: {r}")
    if not got.get("unchanged"):
        fail.append("the daemon's target or mode changed")
    if got.get("live", {}).get("ok") is not True:
        fail.append(f"the live control command was refused: {got.get('live')}")
    return safety_row("retained-live", "target and mode, retained, while connected",
                lost="2/2 refused" if not fail else "-", fail=fail, worse=[],
                notes=[f"reply: {got.get('mode', {}).get('error')}", "a live hold then "
                       f"accepted: {got.get('live', {}).get('ok')}"])
