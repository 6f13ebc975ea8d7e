"""Eq. 14-16 with integral and the arm feed-forward: the bounds of docs/simulator.md
("Tracking bounds"), stated there before these tests were written."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest

from sim_board.flight_controller import FlightPath, Setpoint
from tests.aerial.helpers import arm_at, flying, tilt_rad

H = 0.001
FC_EVERY = 4  # 250 Hz


def fly(setpoint: Callable[[float], Setpoint], t_end_s: float, *,
        arm_theta: Callable[[float], float] | None = None, payload_kg: float = 0.26,
        **fc: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, V positions (NED) and tilts of a flight."""
    quad, ctl = flying(payload_kg, **fc)
    n = round(t_end_s / H)
    pos = np.zeros((n, 3))
    tilt = np.zeros(n)
    for k in range(n):
        t = k * H
        if arm_theta is not None and k % 10 == 0:
            arm = arm_at(arm_theta(t), payload_kg)
            quad.set_arm(arm)
            ctl.arm = arm
        if k % FC_EVERY == 0:
            ctl.update(setpoint(t), FC_EVERY * H)
        quad.step(H)
        pos[k] = quad.position_v_ned()
        tilt[k] = tilt_rad(quad)
    return np.arange(n) * H, pos, tilt


HOME = (0.0, 0.0, -1.0)


def test_hover() -> None:
    t, pos, tilt = fly(lambda t: Setpoint(HOME), 4.0)
    after = t >= 2.0
    assert np.abs(pos[after] - HOME).max() <= 0.005
    assert math.degrees(tilt[after].max()) <= 0.5


def test_step() -> None:
    t, pos, tilt = fly(lambda t: Setpoint((0.5 if t >= 1.0 else 0.0, 0.0, -1.0)), 7.0)
    x = pos[:, 0]
    t90 = t[np.argmax(x >= 0.45)] - 1.0
    assert 0.0 < t90 <= 2.0
    assert x.max() - 0.5 <= 0.15 * 0.5
    assert np.abs(x[t >= 5.0] - 0.5).max() <= 0.02
    assert math.degrees(tilt.max()) <= 20.0


def test_circle_path() -> None:
    r, w = 0.5, 2 * math.pi / 10.0

    def circle(t: float) -> Setpoint:
        s, c = math.sin(w * t), math.cos(w * t)
        return Setpoint((r * s, r * (1 - c), -1.0), (r * w * c, r * w * s, 0.0),
                        (-r * w * w * s, r * w * w * c, 0.0))

    t, pos, _ = fly(circle, 20.0)
    ref = np.array([circle(x).pos_ned_m for x in t])
    e = np.linalg.norm(pos - ref, axis=1)[t >= 5.0]
    assert float(np.sqrt((e ** 2).mean())) <= 0.01
    assert float(e.max()) <= 0.02


