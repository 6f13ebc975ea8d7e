"""Benchmark of the plant physics: cost per 1 ms tick and integrator accuracy.

Run:  .venv/bin/python bench/bench_plant.py            (cost + 2 s accuracy check, ~40 s)
      .venv/bin/python bench/bench_plant.py --quick    (cost + 1 s check at a coarser reference)

Cost: mean wall time of ``step(0.001)`` plus one read of every sensor (torque ADC,
encoders, both IMUs) per tick, in three scenarios. The emulated board must run at
a real-time factor >= 20 at 1 kHz, i.e. <= 50 us per tick for firmware + protocol
+ plant; the script prints what the plant leaves for the rest.

Accuracy: the plant at 1 ms against ``sim_board.reference.ReferenceArm`` (same model,
no linearisation, exact geometry every evaluation, RK4 at a fine step) on a scripted
motion with a 0.26 kg payload and the base pitched 0.5 rad, with the lumped tendon law the
reference integrates (``tendon_route_model = 0``). The step cost is printed for the default
route model (sim_board/tendon.py) and, in the same run, for the lumped law it replaced.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim_board.base_motion import BaseMotion
from sim_board.plant import ArmPlant
from sim_board.plant_params import load_plant_params
from sim_board.reference import accuracy_check, scripted_command

TICK_S = 0.001
BUDGET_US = 1e6 * TICK_S / 20.0  # real-time factor 20


def _cost(name: str, plant: ArmPlant, cmd_fn, base_fn, n: int, reads: str) -> float:  # type: ignore[no-untyped-def]
    """Mean us per tick; reads = "" (none), "np" (array API) or "list" (list API, as the HAL)."""
    cmds = [cmd_fn(k * TICK_S) for k in range(n)]
    bases = [base_fn(k) for k in range(n)]
    t0 = time.perf_counter()
    if reads == "np":
        for k in range(n):
            plant.step(TICK_S, cmds[k], bases[k])
            plant.read_torque_adc()
            plant.read_encoders()
            plant.read_imu_ee()
            plant.read_imu_base()
    elif reads == "list":
        for k in range(n):
            plant.step(TICK_S, cmds[k], bases[k])
            plant.read_torque_adc_counts()
            plant.read_encoder_counts()
            plant.read_imu_ee_raw()
            plant.read_imu_base_raw()
    else:
        for k in range(n):
            plant.step(TICK_S, cmds[k], bases[k])
    return (time.perf_counter() - t0) / n * 1e6


def bench_cost(n: int) -> None:
    params = load_plant_params(payload_kg=0.26, tendon_initial_stretch_m=[0.0015] * 4)
    lumped = params.replace(tendon_route_model=0)  # the first plant's tendon law, same run
    hover = BaseMotion.hover(seed=1)
    hover_states = [hover.state(k * 0.01) for k in range(n // 10 + 2)]

    def rest_cmd(t: float) -> list[float]:
        return [0.0, 0.0, 0.0, 0.0]

    def swing_cmd(t: float) -> list[float]:  # ~0.5 rad/s EE swing, the paper's Sec. V-C speed
        s = 1.2 * math.sin(2 * math.pi * 0.25 * t)
        return [s, 0.0, -s, 0.0]

    def violent_cmd(t: float) -> list[float]:
        return scripted_command(t % 2.0).tolist()

    scenarios = [
        ("rest, level, no base update", rest_cmd, lambda k: None),
        ("swing 0.5 rad/s + hover sway (base every 10 ms)", swing_cmd,
         lambda k: hover_states[k // 10] if k % 10 == 0 else None),
        ("accuracy script (fast, payload swinging)", violent_cmd, lambda k: None),
    ]
    print(f"cost per 1 ms tick (mean over {n} ticks; budget for RTF 20: {BUDGET_US:.0f} us/tick)")
    print("  (best of 3 runs: the VM is shared, slower runs are other load)")
    for name, cmd_fn, base_fn in scenarios:
        plant = ArmPlant(params, seed=0)
        _cost(name, plant, cmd_fn, base_fn, 200, "np")  # warm-up
        step_runs, total_runs, list_runs, lumped_runs = [], [], [], []
        for _ in range(3):
            plant = ArmPlant(lumped, seed=0)
            lumped_runs.append(_cost(name, plant, cmd_fn, base_fn, n, ""))
            plant = ArmPlant(params, seed=0)
            step_runs.append(_cost(name, plant, cmd_fn, base_fn, n, ""))
            relin = plant.n_relinearizations
            plant = ArmPlant(params, seed=0)
            total_runs.append(_cost(name, plant, cmd_fn, base_fn, n, "np"))
            plant = ArmPlant(params, seed=0)
            list_runs.append(_cost(name, plant, cmd_fn, base_fn, n, "list"))
        step_us, total_us, list_us = min(step_runs), min(total_runs), min(list_runs)
        print(f"  {name}:")
        rate = relin / (n * TICK_S)
        rtf = 1e6 * TICK_S / total_us
        print(f"    step only        {step_us:6.1f} us   ({rate:5.1f} re-linearisations/s)"
              f"   [lumped tendon law, before the route model: {min(lumped_runs):6.1f} us]")
        print(f"    step + 4 reads   {total_us:6.1f} us   -> plant-only RTF {rtf:5.0f},"
              f" leaves {BUDGET_US - total_us:5.1f} us/tick for firmware + protocol")
        print(f"    step + 4 list reads (read_*_counts / read_imu_*_raw) {list_us:6.1f} us")
    plant = ArmPlant(params, seed=0)
    reads = [("read_torque_adc", plant.read_torque_adc), ("read_encoders", plant.read_encoders),
             ("read_imu_ee", plant.read_imu_ee), ("read_imu_base", plant.read_imu_base)]
    parts = []
    for label, fn in reads:
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(n // 4):
                fn()
            best = min(best, (time.perf_counter() - t0) / (n // 4) * 1e6)
        parts.append(f"{label} {best:.1f} us")
    print("  reads: " + ", ".join(parts))
    t0 = time.perf_counter()
    for _ in range(200):
        plant._relinearize()
    print(f"  one re-linearisation: {(time.perf_counter() - t0) / 200 * 1e6:.0f} us;"
          f" truth(): ", end="")
    t0 = time.perf_counter()
    for _ in range(200):
        plant.truth()
    print(f"{(time.perf_counter() - t0) / 200 * 1e6:.0f} us (not meant for every tick)")


def bench_flying_base(n: int, rounds: int = 5) -> None:
    """Issue 15 item 5: the plant step with and without the flying base side by side (same
    run, the two interleaved, best of `rounds`), the base's parts, and the board alone
    (firmware + plant, no host) in lockstep, fixed vs flying. CPU time of this process
    (time.process_time), so other load on a shared machine inflates it less than wall time;
    the best of interleaved rounds keeps the pair comparable."""
    from sim_board.base_c import BaseCUnavailable, make_flying_base
    from sim_board.board import EmulatedBoard

    params = load_plant_params(payload_kg=0.26, tendon_initial_stretch_m=[0.0015] * 4)

    def swing_cmd(t: float) -> list[float]:
        s = 1.2 * math.sin(2 * math.pi * 0.25 * t)
        return [s, 0.0, -s, 0.0]

    try:
        make_flying_base(ArmPlant(params, seed=0), impl="c")
        impls = ["py", "c"]
    except BaseCUnavailable as e:
        print(f"\n(the compiled flying base is not measured: {e})")
        impls = ["py"]

    def run(cmd_fn, impl: str | None) -> float:  # type: ignore[no-untyped-def]
        plant = ArmPlant(params, seed=0)
        fb = make_flying_base(plant, impl=impl) if impl else None
        cmds = [cmd_fn(k * TICK_S) for k in range(n)]
        t0 = time.process_time()
        if fb is None:
            for k in range(n):
                plant.step(TICK_S, cmds[k])
        else:
            for k in range(n):
                plant.step(TICK_S, cmds[k], fb.step(TICK_S, plant))
        return (time.process_time() - t0) / n * 1e6

    def best_us(fn, reps: int) -> float:  # type: ignore[no-untyped-def]
        best = math.inf
        for _ in range(rounds):
            t0 = time.process_time()
            for _ in range(reps):
                fn()
            best = min(best, (time.process_time() - t0) / reps * 1e6)
        return best

    print(f"\nflying base (issue 15; budget: the base adds <= 10 us per plant step), mean over "
          f"{n} ticks, best of {rounds} interleaved rounds")
    print("  (the base's implementations, --base-impl: py the Python reference, c compiled, "
          "the same bits)")
    print(f"  {'plant step':35s} {'base':>4s} {'fixed base':>11s} {'flying base':>12s} "
          f"{'the base adds':>14s}")
    for label, cmd_fn in (("arm at rest, hover", lambda t: [0.0] * 4),
                          ("arm swinging 0.5 rad/s, hover", swing_cmd)):
        fixed = math.inf
        fly = dict.fromkeys(impls, math.inf)
        for _ in range(rounds):  # fixed, py, c, fixed, py, c, ...
            fixed = min(fixed, run(cmd_fn, None))
            for impl in impls:
                fly[impl] = min(fly[impl], run(cmd_fn, impl))
        for impl in impls:
            print(f"    {label:33s} {impl:>4s} {fixed:8.1f} us {fly[impl]:9.1f} us "
                  f"{fly[impl] - fixed:11.1f} us")
    # the parts, per call and per plant step (at their rates)
    plant = ArmPlant(params, seed=0)
    fb = make_flying_base(plant, impl="py")
    for k in range(500):
        plant.step(TICK_S, swing_cmd(k * TICK_S), fb.step(TICK_S, plant))
    q, sp, state = fb.quad, fb.setpoint(), fb.quad.base_state()
    fc_every = round(1.0 / (fb.cfg.fc.rate_hz * TICK_S))
    feed_every = round(fb.cfg.uav.base_feed_period_s / TICK_S)
    arm_every = round(fb.cfg.uav.arm_update_period_s / TICK_S)

    def arm_full() -> None:
        fb._arm_key = None
        fb._update_arm(plant)

    parts = [("rigid body (Quadrotor.step)", best_us(lambda: q.step(TICK_S), 2000), 1),
             ("flight controller (eq. 14-16)", best_us(lambda: fb.fc.update(sp, 0.004), 1000),
              fc_every),
             ("BaseState for the arm", best_us(q.base_state, 1000), feed_every),
             ("the plant takes the BaseState", best_us(lambda: plant._apply_base(state), 1000),
              feed_every),
             ("arm mass distribution (moving)", best_us(arm_full, 500), arm_every)]
    print("  its parts in the Python reference (per call, then per plant step at their "
          "rates):")
    for label, us, every in parts:
        print(f"    {label:32s} {us:6.2f} us / {every} -> {us / every:5.2f} us")
    kinds: list[str | None] = [None, *impls]
    board_best = dict.fromkeys(kinds, math.inf)
    for _ in range(rounds):
        for kind in kinds:
            board = EmulatedBoard(params, lockstep=True)
            if kind:
                board.fly(impl=kind)
            t0 = time.process_time()
            board.step(n)
            board_best[kind] = min(board_best[kind], time.process_time() - t0)
    for kind, best in board_best.items():
        what = f"flying base, {kind}" if kind else "fixed base"
        print(f"  board alone in lockstep ({what}, firmware idle): "
              f"{best / n * 1e6:6.1f} us/tick -> RTF {n * TICK_S / best:5.1f}")


def bench_accuracy(duration_s: float, ref_step_s: float) -> None:
    # the reference integrates the lumped tendon law (tendon_route_model = 0)
    params = load_plant_params(payload_kg=0.26, tendon_initial_stretch_m=[0.0015] * 4,
                               tendon_route_model=0)
    print(f"\naccuracy: plant @ 1 ms vs RK4 reference @ {ref_step_s * 1e6:.0f} us,"
          f" {duration_s:.1f} s scripted motion, 0.26 kg, base pitched 0.5 rad")
    for label, over in [("defaults (theta 0.5, re-linearise at 0.02 rad)", {}),
                        ("re-linearise at 0.005 rad", {"relinearize_threshold_rad": 0.005}),
                        ("backward Euler (theta 1)", {"integrator_theta": 1.0})]:
        t0 = time.perf_counter()
        res = accuracy_check(params.replace(**over), duration_s=duration_s, ref_step_s=ref_step_s)
        print(f"  {label}:")
        print(f"    max joint-angle error {res['max_joint_angle_error_rad']:.2e} rad"
              f" (max |q| {res['max_joint_angle_rad']:.2f} rad),"
              f" max tension error {res['max_tension_error_n']:.3f} N"
              f" (rms {res['rms_tension_error_n']:.3f} N, max T {res['max_tension_n']:.1f} N),"
              f" {res['n_relinearizations']:.0f} re-linearisations"
              f"  [{time.perf_counter() - t0:.0f} s]")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs, coarser reference")
    ap.add_argument("--no-accuracy", action="store_true")
    args = ap.parse_args()
    np.seterr(all="raise")
    bench_cost(5000 if args.quick else 20000)
    bench_flying_base(3000 if args.quick else 10000)
    if not args.no_accuracy:
        if args.quick:
            bench_accuracy(1.0, 2e-4)
        else:
            bench_accuracy(2.0, 1e-4)


if __name__ == "__main__":
    main()
