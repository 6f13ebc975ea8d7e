"""`aecom-daemon`: the onboard-PC daemon closing the AeCoM's outer loop over a serial port.

    aecom-daemon --port /dev/ttyACM0
    aecom-daemon --port /dev/pts/3 --init --target-theta-deg 40 --target-phi-deg 0
    aecom-daemon --port socket://127.0.0.1:5760 --mqtt mqtt://localhost:1883 --mqtt-commands
    aecom-daemon --port /dev/ttyACM0 --record runs/field1 --foxglove   # record + live view
    aecom-daemon --print-config > my.toml                # the effective configuration
    aecom-daemon --port /dev/ttyACM0 --swing pitch --swing-deg 60 --swing-rate-rad-s 0.52 \
        --swing-cycles 3

Flags carry their unit in their name (--rate-hz, --duration-s, --swing-rate-rad-s); the
older spellings --rate, --duration and --swing-rate are kept as aliases.

It never imports the board's code: the port is its only way to the board, real or emulated.

Exit codes: 0 done; 2 bad input (flags, config, MQTT settings), a missing/busy/silent port or
a board of another protocol major or schema hash (also when one appears mid-session);
3 the board stayed gone longer than --board-lost-timeout-s; 4 another board (board_id)
answered behind the port and --exit-on-board-change was given; 5 the board's latch refused
the start (--clear-fault while a fault's cause persists, or a board in FAULT/ESTOP/LOCKOUT
asked to --init or to run a target).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import math
import os
import shlex
import signal
import sys
from typing import Any

from host_daemon.config import (
    CONTROLLERS,
    ConfigError,
    DaemonConfig,
    config_path,
    dump_toml,
    liveview_address,
    load_config,
    mqtt_base_topic,
    mqtt_url,
    recording_path,
)
from host_daemon.daemon import BoardLatchedError, BoardLostError, Daemon
from host_daemon.fc_link import attach_fc, fc_url
from host_daemon.logs import configure_logging
from host_daemon.session import BoardChangedError, SessionError
from host_daemon.trajectory import DualSwing, Hold, Swing, Target
from host_daemon.transport import TransportError
from protocol.argtypes import (
    ArgumentParser,
    existing_file,
    finite_float,
    int_range,
    new_file,
    port_url,
    validator,
)
from protocol.release import version_line

#: --log-level values (logging level names, any case)
LOG_LEVELS = ("debug", "info", "warning", "error", "critical")

PASSWORD_ENV = "AECOM_MQTT_PASSWORD"
BOARD_LOST_TIMEOUT_S = 5.0
#: where --foxglove without a value serves (host_daemon.foxglove.DEFAULT_ADDRESS; the SDK is
#: imported only when the flag is given)
LIVEVIEW_DEFAULT = "127.0.0.1:8765"
EXIT_USAGE = 2
EXIT_BOARD_LOST = 3
EXIT_BOARD_CHANGED = 4
EXIT_LATCHED = 5


@validator("seconds, 0 < S <= 86400, or 0 / inf for no limit")
def timeout_or_forever(text: str) -> float:
    """--board-lost-timeout-s: a finite positive number of seconds, or 0 / inf (wait forever)."""
    if text.strip().lower() in ("inf", "infinity", "0", "0.0"):
        return math.inf
    return finite_float(0, 86400, lo_open=True, unit="s")(text)


@validator("auto, or a SCHED_FIFO priority 0..99 (0: normal scheduling)")
def realtime_priority(text: str) -> int | None:
    """--realtime-priority: auto (None) or 0..99."""
    from host_daemon.realtime import parse_priority

    try:
        return parse_priority(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def apply_realtime(requested: int | None, daemon: Daemon, log: Any) -> bool:
    """Puts the loop's thread SCHED_FIFO as asked (auto: 50 on a wall-clock loop, normal in
    lockstep); logs what it got or why not; True when the thread's policy changed."""
    from host_daemon.realtime import current_policy, loop_priority, set_realtime_priority

    priority = loop_priority(requested, daemon.telemetry_driven)
    if priority == 0:
        return False
    refused = set_realtime_priority(priority)
    if refused is not None:
        log.warning("realtime_priority_refused", priority=priority, reason=refused,
                    note="the control loop runs with normal scheduling: under load it "
                         "misses deadlines (docs/safety.md, Measured); --realtime-priority 0 "
                         "to choose that")
        return False
    log.info("realtime_priority", policy=current_policy(),
             why="asked" if requested is not None else "auto: a wall-clock loop")
    return True


