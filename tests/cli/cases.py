"""The bad-input table: every command line's flags (and the issue's 23 cases, item 8), each
with the word its one-line error must name. `covers` is `PROG FLAG` as
`protocol.argtypes.action_name` spells it (a positional: its dest); tests/cli/test_coverage.py
fails on a value-taking flag of any parser that no row covers."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field

from aecom import (
    campaign,
    conformance,
    dump,
    qemu_board,
    replay,
    results_table,
)
from aecom import cli as aecom_cli
from host_daemon import cli as daemon_cli
from sim_board import cli as board_cli

#: the CLIs: name -> (main, the parsers their flags live in)
MAINS: dict[str, Callable[[list[str]], int]] = {
    "aecom-daemon": daemon_cli.main,
    "aecom-board": board_cli.main,
    "aecom": aecom_cli.main,
    "aecom-conformance": conformance.main,
    "python -m aecom.replay": replay.main,
    "aecom-dump": dump.main,
    "python -m aecom.results_table": results_table.main,
    "python -m aecom.qemu_board": qemu_board.main,
}
PARSERS: dict[str, Callable[[], argparse.ArgumentParser]] = {
    "aecom-daemon": daemon_cli.build_parser,
    "aecom-board": board_cli.build_parser,
    "aecom": aecom_cli.build_parser,
    "aecom campaign": campaign.build_parser,
    "aecom-conformance": conformance.build_parser,
    "python -m aecom.replay": replay.build_parser,
    "aecom-dump": dump.build_parser,
    "python -m aecom.results_table": results_table.build_parser,
    "python -m aecom.qemu_board": qemu_board.build_parser,
}
#: `python -m` module of each CLI (subprocess cases)
MODULES = {"aecom-daemon": "host_daemon.cli", "aecom-board": "sim_board.cli",
           "aecom": "aecom.cli", "aecom-conformance": "aecom.conformance",
           "python -m aecom.replay": "aecom.replay", "aecom-dump": "aecom.dump",
           "python -m aecom.results_table": "aecom.results_table",
           "python -m aecom.qemu_board": "aecom.qemu_board"}
#: prepended to every case's argv: what the CLI requires, and for the board a short run in
#: case a bad value slipped through (the test then fails on the exit code, not a hang)
BASE: dict[str, list[str]] = {
    "aecom-daemon": ["--port", "/dev/nope"],
    "aecom-board": ["--clock", "fast", "--duration", "0.01"],
    "aecom": [],
    "aecom-conformance": ["--port", "/dev/nope"],
    "python -m aecom.replay": [],
    "aecom-dump": [],
    "python -m aecom.results_table": [],
    "python -m aecom.qemu_board": ["--duration", "0.01"],
}


@dataclass(frozen=True)
class Case:
    """One bad input: argv ({tmp} = a fresh folder, `files` written into it first) must
    exit 2 with one line naming `needle`."""

    cli: str
    argv: tuple[str, ...]
    covers: str
    needle: str
    files: dict[str, str] = field(default_factory=dict)
    issue: bool = False  # one of the 23 cases of issue 10 item 8

    @property
    def id(self) -> str:
        return f"{self.cli} {' '.join(self.argv)}"


def C(cli: str, argv: str, covers: str, needle: str, *, issue: bool = False,
      files: dict[str, str] | None = None) -> Case:
    return Case(cli, tuple(argv.split()), covers, needle, files or {}, issue)


D, B, A = "aecom-daemon", "aecom-board", "aecom"
BAD_TOML = "[board\ntorque_ceiling_nm = 0.3\n"

CASES: list[Case] = [
    # --- the issue's 23 (item 8) ----------------------------------------------------------
    C(D, "--target-phi-deg nan", "aecom-daemon --target-phi-deg", "--target-phi-deg",
      issue=True),
    C(D, "--swing pitch --swing-rate nan", "aecom-daemon --swing-rate-rad-s", "--swing-rate",
      issue=True),
    C(D, "--swing pitch --swing-deg 720", "aecom-daemon --swing-deg", "0, 90]", issue=True),
    C(D, "--rate 0", "aecom-daemon --rate-hz", "1..1000 Hz", issue=True),
    C(D, "--duration nan", "aecom-daemon --duration-s", "--duration", issue=True),
    C(D, "--duration -5", "aecom-daemon --duration-s", "--duration", issue=True),
    C(B, "--fault corrupt:q=1", "aecom-board --fault", "unknown argument 'q'", issue=True),
    C(B, "--fault unplug:s=-5", "aecom-board --fault", "s=-5", issue=True),
    C(A, "campaign --only bogus", "aecom campaign --only", "stuck_torque", issue=True),
    C(D, "--config {tmp}/c.toml", "config [board] inner_gain", "inner_gain", issue=True,
      files={"c.toml": "[board]\ninner_gain = nan\n"}),
    C(D, "--config {tmp}/c.toml", "config [board] inner_gain", "inner_gain", issue=True,
      files={"c.toml": "[board]\ninner_gain = inf\n"}),
    C(D, "--config {tmp}/c.toml", "config [board] inner_gain", "hardware limit", issue=True,
      files={"c.toml": "[board]\ninner_gain = 1000\n"}),
    C(D, "--config {tmp}/c.toml", "config [board] torque_ceiling_nm",
      "torque_ceiling_nm = 5 is beyond the board's hardware limit [0, 0.35] N*m", issue=True,
      files={"c.toml": "[board]\ntorque_ceiling_nm = 5\n"}),
    C(D, "--config {tmp}/c.toml", "config [board] watchdog_timeout_ms",
      "watchdog_timeout_ms = 0", issue=True,
      files={"c.toml": "[board]\nwatchdog_timeout_ms = 0\n"}),
    C(D, "--rate nan", "aecom-daemon --rate-hz", "--rate", issue=True),
    C(D, "--rate 5000", "aecom-daemon --rate-hz", "1..1000 Hz", issue=True),
    C(D, "--realtime-priority 100", "aecom-daemon --realtime-priority", "0..99"),
    C(D, "--realtime-priority fifo", "aecom-daemon --realtime-priority", "not an integer"),
    C(D, "--mqtt http://broker:1883", "aecom-daemon --mqtt", "mqtt://", issue=True),
    C(B, "--fault corrupt:p=2", "aecom-board --fault", "p=2", issue=True),
    C(B, "--fault drop:p=-1", "aecom-board --fault", "p=-1", issue=True),
    C(B, "--fault stuck_torque:channel=9", "aecom-board --fault", "channel=9", issue=True),
    C(B, "--truth {tmp}/missing/truth.jsonl", "aecom-board --truth", "does not exist",
      issue=True),
    C(A, "run --port {tmp}/no-such-port", "aecom run --port", "no such port", issue=True),
    C(A, "run --config {tmp}/bad.toml", "aecom run --config", "bad.toml", issue=True,
      files={"bad.toml": BAD_TOML}),
    # --- more of the daemon ---------------------------------------------------------------
    C(D, "--config {tmp}/c.toml", "config [board] torque_ceiling_nm", "0.35",
      files={"c.toml": "[board]\ntorque_ceiling_nm = 3.0\n"}),
    C(D, "--config {tmp}/c.toml", "aecom-daemon --config", "unknown key",
      files={"c.toml": "[board]\ntorque_ceiling = 0.3\n"}),
    C(D, "--config {tmp}/c.toml", "aecom-daemon --config", "must be an integer",
      files={"c.toml": "[board]\nwatchdog_timeout_ms = 'fast'\n"}),
    C(D, "--config {tmp}/none.toml", "aecom-daemon --config", "does not exist"),
    C(D, "--port bogus://x", "aecom-daemon --port", "unknown port scheme"),
    C(D, "--baud 0", "aecom-daemon --baud", "--baud"),
    C(D, "--clock sometimes", "aecom-daemon --clock", "--clock"),
    C(D, "--controller pid", "aecom-daemon --controller", "--controller"),
    C(D, "--target-theta-deg 95", "aecom-daemon --target-theta-deg", "0..90 deg"),
    C(D, "--swing yaw", "aecom-daemon --swing", "--swing"),
    C(D, "--stats-json {tmp}/missing/s.json", "aecom-daemon --stats-json", "does not exist"),
    C(D, "--log-format xml", "aecom-daemon --log-format", "--log-format"),
    C(D, "--log-level loud", "aecom-daemon --log-level", "--log-level"),
    C(B, "--board-id xyz", "aecom-board --board-id", "hexadecimal"),
    C(B, "--board-id 1FFFFFFFF", "aecom-board --board-id", "32 bits"),
    C(D, "--mqtt-password-file {tmp}/none", "aecom-daemon --mqtt-password-file", "no such file"),
    C(D, "--mqtt-ca {tmp}/none.pem", "aecom-daemon --mqtt-ca", "no such file"),
    C(D, "--mqtt-cert {tmp}/none.pem", "aecom-daemon --mqtt-cert", "no such file"),
    C(D, "--mqtt-key {tmp}/none.pem", "aecom-daemon --mqtt-key", "no such file"),
    C(D, "--board-lost-timeout-s nan", "aecom-daemon --board-lost-timeout-s",
      "--board-lost-timeout-s"),
    C(D, "--board-lost-timeout-s -1", "aecom-daemon --board-lost-timeout-s", "out of range"),
    # --- recording, live view, MQTT topics (issue 14) -------------------------------------
    C(D, "--record {tmp}/missing/run", "aecom-daemon --record", "does not exist"),
    C(D, "--record {tmp}/afile", "aecom-daemon --record", "not an empty folder",
      files={"afile": ""}),
    C(D, "--record {tmp}/r.mcap", "aecom-daemon --record", "never overwrites",
      files={"r.mcap": ""}),
    C(D, "--foxglove 127.0.0.1:99999", "aecom-daemon --foxglove", "outside 0..65535"),
    C(D, "--foxglove host:ws", "aecom-daemon --foxglove", "not a number"),
    C(D, "--mqtt mqtt://h --mqtt-base-topic aecom/#", "aecom-daemon --mqtt-base-topic",
      "MQTT topic levels"),
    C(D, "--mqtt mqtt://h --state-rate-hz 0", "aecom-daemon --state-rate-hz", "--state-rate-hz"),
    C(D, "--mqtt mqtt://h --state-rate-hz nan", "aecom-daemon --state-rate-hz", "finite"),
    C(D, "--config {tmp}/c.toml", "config [mqtt] base_topic", "MQTT topic levels",
      files={"c.toml": "[mqtt]\nbase_topic = 'aecom/+/x'\n"}),
    C(D, "--config {tmp}/c.toml", "config [mqtt] state_rate_hz", "state_rate_hz",
      files={"c.toml": "[mqtt]\nstate_rate_hz = 0\n"}),
    C(D, "--config {tmp}/c.toml", "config [frames] base", "tf frame id",
      files={"c.toml": "[frames]\nbase = 'arm base'\n"}),
    C(A, "run --foxglove host:ws", "aecom run --foxglove", "not a number"),
    C(A, "recover {tmp}/none.mcap", "aecom recover file", "no such file"),
    C(A, "recover {tmp}/r.mcap --out {tmp}/missing/r.mcap", "aecom recover --out",
      "does not exist", files={"r.mcap": ""}),
    # the unit-named spellings (the old ones above are their aliases) and --swing-cycles
    C(D, "--rate-hz 0", "aecom-daemon --rate-hz", "1..1000 Hz"),
    C(D, "--duration-s 0", "aecom-daemon --duration-s", "--duration-s"),
    C(D, "--swing pitch --swing-rate-rad-s 9", "aecom-daemon --swing-rate-rad-s", "0.01..3"),
    C(D, "--swing pitch --swing-cycles 0", "aecom-daemon --swing-cycles", "--swing-cycles"),
    C(D, "--swing pitch --swing-cycles many", "aecom-daemon --swing-cycles", "not a number"),
    # --- the board ------------------------------------------------------------------------
    C(B, "--tcp 127.0.0.1:notaport", "aecom-board --tcp", "notaport"),
    C(B, "--link {tmp}/missing/port", "aecom-board --link", "does not exist"),
    C(B, "--port-file {tmp}/missing/url", "aecom-board --port-file", "does not exist"),
    C(B, "--clock slow", "aecom-board --clock", "--clock"),
    C(B, "--baud 0", "aecom-board --baud", "--baud"),
    C(B, "--tick-rate 0", "aecom-board --tick-rate", "--tick-rate"),
    C(B, "--seed -1", "aecom-board --seed", "--seed"),
    C(B, "--params {tmp}/none.toml", "aecom-board --params", "no such file"),
    C(B, "--plant nope", "aecom-board --plant", "MODULE:FACTORY"),
    C(B, "--plant no_such_module_xyz:make", "aecom-board --plant", "cannot import"),
    C(B, "--plant sim_board.plant:NoSuchPlant", "aecom-board --plant", "no callable"),
    C(B, "--payload-kg 2", "aecom-board --payload-kg", "0..0.5 kg"),
    C(B, "--initial-slack-mm 1,2,3", "aecom-board --initial-slack-mm", "4 comma-separated"),
    C(B, "--initial-slack-mm 1,2,3,30", "aecom-board --initial-slack-mm", "0..20"),
    C(B, "--initial-bend-deg 90,0", "aecom-board --initial-bend-deg", "0..60"),
    C(B, "--initial-bend-deg x,0", "aecom-board --initial-bend-deg", "not 2 numbers"),
    C(B, "--fault disturbance:dir=400", "aecom-board --fault", "-360..360"),
    C(B, "--duration 0", "aecom-board --duration", "--duration"),
    C(B, "--lockstep-timeout inf", "aecom-board --lockstep-timeout", "--lockstep-timeout"),
    C(B, "--lockstep-answer-ticks 0", "aecom-board --lockstep-answer-ticks", "out of range"),
    C(B, "--clock lockstep --lockstep-answer-ticks 5", "aecom-board --lockstep-answer-ticks",
      "1..4"),
    C(B, "--lockstep-answer-ticks 2", "aecom-board --lockstep-answer-ticks",
      "needs --clock lockstep"),
    C(B, "--truth-rate -1", "aecom-board --truth-rate", "--truth-rate"),
    C(B, "--defect bad-luck", "aecom-board --defect", "--defect"),
    C(B, "--firmware rust", "aecom-board --firmware", "--firmware"),
    C(B, "--firmware c-host --defect no-nack", "aecom-board --firmware", "--firmware py"),
    C(B, "--fault explode@3", "aecom-board --fault", "unknown fault 'explode'"),
    C(B, "--fault snap:channel=1.5", "aecom-board --fault", "integer"),
    C(B, "--fault snap@-1", "aecom-board --fault", "fault time"),
    C(B, "--fault reset:cause=7", "aecom-board --fault", "cause=7"),
    C(B, "--device {tmp}/no-such-tty", "aecom-board --device", "no such device"),
    C(B, "--device {tmp}", "aecom-board --device", "not a serial"),
    C(B, "--device /dev/null", "aecom-board --device", "not a serial device"),
    C(B, "--device /dev/null --tcp 5760", "aecom-board --tcp", "not allowed with"),
    # --- the wire sniffer -----------------------------------------------------------------
    C("aecom-dump", "{tmp}/none.bin", "aecom-dump capture", "no such file"),
    C("aecom-dump", "--spy {tmp}/none.txt", "aecom-dump --spy", "no such file"),
    C("aecom-dump", "--port bogus://x", "aecom-dump --port", "unknown port scheme"),
    C("aecom-dump", "--port {tmp}/no-such-port", "aecom-dump --port", "no such port"),
    C("aecom-dump", "--port /dev/null --link {tmp}/missing/tap", "aecom-dump --link",
      "does not exist"),
    C("aecom-dump", "--port /dev/null --baud 0", "aecom-dump --baud", "--baud"),
    C("aecom-dump", "--port /dev/null --duration-s -1", "aecom-dump --duration-s",
      "--duration-s"),
    C("aecom-dump", "--only TELEMETRI {tmp}/c.bin", "aecom-dump --only", "known: BOARD_INFO",
      files={"c.bin": ""}),
    C("aecom-dump", "--link {tmp}/tap {tmp}/c.bin", "aecom-dump --link", "--link needs --port",
      files={"c.bin": ""}),
    # --- aecom run / replay / campaign ----------------------------------------------------
    C(A, "run nope", "aecom run scenario", "unknown scenario 'nope'"),
    C(A, "run --out {tmp}/missing/out", "aecom run --out", "does not exist"),
    C(A, "run --seed -3", "aecom run --seed", "--seed"),
    C(A, "run --seeds 0", "aecom run --seeds", "--seeds"),
    C(A, "run --jobs 0", "aecom run --jobs", "--jobs"),
    C(A, "run --firmware rust", "aecom run --firmware", "unknown firmware"),
    C(A, "run --mqtt mqtt://", "aecom run --mqtt", "no host"),
    C(A, "run --config {tmp}/c.toml", "aecom run --config", "torque_ceiling_nm",
      files={"c.toml": "[board]\ntorque_ceiling_nm = 3.0\n"}),
    C(A, "frobnicate", "aecom command", "invalid choice"),
    C(A, "sweep nope", "aecom sweep scenario", "unknown scenario 'nope'"),
    C(A, "sweep demo --samples 0", "aecom sweep --samples", "--samples"),
    C(A, "sweep demo --seeds 0", "aecom sweep --seeds", "--seeds"),
    C(A, "sweep demo --seed -1", "aecom sweep --seed", "--seed"),
    C(A, "sweep demo --jobs 0", "aecom sweep --jobs", "--jobs"),
    C(A, "sweep demo --dask nowhere", "aecom sweep --dask", "--dask"),
    C(A, "sweep demo --dask local:0", "aecom sweep --dask", "1..1024"),
    C(A, "sweep demo --dask udp://h:8786", "aecom sweep --dask", "unknown scheme"),
    C(A, "sweep demo --dask h:99999", "aecom sweep --dask", "1..65535"),
    C(A, "sweep demo --out {tmp}/missing/out", "aecom sweep --out", "does not exist"),
    C(A, "replay {tmp}/none.mcap", "aecom replay file", "no such file"),
    C(A, "summary {tmp}/no-such-out", "aecom summary out", "no such file"),
    C(A, "replay {tmp}/r.mcap --out {tmp}/missing/figs", "aecom replay --out",
      "does not exist", files={"r.mcap": ""}),
    C(A, "export {tmp}/none.mcap --csv {tmp}/c", "aecom export recording", "no such file"),
    C(A, "export {tmp}/r.mcap --csv {tmp}/missing/c", "aecom export --csv", "does not exist",
      files={"r.mcap": ""}),
    C(A, "export {tmp}/r.mcap --parquet {tmp}/missing/r.parquet", "aecom export --parquet",
      "does not exist", files={"r.mcap": ""}),
    C(A, "export {tmp}/r.mcap --csv {tmp}/c --topic tendons", "aecom export --topic",
      "not a topic", files={"r.mcap": ""}),
    C(A, "export {tmp}/r.mcap", "aecom export --csv", "one of the arguments",
      files={"r.mcap": ""}),
    C(A, "campaign --out {tmp}/missing/campaign", "aecom campaign --out", "does not exist"),
    C(A, "campaign --seed x", "aecom campaign --seed", "--seed"),
    C("python -m aecom.replay", "{tmp}/none.mcap", "python -m aecom.replay file",
      "no such file"),
    C("python -m aecom.replay", "{tmp}/r.mcap --out {tmp}/missing/figs",
      "python -m aecom.replay --out", "does not exist", files={"r.mcap": ""}),
    C("python -m aecom.results_table", "{tmp}/none", "python -m aecom.results_table out",
      "no such file"),
    C("python -m aecom.results_table", "{tmp} --readme {tmp}/none.md",
      "python -m aecom.results_table --readme", "no such file"),
    C("python -m aecom.results_table", "{tmp} --block bogus",
      "python -m aecom.results_table --block", "invalid choice"),
    C("python -m aecom.results_table", "{tmp} --fixed {tmp}/none",
      "python -m aecom.results_table --fixed", "no such file"),
    C("python -m aecom.results_table", "{tmp} --block aerial --fixed {tmp}/results.json",
      "python -m aecom.results_table --fixed", "--fixed: ", files={"results.json": "[]"}),
    C("python -m aecom.results_table", "{tmp}", "python -m aecom.results_table out",
      "not a list of results", files={"results.json": "{}"}),
    # --- the conformance checker's arguments ----------------------------------------------
    C("aecom-conformance", "--port socket://host:99999", "aecom-conformance --port",
      "99999"),
    C("aecom-conformance", "--baud -1", "aecom-conformance --baud", "--baud"),
    C("aecom-conformance", "--json {tmp}/missing/r.json", "aecom-conformance --json",
      "does not exist"),
    C("aecom-conformance", "--only bogus", "aecom-conformance --only", "known: ping"),
    C("aecom-conformance", "--timeout-scale nan", "aecom-conformance --timeout-scale",
      "--timeout-scale"),
    # --- the qemu board's launcher (issue 16) -----------------------------------------------
    C("python -m aecom.qemu_board", "--elf {tmp}/none.elf", "python -m aecom.qemu_board --elf",
      "no such file"),
    C("python -m aecom.qemu_board", "--qemu {tmp}/no-qemu", "python -m aecom.qemu_board --qemu",
      "no such executable"),
    C("python -m aecom.qemu_board", "--duration -1", "python -m aecom.qemu_board --duration",
      "--duration"),
    # --- the flying base (issue 15) --------------------------------------------------------
    C(B, "--base hovering", "aecom-board --base", "--base"),
    C(B, "--base flying --uav-params {tmp}/none.toml", "aecom-board --uav-params",
      "no such file"),
    C(B, "--base flying --uav-params {tmp}/u.toml", "aecom-board --uav-params", "missing",
      files={"u.toml": "[uav]\nmass_kg = -1\n"}),
    C(B, "--base flying --flight-path {tmp}/none.csv", "aecom-board --flight-path",
      "no such file"),
    C(B, "--base flying --flight-path {tmp}/p.csv", "aecom-board --flight-path", "increase",
      files={"p.csv": "0,0,0,1\n0,1,0,1\n"}),
    C(B, "--base flying --flight-path-interpolation spline",
      "aecom-board --flight-path-interpolation", "invalid choice"),
    C(B, "--flight-path-interpolation cubic", "aecom-board --flight-path-interpolation",
      "needs --base flying"),
    C(B, "--fc-url udp:127.0.0.1:notaport", "aecom-board --fc-url", "port 1..65535"),
    C(B, "--fc-url udpout:127.0.0.1:14540", "aecom-board --fc-url", "needs --base flying"),
    C(B, "--base flying --base-impl rust", "aecom-board --base-impl", "invalid choice"),
    C(B, "--base-impl c", "aecom-board --base-impl", "needs --base flying"),
    C(D, "--fc serial0", "aecom-daemon --fc", "not a MAVLink URL"),
    C(D, "--fc udpout::14540", "aecom-daemon --fc", "needs a host"),
]

#: run also as `python -m MODULE` subprocesses (no traceback, exit 2)
SUBPROCESS_IDS = (
    "aecom-daemon --target-phi-deg nan",
    "aecom-daemon --rate 5000",
    "aecom-board --fault corrupt:p=2",
    "aecom run --port {tmp}/no-such-port",
)
