"""`aecom-daemon`: the onboard-PC daemon closing the AeCoM's outer loop over a serial port.

    aecom-daemon --port /dev/ttyACM0
    aecom-daemon --port /dev/pts/3 --init --target-theta-deg 40 --target-phi-deg 0
    aecom-daemon --port socket://127.0.0.1:5760 --mqtt mqtt://localhost:1883 --mqtt-commands

It never imports the board's code: the port is its only way to the board, real or emulated.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import signal
import sys
from typing import Any

from host_daemon.config import CONTROLLERS, ConfigError, config_path, load_config, mqtt_url
from host_daemon.daemon import Daemon
from host_daemon.logs import configure_logging
from host_daemon.session import SessionError
from host_daemon.trajectory import DualSwing, Hold, Swing, Target
from host_daemon.transport import TransportError
from protocol.argtypes import ArgumentParser, finite_float, int_range, new_file, port_url

#: --log-level values (logging level names, any case)
LOG_LEVELS = ("debug", "info", "warning", "error", "critical")


def build_parser() -> argparse.ArgumentParser:
    ap = ArgumentParser(prog="aecom-daemon", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--port", required=True, metavar="URL", type=port_url,
                    help="the board's port: /dev/ttyACM0, /dev/pts/N, socket://HOST:PORT, "
                         "rfc2217://HOST:PORT")
    ap.add_argument("--baud", type=int_range(1, 10_000_000), default=921600,
                    help="baud rate (default 921600; ignored by USB CDC-ACM)")
    ap.add_argument("--config", type=config_path,
                    help="TOML overriding host_daemon/default_config.toml")
    ap.add_argument("--rate", type=finite_float(1, 1000, unit="Hz"),
                    help="outer loop rate, 1..1000 Hz (default from the config: 250)")
    ap.add_argument("--clock", choices=("auto", "wall", "telemetry"), default="auto",
                    help="drive the loop by a wall-clock timer or by the board's telemetry; "
                         "auto: telemetry when the board runs in lockstep (default)")
    ap.add_argument("--controller", choices=CONTROLLERS, help="default from the config")
    ap.add_argument("--init", action="store_true",
                    help="run the automatic initialization (Sec. V-A) at start")
    ap.add_argument("--target-theta-deg", type=finite_float(0, 90, unit="deg"),
                    help="hold this bending angle after start (0..90)")
    ap.add_argument("--target-phi-deg", type=finite_float(-180, 180, unit="deg"), default=0.0,
                    help="bending direction (-180..180)")
    ap.add_argument("--swing", choices=("pitch", "roll", "dual"),
                    help="run a swing trajectory after start (amplitude --swing-deg)")
    ap.add_argument("--swing-deg", type=finite_float(0, 90, lo_open=True, unit="deg"),
                    default=90.0, help="swing amplitude, deg (0 < A <= 90, default 90)")
    ap.add_argument("--swing-rate", type=finite_float(0.01, 3, unit="rad/s"), default=0.52,
                    help="rad/s (0.01..3, default 0.52)")
    ap.add_argument("--duration", type=finite_float(0, 1e7, lo_open=True, unit="s"),
                    help="stop after this many seconds (> 0)")
    ap.add_argument("--mqtt", metavar="URL", type=mqtt_url, help="publish state to this broker "
                    "(mqtt://[user:pass@]host[:port] or mqtts://)")
    ap.add_argument("--mqtt-commands", action="store_true",
                    help="accept commands over MQTT (default: read-only)")
    ap.add_argument("--stats-json", type=new_file, metavar="FILE",
                    help="write the loop's statistics (cycles, missed deadlines, round trips, "
                         "compute time, link counters) here at exit")
    ap.add_argument("--log-format", choices=("console", "json"), default="console")
    ap.add_argument("--log-level", type=str.lower, choices=LOG_LEVELS, default="info")
    return ap


def target_from_args(args: argparse.Namespace) -> Target | None:
    if args.swing == "dual":
        return DualSwing(math.radians(args.swing_deg), args.swing_rate, cycles=1000)
    if args.swing:
        return Swing(args.swing, math.radians(args.swing_deg), args.swing_rate, cycles=1000)
    if args.target_theta_deg is not None:
        return Hold(math.radians(args.target_theta_deg), math.radians(args.target_phi_deg))
    return None


async def run(args: argparse.Namespace, log: Any) -> int:
    cfg = load_config(args.config)
    target = target_from_args(args)
    daemon = Daemon(args.port, cfg, logger=log, baud=args.baud, clock=args.clock,
                    rate_hz=args.rate, controller=args.controller)
    await daemon.start()
    bridge_task: asyncio.Task[Any] | None = None
    if args.mqtt:
        from host_daemon.integration import attach_mqtt

        bridge_task = attach_mqtt(daemon, args.mqtt, commands=args.mqtt_commands, log=log)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        if args.init:
            await daemon.set_run_mode("init")
        if target is not None:
            daemon.set_target(target)
            if not args.init:
                await daemon.set_run_mode("run")
        if args.duration is not None:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), args.duration)
        else:
            await stop.wait()
    finally:
        if bridge_task is not None:
            bridge_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await bridge_task
        await daemon.stop()
    log.info("stopped", cycles=daemon.stats.cycles, counters=daemon.session.counters())
    if args.stats_json:
        stats = daemon.stats.summary()
        timer = daemon._timer
        stats["timer"] = ({"cycles": timer.stats.cycles, "missed": timer.stats.missed,
                           "late_wakeups_s": [[round(t - timer.started_at, 4), n]
                                              for t, n in timer.stats.late_wakeups]}
                          if timer is not None else None)
        stats["rate_hz"] = daemon.rate_hz
        stats["link"] = daemon.session.counters()
        args.stats_json.write_text(json.dumps(stats, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        log = configure_logging(args.log_format, args.log_level)
        target_from_args(args)
    except ValueError as e:
        ap.error(str(e))
    try:
        return asyncio.run(run(args, log))
    except ConfigError as e:
        print(f"aecom-daemon: config: {e}", file=sys.stderr)
        return 2
    except TransportError as e:
        print(f"aecom-daemon: port: {e}", file=sys.stderr)
        return 2
    except SessionError as e:
        print(f"aecom-daemon: board: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
