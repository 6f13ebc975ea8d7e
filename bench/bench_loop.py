"""The closed loop in real time over a pty, beside its references, measured in this run.

    make bench            (or: .venv/bin/python bench/bench_loop.py [--duration 60])

For each loop rate (250, 500, 1000 Hz):
- the closed loop: `aecom-board` (real time, 1 kHz tick, 921600 baud) and `aecom-daemon`
  (initialization, then holding a bend) as two processes over a pty; cycles missed by the
  daemon's timer, the round trip from a telemetry frame leaving the board to the setpoint it
  causes arriving back (measured by the board, p50, p99, p99.9), CPU of each process;
- the raw round trip of the same bytes through a pty with a trivial echo peer;
- the best bare wake-up loop this machine allows: a timerfd read from the event loop at the
  same deadlines, doing nothing.
Then the bytes per loop cycle against the line rate: the highest loop rate 921600 and
2000000 baud allow (one telemetry frame a cycle), computed from the frame size and measured
(a board ticking faster than the line, asked for telemetry every tick). This machine's host
stalls it for tens of milliseconds now and then, so absolute figures mislead; the ratios to
the references, measured side by side, are the figures. Targets at 1 kHz: missed cycles
<= 1.5 x the bare loop's; p99 round trip <= 3 x the raw echo's.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import select
import subprocess
import sys
import tempfile
import time
import tty
from pathlib import Path
from typing import Any

from aecom.boardproc import launch_board
from host_daemon.timing import PeriodicTimer
from protocol import messages as m
from protocol.framing import encode_frame

RATES = (250, 500, 1000)
CLK_TCK = os.sysconf("SC_CLK_TCK")


def pct(xs: list[float], q: float) -> float:
    ys = sorted(xs)
    return ys[min(len(ys) - 1, int(q * len(ys)))] if ys else float("nan")


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


#: the emulated board stands for a separate MCU: on a 2-core machine the board process gets
#: one core and the host side (daemon, bare loop, echo client) the other, so the emulation
#: does not steal the host's CPU (on a real robot the board is its own chip)
BOARD_CPU = 0
HOST_CPU = 1


def pin(pid: int, cpu: int) -> None:
    """Pins a process to one CPU where the machine has it (best effort)."""
    try:
        if cpu < (os.cpu_count() or 1):
            os.sched_setaffinity(pid, {cpu})
    except (AttributeError, OSError):
        pass


def bare_timer(rate: int, duration: float) -> dict[str, Any]:
    lat: list[float] = []

    async def main() -> PeriodicTimer:
        timer = PeriodicTimer(1.0 / rate, lambda: lat.append(timer.stats.last_latency_s))
        timer.start()
        await asyncio.sleep(duration)
        timer.stop()
        return timer

    timer = asyncio.run(main())
    n = timer.stats.cycles + timer.stats.missed
    return {"deadlines": n, "missed": timer.stats.missed,
            "missed_pct": 100 * timer.stats.missed / max(1, n),
            "wake_p50_us": pct(lat, 0.5) * 1e6, "wake_p99_us": pct(lat, 0.99) * 1e6,
            "late_wakeups_s": [[round(t - timer.started_at, 4), k]
                               for t, k in timer.stats.late_wakeups]}


ECHO_PEER = r"""
import os, select, sys
fd = int(sys.argv[1])
os.set_blocking(fd, False)
while True:
    select.select([fd], [], [])
    try:
        data = os.read(fd, 4096)
    except BlockingIOError:
        continue
    except OSError:
        break
    if not data:
        break
    os.write(fd, data)
