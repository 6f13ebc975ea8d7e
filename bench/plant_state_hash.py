"""Bit-exactness check for plant speed-ups: a sha256 of the plant's (and the flying base's)
whole state after every step, in 14 scenarios (route and lumped tendon laws; rest, a swing on a
hovering base, the accuracy script, faults and disturbances, 2 ms steps, the flying base with the
arm at rest and swinging, with a push and an offboard set-point). Run it before and after a
change that must not change results and diff the two outputs (on one machine: another BLAS may
round the step's mat-vec differently). Not a benchmark (`make bench` skips it).

    .venv/bin/python bench/plant_state_hash.py > before.txt    # change, run again, diff
    .venv/bin/python bench/plant_state_hash.py --base-impl c   # the compiled flying base: the
                                                               # same hashes as the default (py)
"""

from __future__ import annotations

import argparse
import hashlib
import math
import struct
from collections.abc import Callable
from typing import Any

from sim_board.base_c import IMPLS, make_flying_base
from sim_board.base_motion import BaseMotion, BaseState
from sim_board.flight_controller import Setpoint
from sim_board.flying_base import FlyingBase
from sim_board.plant import ArmPlant
from sim_board.plant_params import PlantParams, load_plant_params
from sim_board.reference import scripted_command

Cmd = Callable[[float], list[float]]


def _floats(h: Any, xs: list[float]) -> None:
    h.update(struct.pack(f"{len(xs)}d", *xs))


def _snap(h: Any, p: ArmPlant, fb: FlyingBase | None = None) -> None:
    """Every piece of state the plant keeps between steps, its sensors and the base's state."""
    h.update(p._z.tobytes())
    for xs in (p._aux, p._tension, p._theta_m, p._omega_m, p._t_arm, [p._time_s], p._f_base_v,
               p._g_b, p._w_b, p._dw_b, p._w_base_v, [x for r in p._base_rot_wv for x in r]):
        _floats(h, list(xs))
    h.update(bytes(p._taut) + str(p._mask).encode() + p._y.tobytes())
    r = p._route
    if r is not None:
        for xs in (r.sp, r.md, r.creep_p, r.creep_s, r.wound_m):
            _floats(h, xs)
        h.update(bytes(r.state + r.dirn))
    reads = (p.read_torque_adc_counts() + p.read_encoder_counts() + p.read_imu_ee_raw()
             + p.read_imu_base_raw())
    h.update(str(reads).encode())
    if fb is not None:
        q = fb.quad
        _floats(h, [*q.q, *q.w_b, *q.dw_b, *q.v_c, *q.a_c, *q.p_c, *q.rotor_w, *q.rotor_cmd,
                    *q.thrust_n, q.mass_kg, *q.c_b, *fb.fc.int_x, *fb.fc.int_r])


def _swing(t: float) -> list[float]:
    s = 1.2 * math.sin(2 * math.pi * 0.25 * t)
    return [s, 0.0, -s, 0.0]


def _rest(t: float) -> list[float]:
    return [0.0] * 4


def _violent(t: float) -> list[float]:
    return [float(x) for x in scripted_command(t % 2.0)]


def run_fixed(params: PlantParams, cmd: Cmd, n: int, base: Callable[[int], BaseState | None],
              faults: bool = False, dt_s: float = 0.001) -> tuple[str, int]:
    """Hash and re-linearisation count of n steps on a given base motion."""
    h = hashlib.sha256()
    p = ArmPlant(params, seed=3)
    for k in range(n):
        if faults:
            if k == 300:
                p.set_disturbance([1.0, -0.5, 0.2], [0.0, 0.01, 0.0], frame="W", duration_s=0.4)
            if k == 900:
                p.set_disturbance([0.0, 2.0, 0.0], body=2, duration_s=0.2)
            if k in (1200, 1500):
                p.stall_motor(1, k == 1200)
            if k == 1700:
                p.set_payload(0.1)
            if k == 2000:
                p.snap_tendon(3)
        p.step(dt_s, cmd(k * dt_s), base(k))
        _snap(h, p)
    return h.hexdigest()[:16], p.n_relinearizations


def run_flying(params: PlantParams, cmd: Cmd, n: int = 3000,
               impl: str = "py") -> tuple[str, int]:
    """The same with the flying base (a push at 0.5-0.9 s, an offboard set-point at 1.2 s)."""
    h = hashlib.sha256()
    p = ArmPlant(params, seed=5)
    fb = make_flying_base(p, impl=impl)
    for k in range(n):
        if k in (500, 900):
            fb.set_push((0.5, -0.3, 0.1) if k == 500 else (0.0, 0.0, 0.0))
        if k == 1200:
            fb.set_offboard(Setpoint((0.3, -0.2, -1.2)))
        p.step(0.001, cmd(k * 0.001), fb.step(0.001, p))
        _snap(h, p, fb)
    return h.hexdigest()[:16], p.n_relinearizations


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base-impl", choices=IMPLS[1:], default="py",
                    help="the flying base's implementation (default: py, the reference)")
    impl = ap.parse_args().base_impl
    params = load_plant_params(payload_kg=0.26, tendon_initial_stretch_m=[0.0015] * 4)
    hover = BaseMotion.hover(seed=1)
    hs = [hover.state(k * 0.01) for k in range(400)]

    def every(m: int) -> Callable[[int], BaseState | None]:
        return lambda k: hs[k // m] if k % m == 0 else None

    for name, pr in (("route", params), ("lumped", params.replace(tendon_route_model=0))):
        runs = {
            "rest": run_fixed(pr, _rest, 1500, lambda k: None),
            "swing+hover": run_fixed(pr, _swing, 3000, every(10)),
            "violent": run_fixed(pr, _violent, 2500, lambda k: None),
            "faults": run_fixed(pr, _swing, 2500, every(10), faults=True),
            "dt2ms": run_fixed(pr, _swing, 1000, every(5), dt_s=0.002),
            "fly-rest": run_flying(pr, _rest, impl=impl),
            "fly-swing": run_flying(pr, _swing, impl=impl),
        }
        for sc, (digest, relin) in runs.items():
            print(f"{name}/{sc:12s} {digest} ({relin} re-linearisations)")


if __name__ == "__main__":
    main()
