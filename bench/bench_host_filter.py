"""Host estimation benchmark: our eq. 5-8 filter beside ahrs.filters.Mahony, per update.

    .venv/bin/python bench/bench_host_filter.py              # timing (~10 s)
    .venv/bin/python bench/bench_host_filter.py --accuracy   # + configuration errors (~1 min)

Both filters run on the same random data in this process, taking turns (interleaved),
and the best of REPEATS rounds is reported (the round least disturbed by the machine).
Also timed: one host estimation cycle without the filters (config_from_attitudes +
the no-twist yaw alignment + eq. 12 FK + eq. 17-19 config error + eq. 20 mapping) and
a full ConfigEstimator.update_raw (two filters + configuration). Figures only, no
assertions: the ratio target is >= 30x.

``--accuracy`` runs the emulated arm (``sim_board.plant.ArmPlant``, 0.26 kg payload,
seed 1) through static bends and prints, per configuration method, the error of
(theta, phi) against the simulator's ground truth after 10 s and the worst error from
10 s to the end (the numbers quoted in docs/estimation.md).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from ahrs.filters import Mahony

from host_daemon import kinematics as kin
from host_daemon.estimation import ConfigEstimator, MahonyFilter

N = 20_000
N_AHRS = 2_000
REPEATS = 5


def main() -> None:
    rng = np.random.default_rng(0)
    gyr = rng.normal(0.0, 0.5, size=(N, 3))
    acc = rng.normal(0.0, 1.0, size=(N, 3)) + np.array([0.0, 0.0, 9.81])
    gyr_l, acc_l = gyr.tolist(), acc.tolist()
    gyr_a, acc_a = list(gyr[:N_AHRS]), list(acc[:N_AHRS])
    dt = 1e-3

    def ours() -> float:
        f = MahonyFilter(1.0, 0.3)
        upd = f.update_imu
        t0 = time.perf_counter()
        for g, a in zip(gyr_l, acc_l, strict=True):
            upd(g, a, dt)
        return (time.perf_counter() - t0) / N

    def ahrs() -> float:
        f = Mahony(frequency=1000.0, k_P=1.0, k_I=0.3)
        q = np.array([1.0, 0.0, 0.0, 0.0])
        t0 = time.perf_counter()
        for g, a in zip(gyr_a, acc_a, strict=True):
            q = f.updateIMU(q, g, a)
        return (time.perf_counter() - t0) / N_AHRS

    qb = (0.999, 0.02, -0.03, 0.01)
    qb = tuple(c / float(np.linalg.norm(qb)) for c in qb)
    qe = tuple(kin.quat_mul(qb, (0.0, 0.95, 0.3, 0.05)))

    def cycle() -> float:
        n = N // 4
        t0 = time.perf_counter()
        for _ in range(n):
            psi, _sens = kin.no_twist_yaw(qb, qe)
            q2 = kin.quat_mul(kin.quat_about_z(0.001 * psi), qe)
            th, ph = kin.config_from_attitudes(qb, q2)
            kin.forward_kinematics(th, ph, 0.4)
            ex, ey = kin.config_error(th, ph, 0.5, 0.3)
            kin.error_to_tendons(ex, ey)
        return (time.perf_counter() - t0) / n

    def cycle_plain() -> float:
        n = N // 4
        t0 = time.perf_counter()
        for _ in range(n):
            th, ph = kin.config_from_attitudes(qb, qe)
            kin.forward_kinematics(th, ph, 0.4)
            kin.config_error(th, ph, 0.5, 0.3)
        return (time.perf_counter() - t0) / n

    # a slightly noisy, static bent arm (counts): EE tilted ~28 deg, base level
    still = np.array([[10, -5, 3], [2000, 1900, 7000], [-4, 6, 2], [0, 0, 8192]])
    raw = (still[None] + rng.integers(-20, 21, size=(N // 4, 4, 3))).tolist()

    def estimator() -> float:
        e = ConfigEstimator(1.0, 0.3)
        t0 = time.perf_counter()
        for ge, ae, gb, ab in raw:
            e.update_raw(ge, ae, gb, ab, dt)
        return (time.perf_counter() - t0) / len(raw)

    fns = {"ours": ours, "ahrs": ahrs, "cycle": cycle, "cycle_plain": cycle_plain,
           "estimator": estimator}
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(REPEATS):
        for name, fn in fns.items():
            best[name] = min(best[name], fn())
    us = {k: v * 1e6 for k, v in best.items()}
    print(f"MahonyFilter.update_imu (ours)      : {us['ours']:8.2f} us / update")
    print(f"ahrs.filters.Mahony.updateIMU       : {us['ahrs']:8.2f} us / update")
    ratio = us["ahrs"] / us["ours"]
    print(f"speed-up (ahrs / ours)              : {ratio:8.1f} x   (target >= 30)")
    print(f"config_from_attitudes + FK + error  : {us['cycle_plain']:8.2f} us / cycle")
    print(f"  + no-twist yaw alignment, eq. 20  : {us['cycle']:8.2f} us / cycle")
    print(f"ConfigEstimator.update_raw (2 filters + no-twist config): {us['estimator']:.2f} us")
    print(f"  at 1 kHz telemetry: {us['estimator'] / 10:.2f} % of one core")


def accuracy() -> None:
    """Configuration error of each method against the simulator's truth (static bends)."""
    from sim_board.base_motion import BaseMotion
    from sim_board.plant import ArmPlant, load_plant_params

    scenarios = [
        ("T1 bend (phi 0), level", [3.0, 0.0, -3.0, 0.0], None),
        ("diagonal T1+T2, level", [3.0, 3.0, -3.0, -3.0], None),
        ("large diagonal, level", [5.0, 5.0, -5.0, -5.0], None),
        ("diagonal, hover sway", [3.0, 3.0, -3.0, -3.0], BaseMotion.hover(seed=2)),
        ("T2 bend, base pitched 0.5 rad", [0.0, 3.0, 0.0, -3.0],
         BaseMotion.scripted([0.0, 2.0], [(0.0, 0.0, 0.0), (0.0, 0.5, 0.0)])),
    ]
    hold_s, dt = 40.0, 1e-3
    methods = ["no_twist", "no_twist(cardan=None)", "attitudes", "tilts", "memoryless"]
    print(f"\nconfiguration error vs ground truth, 0.26 kg, hold {hold_s:.0f} s "
          "(deg: theta, phi at 10 s | worst |.| over 10 s..end)")
    for title, cmd, motion in scenarios:
        plant = ArmPlant(load_plant_params(payload_kg=0.26, tendon_initial_stretch_m=[0.0015] * 4),
                         seed=1)
        ests = {
            "no_twist": ConfigEstimator(1.0, 0.3),
            "no_twist(cardan=None)": ConfigEstimator(1.0, 0.3, cardan_segments=None),
            "attitudes": ConfigEstimator(1.0, 0.3, method="attitudes"),
            "tilts": ConfigEstimator(1.0, 0.3, method="tilts"),
        }
        at10: dict[str, tuple[float, float]] = {}
        worst = dict.fromkeys(methods, (0.0, 0.0))
        n = round((0.6 + hold_s) / dt)
        for i in range(n):
            t = i * dt
            plant.step(dt, cmd if t < 0.6 else [0.0] * 4,
                       None if motion is None else motion.state(t))
            ae, ge = plant.read_imu_ee()
            ab, gb = plant.read_imu_base()
            ae_l, ge_l, ab_l, gb_l = ae.tolist(), ge.tolist(), ab.tolist(), gb.tolist()
            for e in ests.values():
                e.update_raw(ge_l, ae_l, gb_l, ab_l, dt)
            if (i + 1) % 250 or t < 10.0:
                continue
            tr = plant.truth()
            res = {k: (e.theta, e.phi) for k, e in ests.items()}
            att = ests["attitudes"]
            res["memoryless"] = kin.config_from_attitudes_no_twist(att.base.q, att.ee.q,
                                                                   cardan_segments=5)
            for k, (th, ph) in res.items():
                err = (math.degrees(th - tr.theta_rad),
                       math.degrees(math.remainder(ph - tr.phi_rad, 2 * math.pi)))
                if k not in at10:
                    at10[k] = err
                w = worst[k]
                worst[k] = (max(w[0], abs(err[0])), max(w[1], abs(err[1])))
        tr = plant.truth()
        print(f"- {title}: true theta {math.degrees(tr.theta_rad):.1f}, "
              f"phi {math.degrees(tr.phi_rad):.1f}")
        for k in methods:
            a, w = at10[k], worst[k]
            print(f"    {k:22s} {a[0]:+6.2f} {a[1]:+6.2f} | {w[0]:5.2f} {w[1]:6.2f}")


if __name__ == "__main__":
    main()
    if "--accuracy" in sys.argv[1:]:
        accuracy()