"""


def echo_rtt(rate: int, duration: float) -> dict[str, Any]:
    """A setpoint-sized frame out and back through a pty, once per period."""
    import serial

    master, slave = os.openpty()
    tty.setraw(slave)
    peer = subprocess.Popen([sys.executable, "-c", ECHO_PEER, str(master)], pass_fds=(master,))
    pin(peer.pid, BOARD_CPU)
    port = serial.serial_for_url(os.ttyname(slave), baudrate=921600, timeout=0)
    frame = encode_frame(m.TorqueSetpoint(telemetry_seq=1, tendon_torque=[300] * 4), 0)
    rtts: list[float] = []
    period = 1.0 / rate
    end = time.monotonic() + duration
    deadline = time.monotonic()
    fd = port.fileno()
    try:
        while time.monotonic() < end:
            deadline += period
            wait = deadline - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            t0 = time.perf_counter()
            port.write(frame)
            got = 0
            while got < len(frame):
                r, _, _ = select.select([fd], [], [], 0.5)
                if not r:
                    break
                got += len(port.read(len(frame) - got))
            if got == len(frame):
                rtts.append(time.perf_counter() - t0)
    finally:
        port.close()
        peer.kill()
        peer.wait()
        os.close(master)
    return {"n": len(rtts), "p50_us": pct(rtts, 0.5) * 1e6, "p99_us": pct(rtts, 0.99) * 1e6,
            "p999_us": pct(rtts, 0.999) * 1e6}


def closed_loop(rate: int, duration: float, tmp: Path) -> dict[str, Any]:
    board = launch_board("--baud", "921600")
    url = board.url
    stats_path = tmp / f"stats_{rate}.json"
    daemon = subprocess.Popen([sys.executable, "-m", "host_daemon.cli", "--port", url,
                               "--rate", str(rate), "--init", "--target-theta-deg", "30",
                               "--duration", str(duration), "--stats-json", str(stats_path),
                               "--log-level", "warning"])
    # the bare loop beside it, on the same core over the same seconds: a stall of the host
    # (tens of ms, several times a minute here) then costs both the same cycles
    beside = subprocess.Popen([sys.executable, __file__, "--bare-only", str(rate),
                               "--duration", str(duration)], stdout=subprocess.PIPE, text=True)
    pin(board.pid, BOARD_CPU)
    pin(daemon.pid, HOST_CPU)
    pin(beside.pid, HOST_CPU)
    time.sleep(1.0)
    b0, d0, t0 = cpu_s(board.pid), cpu_s(daemon.pid), time.monotonic()
    b1 = d1 = 0.0
    try:
        while daemon.poll() is None:
            time.sleep(0.5)
            try:
                b1, d1, t1 = cpu_s(board.pid), cpu_s(daemon.pid), time.monotonic()
            except FileNotFoundError:
                break
        daemon.wait(timeout=duration + 30)
    finally:
        board.stop()
    bare_beside = json.loads(beside.communicate(timeout=duration + 30)[0])
    stats = json.loads(stats_path.read_text())
    wall = max(1e-9, t1 - t0)
    timer = stats["timer"] or {"cycles": 0, "missed": 0}
    n = timer["cycles"] + timer["missed"]
    rt = stats["round_trip_us"]
    return {"deadlines": n, "missed": timer["missed"],
            "missed_pct": 100 * timer["missed"] / max(1, n),
            "rtt_p50_us": rt["p50"], "rtt_p99_us": rt["p99"], "rtt_p999_us": rt["p999"],
            "rtt_n": rt["n"], "cpu_board_pct": 100 * (b1 - b0) / wall,
            "cpu_daemon_pct": 100 * (d1 - d0) / wall,
            "slack_events": stats["slack_events_after_init"],
            "watchdog_holds": stats["watchdog_holds"],
            "compute_p50_us": stats["compute_us"]["p50"],
            "estimate_p50_us": stats["estimate_us"]["p50"],
            "answer_p50_us": stats["answer_us"]["p50"], "answer_p99_us": stats["answer_us"]["p99"],
            "link": stats["link"], "bare_beside": bare_beside,
            "late_wakeups_s": timer.get("late_wakeups_s", [])}


def line_capacity(baud: int, duration: float) -> dict[str, Any]:
    """The telemetry rate the line carries, measured: the board is asked for the most the
    protocol allows (1 kHz, one frame a tick); the frames that arrive per second are the
    highest loop rate at this baud rate (one telemetry frame a cycle), bound by the line or
    by the protocol, whichever is lower; the bytes per second they make are the line's use."""
    import structlog

    from host_daemon.config import load_config
    from host_daemon.session import BoardSession

    frame_bytes = m.Telemetry.PAYLOAD_SIZE + m.FRAME_OVERHEAD
    computed_hz = baud / (10 * frame_bytes)
    asked_hz = m.SetParameters.VALUE_MAX[m.SetParameters.FIELD_NAMES.index("telemetry_rate_hz")]
    board = launch_board("--baud", str(baud), "--tick-rate", str(asked_hz))
    url = board.url
    pin(board.pid, BOARD_CPU)
    tick_hz = asked_hz
    arrivals: list[float] = []
    overflows = [0]

    async def main() -> None:
        quiet = structlog.wrap_logger(structlog.PrintLogger(), wrapper_class=(
            structlog.make_filtering_bound_logger(40)))  # errors only
        session = BoardSession(url, baud, logger=quiet,
                               parameters=load_config(None).board.set_parameters(tick_hz))

        def on_telemetry(seq: int, t: m.Telemetry, rx_time: float) -> None:
            arrivals.append(rx_time)
            if t.status_flags & m.StatusFlag.TX_OVERFLOW:
                overflows[0] += 1

        session.on_telemetry = on_telemetry
        await session.connect()
        await asyncio.sleep(0.5)  # the board's queue fills to its steady state
        arrivals.clear()
        overflows[0] = 0
        end = time.monotonic() + duration
        while time.monotonic() < end:
            session.send(m.Heartbeat(telemetry_seq=session.last_telemetry_seq))
            await asyncio.sleep(0.02)
        session.close()

    try:
        asyncio.run(main())
    finally:
        board_stats = board.stop() or {}
    span = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else float("nan")
    measured_hz = (len(arrivals) - 1) / span
    return {"baud": baud, "frame_bytes": frame_bytes, "computed_hz": computed_hz,
            "asked_hz": asked_hz, "measured_hz": measured_hz,
            "line_use": measured_hz * frame_bytes * 10 / baud,
            "tx_overflow_frames": overflows[0],
            "board_missed_ticks": board_stats.get("missed_deadlines")}


