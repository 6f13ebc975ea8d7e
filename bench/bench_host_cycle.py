"""Host cycle benchmark: per-cycle compute of the daemon (decode, filters, kinematics,
control, encode), p50 and p99, against the 1 kHz period.

    make bench            (or: .venv/bin/python bench/bench_host_cycle.py)

Telemetry comes from an emulated board run in-process beforehand (the frames, not the board,
are what is timed). The daemon runs a real session over `mem://` with a scripted board
(`host_daemon.urlhandlers.peer`: handshake, parameters, TORQUE), and its session is then handed
the frames one by one as if just read; each cycle writes its setpoint to the link (one
non-blocking `os.write`), so the figure is the compute a cycle costs plus that write, not the
link's latency. Target: the whole host cycle under 10 % of
a 1 kHz period (100 us).
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.trajectory import Hold
from host_daemon.urlhandlers.peer import ScriptedBoard, telemetry
from host_daemon.urlhandlers.protocol_mem import fresh_url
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
    board.feed_rx(enc.encode(m.SetParameters(**{**m.PARAMETER_DEFAULTS,
                                                 "telemetry_rate_hz": 1000})))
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


async def measure(frames: list[bytes]) -> tuple[list[int], Daemon, list[bytes]]:
    """The daemon after a real handshake over `mem://` with a scripted board (in TORQUE),
    then each recorded frame handed to its session as if just read; returns the per-frame
    times (ns), the daemon and the frames it wrote (as the board read them)."""
    url = fresh_url("bench-host-cycle")
    board = ScriptedBoard(url, keep=None).open()
    daemon = Daemon(url, load_config(), logger=_NullLog(), rate_hz=1000, clock="telemetry")
    await daemon.start()
    board.send(telemetry(0, m.Mode.TORQUE))
    assert await daemon.wait_for(lambda: daemon.state.mode == m.Mode.TORQUE, 2.0)
    await daemon.set_run_mode("run")
    daemon.set_target(Hold(math.radians(30), 0.0))
    await asyncio.sleep(0.01)
    first = len(board.frames)
    # lockstep's OrderedInbox defers a frame until the event loop is idle (the board's reader
    # here keeps it busy); the compute is what is timed, so each frame is handled at once
    inbox: Any = daemon._inbox
    inbox.put = lambda handler, *args: handler(*args)
    feed = daemon.session._on_bytes
    samples = []
    for k, f in enumerate(frames):
        t0 = time.perf_counter_ns()
        feed(f)  # decode -> estimation -> cycle -> controller -> encode -> write to the link
        samples.append(time.perf_counter_ns() - t0)
        if k % 64 == 63:
            await asyncio.sleep(0)  # the board reads what was written (outside the timing)
    await asyncio.sleep(0.05)
    sent = board.frames[first:]
    await daemon.stop()
    board.close()
    return samples, daemon, sent


def main() -> None:
    frames = recorded_frames()
    samples, daemon, sent = asyncio.run(measure(frames))
    samples = sorted(samples[200:])
    p50 = samples[len(samples) // 2] / 1000
    p99 = samples[int(len(samples) * 0.99)] / 1000
    if len(sent) < len(frames) - 1:
        raise SystemExit(f"bench_host_cycle: the daemon answered {len(sent)} of {len(frames)} "
                         "frames, so the figure would not be a cycle's")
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