def build_parser() -> argparse.ArgumentParser:
    ap = ArgumentParser(prog="aecom-daemon", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=version_line("aecom-daemon"))
    ap.add_argument("--port", metavar="URL", type=port_url,
                    help="the board's port (required): /dev/ttyACM0, /dev/pts/N, "
                         "socket://HOST:PORT, rfc2217://HOST:PORT")
    ap.add_argument("--baud", type=int_range(1, 10_000_000), default=921600,
                    help="baud rate (default 921600; ignored by USB CDC-ACM)")
    ap.add_argument("--config", type=config_path,
                    help="TOML overriding host_daemon/default_config.toml")
    ap.add_argument("--rate-hz", "--rate", dest="rate", metavar="HZ",
                    type=finite_float(1, 1000, unit="Hz"),
                    help="outer loop rate, 1..1000 Hz (default from the config: 250)")
    ap.add_argument("--realtime-priority", type=realtime_priority, default=None,
                    metavar="auto|N",
                    help="run the control loop SCHED_FIFO at priority N (1..99, as "
                         "ros2_control's thread_priority; needs CAP_SYS_NICE or an rtprio "
                         "limit, else a warning and normal scheduling); 0: normal; auto "
                         "(default): 50 on a wall-clock loop, normal in lockstep")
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
    ap.add_argument("--swing-rate-rad-s", "--swing-rate", dest="swing_rate", metavar="RAD_S",
                    type=finite_float(0.01, 3, unit="rad/s"), default=0.52,
                    help="swing angular rate, rad/s (0.01..3, default 0.52)")
    ap.add_argument("--swing-cycles", type=finite_float(0, 1e6, lo_open=True, unit="cycles"),
                    default=1000.0, metavar="N",
                    help="swing this many periods, then hold the end (default 1000: until "
                         "--duration-s or Ctrl-C)")
    ap.add_argument("--duration-s", "--duration", dest="duration", metavar="S",
                    type=finite_float(0, 1e7, lo_open=True, unit="s"),
                    help="stop after this many seconds (> 0)")
    ap.add_argument("--mqtt", metavar="URL", type=mqtt_url, help="publish state to this broker "
                    "(mqtt://[user:pass@]host[:port] or mqtts://)")
    ap.add_argument("--mqtt-commands", action="store_true",
                    help="accept commands over MQTT (default: read-only)")
    ap.add_argument("--mqtt-base-topic", metavar="TOPIC", type=mqtt_base_topic,
                    help="prefix of every MQTT topic (default from the config's [mqtt]: "
                         "aecom/{board_id}, the board's id in hex); e.g. aecom/board0")
    ap.add_argument("--state-rate-hz", type=finite_float(0, 1000, lo_open=True, unit="Hz"),
                    help="MQTT state messages per second (0 < R <= 1000; default from the "
                         "config's [mqtt]: 20)")
    ap.add_argument("--mqtt-password-file", type=existing_file, metavar="FILE",
                    help="read the MQTT password from FILE (first line); else from the "
                         f"environment variable {PASSWORD_ENV}; never needed in argv")
    ap.add_argument("--mqtt-ca", type=existing_file, metavar="FILE",
                    help="CA bundle to verify the broker with (TLS; needs mqtts://)")
    ap.add_argument("--mqtt-cert", type=existing_file, metavar="FILE",
                    help="client certificate (PEM) for mutual TLS")
    ap.add_argument("--mqtt-key", type=existing_file, metavar="FILE",
                    help="client certificate's key (PEM), if not in --mqtt-cert")
    ap.add_argument("--fc", metavar="URL", type=fc_url,
                    help="the flight controller's MAVLink link (pymavlink string: "
                    "udp:127.0.0.1:14540 for PX4 SITL's onboard link or the simulated FC, "
                    "/dev/ttyUSB1,921600, tcp:HOST:PORT): the UAV pose and base attitude")
    ap.add_argument("--clear-fault", action="store_true",
                    help="at start, clear a latched FAULT or ESTOP (SET_MODE IDLE; exit 5 if "
                         "the board refuses because a cause persists); never done implicitly")
    ap.add_argument("--board-lost-timeout-s", type=timeout_or_forever,
                    default=BOARD_LOST_TIMEOUT_S,
                    metavar="S", help="exit 3 when the board stays gone this long (default "
                    f"{BOARD_LOST_TIMEOUT_S:g} s; 0 or inf: wait forever)")
    ap.add_argument("--exit-on-board-change", action="store_true",
                    help="exit 4 when another board (another board_id) answers behind the "
                         "port; default: log board_changed and initialize it as a new board")
    ap.add_argument("--stats-json", type=new_file, metavar="FILE",
                    help="write the loop's statistics (cycles, missed deadlines, round trips, "
                         "compute time, link counters) here at exit")
    ap.add_argument("--record", metavar="DIR", type=recording_path,
                    help="record the run as MCAP (ROS 2 schemas): DIR becomes a rosbag2 folder "
                         "(ros2 bag play, Foxglove, rosbags), or a bare FILE.mcap; Ctrl-C or "
                         "SIGTERM closes it cleanly (docs/recording.md)")
    ap.add_argument("--foxglove", nargs="?", const=LIVEVIEW_DEFAULT, metavar="HOST:PORT",
                    type=liveview_address,
                    help="serve a live view to Foxglove on ws://HOST:PORT (default "
                         "127.0.0.1:8765; 0.0.0.0:8765 for the network; docs/liveview.md)")
    ap.add_argument("--print-config", action="store_true",
                    help="print the effective configuration (defaults, --config and the "
                         "flags that set config keys) as TOML and exit")
    ap.add_argument("--log-format", choices=("console", "json"), default="console")
    ap.add_argument("--log-level", type=str.lower, choices=LOG_LEVELS, default="info")
    return ap


