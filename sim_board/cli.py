"""`aecom-board`: the emulated AeCoM tendon board behind a virtual serial port or TCP.

    aecom-board                       # pty, real time; prints the port's path first
    aecom-board --tcp 127.0.0.1:5760  # pyserial: socket://127.0.0.1:5760
    aecom-board --device /dev/ttyUSB0 # a real serial port (a null-modem cable to the host)
    aecom-board --clock lockstep --seed 3 --payload-kg 0.26 --truth truth.jsonl
    aecom-board --fault corrupt:p=0.01@5 --fault snap:channel=1@20
    aecom-board --plant mypkg.myplant:make_plant   # another plant (sim_board.plant_api.Plant)
    aecom-board --base flying --flight-path path.csv --fc-url udpout:127.0.0.1:14540

The first line of output is the URL a host opens (the pty's /dev/pts/N, the --link path,
socket://HOST:PORT, or the --device path: the host opens its own end of the cable);
--port-file writes it to a file as well. The TCP server takes one host at
a time: a second client while one is connected is closed at once (counted, one JSON line on
stderr). BOARD_INFO's board_id is --board-id, by default a fixed function of --seed. Faults are
KIND[:k=v,...][@T]: KIND one of drop, corrupt (p), delay (s), stall_link (s), unplug (s), reset
(cause), stuck_torque (channel, count), noisy_torque (channel, amplitude), stuck_imu
(base=0|1), snap (channel), motor_stall (channel, on), fault_line (on), disturbance (s, n, dir:
a push mostly along the azimuth dir deg),
payload (kg); T in board seconds (default 0). drop and corrupt are per byte, both directions;
p=0 ends them.

unplug:s=S pulls the cable for S board seconds: the pty (master and slave) closes, so the
host's end hangs up (its reads fail: EOF or EIO, a SerialException in pyserial, as when a
USB CDC-ACM port disappears) and the --link path goes; the board keeps running
(its watchdog puts it in HOLD; in lockstep it runs free meanwhile); then a new pty appears at
the same --link path (give --link, since the new pty has a new /dev/pts/N) or a new server at
the same TCP address. Each unplug and replug is a JSON line on stderr; when the board stops
it prints its own counters there (link damage, the firmware decoder's rejections summed over
resets, resets, unplugs): as one machine line `BOARD_STATS {json}` when stderr is a file or
a pipe (what launchers parse), as a readable line on a terminal.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import stat
import sys
from types import FrameType

from protocol import messages as m
from protocol.argtypes import (
    ArgumentParser,
    existing_file,
    finite_float,
    int_range,
    new_file,
    tcp_address,
    validator,
)
from protocol.release import version_line
from sim_board.base_c import ENV as BASE_ENV
from sim_board.base_c import IMPLS, BaseCUnavailable
from sim_board.board import FAULT_KINDS, parse_board_id
from sim_board.defects import DEFECTS, make_board
from sim_board.firmware_c import FIRMWARES
from sim_board.flight_controller import INTERPOLATIONS, FlightPath
from sim_board.fwc_build import FirmwareCUnavailable
from sim_board.plant_api import DEFAULT_PLANT, PLANTS, PlantFactory, load_plant_factory
from sim_board.plant_params import load_plant_params
from sim_board.runner import CLOCKS, BoardRunner, telemetry_divider
from sim_board.sensors import ADC_MAX_COUNTS
from sim_board.uart import DeviceUart, PtyUart, TcpUart, UartPort
from sim_board.uav_params import load_uav_config


@validator("a pymavlink connection string: udp|udpin|udpout|tcp|tcpin:HOST:PORT or "
           "/dev/DEVICE[,BAUD]")
def _fc_url(text: str) -> str:
    """--fc-url (`sim_board.mavlink_fc.mavlink_url`; pymavlink, 70 ms of start-up, is imported
    only by a board that is given one)."""
    from sim_board.mavlink_fc import mavlink_url

    return mavlink_url(text)


#: one fault argument: (lowest, highest, integer?)
Arg = tuple[float, float, bool]
_CH: Arg = (0, 3, True)  # tendon channel T1..T4
_ON: Arg = (0, 1, True)
_S: Arg = (0, 3600.0, False)  # board seconds

#: fault kind -> its arguments and their ranges; an unknown key or a value outside is an error
FAULT_ARGS: dict[str, dict[str, Arg]] = {
    "drop": {"p": (0, 1, False)},
    "corrupt": {"p": (0, 1, False)},
    "delay": {"s": (0, 10.0, False)},
    "stall_link": {"s": _S},
    "unplug": {"s": _S},
    "reset": {"cause": (min(m.ResetCause), max(m.ResetCause), True)},
    "stuck_torque": {"channel": _CH, "count": (0, ADC_MAX_COUNTS, True)},
    "noisy_torque": {"channel": _CH, "amplitude": (0, ADC_MAX_COUNTS, True)},
    "stuck_imu": {"base": _ON},
    "snap": {"channel": _CH},
    "motor_stall": {"channel": _CH, "on": _ON},
    "fault_line": {"on": _ON},
    "disturbance": {"s": _S, "n": (0, 50.0, False), "dir": (-360.0, 360.0, False)},
    "payload": {"kg": (0, 0.5, False)},
}


@validator("KIND[:k=v,...][@T]: a known fault kind, its known arguments in range, T >= 0")
def parse_fault(spec: str) -> tuple[float, str, dict[str, float]]:
    """KIND[:k=v,...][@T] -> (T, KIND, {k: v}); ArgumentTypeError naming what is wrong."""
    at = 0.0
    if "@" in spec:
        spec, t = spec.rsplit("@", 1)
        try:
            at = float(t)
        except ValueError:
            raise argparse.ArgumentTypeError(f"fault time {t!r} is not a number") from None
        if not (math.isfinite(at) and at >= 0):
            raise argparse.ArgumentTypeError(f"fault time {t!r} must be a finite number >= 0 "
                                             "(board seconds)")
    kind, _, rest = spec.partition(":")
    if kind not in FAULT_KINDS:
        raise argparse.ArgumentTypeError(f"unknown fault {kind!r}; one of {', '.join(FAULT_KINDS)}")
    known = FAULT_ARGS[kind]
    args: dict[str, float] = {}
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq:
            raise argparse.ArgumentTypeError(f"fault argument {item!r} is not k=v")
        if key not in known:
            raise argparse.ArgumentTypeError(
                f"{kind}: unknown argument {key!r}; known: {', '.join(known) or '(none)'}")
        if key in args:
            raise argparse.ArgumentTypeError(f"{kind}: argument {key!r} given twice")
        try:
            v = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"fault argument {item!r}: not a number") from None
        lo, hi, integer = known[key]
        if not (math.isfinite(v) and lo <= v <= hi) or (integer and v != int(v)):
            what = "an integer" if integer else "a number"
            raise argparse.ArgumentTypeError(
                f"{kind}: {key}={value} must be {what} within {lo:g}..{hi:g}")
        args[key] = v
    return at, kind, args


def _floats(text: str, n: int, lo: float, hi: float, what: str) -> list[float]:
    parts = text.split(",")
    if len(parts) != n:
        raise argparse.ArgumentTypeError(f"{what}: {n} comma-separated numbers, got {text!r}")
    try:
        values = [float(x) for x in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: {text!r} is not {n} numbers") from None
    for v in values:
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(f"{what}: {v:g} must be within {lo:g}..{hi:g}")
    return values


@validator("four slack lengths T1,T2,T3,T4 in mm, each 0..20")
def slack_mm_arg(text: str) -> list[float]:
    """--initial-slack-mm: four numbers in 0..20 mm."""
    return _floats(text, 4, 0.0, 20.0, "--initial-slack-mm")


@validator("THETA,PHI in degrees: bend 0..60, direction -360..360")
def bend_deg_arg(text: str) -> list[float]:
    """--initial-bend-deg: the arm's bend theta (0..60) and its direction phi (deg)."""
    theta, phi = _floats(text, 2, -360.0, 360.0, "--initial-bend-deg")
    if not 0.0 <= theta <= 60.0:
        raise argparse.ArgumentTypeError(f"--initial-bend-deg: bend {theta:g} must be within 0..60")
    return [theta, phi]


