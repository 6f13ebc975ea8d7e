"""Units of the daemon: the periodic timer, trajectories, the controllers, the config file."""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import pytest

from host_daemon.config import ConfigError, load_config
from host_daemon.control import (
    ArmState,
    CascadedController,
    ConfigPiController,
    OpenLoopController,
    split_pair,
)
from host_daemon.timing import PeriodicTimer, timerfd_available
from host_daemon.trajectory import DualSwing, PointToPoint, Swing, config_from_pitch_roll


@pytest.mark.parametrize("use_timerfd", [True, False])
async def test_timer_counts_missed_cycles_instead_of_bursting(use_timerfd: bool) -> None:
    if use_timerfd and not timerfd_available():
        pytest.skip("no timerfd on this system")
    calls: list[float] = []
    timer = PeriodicTimer(0.01, lambda: calls.append(time.monotonic()), use_timerfd=use_timerfd)
    timer.start()
    await asyncio.sleep(0.055)
    before = len(calls)
    time.sleep(0.06)  # the loop is blocked: at least 5 deadlines pass
    await asyncio.sleep(0.005)
    after_stall = len(calls)
    timer.stop()
    assert before >= 3
    assert after_stall - before <= 2  # one late cycle (maybe two), not a burst of six
    assert timer.stats.missed >= 4
    assert timer.stats.cycles == len(calls)


def test_swings_have_the_requested_amplitude_and_peak_rate() -> None:
    s = Swing("pitch", math.radians(90), 0.52)
    quarter = math.pi / 2 / s.omega
    theta, phi = s.at(quarter)
    assert theta == pytest.approx(math.radians(90)) and phi == pytest.approx(0.0)
    theta, phi = s.at(3 * quarter)
    assert theta == pytest.approx(math.radians(90)) and abs(phi) == pytest.approx(math.pi)
    dt = 1e-4
    rate = (s.angle(dt) - s.angle(0.0)) / dt
    assert rate == pytest.approx(0.52, rel=1e-3)
    r = Swing("roll", math.radians(30), 0.52)
    assert r.at(math.pi / 2 / r.omega)[1] == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError):
        Swing("yaw")


def test_dual_swing_and_point_to_point() -> None:
    d = DualSwing(math.radians(50), 0.52)
    theta, _ = d.at(d.duration_s / 2)
    assert theta == pytest.approx(math.radians(50), abs=1e-6)
    p = PointToPoint((0.0, 0.0), (math.radians(40), math.radians(90)), 2.0)
    assert p.at(0.0) == (0.0, pytest.approx(math.radians(90)))
    assert p.at(2.0)[0] == pytest.approx(math.radians(40))
    assert p.at(1.0)[0] == pytest.approx(math.radians(20))
    assert config_from_pitch_roll(0.0, 0.0) == (0.0, 0.0)


def test_split_pair_keeps_the_difference_and_the_floor() -> None:
    assert split_pair(0.0, 0.06, 0.02, 0.33) == (0.06, 0.06)
    a, b = split_pair(0.1, 0.06, 0.02, 0.33)
    assert b == pytest.approx(0.02) and a - b == pytest.approx(0.2)
    a, b = split_pair(-0.1, 0.06, 0.02, 0.33)
    assert a == pytest.approx(0.02) and b - a == pytest.approx(0.2)
    assert max(split_pair(1.0, 0.06, 0.02, 0.33)) == 0.33


def test_cascaded_asks_the_right_tendons_and_winds_no_integral_up() -> None:
    cfg = load_config()
    c = CascadedController(cfg.cascaded, cfg.board.pretension_floor_nm)
    st = ArmState()
    t1, t2, t3, t4 = c.update(st, math.radians(30), 0.0, 0.004)  # bend toward +x_B
    assert t1 > t3 and t2 == pytest.approx(t4)
    assert min(t1, t2, t3, t4) >= cfg.board.pretension_floor_nm
    for _ in range(100_000):  # a target it can never reach
        out = c.update(st, math.radians(90), math.radians(90), 0.004)
    assert max(out) <= cfg.cascaded.max_torque_nm
    assert abs(c.integral[1]) * cfg.cascaded.k_ci <= cfg.cascaded.integral_limit_nm + 1e-12
    # at the target the output is the bias (after the integral unwinds from zero)
    c.reset(st)
    st.theta_rad, st.phi_rad = math.radians(20), 0.0
    assert c.update(st, math.radians(20), 0.0, 0.004) == pytest.approx(
        (cfg.cascaded.bias_torque_nm,) * 4)


def test_baselines_command_velocities_with_the_right_signs() -> None:
    cfg = load_config()
    pi = ConfigPiController(cfg.config_pi, cfg.board.velocity_limit_rad_s)
    v = pi.update(ArmState(), math.radians(30), math.radians(90), 0.004)  # toward +y_B
    assert v[1] > 0 > v[3] and v[0] == pytest.approx(0.0, abs=1e-12)
    ol = OpenLoopController(cfg.open_loop, cfg.arm.pulley_radius_m, cfg.arm.disk_radius_m,
                            cfg.board.velocity_limit_rad_s)
    ol.reset(ArmState())
    target = ol.target_motor_angles(math.radians(30), 0.0)
    assert target[0] > 0 > target[2]
    v = ol.update(ArmState(), math.radians(30), 0.0, 0.004)
    assert v[0] > 0 > v[2] and all(abs(x) <= cfg.board.velocity_limit_rad_s for x in v)


def test_config_file_errors_name_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "c.toml"
    bad.write_text("[loop]\nrate_hz = 5000\n")
    with pytest.raises(ConfigError, match="rate_hz must be within"):
        load_config(bad)
    bad.write_text("[cascaded]\nk_cpp = 1.0\n")
    with pytest.raises(ConfigError, match=r"unknown key.*k_cpp"):
        load_config(bad)
    bad.write_text("[arm]\nlength_m = 'long'\n")
    with pytest.raises(ConfigError, match="length_m must be a number"):
        load_config(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "none.toml")
    good = tmp_path / "g.toml"
    good.write_text("[loop]\nrate_hz = 500\n")
    assert load_config(good).loop.rate_hz == 500


async def test_timer_phase_shift_moves_deadlines_without_counting_misses() -> None:
    calls: list[float] = []
    timer = PeriodicTimer(0.01, lambda: calls.append(time.monotonic()))
    timer.start()
    await asyncio.sleep(0.035)
    t_shift = time.monotonic()
    timer.shift_phase(0.004)
    await asyncio.sleep(0.05)
    timer.stop()
    assert timer.stats.missed == 0
    after = [c for c in calls if c > t_shift + 0.011]
    phases = [timer.phase_of(c) for c in after]
    # every wake-up after the shift sits just after the new deadlines (phase ~ 0 + latency)
    assert phases and all(p < 0.005 for p in phases), phases
    assert timer.phase_of(timer._start + 0.0123) == pytest.approx(0.0023)
