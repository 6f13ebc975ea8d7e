"""Host cycle benchmark: per-cycle compute of the daemon (decode, filters, kinematics,
control, encode), p50 and p99, against the 1 kHz period.

    make bench            (or: .venv/bin/python bench/bench_host_cycle.py)

Telemetry comes from an emulated board run in-process beforehand (the frames, not the board,
are what is timed); the daemon's own code then processes them one by one with no I/O, so the
figure is the compute a cycle costs, not the link. Target: the whole host cycle under 10 % of
a 1 kHz period (100 us).
"""

from __future__ import annotations

import math
import time
from typing import Any

from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.trajectory import Hold
from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder
from protocol.handshake import own_hello
from sim_board.board import EmulatedBoard

N_FRAMES = 4000


class _NullLog:
    def __getattr__(self, name: str) -> Any:
        return lambda *a, **k: None


def recorded_frames() -> list[bytes]:
    """Telemetry frames at 1 kHz of a board holding a bend (one frame per chunk)."""
    board = EmulatedBoard(seed=1)
    enc = FrameEncoder()
    board.feed_rx(enc.encode(own_hello()))
    board.step(3)
    board.feed_rx(enc.encode(m.SetParameters(
        inner_gain=24576, torque_ceiling=3500, pretension_floor=200, velocity_limit=8000,
        slew_limit=2000, telemetry_rate_hz=1000, watchdog_timeout_ms=100)))
    board.step(2)
    board.feed_rx(enc.encode(m.SetMode(mode=m.Mode.TORQUE)))
    board.take_tx()
    frames = []
    dec = StreamDecoder()
    while len(frames) < N_FRAMES:
        board.step()
        out = board.take_tx()
        for seq, msg in dec.feed(out):
            if isinstance(msg, m.Telemetry):
                frames.append(FrameEncoder(seq).encode(msg))
                board.feed_rx(enc.encode(m.TorqueSetpoint(telemetry_seq=seq,
                                                          tendon_torque=[900, 300, 300, 300])))
    return frames


def main() -> None:
    frames = recorded_frames()
    daemon = Daemon("loop://", load_config(), logger=_NullLog(), rate_hz=1000, clock="telemetry")
    daemon._telemetry_driven = True
    sent: list[bytes] = []

    class _Sink:
        def write(self, data: bytes) -> None:
            sent.append(data)

        def close(self) -> None:
            pass

    daemon.session._transport = _Sink()  # type: ignore[assignment]
    daemon.session.ready = True
    daemon.state.mode = m.Mode.TORQUE
    daemon.run_mode = "run"
    daemon.set_target(Hold(math.radians(30), 0.0))
    feed = daemon.session._on_bytes
    samples = []
    for f in frames:
        t0 = time.perf_counter_ns()
        feed(f)  # decode -> estimation -> cycle -> controller -> encode -> "write"
        samples.append(time.perf_counter_ns() - t0)
    samples = sorted(samples[200:])
    p50 = samples[len(samples) // 2] / 1000
    p99 = samples[int(len(samples) * 0.99)] / 1000
    assert len(sent) >= len(frames) - 1
    est = sorted(daemon.stats.estimate_us)[len(daemon.stats.estimate_us) // 2]
    ctl = sorted(daemon.stats.compute_us)[len(daemon.stats.compute_us) // 2]
    print("== host cycle (python bench/bench_host_cycle.py) ==")
    print(f"whole host cycle per telemetry frame (decode + filters + kinematics + control + "
          f"encode): p50 {p50:.1f} us, p99 {p99:.1f} us = {p50 / 10:.1f} % / {p99 / 10:.1f} % "
          f"of a 1 kHz period (target < 10 %)")
    print(f"  of which estimation (2 filters, config, FK) p50 {est:.1f} us, control + encode "
          f"p50 {ctl:.1f} us")


if __name__ == "__main__":
    main()