@validator("32-bit hexadecimal board id, e.g. 0xAEC00001")
def board_id_arg(text: str) -> int:
    """--board-id: a uint32 in hex."""
    try:
        return parse_board_id(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


@validator(f"a plant: {', '.join(PLANTS)} or MODULE:FACTORY (sim_board.plant_api)")
def plant_arg(text: str) -> PlantFactory:
    """--plant: a registered plant's name or MODULE:FACTORY, imported now."""
    try:
        return load_plant_factory(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


@validator("an existing serial device (a character device such as /dev/ttyUSB0)")
def serial_device(text: str) -> str:
    """--device: a path that exists now and is a character device."""
    try:
        mode = os.stat(text).st_mode
    except OSError:
        raise argparse.ArgumentTypeError(f"{text}: no such device") from None
    if not stat.S_ISCHR(mode):
        raise argparse.ArgumentTypeError(f"{text} is not a serial (character) device")
    return text


def build_parser() -> argparse.ArgumentParser:
    ap = ArgumentParser(prog="aecom-board", description=__doc__,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=version_line("aecom-board"))
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="a pseudo-terminal (the default)")
    where.add_argument("--tcp", metavar="[HOST:]PORT", type=tcp_address,
                       help="a TCP server instead of a pty")
    where.add_argument("--device", metavar="PATH", type=serial_device,
                       help="an existing serial device instead of a pty (/dev/ttyUSB0 with a "
                            "null-modem cable to the host's machine), raw at --baud")
    ap.add_argument("--link", metavar="PATH", type=new_file,
                    help="also make PATH a symlink to the pty (its directory must exist)")
    ap.add_argument("--port-file", type=new_file, help="write the port's URL to this file")
    ap.add_argument("--clock", choices=CLOCKS, default="realtime", help="default: realtime")
    ap.add_argument("--baud", type=int_range(1, 10_000_000), default=921600,
                    help="line rate in real time (default 921600)")
    ap.add_argument("--tick-rate", type=int_range(1, 100_000), default=1000,
                    help="firmware tick, Hz, a divisor of 1 000 000 (default 1000)")
    ap.add_argument("--seed", type=int_range(0, 2**32 - 1), default=0,
                    help="noise seed (default 0)")
    ap.add_argument("--board-id", metavar="HEX", type=board_id_arg,
                    help="BOARD_INFO's board_id, 32-bit hex (default: derived from --seed, so "
                    "two seeds differ and a seed repeats)")
    ap.add_argument("--plant", type=plant_arg, default=DEFAULT_PLANT, metavar="NAME|MODULE:FACTORY",
                    help=f"the plant behind the HAL (default {DEFAULT_PLANT}: the 5-segment arm; "
                    "MODULE:FACTORY builds a sim_board.plant_api.Plant from (params, seed))")
    ap.add_argument("--params", type=existing_file,
                    help="plant parameter TOML (default: the shipped one)")
    ap.add_argument("--payload-kg", type=finite_float(0, 0.5, unit="kg"),
                    help="payload at the EE, kg (0 to 0.5)")
    ap.add_argument("--initial-slack-mm", type=slack_mm_arg, metavar="T1,T2,T3,T4",
                    help="slack of each tendon at t = 0, mm (default: just taut)")
    ap.add_argument("--initial-bend-deg", type=bend_deg_arg, metavar="THETA,PHI",
                    help="the arm's bend at t = 0 (spread evenly over the joints), deg")
    ap.add_argument("--duration", type=finite_float(0, 1e7, lo_open=True, unit="s"),
                    help="stop after this many board seconds")
    ap.add_argument("--lockstep-timeout", type=finite_float(0, 3600, lo_open=True, unit="s"),
                    default=1.0,
                    help="lockstep: advance anyway after this many wall seconds (default 1)")
    ap.add_argument("--lockstep-answer-ticks", type=int_range(1, 100_000), metavar="N",
                    help="lockstep: the answer to the telemetry of tick t is awaited before "
                         "tick t+N, 1..ticks per telemetry period (default: the frame's and its "
                         "answer's wire time at --baud plus 2 ms of USB frames, 1 + ceil(time * "
                         "tick rate), capped at the telemetry period: 4 at the defaults; 2 = a "
                         "bare UART at 921600 baud; 1 = at the next tick)")
    ap.add_argument("--truth", type=new_file, help="write ground truth as JSON lines here")
    ap.add_argument("--truth-rate", type=finite_float(0, 100_000, lo_open=True, unit="Hz"),
                    default=50.0, help="truth lines per board second (default 50)")
    ap.add_argument("--fault", action="append", type=parse_fault, default=[],
                    metavar="KIND[:k=v,...][@T]", help="inject a fault (repeatable)")
    ap.add_argument("--base", choices=("fixed", "flying"), default="fixed",
                    help="the arm's base: fixed (level and still, the default) or flying (a "
                    "quadrotor with the eq. 14-16 flight controller, hovering at start)")
    ap.add_argument("--uav-params", type=existing_file, metavar="FILE",
                    help="--base flying: UAV/FC/link parameter TOML (default: the shipped "
                    "sim_board/uav_params.toml)")
    ap.add_argument("--flight-path", type=existing_file, metavar="CSV",
                    help="--base flying: fly this path (t_s,x_m,y_m,z_m[,yaw_rad] in the "
                    "world frame, ENU), deterministic in board time")
    ap.add_argument("--flight-path-interpolation", choices=INTERPOLATIONS,
                    help="--flight-path between knots: linear (velocity feed-forward only) or "
                    "cubic (C1 Hermite: velocity and acceleration feed-forward); default linear")
    ap.add_argument("--fc-url", type=_fc_url, metavar="URL",
                    help="--base flying: publish the flight controller over MAVLink 2 here "
                    "(pymavlink string; PX4 SITL's onboard link: udpout:127.0.0.1:14540)")
    ap.add_argument("--base-impl", choices=IMPLS,
                    help="--base flying: the base's implementation: c (compiled, built on "
                    "first use), py (the Python reference, the same bits) or auto (c if a C "
                    f"compiler is found, else py with a note; the default, or ${BASE_ENV})")
    ap.add_argument("--firmware", choices=FIRMWARES, default="py",
                    help="the firmware behind the HAL: py (firmware_py, the default), c (the "
                    "Cortex-M4 ELF of firmware_c under unicorn) or c-host (firmware_c's host "
                    "build through ctypes); c and c-host are built on first use (cached)")
    ap.add_argument("--defect", action="append", choices=list(DEFECTS), default=[],
                    metavar="NAME", help="a deliberately non-conforming board, to test "
                    f"aecom-conformance (repeatable): {', '.join(DEFECTS)}")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.lockstep_answer_ticks is not None:
        divider = telemetry_divider(args.tick_rate)
        if args.clock != "lockstep":
            ap.error("--lockstep-answer-ticks needs --clock lockstep")
        if args.lockstep_answer_ticks > divider:
            ap.error(f"--lockstep-answer-ticks {args.lockstep_answer_ticks}: must be 1..{divider}"
                     f" (the ticks per telemetry period at --tick-rate {args.tick_rate})")
    try:
        params = load_plant_params(args.params) if args.params else None
        board = make_board(args.defect, params, seed=args.seed, tick_rate_hz=args.tick_rate,
                           lockstep=args.clock == "lockstep",
                           wall_clock_tick_timer=args.clock == "realtime", board_uid=args.board_id,
                           plant_factory=args.plant, firmware=args.firmware)
    except (ValueError, OSError) as e:
        ap.error(str(e))
    except RuntimeError as e:  # FirmwareCUnavailable, or firmware_c does not compile
        what = "" if isinstance(e, FirmwareCUnavailable) else "firmware_c build failed: "
        ap.error(f"--firmware {args.firmware}: {what}{str(e).splitlines()[0]}")
    if args.payload_kg is not None:
        board.plant.set_payload(args.payload_kg)
    if args.initial_slack_mm is not None or args.initial_bend_deg is not None:
        bend = args.initial_bend_deg or [0.0, 0.0]
        try:
            board.set_initial_condition(math.radians(bend[0]), math.radians(bend[1]),
                                        [x * 1e-3 for x in (args.initial_slack_mm or [0.0] * 4)])
        except ValueError as e:
            ap.error(str(e))
    mavlink = None
    if args.base == "fixed":
        for flag in ("uav_params", "flight_path", "flight_path_interpolation", "fc_url",
                     "base_impl"):
            if getattr(args, flag) is not None:
                ap.error(f"--{flag.replace('_', '-')} needs --base flying")
    else:
        try:
            uav = load_uav_config(args.uav_params)
            path = FlightPath.load(args.flight_path,
                                   args.flight_path_interpolation or "linear") \
                if args.flight_path else None
            base = board.fly(uav, path, args.base_impl)
            if args.fc_url:
                from sim_board.mavlink_fc import MavlinkFc, open_mavlink

                mavlink = MavlinkFc(base, open_mavlink(args.fc_url, uav.link.system_id,
                                                       uav.link.component_id),
                                    uav.link, seed=args.seed)
        except (ValueError, OSError, BaseCUnavailable) as e:
            ap.error(str(e))
    port: UartPort
    if args.device:
        if args.link:
            ap.error("--link is for the pty (the device has its own path)")
        try:
            port = DeviceUart(args.device, args.baud)
        except (ValueError, OSError) as e:
            ap.error(f"--device {args.device}: {e}")
    elif args.tcp:
        host, _, p = args.tcp.rpartition(":")
        try:
            port = TcpUart(host or "127.0.0.1", int(p))
        except (ValueError, OSError) as e:
            ap.error(f"--tcp {args.tcp}: {e}")
    else:
        try:
            port = PtyUart(str(args.link) if args.link else None)
        except OSError as e:
            ap.error(f"--link {args.link}: {e}")
    try:
        if args.port_file:
            args.port_file.write_text(port.url + "\n")
    except OSError as e:
        port.close()
        ap.error(f"--port-file {args.port_file}: {e}")
    # the handlers are in place before the URL is out: a launcher that stops the board at once
    # (SIGTERM right after the URL) still gets its counters, never a board killed by default
    stop_asked: list[BoardRunner | None] = [None]
    stopped_early = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stopped_early
        stopped_early = True
        if stop_asked[0] is not None:
            stop_asked[0].stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    print(port.url, flush=True)
    try:
        runner = BoardRunner(board, port, clock=args.clock, baud=args.baud,
                             lockstep_timeout_s=args.lockstep_timeout, truth_path=args.truth,
                             truth_rate_hz=args.truth_rate, scheduled_faults=args.fault,
                             mavlink=mavlink, lockstep_answer_ticks=args.lockstep_answer_ticks)
    except OSError as e:
        port.close()
        ap.error(f"--truth {args.truth}: {e}")

    stop_asked[0] = runner
    if stopped_early:
        runner.stop()
    # the tick loop allocates little but often: keep the cyclic collector from walking the
    # start-up objects (frozen) and from running every few hundred allocations
    gc.freeze()
    gc.set_threshold(50_000, 20, 100)
    try:
        runner.run(args.duration)
    finally:
        port.close()
    print(f"board stopped at t = {board.time_s:.3f} s after {board.ticks} ticks, "
          f"{runner.missed_deadlines} missed deadlines", file=sys.stderr)
    stats = runner.final_stats()
    if sys.stderr.isatty():  # a person at a terminal: the counters, readable
        flat = {f"{k}.{k2}" if isinstance(v, dict) else k: v2
                for k, v in stats.items() for k2, v2 in (v.items() if isinstance(v, dict)
                                                         else [(k, v)])}
        print("board counters: " + ", ".join(f"{k} {v}" for k, v in flat.items()),
              file=sys.stderr, flush=True)
    else:  # a log file or a launcher's pipe (aecom.boardproc parses it)
        print("BOARD_STATS " + json.dumps(stats), file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
