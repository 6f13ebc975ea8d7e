"""Geometry of the PRB chain: derivatives against finite differences, eq. 3, conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_board.geometry import ArmModel, configuration_of
from sim_board.plant_params import load_plant_params

EPS = 1e-6


def model(payload_kg: float = 0.26) -> ArmModel:
    return ArmModel(load_plant_params(payload_kg=payload_kg))


def random_q(seed: int, scale: float = 0.3) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, scale, 10)


def fd(fun, q: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    cols = []
    for a in range(q.size):
        dq = np.zeros_like(q)
        dq[a] = EPS
        cols.append((fun(q + dq) - fun(q - dq)) / (2 * EPS))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tendon_jacobian_and_hessian_match_finite_differences(seed: int) -> None:
    m = model()
    q = random_q(seed)
    tg = m.tendons(q)
    assert np.allclose(fd(lambda x: m.tendons(x).length_m, q), tg.jacobian, atol=1e-9)
    hess_fd = fd(lambda x: m.tendons(x).jacobian, q)  # (4, 10, 10)
    for k in range(5):
        blk = hess_fd[:, 2 * k:2 * k + 2, 2 * k:2 * k + 2]
        assert np.allclose(blk, tg.hessian_blocks[:, k], atol=1e-8)
    off = hess_fd.copy()
    for k in range(5):
        off[:, 2 * k:2 * k + 2, 2 * k:2 * k + 2] = 0.0
    assert np.abs(off).max() < 1e-8  # the path length is separable per joint
    gen = m.tendons_general(q)
    assert np.allclose(gen.length_m, tg.length_m, atol=1e-14)
    assert np.allclose(gen.hessian_blocks, tg.hessian_blocks, atol=1e-13)


@pytest.mark.parametrize("seed", [3, 4])
def test_gravity_map_and_hessian_match_potential(seed: int) -> None:
    m = model()
    g = np.array([1.0, -3.0, 9.0])
    q = random_q(seed)

    def potential(x: np.ndarray) -> float:
        pts, masses, _ = m.mass_points(m.kinematics(x))
        return float(-(masses[:, None] * pts).sum(axis=0) @ g)

    def torque(x: np.ndarray) -> np.ndarray:
        kin = m.kinematics(x)
        pts, masses, bodies = m.mass_points(kin)
        jac = m.point_jacobians(kin, pts, bodies)
        return m.gravity_maps(kin, jac, pts, masses, g)[0] @ g

    kin = m.kinematics(q)
    pts, masses, bodies = m.mass_points(kin)
    jac = m.point_jacobians(kin, pts, bodies)
    pmap, hess, _ = m.gravity_maps(kin, jac, pts, masses, g)
    grad = fd(lambda x: np.array(potential(x)), q)
    assert np.allclose(pmap @ g, -grad, atol=1e-8)
    assert np.allclose(hess, fd(torque, q), atol=1e-7)
    mass = m.mass_matrix(kin, jac, masses)
    assert np.allclose(mass, mass.T)
    assert np.linalg.eigvalsh(mass).min() > 0.0


def test_straight_arm_conventions() -> None:
    m = model()
    kin = m.kinematics(np.zeros(10))
    assert np.allclose(kin.tip_pos, [0.0, 0.0, 0.4])
    assert np.allclose(kin.rot[-1], np.eye(3))
    assert np.allclose(m.tendons(np.zeros(10)).length_m, 0.4)
    # beta > 0 tilts toward +x_B (phi = 0), alpha < 0 toward +y_B (phi = +90 deg)
    q = np.zeros(10)
    q[1::2] = 0.1
    theta, phi = configuration_of(m.kinematics(q).rot[-1])
    assert theta == pytest.approx(0.5) and phi == pytest.approx(0.0, abs=1e-12)
    q = np.zeros(10)
    q[0::2] = -0.1
    theta, phi = configuration_of(m.kinematics(q).rot[-1])
    assert theta == pytest.approx(0.5) and phi == pytest.approx(math.pi / 2)


def cc_configuration(theta: float, phi: float, n: int = 5) -> np.ndarray:
    """Joint angles of a constant-curvature bend: every gimbal tilts by theta/n toward phi."""
    tk = theta / n
    zx, zy, zz = math.sin(tk) * math.cos(phi), math.sin(tk) * math.sin(phi), math.cos(tk)
    beta = math.asin(zx)
    alpha = math.atan2(-zy, zz)
    # Rx(alpha) Ry(beta) e_z = (s_b, -s_a c_b, c_a c_b). Off the x/y axes the gimbal adds a
    # tiny twist, so repeating (alpha, beta) is planar only to O(theta^3).
    return np.tile([alpha, beta], n)


@pytest.mark.parametrize("phi_deg", [0.0, 30.0, 90.0, 135.0, 180.0, -90.0, -60.0])
def test_tendon_lengths_follow_eq3_to_first_order(phi_deg: float) -> None:
    """l - l_i = theta r cos(phi - (i-1) pi/2) with T2 at +y_B (see docs: eq. 3 sign)."""
    m = model()
    r = m.r
    phi = math.radians(phi_deg)
    for theta in (0.02, 0.1):
        q = cc_configuration(theta, phi)
        th, ph = configuration_of(m.kinematics(q).rot[-1])
        assert th == pytest.approx(theta, rel=1e-6)
        assert math.cos(ph - phi) == pytest.approx(1.0, abs=1e-6)
        dl = 0.4 - m.tendons(q).length_m
        expected = theta * r * np.cos(phi - np.arange(4) * math.pi / 2)
        # second-order remainder ~ theta^2 * (r^2 / gap) / n
        assert np.abs(dl - expected).max() < 0.2 * theta**2 * r + 1e-12
