"""Issue 10's measured figures, each beside its peer measured in the same run (never asserted).

    make bench            (or: .venv/bin/python bench/bench_safety.py [--trials 20] [--soak]
                           [--only ab|c|d ...] [--estop-connection])

The emulated board in real time (a process, 1 kHz tick, 921600 baud, pty), the real daemon
in this process (wall-clock loop at 250 Hz, holding a 30 deg bend after its initialization),
a real mosquitto on a free loopback port (started and stopped by its PID), the flooding
client in its own process:

(a) estop latency: from the MQTT publish of {"mode": "estop"} (QoS 0, an operator's client
    with TCP_NODELAY)
    to the daemon's first telemetry showing the board in ESTOP (the daemon's view; the
    telemetry comes every 4 ms, so this includes up to one telemetry period after the board's
    mode change), `--trials` times idle and `--trials` times under a flood of 1000 commands/s
    (valid and invalid, one client), against the loop period measured in the same run (the
    daemon timer's cycles over the wall time). Target: p99 <= one loop period + 20 ms.
(b) the loop's missed cycles (the daemon's timer) over `--window` seconds under the flood,
    as a ratio to the same window without it (counts + 1, so a clean run is 1.0).
    Target: <= 1.5.
(c) telemetry delivered to the daemon under a PING flood at line rate (a relay on the line
    injects them): target >= 95 %.
(d) the soak: daemon and board RSS over `--soak-s` seconds (default 60; `--soak`: 600) at a
    1 kHz loop (and 1 kHz telemetry): first, last, max - min and the least-squares slope
    (MB/min), sampled every 5 s. Target: flat within 5 MB.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import os
import socket
import tempfile
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import aiomqtt

from aecom import campaign_safety_mqtt
from aecom.campaign_board import (
    ESTOP_MARGIN_S,
    FLOOD_PER_S,
    Board,
    Commander,
    init_and_hold,
    started,
    wait_until,
)
from aecom.campaign_model import NullLog
from aecom.campaign_mqtt import Mosquitto, find_mosquitto
from aecom.campaign_safety import ping_flood_run
from aecom.campaign_safety_mqtt import estop_trial
from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.integration import attach_mqtt
from host_daemon.realtime import set_realtime_priority
from host_daemon.trajectory import Hold
from protocol import argtypes

#: --pin: the daemon (this process, its bridge and the broker: the onboard PC) on this CPU, the
#: emulated board and the flooding client (hardware and an attacker elsewhere) on the other
DAEMON_CPU, OTHERS_CPU = 1, 0


class PinnedFlooder(campaign_safety_mqtt.Flooder):
    """The flooding client, on the CPU of the things that are not the onboard PC."""

    pin = False

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        if self.pin:
            os.sched_setaffinity(self.proc.pid, {OTHERS_CPU})


#: --isolation -> the bridge placements measured, in order
ISOLATIONS: dict[str, tuple[str, ...]] = {
    "process": ("process",), "thread": ("thread",), "fifo": ("process+fifo",),
    "both": ("process", "thread"), "all": ("process", "process+fifo", "thread")}
#: the daemon's --realtime-priority in the "+fifo" variant (ros2_control's default is 50)
FIFO_PRIORITY = 50


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, math.ceil(q * len(s)) - 1)] if s else math.nan


def ms(x: float) -> str:
    return f"{x * 1e3:7.1f} ms"


async def with_mqtt(d: Daemon, broker: Mosquitto, body: Callable[[Commander], Awaitable[None]],
                    timeout_s: float, **settings: Any) -> None:
    """The daemon's bridge and an operator's client around `body` (as the campaign's, with a
    timeout that grows with the trials: the campaign's 150 s is too short for 2 x 20 trials on
    a loaded machine)."""
    task = attach_mqtt(d, broker.url, commands=True, log=NullLog(), **settings)
    try:
        await wait_until(lambda: bool(d.mqtt_bridge.connected), 10)
        info = d.session.board_info
        base = f"aecom/{info.board_id:08x}" if info is not None else "aecom/board0"
        op = Commander(broker.port, base)
        # the operator's client sets TCP_NODELAY, as an estop publisher should (docs/mqtt.md):
        # without it its lone estop can wait for the ACK of its previous packet (~40 ms)
        op.client = aiomqtt.Client("127.0.0.1", broker.port, timeout=5,
                                   protocol=aiomqtt.ProtocolVersion.V5,
                                   socket_options=((socket.IPPROTO_TCP, socket.TCP_NODELAY, 1),))
        async with op:
            await asyncio.wait_for(body(op), timeout_s)
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await task


async def estop_and_flood(tmp: Path, broker: Mosquitto, trials: int, window_s: float,
                          **settings: Any) -> dict[str, Any]:
    """(a) and (b) on one board and one daemon."""
    board = Board(tmp / "board", "--seed", "21")
    if PinnedFlooder.pin:
        os.sched_setaffinity(board.proc.pid, {OTHERS_CPU})
    d = await started(str(board.link))
    out: dict[str, Any] = {}
    try:
        await init_and_hold(d)
        timer = d.timer_stats()
        assert timer is not None

        async def body(op: Any) -> None:
            c0, t0 = timer.cycles, time.monotonic()
            idle = [await estop_trial(d, op, False) for _ in range(trials)]
            flood = [await estop_trial(d, op, True) for _ in range(trials)]
            out["period_s"] = (time.monotonic() - t0) / max(1, timer.cycles - c0)
            out["idle"] = [t["latency_s"] for t in idle]
            out["flood"] = [t["latency_s"] for t in flood]
            out["flooded"] = [t["flooded"] for t in flood]
            out["still_estop"] = all(t["still_estop"] for t in idle + flood)
            d.set_target(Hold(math.radians(30), 0.0))
            await asyncio.sleep(1.0)
            for label, flooded in (("quiet", False), ("flood", True)):
                m0, c0 = timer.missed, timer.cycles
                f = PinnedFlooder(op.port, op.base, FLOOD_PER_S, window_s) if flooded else None
                await asyncio.sleep(window_s)
                out[f"missed_{label}"] = timer.missed - m0
                out[f"cycles_{label}"] = timer.cycles - c0
                if f is not None:
                    out["window_flooded"] = await f.wait()
            bridge = d.mqtt_bridge.stats
            out["rate_limited"] = bridge.commands_rate_limited
            out["dropped"] = bridge.commands_dropped

        await with_mqtt(d, broker, body, 120.0 + 15.0 * trials + 4 * window_s, **settings)
    finally:
        await d.stop()
        board.stop()
    return out


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return math.nan


def slope_per_min(ts: list[float], ys: list[float]) -> float:
    n = len(ts)
    if n < 2:
        return math.nan
    mt, my = sum(ts) / n, sum(ys) / n
    den = sum((t - mt) ** 2 for t in ts)
    return 60 * sum((t - mt) * (y - my) for t, y in zip(ts, ys, strict=True)) / den


async def soak(tmp: Path, seconds: float) -> dict[str, Any]:
    """(d): RSS of this process (the daemon) and of the board at a 1 kHz loop."""
    board = Board(tmp / "soak", "--seed", "22", truth_rate_hz=10)
    if PinnedFlooder.pin:
        os.sched_setaffinity(board.proc.pid, {OTHERS_CPU})
    d = Daemon(str(board.link), load_config(), logger=_Quiet(), clock="wall", rate_hz=1000)
    await d.start()
    samples: list[tuple[float, float, float]] = []
    try:
        await init_and_hold(d)
        t0 = time.monotonic()
        while (t := time.monotonic() - t0) < seconds:
            samples.append((t, rss_mb(os.getpid()), rss_mb(board.proc.pid)))
            await asyncio.sleep(min(5.0, max(0.0, seconds - t)))
        samples.append((time.monotonic() - t0, rss_mb(os.getpid()), rss_mb(board.proc.pid)))
        cycles = d.stats.cycles
        timer = d.timer_stats()
        missed = timer.missed if timer is not None else 0
    finally:
        await d.stop()
        board.stop()
    ts = [s[0] for s in samples]
    return {"seconds": seconds, "cycles": cycles, "missed": missed,
            "daemon": [s[1] for s in samples], "board": [s[2] for s in samples], "t": ts}


class _Quiet:
    def __getattr__(self, name: str) -> Any:
        return lambda *a, **k: None


#: the daemon's statistics rings (60 000 samples) are full after 60 s at 1 kHz: RSS after
#: this much is the steady state (a leak shows as a slope there; the fill does not)
RINGS_FULL_S = 90.0


def report_rss(name: str, ts: list[float], ys: list[float]) -> None:
    print(f"  {name:7s} RSS first {ys[0]:6.1f} MB, last {ys[-1]:6.1f} MB, max - min "
          f"{max(ys) - min(ys):5.2f} MB, slope {slope_per_min(ts, ys):+.3f} MB/min "
          f"(target: flat within 5 MB: {'met' if max(ys) - min(ys) <= 5 else 'NOT met'})")
    late = [(t, y) for t, y in zip(ts, ys, strict=True) if t >= RINGS_FULL_S]
    if len(late) >= 2:
        lt, ly = [t for t, _ in late], [y for _, y in late]
        print(f"  {'':7s} from {RINGS_FULL_S:g} s on (rings full): {ly[0]:6.1f} -> {ly[-1]:6.1f} "
              f"MB, max - min {max(ly) - min(ly):5.2f} MB, slope {slope_per_min(lt, ly):+.3f} "
              f"MB/min")
    marks = [next((y for t, y in zip(ts, ys, strict=True) if t >= k), ys[-1])
             for k in range(0, int(ts[-1]) + 1, 60)]
    print(f"  {'':7s} each minute: {' '.join(f'{y:.1f}' for y in marks)} MB")


async def main_async(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="bench-safety-") as dname:
        tmp = Path(dname)
        parts = set(args.only or ("ab", "c", "d"))
        settings = {"estop_connection": True} if args.estop_connection else {}
        if "ab" in parts and find_mosquitto() is None:
            print("(a), (b): skipped, mosquitto not installed")
        elif "ab" in parts:
            (tmp / "mqtt").mkdir()
            broker = Mosquitto(tmp / "mqtt")
            broker.start()
            try:
                for variant in ISOLATIONS[args.isolation]:
                    isolation, _, fifo = variant.partition("+")
                    (tmp / variant).mkdir()
                    if fifo:
                        refused = set_realtime_priority(FIFO_PRIORITY)
                        if refused is not None:
                            print(f"{variant}: skipped, SCHED_FIFO refused: {refused}")
                            continue
                    try:
                        r = await estop_and_flood(tmp / variant, broker, args.trials,
                                                  args.window, isolation=isolation, **settings)
                    finally:
                        if fifo:
                            set_realtime_priority(0)
                    report_ab(args, variant, r)
            finally:
                broker.stop()
        if "c" in parts:
            await ping_part(tmp, args)
        if "d" in parts:
            await soak_part(tmp, args)
    return 0


def report_ab(args: argparse.Namespace, isolation: str, r: dict[str, Any]) -> None:
    """Prints (a) and (b) of one run."""
    bridge, _, fifo = isolation.partition("+")
    print(f"the MQTT bridge in its own {bridge}"
          + (f", the control loop SCHED_FIFO {FIFO_PRIORITY} (--realtime-priority)" if fifo
             else "") + ":")
    period = r["period_s"]
    target = period + ESTOP_MARGIN_S
    print(f"(a) estop latency, publish -> the daemon's first telemetry in ESTOP, "
          f"{args.trials} trials each; loop period measured {ms(period)}, target p99 "
          f"<= {ms(target)}")
    for label in ("idle", "flood"):
        xs = [x for x in r[label] if x is not None]
        lost = len(r[label]) - len(xs)
        print(f"  {label:5s}  p50 {ms(pct(xs, 0.5))}  p99 {ms(pct(xs, 0.99))}  max "
              f"{ms(max(xs) if xs else math.nan)}  ({lost} not seen)  target "
              f"{'met' if xs and pct(xs, 0.99) <= target else 'NOT met'}")
    print(f"  flood: {sum(r['flooded']) / max(1, len(r['flooded'])):.0f} commands "
          f"per trial (about 1.8 s each at {FLOOD_PER_S}/s); the board stayed in "
          f"ESTOP until clear_fault every time: {r['still_estop']}")
    ratio = (r["missed_flood"] + 1) / (r["missed_quiet"] + 1)
    print(f"(b) missed cycles over {args.window:g} s: quiet {r['missed_quiet']} of "
          f"{r['cycles_quiet']}, under {r.get('window_flooded', 0)} flood commands "
          f"{r['missed_flood']} of {r['cycles_flood']}; ratio (n+1) {ratio:.2f} "
          f"(target <= 1.5: {'met' if ratio <= 1.5 else 'NOT met'}); the bridge "
          f"rate-limited {r['rate_limited']}, dropped {r['dropped']}")


async def ping_part(tmp: Path, args: argparse.Namespace) -> None:
    p = await ping_flood_run(tmp / "ping", args.ping_s)
    print(f"(c) telemetry under a PING flood at line rate ({p['per_s']:.0f}/s, "
          f"{p['injected']} PINGs over {p['span_s']:g} s): {p['telemetry']} of "
          f"{p['expected']} delivered, {p['delivered']:.1%} (target >= 95 %: "
          f"{'met' if p['delivered'] >= 0.95 else 'NOT met'}); PONGs sent "
          f"{p['pongs_sent']}, dropped {p['pongs_dropped']}; watchdog HOLDs {p['holds']}")


async def soak_part(tmp: Path, args: argparse.Namespace) -> None:
    seconds = 600.0 if args.soak else args.soak_s
    s = await soak(tmp, seconds)
    print(f"(d) soak at a 1 kHz loop for {seconds:g} s ({s['cycles']} cycles, "
          f"{s['missed']} missed), RSS sampled every 5 s:")
    report_rss("daemon", s["t"], s["daemon"])
    report_rss("board", s["t"], s["board"])


def main(argv: list[str] | None = None) -> int:
    ap = argtypes.ArgumentParser(prog="bench_safety.py", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=argtypes.int_range(1, 1000), default=20,
                    help="estops idle and under the flood, each (default 20)")
    ap.add_argument("--window", type=argtypes.finite_float(0.5, 600, unit="s"), default=5.0,
                    help="the missed-cycles window, quiet and flooded (default 5 s)")
    ap.add_argument("--ping-s", type=argtypes.finite_float(0.5, 600, unit="s"), default=5.0,
                    help="the PING flood's length (default 5 s)")
    ap.add_argument("--soak-s", type=argtypes.finite_float(1, 86400, unit="s"), default=60.0,
                    help="the soak's length (default 60 s)")
    ap.add_argument("--soak", action="store_true", help="the 10-minute soak (600 s)")
    ap.add_argument("--only", action="append", choices=("ab", "c", "d"),
                    help="run only these parts (repeatable; default all)")
    ap.add_argument("--isolation", choices=tuple(ISOLATIONS), default="all",
                    help="(a), (b): the bridge in its own process (the daemon's default), "
                         "that and the control loop SCHED_FIFO (fifo), the bridge in its own "
                         "thread, both of the first and the last, or all three one after the "
                         "other (default)")
    ap.add_argument("--pin", choices=("auto", "on", "off"), default="auto",
                    help="(a), (b): pin the daemon's side and the rest to different CPUs "
                         "(auto: when there are two)")
    ap.add_argument("--estop-connection", action="store_true",
                    help="the bridge reads command/mode on a second connection of its own")
    args = ap.parse_args(argv)
    if args.pin == "on" or (args.pin == "auto" and len(os.sched_getaffinity(0)) >= 2):
        os.sched_setaffinity(0, {DAEMON_CPU})  # before anything starts: children inherit it
        PinnedFlooder.pin = True
        campaign_safety_mqtt.Flooder = PinnedFlooder  # type: ignore[misc]  # estop_trial's
        print(f"pinned: the daemon, its MQTT bridge and mosquitto on CPU {DAEMON_CPU}; the "
              f"emulated board and the flooding client on CPU {OTHERS_CPU} (--pin off: none)")
    return asyncio.run(main_async(args))


if __name__ == "__main__":
    raise SystemExit(main())
