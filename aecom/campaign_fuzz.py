"""Campaign rows for bad input and a bad broker: fuzz at the board, fuzz at the daemon, the MQTT
broker killed and restarted under a running daemon, hostile MQTT commands.

`fuzz_rows(quick)` returns one row per fault, {fault, level, lost, tracking_rms_deg,
tracking_max_deg, recovery_s, outcome, notes}; `aecom/campaign.py` adds them to the campaign
table. `lost` says what the stack lost (the CRC's share of damaged frames accepted,
telemetry dropped while the broker was down); `outcome` is one of
`aecom.campaign_model.OUTCOMES`: pass, degraded, fail or skipped (no mosquitto here). The
broker rows live in `aecom.campaign_mqtt` (re-exported here).

Rooms: this module never imports `firmware_py` or `sim_board`. The board-side fuzz runs in a
subprocess (`python -m sim_board.fuzz --frames N --json`); the broker rows start the emulated
board as a process (`python -m sim_board.cli`) and reach it over its pty, as the daemon does.

Integrity bound (both fuzzers): a candidate frame reaching the CRC check without having been
sent intact passes CRC-16 with probability ~2^-16, so over `crc_trials` candidates the false
accepts allowed are the Poisson tail lambda + 6 sqrt(lambda) + 3, lambda = crc_trials / 2^16.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from aecom.campaign_model import FAIL, PASS, SKIPPED
from aecom.campaign_mqtt import (
    BrokerLike,
    Mosquitto,
    broker_outage_run,
    find_mosquitto,
    hostile_commands_run,
)
from host_daemon.api import (
    Daemon,
    Hold,
    ScriptedBoard,
    fresh_url,
    load_config,
    telemetry,
)
from protocol import messages as m
from protocol.base import Message
from protocol.framing import SentFrames, StreamDecoder, encode_frame

FULL_FRAMES = 1_000_000
QUICK_FRAMES = 100_000

Row = dict[str, Any]
__all__ = ["BrokerLike", "Mosquitto", "broker_outage_run", "find_mosquitto", "fuzz_rows",
           "hostile_commands_run", "make_ready", "rows_from_results", "run_daemon_fuzz"]


class _NullLog:
    """A logger that drops everything (the fuzz makes a lot of noise on purpose)."""

    def __getattr__(self, name: str) -> Any:
        return lambda *a, **k: None


def poisson_bound(lam: float) -> float:
    return lam + 6 * math.sqrt(lam) + 3


# ---------------------------------------------------------------------------------------------
# the daemon-side fuzz
# ---------------------------------------------------------------------------------------------

_TYPE_RANGE = {"B": (0, 0xFF), "b": (-0x80, 0x7F), "H": (0, 0xFFFF), "h": (-0x8000, 0x7FFF),
               "I": (0, 0xFFFF_FFFF), "i": (-0x8000_0000, 0x7FFF_FFFF)}


def _wire_ranges(cls: type[Message]) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    count = ""
    for ch in cls.STRUCT.format.lstrip("<"):
        if ch.isdigit():
            count += ch
        else:
            out += [_TYPE_RANGE[ch]] * int(count or "1")
            count = ""
    return out


_BOARD_TO_HOST = [c for c in sorted(m.MESSAGES_BY_ID.values(), key=lambda c: c.MSG_ID)
                  if c.DIRECTION.name == "BOARD_TO_HOST"]
_WIRE = {c: _wire_ranges(c) for c in _BOARD_TO_HOST}


class _BoardStream:
    """Board-to-host frames with random values: mostly telemetry (a moving board clock, extreme
    torques, IMU counts at the int16 rails, random modes and flags), the other board ids with
    in-range and out-of-range values (unknown enum values included), damaged and cut frames,
    false headers, garbage."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.seq = 0
        self.board_us = 1_000_000
        self.crafted = 0

    def _value(self, lo: int, hi: int, wlo: int, whi: int, oor: bool) -> int:
        rng = self.rng
        if oor and (wlo < lo or whi > hi):
            pool = ([wlo, lo - 1] if wlo < lo else []) + ([hi + 1, whi] if whi > hi else [])
            return rng.choice(pool) if rng.random() < 0.5 else rng.randint(
                *((wlo, lo - 1) if wlo < lo and (whi <= hi or rng.random() < 0.5)
                  else (hi + 1, whi)))
        if rng.random() < 0.3:
            return rng.choice((lo, hi, lo if lo > 0 or hi < 0 else 0))
        return rng.randint(lo, hi)

    def message(self, cls: type[Message], oor: bool) -> Message:
        rng = self.rng
        values = [self._value(lo, hi, w[0], w[1], oor and rng.random() < 0.3)
                  for lo, hi, w in zip(cls.VALUE_MIN, cls.VALUE_MAX, _WIRE[cls], strict=True)]
        if cls is m.Telemetry:
            r = rng.random()
            self.board_us = (self.board_us + (rng.choice((4000, 4000, 1, 0, 499_999))
                                              if r < 0.97 else rng.randrange(2**32))) & 0xFFFF_FFFF
            values[0] = self.board_us
            if rng.random() < 0.8:
                values[25] = int(m.Mode.TORQUE)  # so the controller runs on it
            if rng.random() < 0.3:  # the IMUs at rest, gravity along z: a plausible sample
                values[13:25] = [0, 0, 8192, 0, 0, 0, 0, 0, 8192, 0, 0, 0]
        return cls.from_values(values)

    def chunk(self, n: int) -> tuple[bytes, list[bytes]]:
        rng = self.rng
        out = bytearray()
        intact: list[bytes] = []
        damaged: list[tuple[int, bytes]] = []
        for k in range(n):
            r = rng.random() if k < n - 1 else rng.random() * 0.6
            cls = m.Telemetry if rng.random() < 0.6 else rng.choice(_BOARD_TO_HOST)
            seq = self.seq
            self.seq = (seq + 1) & 0xFF
            if r < 0.6:
                frame = encode_frame(self.message(cls, r >= 0.45), seq, check=False)
                intact.append(frame)
                out += frame
            elif r < 0.8:
                orig = encode_frame(self.message(cls, False), seq, check=False)
                bad = bytearray(orig)
                for _ in range(rng.randint(1, 6)):
                    bit = rng.randrange(len(bad) * 8)
                    bad[bit // 8] ^= 1 << (bit % 8)
                if bytes(bad) == orig:
                    bad[-1] ^= 1
                damaged.append((len(out), orig))
                out += bad
            elif r < 0.88:
                frame = encode_frame(self.message(cls, False), seq, check=False)
                damaged.append((len(out), frame))
                out += frame[:rng.randrange(1, len(frame))]
            elif r < 0.95:
                out += bytes((m.MAGIC, cls.PAYLOAD_SIZE, seq, cls.MSG_ID))
                out += rng.randbytes(cls.PAYLOAD_SIZE + 2)
            else:
                out += rng.randbytes(rng.randint(1, 80))
        for pos, frame in damaged:
            if out[pos:pos + len(frame)] == frame:
                intact.append(frame)
        return bytes(out), intact


async def make_ready(daemon: Daemon) -> list[bytes]:
    """The daemon (on a `mem://` URL, e.g. `fresh_url()`) after a real handshake with a scripted
    board at the other end (`host_daemon.urlhandlers.peer`), the board in TORQUE, the loop
    running toward a held bend; returns the frames the daemon writes (as the board reads them,
    the last few thousand). The board ends with the daemon's tasks."""
    board = ScriptedBoard(daemon.session.url).open()
    daemon.background(board.serve())
    await daemon.start()
    board.send(telemetry(1_000_000, m.Mode.TORQUE))
    if not await daemon.wait_for(lambda: daemon.state.mode == m.Mode.TORQUE, 2.0):
        raise RuntimeError(f"the scripted board's telemetry never reached the daemon "
                           f"({daemon.session.url})")
    await daemon.set_run_mode("run")
    daemon.set_target(Hold(math.radians(30), 0.0))
    return board.frames


def _finite_state(d: Daemon) -> bool:
    st = d.state
    xs = [st.theta_rad, st.phi_rad, st.ee_roll_rad, st.ee_pitch_rad, *st.ee_pos_b_m,
          *d.estimator.ee.q, *d.estimator.base.q, *d.estimator.ee.integral,
          *d.estimator.base.integral]
    return all(math.isfinite(float(x)) for x in xs)


def _finite_controller(d: Daemon) -> bool:
    for v in vars(d.controller).values():
        items = v if isinstance(v, (list, tuple)) else [v]
        for x in items:
            if isinstance(x, float) and not math.isfinite(x):
                return False
    return True


async def run_daemon_fuzz(frames: int = FULL_FRAMES, *, seed: int = 2,
                          chunk: int = 20) -> dict[str, Any]:
    """`frames` fuzz items (board-to-host ids) fed to `BoardSession._on_bytes` of a ready
    daemon, `chunk` per call, yielding to the event loop between calls (so the tasks the
    daemon spawns, e.g. the resume after a watchdog FAULT_EVENT, run too)."""
    daemon = Daemon(fresh_url("fuzz"), load_config(), logger=_NullLog(), rate_hz=250,
                    clock="telemetry")
    sent = await make_ready(daemon)
    accepted: list[tuple[int, Message]] = []

    class _Checking(StreamDecoder):
        feeds = 0

        def feed(self, data: bytes | bytearray | memoryview) -> list[tuple[int, Message]]:
            self.feeds += 1
            out = super().feed(data)
            accepted.extend(out)
            return out

    dec = _Checking()
    daemon.session.decoder = dec
    stream = _BoardStream(seed)
    recent = SentFrames()
    exceptions = 0
    first: str | None = None
    non_finite_est = non_finite_cmd = 0
    not_intact = 0
    telemetry = 0
    resets_rearmed = 0
    max_chunk = 0.0
    n_sent0 = daemon.stats.sent
    t_start = time.perf_counter()
    done = 0
    feed = daemon.session._on_bytes
    while done < frames:
        n = min(chunk, frames - done)
        data, intact = stream.chunk(n)
        done += n
        recent.sent(intact)
        t0 = time.perf_counter()
        try:
            feed(data)
        except Exception as e:  # the fuzz reports every exception
            exceptions += 1
            if first is None:
                first = f"{type(e).__name__}: {e}"
        max_chunk = max(max_chunk, time.perf_counter() - t0)
        for s, msg in accepted:
            if isinstance(msg, m.Telemetry):
                telemetry += 1
            if recent.claim(s, msg) is not None:
                not_intact += 1
        accepted.clear()
        if not _finite_state(daemon):
            non_finite_est += 1
        if not _finite_controller(daemon):
            non_finite_cmd += 1
        if not daemon.session.ready:  # a detected board reset: re-arm, as a handshake would
            resets_rearmed += 1
            daemon.session.ready = True
        if done % (chunk * 50) == 0:
            await asyncio.sleep(0)
    elapsed = time.perf_counter() - t_start
    tasks = daemon.spawned_tasks()
    for t in tasks:
        t.cancel()
    for t in tasks:
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await t
    trials = dec.stats.bad_crc + not_intact
    bound = poisson_bound(trials / 2**16)
    report: dict[str, Any] = {
        "frames": frames, "seed": seed, "elapsed_s": round(elapsed, 3),
        "frames_per_s": round(frames / elapsed) if elapsed > 0 else 0,
        "exceptions": exceptions, "first_exception": first,
        "non_finite_estimates": non_finite_est, "non_finite_commands": non_finite_cmd,
        "telemetry_frames": telemetry, "cycles": daemon.stats.cycles,
        "setpoints_sent": daemon.stats.sent - n_sent0, "frames_written": len(sent),
        "resets_detected": daemon.session.stats.resets_detected,
        "resets_rearmed": resets_rearmed, "nacks": daemon.session.stats.nacks,
        "fault_events": daemon.session.stats.fault_events,
        "accepted_not_intact": not_intact, "crc_trials": trials, "crc_bound": round(bound, 2),
        "max_chunk_s": round(max_chunk, 6), "decoder": dec.stats.as_dict(),
        # the work bound (at most one scan step per byte received plus one per feed; see
        # protocol.framing.StreamDecoder): a count, independent of the machine's load
        "scan_steps": dec.scan_steps, "feeds": dec.feeds,
        "scan_linear": dec.scan_steps <= dec.stats.bytes_in + dec.feeds,
        "last_state": {"theta_deg": math.degrees(daemon.state.theta_rad),
                       "phi_deg": math.degrees(daemon.state.phi_rad)},
    }
    report["ok"] = (exceptions == 0 and non_finite_est == 0 and non_finite_cmd == 0
                    and not_intact <= bound and report["scan_linear"])
    return report


def run_board_fuzz_subprocess(frames: int, seed: int = 1,
                              timeout_s: float = 900.0) -> dict[str, Any]:
    """`python -m sim_board.fuzz --frames N --json` (the board's code stays in its room)."""
    proc = subprocess.run([sys.executable, "-m", "sim_board.fuzz", "--frames", str(frames),
                           "--seed", str(seed), "--json"], capture_output=True, text=True,
                          timeout=timeout_s)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        return {"frames": frames, "ok": False, "exceptions": 1,
                "first_exception": f"exit {proc.returncode}: {proc.stderr[-500:]}"}
    out: dict[str, Any] = json.loads(lines[-1])
    return out


# ---------------------------------------------------------------------------------------------
# rows
# ---------------------------------------------------------------------------------------------


def _row(fault: str, level: str, *, lost: str, outcome: str, notes: str,
         recovery_s: float | None = None, rms: float | None = None,
         mx: float | None = None) -> Row:
    return {"fault": fault, "level": level, "lost": lost, "tracking_rms_deg": rms,
            "tracking_max_deg": mx, "recovery_s": recovery_s, "outcome": outcome,
            "notes": notes}


def rows_from_results(board: dict[str, Any] | None, daemon: dict[str, Any] | None,
                      broker: dict[str, Any] | None, hostile: dict[str, Any] | None) -> list[Row]:
    rows: list[Row] = []
    if board is not None:
        ok = bool(board.get("ok"))
        rows.append(_row(
            "fuzz at the board", f"{board.get('frames', 0):,} frames",
            lost=f"{board.get('accepted_not_intact')} damaged frames accepted (the CRC's share)",
            outcome=PASS if ok else FAIL,
            notes=(f"{board.get('frames_per_s', 0):,} frames/s; exceptions "
                   f"{board.get('exceptions')}; PING answered after: {board.get('final_pong')}; "
                   f"false accepts {board.get('accepted_not_intact')} <= bound "
                   f"{board.get('crc_bound')} (Poisson, lambda = "
                   f"{board.get('crc_trials', 0)}/2^16); velocity limit broken "
                   f"{board.get('velocity_limit_violations')}x; longest chunk "
                   f"{board.get('max_chunk_s', 0) * 1e3:.2f} ms"
                   + (f"; first exception: {board['first_exception']}"
                      if board.get("first_exception") else ""))))
    if daemon is not None:
        ok = bool(daemon.get("ok"))
        rows.append(_row(
            "fuzz at the daemon", f"{daemon.get('frames', 0):,} frames",
            lost=f"{daemon.get('accepted_not_intact')} damaged frames accepted (the CRC's share)",
            outcome=PASS if ok else FAIL,
            notes=(f"{daemon.get('frames_per_s', 0):,} frames/s; exceptions "
                   f"{daemon.get('exceptions')}; non-finite estimates "
                   f"{daemon.get('non_finite_estimates')}, controller "
                   f"{daemon.get('non_finite_commands')}; false accepts "
                   f"{daemon.get('accepted_not_intact')} <= bound {daemon.get('crc_bound')}; "
                   f"longest chunk {daemon.get('max_chunk_s', 0) * 1e3:.2f} ms"
                   + (f"; first exception: {daemon['first_exception']}"
                      if daemon.get("first_exception") else ""))))
    if broker is None:
        rows.append(_row("MQTT broker killed and restarted", "-", lost="-",
                         outcome=SKIPPED, notes="mosquitto not available"))
    else:
        margin = 2 * broker.get("down_s", 0) + 5
        ok = (broker.get("missed_down", 1e9) <= broker.get("missed_up", 0) + margin
              and bool(broker.get("telemetry_resumed")) and broker.get("daemon_alive", False)
              and broker.get("dropped_during_outage", 0) > 0)
        rows.append(_row(
            "MQTT broker killed and restarted", f"{broker.get('down_s')} s down",
            lost=(f"{broker.get('dropped_during_outage')} telemetry messages dropped (counted) "
                  "while the broker was down"),
            outcome=PASS if ok else FAIL,
            recovery_s=broker.get("recovery_s"), rms=broker.get("tracking_rms_down_deg"),
            mx=broker.get("tracking_max_down_deg"),
            notes=(f"missed cycles up {broker.get('missed_up')} / down "
                   f"{broker.get('missed_down')} (margin {margin:g}); round trip p50 up "
                   f"{broker.get('rtt_p50_up_us')} us / down {broker.get('rtt_p50_down_us')} us; "
                   f"dropped {broker.get('dropped_during_outage')} while down; reconnects "
                   f"{broker.get('reconnects')}; watchdog holds {broker.get('watchdog_holds')}; "
                   "recovery = restart to first state at a subscriber")))
    if hostile is None:
        rows.append(_row("hostile MQTT commands", "-", lost="-", outcome=SKIPPED,
                         notes="mosquitto not available"))
    else:
        ok = (bool(hostile.get("anonymous_refused")) and bool(hostile.get("bad_password_refused"))
              and hostile.get("hostile_refused") == hostile.get("hostile_sent")
              and hostile.get("valid_accepted") == 1 and bool(hostile.get("target_unchanged")))
        rows.append(_row(
            "hostile MQTT commands", f"{hostile.get('hostile_sent')} commands",
            lost=f"{hostile.get('hostile_refused')}/{hostile.get('hostile_sent')} refused",
            outcome=PASS if ok else FAIL,
            notes=(f"anonymous refused {hostile.get('anonymous_refused')}, wrong password "
                   f"refused {hostile.get('bad_password_refused')}; malformed/oversized/"
                   f"out-of-range/non-finite/duplicate/unknown/retained refused "
                   f"{hostile.get('hostile_refused')}/{hostile.get('hostile_sent')}; valid "
                   f"accepted {hostile.get('valid_accepted')}; target unchanged "
                   f"{hostile.get('target_unchanged')}")))
    return rows


def fuzz_rows(quick: bool) -> list[Row]:
    """The four campaign rows (10^6 fuzz frames each side, 10^5 if `quick`)."""
    frames = QUICK_FRAMES if quick else FULL_FRAMES
    board = run_board_fuzz_subprocess(frames)
    daemon = asyncio.run(run_daemon_fuzz(frames))
    broker_r: dict[str, Any] | None = None
    hostile_r: dict[str, Any] | None = None
    if find_mosquitto() is not None:
        with tempfile.TemporaryDirectory(prefix="aecom-mqtt-") as d:
            tmp = Path(d)
            (tmp / "a").mkdir()
            (tmp / "b").mkdir()
            b1 = Mosquitto(tmp / "a")
            b1.start()
            try:
                span = 3.0 if quick else 5.0
                broker_r = asyncio.run(broker_outage_run(tmp, b1, up_s=span, down_s=span,
                                                         after_s=span))
            finally:
                b1.stop()
            users = {"daemon": "campaign-daemon-pw", "operator": "campaign-operator-pw"}
            b2 = Mosquitto(tmp / "b", users)
            b2.start()
            try:
                hostile_r = asyncio.run(hostile_commands_run(
                    tmp, b2, users["daemon"], operator=("operator", users["operator"])))
            finally:
                b2.stop()
    return rows_from_results(board, daemon, broker_r, hostile_r)


if __name__ == "__main__":
    for r in fuzz_rows(quick="--quick" in sys.argv):
        print(json.dumps(r))
