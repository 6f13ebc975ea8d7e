"""Frame conventions shared by the rooms: PX4/MAVLink's NED/FRD and REP-103's ENU/FLU.

One copy for both ends of the flight-controller link: the simulated flight controller
(`sim_board.quadrotor`, `sim_board.flight_controller`) and the daemon's reader
(`host_daemon.fc_link`). Pure stdlib (the import contract of `protocol`); tuples in, tuples
out; quaternions [w, x, y, z], w >= 0 on the way out.

    p_ENU = (p_E, p_N, -p_D),  w_FLU = (w_x, -w_y, -w_z),
    q_ENU^FLU = q(R_ENU^NED) * q_NED^FRD * q(R_FRD^FLU),  q(R_ENU^NED) = (0, 1/sqrt2, 1/sqrt2, 0),
    q(R_FRD^FLU) = (0, 1, 0, 0);  the arm's base B: q_W^B = q_ENU^FLU * (0, 1, 0, 0).

`tests/aerial/test_frames.py` checks these against fixtures worked out by hand from the
rotation matrices, not against a stream written by this code.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
_S2 = math.sqrt(0.5)

__all__ = ["enu_yaw_to_ned", "frd_to_flu", "ned_to_enu", "ned_yaw_to_enu",
           "quat_enu_flu_to_base", "quat_ned_frd_to_enu_flu"]


def ned_to_enu(v: Vec3) -> Vec3:
    """A world vector NED -> ENU (also ENU -> NED: the map is its own inverse)."""
    return (v[1], v[0], -v[2])


def frd_to_flu(v: Vec3) -> Vec3:
    """A body vector FRD -> FLU (and back)."""
    return (v[0], -v[1], -v[2])


def quat_ned_frd_to_enu_flu(q: Quat) -> Quat:
    """q of R_NED^FRD -> q of R_ENU^FLU = R_ENU^NED R_NED^FRD R_FRD^FLU (w >= 0).

    R_ENU^NED is a half turn about (1, 1, 0)/sqrt2: q = (0, s, s, 0); R_FRD^FLU a half turn
    about x: q = (0, 1, 0, 0). Multiplied out by hand:
    (0, s, s, 0) * (w, x, y, z) = s (-x-y, w+z, w-z, y-x); (a, b, c, d) * (0, 1, 0, 0) =
    (-b, a, d, -c) -> s (-w-z, -x-y, y-x, z-w), the same rotation as its negative."""
    w, x, y, z = q
    r = (_S2 * (w + z), _S2 * (x + y), _S2 * (x - y), _S2 * (w - z))
    return r if r[0] >= 0.0 else (-r[0], -r[1], -r[2], -r[3])


def quat_enu_flu_to_base(q: Quat) -> Quat:
    """q_W^V (FLU) -> q_W^B of the arm's base (R_V^B = diag(1, -1, -1)): q * (0, 1, 0, 0)."""
    w, x, y, z = q
    r = (-x, w, z, -y)
    return r if r[0] >= 0.0 else (-r[0], -r[1], -r[2], -r[3])


def enu_yaw_to_ned(yaw_enu_rad: float) -> float:
    """REP-103 yaw (from east, counter-clockwise) -> NED yaw (from north, clockwise)."""
    return math.remainder(0.5 * math.pi - yaw_enu_rad, 2.0 * math.pi)


def ned_yaw_to_enu(yaw_ned_rad: float) -> float:
    """NED yaw -> REP-103 yaw (the same map: pi/2 - yaw, wrapped to [-pi, pi])."""
    return math.remainder(0.5 * math.pi - yaw_ned_rad, 2.0 * math.pi)