def test_flight_path_file_is_followed(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # ENU path: 1 m up to 1.5 m, then 0.6 m east over 6 s
    f = tmp_path / "p.csv"
    f.write_text("t_s,x_m,y_m,z_m\n0,0,0,1\n2,0,0,1.5\n8,0.6,0,1.5\n")
    path = FlightPath.load(f)
    _, pos, _ = fly(path.setpoint, 12.0)
    # NED: east is y, up is -z
    assert abs(pos[-1][1] - 0.6) <= 0.01 and abs(pos[-1][2] + 1.5) <= 0.01


def _swing(t: float) -> float:
    return min(math.pi / 2, max(0.0, 0.52 * (t - 1.0)))


def test_arm_swing_tilts_the_base_and_feedforward_cuts_it() -> None:
    _, pos_off, tilt_off = fly(lambda t: Setpoint(HOME), 8.0, arm_theta=_swing,
                               arm_feedforward=0.0)
    _, pos_on, tilt_on = fly(lambda t: Setpoint(HOME), 8.0, arm_theta=_swing,
                             arm_feedforward=1.0)
    peak_off, peak_on = math.degrees(tilt_off.max()), math.degrees(tilt_on.max())
    assert peak_off >= 0.3  # the arm's moment moves the base
    assert peak_off / peak_on >= 2.0  # the feed-forward's stated factor
    assert np.abs(pos_off - HOME).max() <= 0.05 and np.abs(pos_on - HOME).max() <= 0.05


def _standing_error(**fc: object) -> tuple[float, float]:
    """|e_R| and |e_x| after 6 s of hover with the arm at 90 deg / 260 g."""
    quad, ctl = flying(0.26, theta_rad=math.pi / 2, **fc)  # type: ignore[arg-type]
    for k in range(6000):
        if k % FC_EVERY == 0:
            ctl.update(Setpoint(HOME), FC_EVERY * H)
        quad.step(H)
    return math.hypot(*ctl.e_r), math.hypot(*ctl.e_x)


def test_printed_pd_law_holds_the_arm_with_an_attitude_error() -> None:
    # eq. 16 as printed (no integral, no feed-forward): the 0.75 N*m are held by a standing
    # attitude error e_R = M / (J k_R) (the base levels, R_d does not: a position offset)
    er, ex = _standing_error(k_ir_per_s3=(0.0, 0.0, 0.0), arm_feedforward=0.0,
                             k_i_per_s3=(0.0, 0.0, 0.0))
    _, ctl = flying(0.26, theta_rad=math.pi / 2)
    moment = -arm_at(math.pi / 2, 0.26).static_moment_nm()[1]
    expected = moment / (ctl.j_fc[1][1] * ctl.k.k_r_per_s2[1])
    assert abs(er - expected) < 0.1 * expected
    assert ex > 0.05
    # the integral (or the feed-forward) removes both
    for fc in ({"arm_feedforward": 0.0}, {"k_ir_per_s3": (0.0, 0.0, 0.0)}):
        er2, ex2 = _standing_error(**fc)
        assert er2 < 0.05 * expected and ex2 < 0.02


# -- the flight path's yaw and its acceleration feed-forward ---------------------------------
def test_a_path_without_yaw_keeps_the_take_off_heading(tmp_path) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "p.csv"
    f.write_text("t_s,x_m,y_m,z_m\n0,0,0,1\n1,1,0,1\n2,1,1,1,3.0\n3,0,1,1\n")
    path = FlightPath.load(f)
    assert path.setpoint(0.0).yaw_rad == 0.0  # ENU pi/2 = north = NED 0: as it took off
    assert path.setpoint(0.5).yaw_rad == 0.0
    # a row without a yaw keeps the previous row's
    assert path.setpoint(3.0).yaw_rad == path.setpoint(2.0).yaw_rad


def test_yaw_turns_the_short_way_across_pi() -> None:
    path = FlightPath([(0.0, 0, 0, 1, 3.0), (1.0, 0, 0, 1, -3.0)])
    mid = path.setpoint(0.5).yaw_rad  # NED; ENU pi is NED -pi/2
    assert abs(math.remainder(mid - (-math.pi / 2), 2 * math.pi)) < 1e-9


def _circle(interpolation: str) -> FlightPath:
    """A 1 m circle at 1 rad/s (1 m/s^2 centripetal), ENU, knots every 0.25 s."""
    knots = [(0.0, 1.0, 0.0, 1.0, math.pi / 2)]
    knots += [(1.0 + 0.25 * i, math.cos(0.25 * i), math.sin(0.25 * i), 1.0, math.pi / 2)
              for i in range(41)]
    return FlightPath(knots, interpolation)


def test_cubic_path_gives_the_acceleration_of_the_curve() -> None:
    sp = _circle("cubic").setpoint(1.0 + 3.1)
    acc_enu = (sp.acc_ned_m_s2[1], sp.acc_ned_m_s2[0], -sp.acc_ned_m_s2[2])
    pos_enu = (sp.pos_ned_m[1], sp.pos_ned_m[0])
    # centripetal: -omega^2 p, 1 m/s^2 toward the centre (Catmull-Rom at 0.25 rad a knot: its
    # acceleration is piecewise linear, within 10 % of the curve's)
    assert acc_enu[0] == pytest.approx(-pos_enu[0], abs=0.1)
    assert acc_enu[1] == pytest.approx(-pos_enu[1], abs=0.1)
    assert _circle("linear").setpoint(4.1).acc_ned_m_s2 == (0.0, 0.0, 0.0)


def test_acceleration_feed_forward_tracks_a_curve_better() -> None:
    path = _circle("cubic")

    def error(with_acc: bool) -> float:
        def sp(t: float) -> Setpoint:
            s = path.setpoint(t)
            return s if with_acc else dataclasses.replace(s, acc_ned_m_s2=(0.0, 0.0, 0.0))
        t, pos, _ = fly(sp, 9.0)
        want = np.array([path.setpoint(x).pos_ned_m for x in t])
        after = t >= 4.0
        return float(np.sqrt(np.mean(np.sum((pos[after] - want[after]) ** 2, axis=1))))

    with_ff, without = error(True), error(False)
    # docs/simulator.md, "Tracking bounds": the feed-forward at least halves the error
    print(f"circle RMSE: {with_ff:.4f} m with the acceleration feed-forward, "
          f"{without:.4f} m without")
    assert with_ff < 0.5 * without, (with_ff, without)
