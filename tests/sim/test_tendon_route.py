"""The tendon route model (sim_board/tendon.py): stick-slip hysteresis at the routing, slack
at the distal end while the spool reads tension, creep, spool slip and layering, and the
integrator's convergence with it. Every check has a contrast that would fail it."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from sim_board.base_motion import BaseState, euler_zyx_to_quat
from sim_board.plant import ArmPlant
from sim_board.reference import scripted_command
from sim_board.tendon import SLIP_IN, SLIP_OUT, STICK

from .conftest import make_plant, run

QUIET: dict[str, Any] = {"creep_primary_m_per_n": 0.0, "creep_secondary_strain_rate_per_s": 0.0,
                         "spool_slip_per_n": 0.0, "spool_layer_growth_m_per_rad": 0.0}


def test_friction_depends_on_direction_with_stick_between() -> None:
    kw = {**QUIET, "friction_coefficient": 0.1, "base_routing_wrap_rad": 1.0,
          "tendon_breakaway_n": 0.5, "tendon_initial_stretch_m": [0.003] * 4}
    p = make_plant(**kw)
    route = p._route
    assert route is not None
    rho, f0 = math.exp(0.1), 0.5
    run(p, 0.3, [0.5, 0.0, 0.0, 0.0])  # wind T1 in: it slides toward the spool
    tr = p.truth()
    assert route.state[0] == SLIP_IN
    assert tr.tension_n[0] > tr.arm_tension_n[0]
    assert abs(tr.tension_n[0] - (rho * tr.arm_tension_n[0] + f0)) < 0.3
    # reverse: the motor slows, turns, and pays out; the tendon first sticks at the routing
    states, spool, arm = [], [], []
    for _ in range(300):
        p.step(0.001, [-0.3, 0.0, 0.0, 0.0])
        tr = p.truth()
        states.append(route.state[0])
        spool.append(float(tr.tension_n[0]))
        arm.append(float(tr.arm_tension_n[0]))
    stick = [k for k, st in enumerate(states) if st == STICK]
    assert stick, states
    a, b = stick[0], stick[-1]
    assert states[:a] == [SLIP_IN] * a and set(states[b + 1:]) == {SLIP_OUT}
    assert b - a > 5  # the stick zone is crossed, not skipped
    assert spool[a] - spool[b] > 2 * f0  # the spool side unloads ...
    assert abs(arm[b] - arm[a]) < 0.1 * (spool[a] - spool[b])  # ... the arm side barely
    tr = p.truth()  # paying out: it slides toward the tip
    assert tr.arm_tension_n[0] > tr.tension_n[0]
    assert abs(tr.arm_tension_n[0] - (rho * tr.tension_n[0] + f0)) < 0.3


def test_distal_end_goes_slack_while_the_spool_reads_tension() -> None:
    push = (4.0, 0.0, 0.0)  # the tip toward +x_B: T1's path shortens

    def pushed(**kw: Any) -> tuple[float, float, bool, int]:
        p = make_plant(**QUIET, tendon_initial_stretch_m=[0.0005] * 4, **kw)
        p.set_disturbance(force_n=push, frame="B")
        run(p, 0.6)
        tr = p.truth()
        counts = int(p.read_torque_adc()[0])
        return float(tr.tension_n[0]), float(tr.arm_tension_n[0]), bool(tr.slack[0]), counts

    t_spool, t_arm, slack, counts = pushed(tendon_breakaway_n=1.0)
    assert t_arm == 0.0 and slack
    assert 0.9 < t_spool <= 1.0 + 1e-9  # held by the breakaway friction at the routing
    assert counts > 200 + 30  # the torque sensor reads ~5 mN*m: the host sees tension
    # contrast: the lumped law cannot do it (slack at the tip means slack at the spool)
    t_spool0, _, slack0, _ = pushed(tendon_route_model=0)
    assert t_spool0 == 0.0 and slack0


def test_secondary_creep_is_unbounded_and_primary_saturates() -> None:
    base = {**QUIET, "tendon_initial_stretch_m": [0.003] * 4}
    p = make_plant(**{**base, "creep_secondary_strain_rate_per_s": 2e-4})
    run(p, 1.0)
    c1 = p.truth().creep_m.copy()
    t1 = p.truth().arm_tension_n.copy()
    run(p, 1.0)
    c2 = p.truth().creep_m
    assert (c1 > 1e-5).all()
    assert ((c2 - c1) > 0.5 * c1).all()  # still growing at nearly its first-second rate
    tr = p.truth()
    assert (tr.arm_tension_n < t1).all()  # the held tendons relax in the arm ...
    assert (tr.tension_n > tr.arm_tension_n).all()  # ... before the spool side slips
    q = make_plant(**{**base, "creep_primary_m_per_n": 2e-5, "creep_primary_time_s": 0.1})
    run(q, 1.5)
    tr = q.truth()
    np.testing.assert_allclose(tr.creep_m, 2e-5 * tr.arm_tension_n, rtol=0.05)
    assert (make_plant(**base).truth().creep_m == 0.0).all()


def test_spool_slip_accumulates_and_layering_is_exact() -> None:
    def cycled(**kw: Any) -> list[float]:
        p = make_plant(**{**QUIET, "tendon_initial_stretch_m": [0.003] * 4, **kw})
        drift = []
        for _ in range(4):
            run(p, 0.2, [1.0, 1.0, 1.0, 1.0])
            run(p, 0.2, [-1.0, -1.0, -1.0, -1.0])
            tr = p.truth()
            drift.append(float(tr.wound_length_m[0] - p.params.pulley_radius_m
                               * tr.motor_angle_rad[0]))
        return drift

    slip = cycled(spool_slip_per_n=5e-4)
    assert all(b < a for a, b in itertools.pairwise(slip))  # grows every cycle
    assert slip[-1] < -2e-5
    assert max(abs(x) for x in cycled()) < 1e-12  # no slip, no layering: exact
    p = make_plant(**{**QUIET, "spool_layer_growth_m_per_rad": 1e-5})
    run(p, 0.5, [2.0, 0.0, 0.0, 0.0])
    tr = p.truth()
    th = tr.motor_angle_rad[0]
    assert abs(tr.wound_length_m[0] - (0.005 * th + 0.5e-5 * th * th)) < 1e-12


def test_route_model_converges_with_the_step() -> None:
    base = BaseState(quat_wv_wxyz=euler_zyx_to_quat(0.0, 0.5, 0.0))

    def q_series(max_substep_s: float) -> np.ndarray:
        p = ArmPlant(make_plant(payload_kg=0.26, tendon_initial_stretch_m=[0.0015] * 4,
                                max_substep_s=max_substep_s).params, seed=0)
        out = []
        for k in range(1000):
            p.step(0.001, scripted_command(k * 0.001), base)
            out.append(p.truth().joint_angles_rad if k % 50 == 0 else None)
        return np.array([x for x in out if x is not None])

    fine, coarse = q_series(2e-4), q_series(1e-3)
    assert np.abs(fine).max() > 0.1
    assert np.abs(coarse - fine).max() < 2e-3