def target_from_args(args: argparse.Namespace) -> Target | None:
    if args.swing == "dual":
        return DualSwing(math.radians(args.swing_deg), args.swing_rate,
                         cycles=args.swing_cycles)
    if args.swing:
        return Swing(args.swing, math.radians(args.swing_deg), args.swing_rate,
                     cycles=args.swing_cycles)
    if args.target_theta_deg is not None:
        return Hold(math.radians(args.target_theta_deg), math.radians(args.target_phi_deg))
    return None


def effective_config(args: argparse.Namespace) -> DaemonConfig:
    """The config file over the defaults, then the flags that set config keys (--rate,
    --controller, --mqtt-base-topic, --state-rate-hz)."""
    cfg = load_config(args.config)
    loop, mqtt = cfg.loop, cfg.mqtt
    if args.rate is not None:
        loop = dataclasses.replace(loop, rate_hz=float(args.rate))
    if args.controller is not None:
        loop = dataclasses.replace(loop, controller=args.controller)
    if args.mqtt_base_topic is not None:
        mqtt = dataclasses.replace(mqtt, base_topic=args.mqtt_base_topic)
    if args.state_rate_hz is not None:
        mqtt = dataclasses.replace(mqtt, state_rate_hz=float(args.state_rate_hz))
    return dataclasses.replace(cfg, loop=loop, mqtt=mqtt)


def mqtt_settings(args: argparse.Namespace, log: Any) -> Any:
    """The MQTT settings of the flags, checked before the board's port is opened (raises
    MqttConfigError or OSError); None without --mqtt."""
    from host_daemon.mqtt import MqttSettings

    if not args.mqtt:
        if (args.mqtt_password_file or args.mqtt_ca or args.mqtt_cert or args.mqtt_key
                or args.mqtt_base_topic or args.state_rate_hz is not None):
            raise ValueError("--mqtt-password-file/--mqtt-ca/--mqtt-cert/--mqtt-key/"
                             "--mqtt-base-topic/--state-rate-hz need --mqtt")
        return None
    kw: dict[str, Any] = {"commands_enabled": args.mqtt_commands}
    if args.mqtt_password_file is not None:
        text = args.mqtt_password_file.read_text().splitlines()
        kw["password"] = text[0] if text else ""
    elif os.environ.get(PASSWORD_ENV) and MqttSettings.from_url(args.mqtt).username:
        kw["password"] = os.environ[PASSWORD_ENV]  # (only for a URL naming a user)
    for flag, key in (("mqtt_ca", "ca_file"), ("mqtt_cert", "cert_file"),
                      ("mqtt_key", "key_file")):
        path = getattr(args, flag)
        if path is not None:
            if not path.is_file():
                raise ValueError(f"--{flag.replace('_', '-')} {path}: no such file")
            kw[key] = str(path)
    settings = MqttSettings.from_url(args.mqtt, **kw)
    if "password" not in kw and settings.password is not None:
        log.warning("mqtt_password_in_url", hint="it shows in ps: use --mqtt-password-file "
                    f"or {PASSWORD_ENV}")
    return settings


def open_outputs(args: argparse.Namespace, cfg: DaemonConfig, daemon: Daemon, log: Any
                 ) -> tuple[Any, Any]:
    """The recorder (--record) and the live view (--foxglove), attached to `daemon` before it
    starts (so they see its first event); None for what was not asked."""
    recorder: Any = None
    live: Any = None
    if args.record is not None:
        from host_daemon.recording import Recorder, run_metadata

        recorder = Recorder(args.record, metadata=run_metadata(
            config=dump_toml(cfg), command_line=shlex.join(["aecom-daemon", *sys.argv[1:]]),
            port=args.port))
        recorder.attach(daemon)
        log.info("recording", path=str(recorder.path))
    if args.foxglove is not None:
        from host_daemon.foxglove import LiveView, parse_address

        host, port = parse_address(args.foxglove)
        try:
            live = LiveView(host, port)
        except Exception as e:  # the SDK's error: port in use, address not ours
            if recorder is not None:
                recorder.close()
            raise LiveViewError(f"cannot serve on {args.foxglove}: {e}") from None
        live.attach(daemon)
        log.info("liveview_listening", url=live.url, open="Foxglove: Open connection -> "
                 f"Foxglove WebSocket -> {live.url}")
    return recorder, live


