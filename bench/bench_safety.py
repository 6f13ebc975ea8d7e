"""Issue 10's measured figures, each beside its peer measured in the same run (never asserted).

    make bench            (or: .venv/bin/python bench/bench_safety.py [--trials 20] [--soak]
                           [--pairs 6] [--window 10] [--isolation all|process|fifo|slice...]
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
    daemon timer's cycles over the wall time). Target: p99 <= one loop period + 20 ms. Each
    estop is split into publish -> the daemon's `estop_now` (broker and bridge) and the rest
    (the ESTOP frame over the line, the board, its next telemetry).
(b) the loop's missed cycles (deadlines of the daemon's timer that passed without their cycle)
    in `--pairs` pairs of a quiet and a flooded window of `--window` seconds, interleaved
    (Q F, F Q, ...: the machine's load that minute falls on both): the ratio of the flooded
    windows' misses per cycle to the quiet ones', with a 90 % band (a bootstrap over the
    pairs, and the exact Poisson-ratio band, which assumes independent misses); target
    <= 1.5: "met" when the whole bootstrap band is at or below it, "NOT met" when it is all
    above, else "undecided" (run longer). Per placement it also prints where the stalls' time
    went (the loop thread running, or runnable and waiting for the CPU: schedstat), the GC
    pauses, the CPU share of the daemon, its bridge, the broker and the board, and the IPC
    messages and commands that reached the daemon (bench/safety_windows.py).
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
import sys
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
from host_daemon.realtime import (
    AUTO_PRIORITY,
    LOOP_SLICE_S,
    set_fair_slice,
    set_realtime_priority,
)
from host_daemon.trajectory import Hold
from protocol import argtypes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from safety_windows import (  # bench/ is not a package: its own directory on the path
    LEVEL,
    Probe,
    bootstrap_band,
    cpu_s,
    poisson_band,
    rate_ratio,
    verdict,
)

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
        set_fair_slice(0, self.proc.pid)  # not the daemon's short slice, if it has one


#: --isolation -> the bridge placements measured, in order
ISOLATIONS: dict[str, tuple[str, ...]] = {
    "process": ("process",), "thread": ("thread",), "fifo": ("process+fifo",),
    "slice": ("process+slice",), "both": ("process", "thread"),
    "all": ("process", "process+fifo", "thread")}
#: the "+fifo" variant: what `aecom-daemon` does by default on a wall-clock loop
#: (--realtime-priority auto: SCHED_FIFO 50, ros2_control's default); "process" alone is the
#: loop with normal scheduling (--realtime-priority 0, or auto refused: no CAP_SYS_NICE)
FIFO_PRIORITY = AUTO_PRIORITY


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


async def estop_and_flood(tmp: Path, broker: Mosquitto, trials: int, pairs: int,
                          window_s: float, short_slice: bool = False, **settings: Any
                          ) -> dict[str, Any]:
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
            if short_slice:  # the loop thread alone: the board and the bridge are started
                refused = set_fair_slice()
                out["slice_refused"] = refused
            c0, t0 = timer.cycles, time.monotonic()
            pubs, calls = watch_estops(d, op)
            idle = [await estop_trial(d, op, False) for _ in range(trials)]
            out["split_idle"] = split_estops(pubs, calls, idle)
            flood = [await estop_trial(d, op, True) for _ in range(trials)]
            out["split_flood"] = split_estops(pubs, calls, flood)
            out["period_s"] = (time.monotonic() - t0) / max(1, timer.cycles - c0)
            out["idle"] = [t["latency_s"] for t in idle]
            out["flood"] = [t["latency_s"] for t in flood]
            out["flooded"] = [t["flooded"] for t in flood]
            out["still_estop"] = all(t["still_estop"] for t in idle + flood)
            out["not_still"] = [(label, k, t["latency_s"]) for label, ts in
                                (("idle", idle), ("flood", flood))
                                for k, t in enumerate(ts) if not t["still_estop"]]
            d.set_target(Hold(math.radians(30), 0.0))
            await asyncio.sleep(1.0)
            out["windows"] = await ab_windows(d, op, board, broker, pairs, window_s)
            bridge = d.mqtt_bridge.stats
            out["rate_limited"] = bridge.commands_rate_limited
            out["dropped"] = bridge.commands_dropped

        await with_mqtt(d, broker, body,
                        120.0 + 15.0 * trials + 2 * pairs * (window_s + 3 * LEAD_S), **settings)
    finally:
        if short_slice:
            set_fair_slice(0)
        await d.stop()
        board.stop()
    return out


def watch_estops(d: Daemon, op: Any) -> tuple[list[float], list[float]]:
    """The times of the operator's estop publishes and of the daemon's estop_now calls (the
    estop reaching the daemon's loop, which writes it to the board at once)."""
    pubs: list[float] = []
    calls: list[float] = []
    publish, estop_now = op.publish, d.estop_now

    async def timed_publish(kind: str, payload: Any, **kw: Any) -> Any:
        if kind == "mode" and payload.get("mode") == "estop":
            pubs.append(time.monotonic())
        return await publish(kind, payload, **kw)

    def timed_estop_now(*a: Any, **kw: Any) -> Any:
        calls.append(time.monotonic())
        return estop_now(*a, **kw)

    op.publish = timed_publish
    d.estop_now = timed_estop_now  # type: ignore[method-assign]
    return pubs, calls


def split_estops(pubs: list[float], calls: list[float], trials: list[dict[str, Any]]
                 ) -> list[tuple[float, float]]:
    """Per trial (the last len(trials) publishes): (publish -> the daemon's estop_now: broker
    and bridge; estop_now -> the telemetry showing ESTOP: the line and the board)."""
    out: list[tuple[float, float]] = []
    for t_pub, trial in zip(pubs[-len(trials):], trials, strict=True):
        t_call = next((c for c in calls if c >= t_pub), math.nan)
        lat = trial["latency_s"]
        out.append((t_call - t_pub, math.nan if lat is None else t_pub + lat - t_call))
    return out


#: before each window: the flooder's start-up (a Python process connecting to the broker), or
#: the same pause before a quiet window
LEAD_S = 0.8


async def ab_windows(d: Daemon, op: Any, board: Board, broker: Mosquitto, pairs: int,
                     window_s: float) -> list[dict[str, Any]]:
    """(b): `pairs` pairs of a quiet and a flooded window of `window_s` each, interleaved in
    the order Q F, F Q, Q F, ... (a trend of the machine's load falls on both alike); per
    window the timer's misses and cycles, the probe's stalls and GC pauses, the CPU seconds of
    the daemon, its bridge, the broker and the board, the cycles run at a deadline for want of
    telemetry (the board late), the commands that reached the daemon."""
    timer = d.timer_stats()
    assert timer is not None
    probe = Probe(d._timer.period_s if d._timer is not None else 0.004)
    probe.install(d)
    bridge_pid = getattr(d.mqtt_bridge, "pid", None)
    pids = {"daemon": os.getpid(), "bridge": bridge_pid,
            "broker": broker.proc.pid if broker.proc is not None else None,
            "board": board.proc.pid}
    out: list[dict[str, Any]] = []
    try:
        for i in range(pairs):
            for flooded in ((False, True) if i % 2 == 0 else (True, False)):
                f = (PinnedFlooder(op.port, op.base, FLOOD_PER_S, window_s + LEAD_S)
                     if flooded else None)
                await asyncio.sleep(LEAD_S)
                bs0 = d.mqtt_bridge.stats
                cpu0 = {k: cpu_s(p) for k, p in pids.items()}
                m0, c0, dl0, n0 = timer.missed, timer.cycles, d.stats.deadline_cycles, \
                    probe.bridge_messages
                t0 = time.monotonic()
                await asyncio.sleep(window_s)
                t1 = time.monotonic()
                w = {"pair": i, "flooded": flooded, "missed": timer.missed - m0,
                     "cycles": timer.cycles - c0, "deadline_cycles": d.stats.deadline_cycles - dl0,
                     "bridge_messages": probe.bridge_messages - n0,
                     "cpu_s": {k: cpu_s(p) - cpu0[k] for k, p in pids.items()},
                     **probe.between(t0, t1)}
                bs1 = d.mqtt_bridge.stats
                w["commands_to_daemon"] = (bs1.commands_accepted - bs0.commands_accepted)
                w["rate_limited"] = bs1.commands_rate_limited - bs0.commands_rate_limited
                w["sent"] = await f.wait() if f is not None else 0
                out.append(w)
    finally:
        probe.uninstall()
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
                    isolation, _, how = variant.partition("+")
                    fifo = how == "fifo"
                    (tmp / variant).mkdir()
                    if fifo:
                        refused = set_realtime_priority(FIFO_PRIORITY)
                        if refused is not None:
                            print(f"{variant}: skipped, SCHED_FIFO refused: {refused}")
                            continue
                    try:
                        r = await estop_and_flood(tmp / variant, broker, args.trials,
                                                  args.pairs, args.window,
                                                  short_slice=how == "slice",
                                                  isolation=isolation, **settings)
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
    bridge, _, how = isolation.partition("+")
    print(f"the MQTT bridge in its own {bridge}"
          + (f", the control loop SCHED_FIFO {FIFO_PRIORITY} (aecom-daemon's default: "
             "--realtime-priority auto)" if how == "fifo" else
             ", the control loop with normal scheduling (--realtime-priority 0, or auto "
             "refused)" if not how else "")
          + (f", the control loop's EEVDF slice {LOOP_SLICE_S * 1e3:g} ms"
             + (f" (refused: {r['slice_refused']})" if r.get("slice_refused") else "")
             if how == "slice" else "") + ":")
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
    for label in ("idle", "flood"):
        bridge_s = [b for b, _ in r[f"split_{label}"] if not math.isnan(b)]
        board_s = [x for _, x in r[f"split_{label}"] if not math.isnan(x)]
        print(f"  {label:5s}  of which publish -> the daemon's estop_now (broker, bridge): p50 "
              f"{ms(pct(bridge_s, 0.5))} max {ms(max(bridge_s, default=math.nan))}; estop_now "
              f"-> telemetry in ESTOP (line, board): p50 {ms(pct(board_s, 0.5))} max "
              f"{ms(max(board_s, default=math.nan))}")
    print(f"  flood: {sum(r['flooded']) / max(1, len(r['flooded'])):.0f} commands "
          f"per trial (about 1.8 s each at {FLOOD_PER_S}/s); the board stayed in "
          f"ESTOP until clear_fault every time: {r['still_estop']}"
          + "".join(f"; NOT in ESTOP 0.2 s after the {label} trial {k}'s estop was seen "
                    f"({'-' if lat is None else ms(lat).strip()} after its publish)"
                    for label, k, lat in r["not_still"]))
    report_windows(args, r["windows"], r)


#: (b)'s target: misses per cycle under the flood at most this times the quiet windows'
MISSED_RATIO_TARGET = 1.5
#: fewer pairs than this give no verdict
MIN_PAIRS = 3


def report_windows(args: argparse.Namespace, ws: list[dict[str, Any]], r: dict[str, Any]
                   ) -> None:
    """Prints (b): the windows, the ratios with their bands, where the stalls went."""
    print(f"(b) missed cycles in {args.pairs} pairs of {args.window:g} s windows, quiet and "
          f"flooded ({FLOOD_PER_S}/s) interleaved Q F, F Q, ...; per window: missed of cycles "
          f"[stalls, largest]")
    q = [w for w in ws if not w["flooded"]]
    f = [w for w in ws if w["flooded"]]

    def cell(w: dict[str, Any]) -> str:
        return f"{w['missed']:4d} of {w['cycles']:5d} [{w['stalls']:3d}, {w['largest']:2d}]"

    for i in range(args.pairs):
        wq = next(w for w in q if w["pair"] == i)
        wf = next(w for w in f if w["pair"] == i)
        print(f"  pair {i}  quiet {cell(wq)}   flooded {cell(wf)} ({wf['sent']} sent)")
    pairs = [(wq["missed"], wq["cycles"], wf["missed"], wf["cycles"])
             for wq, wf in zip(sorted(q, key=lambda w: w["pair"]),
                               sorted(f, key=lambda w: w["pair"]), strict=True)]
    spairs = [(wq["stalls"], wq["cycles"], wf["stalls"], wf["cycles"])
              for wq, wf in zip(sorted(q, key=lambda w: w["pair"]),
                                sorted(f, key=lambda w: w["pair"]), strict=True)]
    for label, ps in (("missed cycles", pairs), ("stalls", spairs)):
        xq, cq = sum(p[0] for p in ps), sum(p[1] for p in ps)
        xf, cf = sum(p[2] for p in ps), sum(p[3] for p in ps)
        ratio = rate_ratio(xf, cf, xq, cq)
        plo, phi = poisson_band(xf, cf, xq, cq)
        blo, bhi = bootstrap_band(ps)
        line = (f"  {label}: quiet {xq} of {cq}, flooded {xf} of {cf}; ratio of rates "
                f"{ratio:.2f}, {LEVEL:.0%} band: bootstrap over pairs [{blo:.2f}, {bhi:.2f}], "
                f"Poisson [{plo:.2f}, {phi:.2f}]")
        if label == "missed cycles":
            # on both bands at once (the bootstrap is blind with few misses or few pairs)
            said = (verdict(min(blo, plo), max(bhi, phi), MISSED_RATIO_TARGET)
                    if len(ps) >= MIN_PAIRS else f"undecided (fewer than {MIN_PAIRS} pairs)")
            line += f"; target <= {MISSED_RATIO_TARGET:g} (on both bands): {said}"
        print(line)

    def tot(ws_: list[dict[str, Any]], key: str) -> float:
        return float(sum(w[key] for w in ws_))

    for label, ws_ in (("quiet", q), ("flooded", f)):
        span = max(1e-9, args.window * len(ws_))
        gcs = [sum(w["gc"][k] for w in ws_) for k in range(3)]
        cpu = {k: sum(w["cpu_s"][k] for w in ws_) / span for k in ws_[0]["cpu_s"]}
        print(f"  {label:7s} stalls' time: ran {tot(ws_, 'stall_ran_s') * 1e3:.0f} ms, waited "
              f"for the CPU {tot(ws_, 'stall_waited_s') * 1e3:.0f} ms, of "
              f"{tot(ws_, 'stall_wall_s') * 1e3:.0f} ms ({tot(ws_, 'by_waiting'):.0f} stalls "
              f"mostly waiting, {tot(ws_, 'by_running'):.0f} mostly running; in GC "
              f"{tot(ws_, 'stall_gc_s') * 1e3:.1f} ms); GC gen0/1/2 {gcs[0]}/{gcs[1]}/{gcs[2]}, "
              f"largest pause {max(w['gc_max_ms'] for w in ws_):.1f} ms")
        print(f"  {'':7s} CPU (share of one core): "
              + ", ".join(f"{k} {v:.0%}" if not math.isnan(v) else f"{k} (in the daemon)"
                          for k, v in cpu.items())
              + f"; bridge -> daemon messages {tot(ws_, 'bridge_messages') / span:.0f}/s, "
              f"commands run by the daemon {tot(ws_, 'commands_to_daemon') / span:.0f}/s; "
              f"cycles at a deadline (telemetry late) {tot(ws_, 'deadline_cycles'):.0f}")
    print(f"  the bridge rate-limited {r['rate_limited']} commands in all, dropped "
          f"{r['dropped']}")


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
    ap.add_argument("--window", type=argtypes.finite_float(0.5, 600, unit="s"), default=10.0,
                    help="(b): each window's length, quiet and flooded (default 10 s)")
    ap.add_argument("--pairs", type=argtypes.int_range(1, 1000), default=6,
                    help="(b): pairs of a quiet and a flooded window, interleaved (default 6)")
    ap.add_argument("--ping-s", type=argtypes.finite_float(0.5, 600, unit="s"), default=5.0,
                    help="the PING flood's length (default 5 s)")
    ap.add_argument("--soak-s", type=argtypes.finite_float(1, 86400, unit="s"), default=60.0,
                    help="the soak's length (default 60 s)")
    ap.add_argument("--soak", action="store_true", help="the 10-minute soak (600 s)")
    ap.add_argument("--only", action="append", choices=("ab", "c", "d"),
                    help="run only these parts (repeatable; default all)")
    ap.add_argument("--isolation", choices=tuple(ISOLATIONS), default="all",
                    help="(a), (b): the bridge in its own process (the daemon's default), "
                         "that and the control loop SCHED_FIFO (fifo), that and the loop's "
                         "EEVDF slice 0.2 ms (slice; not in all: no gain measured), the bridge "
                         "in its own thread, both of the first and the last, or process, fifo "
                         "and thread one after the other (all, the default)")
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
    print(f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, {os.cpu_count()} CPUs, "
          f"load average {load()}; bench_safety.py {' '.join(argv or sys.argv[1:])}")
    try:
        return asyncio.run(main_async(args))
    finally:
        print(f"done {time.strftime('%H:%M:%S UTC', time.gmtime())}, load average {load()}")


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


if __name__ == "__main__":
    raise SystemExit(main())
