"""BaseMotion profiles: consistent attitude, rates and accelerations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_board.base_motion import BaseMotion, PushDisturbance
from sim_board.geometry import quat_to_rot


def body_rate_from_rotations(motion: BaseMotion, t: float, e: float = 1e-5) -> np.ndarray:
    r0 = quat_to_rot(motion.state(t).quat_wv_wxyz)
    dr = (quat_to_rot(motion.state(t + e).quat_wv_wxyz)
          - quat_to_rot(motion.state(t - e).quat_wv_wxyz)) / (2 * e)
    w = r0.T @ dr
    return np.array([w[2, 1], w[0, 2], w[1, 0]])


@pytest.mark.parametrize("t", [0.3, 1.7, 4.2])
def test_hover_rates_are_consistent(t: float) -> None:
    motion = BaseMotion.hover(seed=3, sway_amplitude_rad=0.05)
    st = motion.state(t)
    assert np.allclose(st.omega_v_rad_s, body_rate_from_rotations(motion, t), atol=1e-6)
    e = 1e-4
    wdot = (np.array(motion.state(t + e).omega_v_rad_s)
            - np.array(motion.state(t - e).omega_v_rad_s)) / (2 * e)
    assert np.allclose(st.omega_dot_v_rad_s2, wdot, atol=1e-4)
    assert abs(st.pos_w_m[2] - 1.0) < 0.05
    assert np.linalg.norm(st.accel_w_m_s2) < 1.0


def test_hover_depends_on_seed_only() -> None:
    a, b, c = BaseMotion.hover(seed=1), BaseMotion.hover(seed=1), BaseMotion.hover(seed=2)
    assert a.state(2.0) == b.state(2.0)
    assert a.state(2.0) != c.state(2.0)


def test_scripted_profile_hits_the_knots() -> None:
    motion = BaseMotion.scripted([0.0, 2.0, 4.0], [(0, 0, 0), (0, math.pi / 2, 0), (0.3, 0, 0)])
    for t, (roll, pitch) in [(0.0, (0, 0)), (2.0, (0, math.pi / 2)), (5.0, (0.3, 0))]:
        r = quat_to_rot(motion.state(t).quat_wv_wxyz)
        expected = quat_to_rot(
            BaseMotion.scripted([0.0], [(roll, pitch, 0.0)]).state(0.0).quat_wv_wxyz
        )
        assert np.allclose(r, expected, atol=1e-9)
    assert motion.state(1.0).omega_v_rad_s[1] > 0.5  # pitching up between the knots
    assert np.allclose(motion.state(2.0).omega_v_rad_s, 0.0, atol=1e-3)
    with pytest.raises(ValueError):
        BaseMotion.scripted([0.0, 0.0], [(0, 0, 0), (0, 0, 0)])


def test_push_disturbance_window() -> None:
    push = PushDisturbance(seed=4, start_s=1.0, duration_s=30.0, amplitude_n=2.0)
    assert push.force_at(0.5) == (0.0, 0.0, 0.0)
    assert push.force_at(31.5) == (0.0, 0.0, 0.0)
    peak = max(np.linalg.norm(push.force_at(1.0 + 0.1 * k)) for k in range(300))
    assert 0.5 < peak < 6.0