def print_bare(where: str, bare: dict[str, Any]) -> None:
    print(f"         bare timerfd loop {where}: missed {bare['missed']}/{bare['deadlines']} "
          f"({bare['missed_pct']:.2f} %), wake-up p50/p99 {bare['wake_p50_us']:.0f}/"
          f"{bare['wake_p99_us']:.0f} us")


def print_late_wakeups(whose: str, run: dict[str, Any]) -> None:
    """When the late wake-ups fell (a host stall shows in every loop at once)."""
    if run["late_wakeups_s"]:
        print(f"         {whose} late wake-ups (s after its start: cycles missed): "
              + ", ".join(f"{t:.2f}: {n}" for t, n in run["late_wakeups_s"][:10]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    ap.add_argument("--rates", default=",".join(str(r) for r in RATES))
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("--bare-only", type=int, metavar="RATE", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.bare_only:  # the reference loop beside a closed loop (a child of this script)
        print(json.dumps(bare_timer(args.bare_only, args.duration)))
        return
    rates = [int(r) for r in args.rates.split(",")]
    pin(os.getpid(), HOST_CPU)  # the bare loop and the echo client run here
    results: dict[str, Any] = {}
    print(f"== closed loop in real time over a pty (python bench/bench_loop.py --duration "
          f"{args.duration:g}) ==")
    with tempfile.TemporaryDirectory() as tmp:
        for rate in rates:
            loop = closed_loop(rate, args.duration, Path(tmp))
            bare = bare_timer(rate, args.duration)
            echo = echo_rtt(rate, min(args.duration, 20.0))
            results[str(rate)] = {"loop": loop, "bare_timer": bare, "echo": echo}
            print(f"{rate:5d} Hz  loop: missed {loop['missed']}/{loop['deadlines']} "
                  f"({loop['missed_pct']:.2f} %), round trip p50/p99/p99.9 "
                  f"{loop['rtt_p50_us']:.0f}/{loop['rtt_p99_us']:.0f}/{loop['rtt_p999_us']:.0f}"
                  f" us, CPU board {loop['cpu_board_pct']:.0f} % daemon "
                  f"{loop['cpu_daemon_pct']:.0f} %, slack events after init {loop['slack_events']}")
            print_late_wakeups("the loop's", loop)
            print(f"         of the round trip, the daemon's read-to-answer p50/p99 "
                  f"{loop['answer_p50_us'] or 0:.0f}/{loop['answer_p99_us'] or 0:.0f} us")
            side = loop["bare_beside"]
            print_bare("beside it (same core, same seconds)", side)
            print_late_wakeups("its", side)
            print_bare("alone (after it)", bare)
            print(f"         raw pty echo: round trip p50/p99/p99.9 {echo['p50_us']:.0f}/"
                  f"{echo['p99_us']:.0f}/{echo['p999_us']:.0f} us")
            ratio_beside = loop["missed"] / max(1, side["missed"])
            ratio_alone = loop["missed"] / max(1, bare["missed"])
            ratio_rtt = loop["rtt_p99_us"] / max(1.0, echo["p99_us"])
            results[str(rate)]["ratios"] = {"missed_vs_beside": ratio_beside,
                                            "missed_vs_alone": ratio_alone,
                                            "rtt_p99_vs_echo": ratio_rtt}
            print(f"         ratios: missed {ratio_beside:.2f} x the bare loop's beside it "
                  f"({ratio_alone:.2f} x alone; target <= 1.5 at 1 kHz; with no miss in a "
                  f"reference its count is taken as 1), p99 round trip {ratio_rtt:.2f} x the "
                  f"echo's (target <= 3 at 1 kHz)")
    tele = m.Telemetry.PAYLOAD_SIZE + m.FRAME_OVERHEAD
    setp = m.TorqueSetpoint.PAYLOAD_SIZE + m.FRAME_OVERHEAD
    print(f"== bytes per loop cycle: {tele} (telemetry, board to host) + {setp} (setpoint, host "
          f"to board), 8N1 = 10 bits a byte, the two directions in parallel; the highest loop "
          f"rate is the telemetry the line carries ==")
    results["line"] = {}
    for baud in (460800, 921600, 2000000):
        line = line_capacity(baud, min(args.duration, 5.0))
        results["line"][str(baud)] = line
        bound = "the line" if line["computed_hz"] < line["asked_hz"] else "the protocol's 1 kHz"
        print(f"  {baud:>8d} baud: the line carries {line['computed_hz']:6.0f} telemetry "
              f"frames/s (computed); asked for {line['asked_hz']}, measured "
              f"{line['measured_hz']:6.0f} Hz ({bound} bounds it), {line['line_use']:.0%} of "
              f"the line, {line['tx_overflow_frames']} frames flagged TX_OVERFLOW, "
              f"{line['board_missed_ticks']} board ticks missed")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
