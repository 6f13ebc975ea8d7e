"""NED/FRD -> ENU/FLU (REP-103) against hand-computed fixtures: protocol.frames (the one copy
both ends of the flight-controller link use) and the simulated FC's inlined form in
Quadrotor.base_state."""

from __future__ import annotations

import math

import pytest

from host_daemon import fc_link
from protocol import frames
from sim_board import flight_controller, quadrotor
from sim_board.uav_params import load_uav_config

S = math.sqrt(0.5)
C22, S22 = math.cos(math.pi / 8), math.sin(math.pi / 8)

# (q_NED^FRD, q_ENU^FLU), each worked out by hand from the rotation matrices:
# R_ENU^FLU = [[0,1,0],[1,0,0],[0,0,-1]] R_NED^FRD diag(1,-1,-1)
QUATS = [
    # level, nose north: in ENU nose north is yaw +90 deg about up
    ((1.0, 0.0, 0.0, 0.0), (S, 0.0, 0.0, S)),
    # level, nose east (NED yaw +90 deg): ENU yaw 0, identity
    ((S, 0.0, 0.0, S), (1.0, 0.0, 0.0, 0.0)),
    # level, nose west (NED yaw -90): ENU yaw 180 deg -> (0, 0, 0, 1)
    ((S, 0.0, 0.0, -S), (0.0, 0.0, 0.0, 1.0)),
    # nose north, rolled right 90 deg (FRD roll +90: right wing down, z_FRD to the west).
    # R_ENU^FLU columns: x_FLU -> north (0,1,0), y_FLU (left wing, now up) -> (0,0,1),
    # z_FLU (= -z_FRD, now east) -> (1,0,0): [[0,0,1],[1,0,0],[0,1,0]], trace 0 ->
    # w = 1/2, x = (R21-R12)/4w = 1/2, y = (R02-R20)/4w = 1/2, z = (R10-R01)/4w = 1/2
    ((S, S, 0.0, 0.0), (0.5, 0.5, 0.5, 0.5)),
    # nose north, pitched up 45 deg (FRD pitch +45 about y_FRD = east):
    # x_FLU -> (0, c45, s45), y_FLU (west) -> (-1, 0, 0), z_FLU -> (0, -s45, c45):
    # R = [[0,-1,0],[c,0,-s],[s,0,c]] (c = s = 1/sqrt2): w = sqrt(1 + c)/2,
    # x = (R21-R12)/4w = s/4w, y = (R02-R20)/4w = -s/4w, z = (R10-R01)/4w = (1+c)/4w
    ((C22, 0.0, S22, 0.0), (0.5 * math.sqrt(1 + S), (S / 2) / math.sqrt(1 + S),
                            -(S / 2) / math.sqrt(1 + S), 0.5 * math.sqrt(1 + S))),
]
VECS = [((1.0, 2.0, 3.0), (2.0, 1.0, -3.0)), ((0.0, 0.0, -1.0), (0.0, 0.0, 1.0))]


def _same_rotation(a: tuple[float, ...], b: tuple[float, ...]) -> None:
    dot = abs(sum(x * y for x, y in zip(a, b, strict=True)))
    assert dot == pytest.approx(1.0, abs=1e-12), (a, b)


@pytest.mark.parametrize(("q_ned", "q_enu"), QUATS)
def test_attitude_fixtures(q_ned, q_enu) -> None:  # type: ignore[no-untyped-def]
    _same_rotation(frames.quat_ned_frd_to_enu_flu(q_ned), q_enu)
    assert frames.quat_ned_frd_to_enu_flu(q_ned)[0] >= 0.0


@pytest.mark.parametrize(("q_ned", "q_enu"), QUATS)
def test_base_state_inlines_the_same_conversion(q_ned, q_enu) -> None:  # type: ignore[no-untyped-def]
    # the simulated FC publishes the arm's BaseState with the conversion inlined (it runs every
    # feed): the same fixtures, and the same bits as protocol.frames
    quad = quadrotor.Quadrotor(load_uav_config().uav)
    quad.q = q_ned
    got = quad.base_state().quat_wv_wxyz
    _same_rotation(got, q_enu)
    assert got == frames.quat_ned_frd_to_enu_flu(q_ned)


@pytest.mark.parametrize(("v_ned", "v_enu"), VECS)
def test_position_fixtures(v_ned, v_enu) -> None:  # type: ignore[no-untyped-def]
    assert frames.ned_to_enu(v_ned) == v_enu
    assert frames.ned_to_enu(v_enu) == v_ned  # its own inverse


def test_body_rates() -> None:
    # rolling right, pitching up, yawing right (FRD) = +x, +y... in FLU: roll +, pitch -, yaw -
    assert frames.frd_to_flu((0.1, 0.2, 0.3)) == (0.1, -0.2, -0.3)


def test_one_copy_for_both_rooms() -> None:
    # the daemon's reader and the simulated FC convert with the same functions
    for name in ("ned_to_enu", "frd_to_flu", "quat_ned_frd_to_enu_flu", "quat_enu_flu_to_base",
                 "enu_yaw_to_ned"):
        assert getattr(fc_link, name) is getattr(frames, name)
    for name in ("ned_to_enu", "frd_to_flu", "quat_ned_frd_to_enu_flu"):
        assert getattr(quadrotor, name) is getattr(frames, name)
    assert flight_controller.enu_yaw_to_ned is frames.enu_yaw_to_ned


def test_yaw_conventions() -> None:
    assert frames.enu_yaw_to_ned(math.pi / 2) == pytest.approx(0.0)  # north
    assert frames.enu_yaw_to_ned(0.0) == pytest.approx(math.pi / 2)  # east
    assert frames.enu_yaw_to_ned(math.pi) == pytest.approx(-math.pi / 2)  # west
    assert frames.ned_yaw_to_enu(math.pi / 2) == pytest.approx(0.0)  # NED east = ENU 0
    assert frames.ned_yaw_to_enu(math.pi) == pytest.approx(-math.pi / 2)  # south


def test_base_frame_hangs_below() -> None:
    # level UAV facing east (identity in ENU/FLU): B = V turned half a turn about x,
    # so z_B points down the backbone
    q = frames.quat_enu_flu_to_base((1.0, 0.0, 0.0, 0.0))
    _same_rotation(q, (0.0, 1.0, 0.0, 0.0))
    # facing north: q_W^V = (S, 0, 0, S); R_W^B = Rz(90) Rx(180) = [[0,1,0],[1,0,0],[0,0,-1]]
    # -> the half turn about (1,1,0)/sqrt2: (0, S, S, 0)
    _same_rotation(frames.quat_enu_flu_to_base((S, 0.0, 0.0, S)), (0.0, S, S, 0.0))