class LiveViewError(RuntimeError):
    """The live view's server did not start (exit 2)."""


async def run(args: argparse.Namespace, log: Any) -> int:
    cfg = effective_config(args)
    target = target_from_args(args)
    from host_daemon.mqtt import MqttConfigError

    try:
        settings = mqtt_settings(args, log)
    except MqttConfigError:
        raise
    except (ValueError, OSError) as e:
        raise MqttConfigError(str(e)) from None
    daemon = Daemon(args.port, cfg, logger=log, baud=args.baud, clock=args.clock,
                    rate_hz=args.rate, controller=args.controller,
                    board_lost_timeout_s=args.board_lost_timeout_s,
                    fatal_board_change=args.exit_on_board_change)
    # Ctrl-C and SIGTERM end the run through the same path as --duration: the daemon stops,
    # then the recording is closed (summary, footer, metadata.yaml)
    fc_link = None
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    recorder, live = open_outputs(args, cfg, daemon, log)
    bridge_task: asyncio.Task[Any] | None = None
    failed: BaseException | None = None
    realtime = False
    try:
        await daemon.start()
        # once the session says whether the loop keeps deadlines (lockstep or not); before
        # the MQTT bridge starts, which takes its niceness from the loop's policy
        realtime = apply_realtime(args.realtime_priority, daemon, log)
        if args.fc:
            try:
                fc_link = attach_fc(daemon, args.fc, log=log)
            except (ValueError, OSError) as e:
                raise TransportError(f"--fc {args.fc}: {e}") from None
        if settings is not None:
            from host_daemon.integration import attach_mqtt

            bridge_task = attach_mqtt(daemon, settings, commands=args.mqtt_commands, log=log)
        if args.clear_fault:
            await daemon.wait_for(lambda: daemon.state.samples > 0, 1.0)
            await daemon.set_run_mode("clear_fault")
        if args.init:
            await daemon.set_run_mode("init")
        if target is not None:
            daemon.set_target(target)
            if not args.init:
                await daemon.set_run_mode("run")
        stopping = asyncio.ensure_future(stop.wait())
        failing = asyncio.ensure_future(daemon.wait_failed())
        try:
            await asyncio.wait({stopping, failing}, timeout=args.duration,
                               return_when=asyncio.FIRST_COMPLETED)
        finally:
            stopping.cancel()
            failing.cancel()
        if daemon.failure is not None and daemon.failure.done():
            failed = daemon.failure.result()
    finally:
        if fc_link is not None:
            fc_link.close()
        if bridge_task is not None:
            bridge_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await bridge_task
        await daemon.stop()
        if live is not None:
            live.close()
        if recorder is not None:
            recorder.close()
            log.info("recording_closed", path=str(recorder.path), counts=recorder.counts)
        if realtime:  # main(argv) in-process (the tests) leaves its caller as it found it
            from host_daemon.realtime import set_realtime_priority

            set_realtime_priority(0)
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
    if failed is not None:
        raise failed
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.print_config:
        try:
            print(dump_toml(effective_config(args)), end="")
        except ConfigError as e:
            print(f"aecom-daemon: config: {e}", file=sys.stderr)
            return EXIT_USAGE
        return 0
    if args.port is None:
        ap.error("the following arguments are required: --port")
    try:
        log = configure_logging(args.log_format, args.log_level)
        target_from_args(args)
    except ValueError as e:
        ap.error(str(e))
    from host_daemon.mqtt import MqttConfigError

    try:
        return asyncio.run(run(args, log))
    except BoardLostError as e:
        print(f"aecom-daemon: board lost: {e}", file=sys.stderr)
        return EXIT_BOARD_LOST
    except BoardChangedError as e:
        print(f"aecom-daemon: board changed: {e}", file=sys.stderr)
        return EXIT_BOARD_CHANGED
    except BoardLatchedError as e:
        print(f"aecom-daemon: board latched: {e}", file=sys.stderr)
        return EXIT_LATCHED
    except ConfigError as e:
        print(f"aecom-daemon: config: {e}", file=sys.stderr)
        return EXIT_USAGE
    except MqttConfigError as e:
        print(f"aecom-daemon: mqtt: {e}", file=sys.stderr)
        return EXIT_USAGE
    except TransportError as e:
        print(f"aecom-daemon: port: {e}", file=sys.stderr)
        return EXIT_USAGE
    except LiveViewError as e:
        print(f"aecom-daemon: foxglove: {e}", file=sys.stderr)
        return EXIT_USAGE
    except SessionError as e:  # silent board, another protocol major or schema hash
        print(f"aecom-daemon: board: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
