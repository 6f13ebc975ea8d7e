"""Emulated-board benchmark: firmware tick cost and the simulator's real-time factor.

    make bench            (or: .venv/bin/python bench/bench_board.py)

Measured in this run: the firmware tick alone (against the plant's sensors), the plant step
alone, and a lockstep run of the whole board (firmware + plant + protocol) at the default
rates (1 kHz tick, 250 Hz telemetry) with a host answering every telemetry frame in-process,
as the lockstep clock lets it. The real-time factor counts the board's work (firmware, plant,
its UART queues), as in a run where the daemon is another process; the figure with the
scripted host's work included is printed beside it, in wall time (as always) and in CPU time of
this process (the same run; on a shared machine other load inflates it less). Target: real-time
factor >= 20 (docs/simulator.md, "The integrator": the whole board at 1 kHz).
"""

from __future__ import annotations

import statistics
import time

from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder
from protocol.handshake import own_hello
from sim_board.board import EmulatedBoard
from sim_board.plant_params import PlantParams, load_plant_params

SIM_SECONDS = 5.0


def session(board: EmulatedBoard, enc: FrameEncoder) -> None:
    board.feed_rx(enc.encode(own_hello()))
    board.step(3)
    board.feed_rx(enc.encode(m.SetMode(mode=m.Mode.TORQUE)))
    board.step(1)
    board.take_tx()


def plant_step_us(params: PlantParams | None, n: int = 3000) -> float:
    """Median plant step (1 ms) with the board's plant, after a session is up."""
    board = EmulatedBoard(params, seed=1, lockstep=True)
    session(board, FrameEncoder())
    plant = board.plant
    samples = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        plant.step(board.dt_s, [0.2, 0.0, -0.2, 0.0])
        samples.append(time.perf_counter_ns() - t0)
    return statistics.median(samples) / 1000


def lockstep_run(params: PlantParams | None) -> tuple[float, float, int, float]:
    """Board work (s), wall time with the scripted host (s), ticks, and the CPU time of the
    whole loop with the scripted host (s, process_time: what other load on a shared machine
    inflates least) of a lockstep run."""
    board = EmulatedBoard(params, seed=1, lockstep=True)
    enc, dec = FrameEncoder(), StreamDecoder()
    session(board, enc)
    ticks = round(SIM_SECONDS * board.tick_rate_hz)
    board_ns = 0
    c0 = time.process_time()
    t0 = time.perf_counter()
    for _ in range(ticks):
        t1 = time.perf_counter_ns()
        board.step()
        out = board.take_tx()
        board_ns += time.perf_counter_ns() - t1
        # the host's side (in the daemon's process in a real run): not the board's cost
        for seq, msg in dec.feed(out):
            if isinstance(msg, m.Telemetry):
                reply = enc.encode(m.TorqueSetpoint(telemetry_seq=seq,
                                                    tendon_torque=[900, 300, 300, 300]))
                t1 = time.perf_counter_ns()
                board.feed_rx(reply)
                board_ns += time.perf_counter_ns() - t1
    wall = time.perf_counter() - t0
    return board_ns * 1e-9, wall, ticks, time.process_time() - c0


def main() -> None:
    board = EmulatedBoard(seed=1, lockstep=True)
    enc = FrameEncoder()
    session(board, enc)
    fw = board.firmware

    n = 3000
    samples = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        fw.tick()
        samples.append(time.perf_counter_ns() - t0)
        board.take_tx()
    tick_us = statistics.median(samples) / 1000
    tick_p99 = sorted(samples)[int(n * 0.99)] / 1000

    lumped = load_plant_params(tendon_route_model=0)  # the first plant's tendon law
    plant_us, plant_lumped_us = plant_step_us(None), plant_step_us(lumped)
    board_s, wall, ticks, cpu = lockstep_run(None)
    board_lumped_s, _, _, _ = lockstep_run(lumped)
    rtf = SIM_SECONDS / board_s

    print("== emulated board (python bench/bench_board.py) ==")
    print(f"firmware tick (median, p99):           {tick_us:7.1f} us, {tick_p99:7.1f} us "
          f"(budget at 1 kHz: 1000 us)")
    print(f"plant step at dt = 1 ms (median):      {plant_us:7.1f} us "
          f"(lumped tendon law, before the route model: {plant_lumped_us:.1f} us)")
    print(f"lockstep board, {SIM_SECONDS:.0f} s simulated:       {board_s * 1e3:7.0f} ms of board "
          f"work, real-time factor {rtf:.1f} (target >= 20), {board_s / ticks * 1e6:.1f} us "
          f"per tick (lumped tendon law: real-time factor {SIM_SECONDS / board_lumped_s:.1f})")
    print(f"  with the scripted host in the same process: {wall * 1e3:.0f} ms wall, "
          f"real-time factor {SIM_SECONDS / wall:.1f}; in CPU time (process_time) "
          f"{cpu * 1e3:.0f} ms, real-time factor {SIM_SECONDS / cpu:.1f}")


if __name__ == "__main__":
    main()
