"""The flying base: a quadrotor rigid body (NED/FRD, as PX4) carrying the arm.

Model (docs/simulator.md, "Flying base"):

- 6-DOF rigid body of the UAV (`[uav]` of uav_params.toml: 760 g, inertia from a stated mass
  model) plus the arm and its payload, with gravity and four X-configuration rotors (PX4
  quad_x: thrust k_f w^2 along -z_FRD, drag moment +-k_m w^2 about z_FRD, a first-order lag
  of each rotor's speed to its command, saturation at the speed of the maximum thrust).
- The arm's wrench on the base is that of the *frozen* arm (quasi-static Newton-Euler): the
  arm moves with the base as one rigid body whose mass distribution is read from the arm
  model (`sim_board.geometry.ArmModel`, the plant's own masses and joint angles) every
  `arm_update_period_s`; its own relative accelerations are neglected (issue 15: ~4 mN*m at
  0.52 rad/s against 0.75 N*m of gravity moment). The tendon tensions are internal forces
  between the arm and the base (the servos sit on the base): they cancel in the combined body,
  so what reaches the UAV is the arm's gravity and inertial load, i.e. the gravity moment of
  arm and payload about V plus their share of the inertia. The dynamics are written about the
  combined centre of mass, so that moment appears as the thrust's lever arm about it.
  Chosen for the budget (item 5): scalar Python per step, the arm model's kinematics (numpy)
  only at the update rate.

The base's motion feeds the arm as a `BaseState` (W = ENU, V = FLU, REP-103) every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from protocol.frames import frd_to_flu, ned_to_enu, quat_ned_frd_to_enu_flu
from sim_board.base_motion import BaseState
from sim_board.uav_params import QuadParams

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
GRAVITY_M_S2 = 9.81
_S2 = math.sqrt(0.5)
#: the slot setters of BaseState's fields in order: base_state() builds one every feed, at
#: half the cost of the frozen dataclass's __init__ (the same object: tests/aerial)
_BASE_STATE_SETTERS = tuple(getattr(BaseState, f.name).__set__ for f in fields(BaseState))
_new = object.__new__
#: PX4 quad_x: (x, y) in FRD and spin (+1 CCW: drag moment +z_FRD), M1..M4
ROTOR_LAYOUT = ((1.0, 1.0, 1.0), (-1.0, -1.0, 1.0), (1.0, -1.0, -1.0), (-1.0, 1.0, -1.0))


# ------------------------------------------------------------------------------------------
# frames: NED/FRD (PX4, MAVLink) <-> ENU/FLU (REP-103, the arm, the daemon): the conversions
# are protocol.frames' (one copy for the FC and the daemon); base_state() inlines them
# ------------------------------------------------------------------------------------------
__all__ = ["GRAVITY_M_S2", "ROTOR_LAYOUT", "ArmMass", "Quadrotor", "arm_mass_from_points",
           "arm_mass_of_model",
           "arm_mass_of_plant", "euler_zyx_from_quat", "frd_to_flu", "ned_to_enu",
           "quat_mul", "quat_ned_frd_to_enu_flu", "quat_to_rot"]


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a*b, [w, x, y, z]."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def quat_to_rot(q: Quat) -> list[list[float]]:
    """Rotation matrix (rows) of a unit quaternion."""
    w, x, y, z = q
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def euler_zyx_from_quat(q: Quat) -> Vec3:
    """(roll, pitch, yaw) of q (ZYX)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


# ------------------------------------------------------------------------------------------
# the arm's mass distribution, as the base sees it
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ArmMass:
    """Arm + payload about the origin of V, in FRD (B = FRD axes, d_base below V)."""

    mass_kg: float
    #: first mass moment sum m_i r_i, kg*m
    moment_kg_m: Vec3
    #: inertia tensor of the point masses about V, rows
    inertia_kg_m2: tuple[Vec3, Vec3, Vec3]
    #: the EE disk's position (where a push on the EE acts), m
    tip_m: Vec3

    @staticmethod
    def none() -> ArmMass:
        z = (0.0, 0.0, 0.0)
        return ArmMass(0.0, z, (z, z, z), z)

    def static_moment_nm(self, g_frd: Vec3 = (0.0, 0.0, GRAVITY_M_S2)) -> Vec3:
        """The arm's gravity moment on the base about V: S x g (FRD), N*m."""
        s = self.moment_kg_m
        return (s[1] * g_frd[2] - s[2] * g_frd[1], s[2] * g_frd[0] - s[0] * g_frd[2],
                s[0] * g_frd[1] - s[1] * g_frd[0])


def arm_mass_from_points(masses_kg: Any, points_b_m: Any, tip_b_m: Any,
                         d_base_m: float) -> ArmMass:
    """Point masses at positions in B (z_B along the hanging backbone = z_FRD) -> ArmMass."""
    mt = sx = sy = sz = ixx = iyy = izz = ixy = ixz = iyz = 0.0
    for mi, (x, y, z) in zip(list(masses_kg), np.asarray(points_b_m, float).tolist(),
                             strict=True):
        z += d_base_m
        mt += mi
        sx += mi * x
        sy += mi * y
        sz += mi * z
        ixx += mi * (y * y + z * z)
        iyy += mi * (x * x + z * z)
        izz += mi * (x * x + y * y)
        ixy -= mi * x * y
        ixz -= mi * x * z
        iyz -= mi * y * z
    tx, ty, tz = (float(v) for v in tip_b_m)
    return ArmMass(float(mt), (sx, sy, sz), ((ixx, ixy, ixz), (ixy, iyy, iyz), (ixz, iyz, izz)),
                   (tx, ty, tz + d_base_m))


def arm_mass_of_plant(plant: Any) -> ArmMass:
    """The arm's mass distribution now, from a plant with an `ArmModel` (`plant.model`):
    its segment centres and payload at the current joint angles. Other plants: no arm."""
    model = getattr(plant, "model", None)
    if model is None or not hasattr(model, "kinematics"):
        return ArmMass.none()
    z = getattr(plant, "_z", None)  # ArmPlant's state vector: q first (cheaper than truth())
    q = z[: model.ndof].tolist() if z is not None else \
        plant.truth().joint_angles_rad.tolist()
    return arm_mass_of_model(model, q)


def arm_mass_of_model(model: Any, q: list[float]) -> ArmMass:
    """`arm_mass_from_points` of the model's segment centres and payload at q, in scalar
    Python: `ArmModel.kinematics`' recursion and the same sums in the same order (so the
    same bits), without its arrays (it runs every `arm_update_period_s`)."""
    n = model.n
    seg = model.seg_len
    offs = model.body_com_offset.tolist()
    masses = model.body_mass.tolist()
    d = model.params.d_base_m
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.5 * seg
    cos, sin = math.cos, math.sin
    mt = sx = sy = sz = ixx = iyy = izz = ixy = ixz = iyz = 0.0
    for k in range(n):
        a, b = q[2 * k], q[2 * k + 1]
        ca, sa, cb, sb = cos(a), sin(a), cos(b), sin(b)
        q10, q12, q20, q22 = sa * sb, -sa * cb, -ca * sb, ca * cb
        r00, r01, r02 = (r00 * cb + r01 * q10 + r02 * q20, r01 * ca + r02 * sa,
                         r00 * sb + r01 * q12 + r02 * q22)
        r10, r11, r12 = (r10 * cb + r11 * q10 + r12 * q20, r11 * ca + r12 * sa,
                         r10 * sb + r11 * q12 + r12 * q22)
        r20, r21, r22 = (r20 * cb + r21 * q10 + r22 * q20, r21 * ca + r22 * sa,
                         r20 * sb + r21 * q12 + r22 * q22)
        o = offs[k]
        mi = masses[k]
        x, y, zz = px + o * r02, py + o * r12, pz + o * r22
        zz += d
        mt += mi
        sx += mi * x
        sy += mi * y
        sz += mi * zz
        ixx += mi * (y * y + zz * zz)
        iyy += mi * (x * x + zz * zz)
        izz += mi * (x * x + y * y)
        ixy -= mi * x * y
        ixz -= mi * x * zz
        iyz -= mi * y * zz
        if k < n - 1:
            px, py, pz = px + seg * r02, py + seg * r12, pz + seg * r22
    h = 0.5 * seg
    tx, ty, tz = px + h * r02, py + h * r12, pz + h * r22
    off = model.params.payload_com_offset_m
    mi = float(model.payload_kg)
    x, y, zz = tx + off * r02, ty + off * r12, tz + off * r22
    zz += d
    mt += mi
    sx += mi * x
    sy += mi * y
    sz += mi * zz
    ixx += mi * (y * y + zz * zz)
    iyy += mi * (x * x + zz * zz)
    izz += mi * (x * x + y * y)
    ixy -= mi * x * y
    ixz -= mi * x * zz
    iyz -= mi * y * zz
    return ArmMass(mt, (sx, sy, sz), ((ixx, ixy, ixz), (ixy, iyy, iyz), (ixz, iyz, izz)),
                   (tx, ty, tz + d))


# ------------------------------------------------------------------------------------------
# the rigid body
# ------------------------------------------------------------------------------------------
class Quadrotor:
    """UAV + frozen arm: state about the combined centre of mass, NED world, FRD body."""

    def __init__(self, p: QuadParams, arm: ArmMass | None = None,
                 position_ned_m: Vec3 = (0.0, 0.0, 0.0)) -> None:
        self.p = p
        self.g = GRAVITY_M_S2
        a = p.rotor_arm_m * _S2
        self._a = a
        self._kf = p.thrust_coeff_n_s2
        self._km = p.drag_coeff_nm_s2
        self._km_kf = self._km / self._kf
        self._tau_m = p.rotor_time_constant_s
        self._wmax = p.rotor_speed_max_rad_s
        self._wmin = p.rotor_speed_min_rad_s
        #: rotor speeds and their commands, rad/s (M1..M4)
        self.rotor_w = [0.0] * 4
        self.rotor_cmd = [0.0] * 4
        self.thrust_n = [0.0] * 4
        self._h = -1.0
        self._alpha = 0.0
        # state: COM position / velocity (NED), attitude R_NED^FRD, body rate (FRD)
        self.q: Quat = (1.0, 0.0, 0.0, 0.0)
        #: (q, R_NED^FRD of q): `rot` builds it when read; step() needs only its last column
        self._rot: tuple[Quat, list[list[float]]] | None = None
        self.w_b: list[float] = [0.0, 0.0, 0.0]
        self.dw_b: list[float] = [0.0, 0.0, 0.0]
        self.v_c: list[float] = [0.0, 0.0, 0.0]
        self.a_c: list[float] = [0.0, 0.0, 0.0]
        self.time_s = 0.0
        #: external force on the EE, NED (a push on the arm), N
        self.ext_force_ned: Vec3 = (0.0, 0.0, 0.0)
        self.arm = ArmMass.none()
        self.set_arm(arm or ArmMass.none())
        c = self.c_b
        self.p_c = [position_ned_m[0] + c[0], position_ned_m[1] + c[1], position_ned_m[2] + c[2]]

    @property
    def rot(self) -> list[list[float]]:
        """R_NED^FRD (rows) of the attitude q (`quat_to_rot`, built on the first read after a
        step)."""
        q, c = self.q, self._rot
        if c is not None and c[0] is q:
            return c[1]
        r = quat_to_rot(q)
        self._rot = (q, r)
        return r

    # -- mass properties ---------------------------------------------------------------------
    def set_arm(self, arm: ArmMass) -> None:
        """A new mass distribution of the arm (the COM in the world and the rates are kept:
        internal motion does not move the COM). Scalar: it runs at the arm update rate."""
        self.arm = arm
        p = self.p
        m = p.mass_kg + arm.mass_kg
        s = arm.moment_kg_m
        cx, cy, cz = s[0] / m, s[1] / m, s[2] / m
        ja = arm.inertia_kg_m2
        ju = p.inertia_kg_m2
        # parallel axes: J_c = J_V - m (|c|^2 I - c c^T)
        c2 = cx * cx + cy * cy + cz * cz
        a00 = ju[0] + ja[0][0] - m * (c2 - cx * cx)
        a11 = ju[1] + ja[1][1] - m * (c2 - cy * cy)
        a22 = ju[2] + ja[2][2] - m * (c2 - cz * cz)
        a01 = ja[0][1] + m * cx * cy
        a02 = ja[0][2] + m * cx * cz
        a12 = ja[1][2] + m * cy * cz
        self.mass_kg = m
        self.c_b = (cx, cy, cz)
        self.j_c = [[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]]
        # symmetric 3x3 inverse by cofactors
        b00 = a11 * a22 - a12 * a12
        b01 = a02 * a12 - a01 * a22
        b02 = a01 * a12 - a02 * a11
        b11 = a00 * a22 - a02 * a02
        b12 = a01 * a02 - a00 * a12
        b22 = a00 * a11 - a01 * a01
        k = 1.0 / (a00 * b00 + a01 * b01 + a02 * b02)
        self.j_c_inv = [[b00 * k, b01 * k, b02 * k], [b01 * k, b11 * k, b12 * k],
                        [b02 * k, b12 * k, b22 * k]]
        #: the six distinct entries of J_c and J_c^-1 (both symmetric), for step()
        self._j6 = (a00, a01, a02, a11, a12, a22)
        self._i6 = (b00 * k, b01 * k, b02 * k, b11 * k, b12 * k, b22 * k)

    def hover_trim(self) -> None:
        """Rotors at the speeds that hold the current mass level (moments balanced about the
        COM), so a run starts in hover."""
        t = self.mass_kg * self.g
        c = self.c_b
        # moments about the COM: rotor torques about V plus c x (0, 0, T) == 0
        f = self.allocate(t, -c[1] * t, c[0] * t, 0.0)
        self.rotor_w = [math.sqrt(x / self._kf) for x in f]
        self.rotor_cmd = list(self.rotor_w)
        self.thrust_n = [self._kf * w * w for w in self.rotor_w]

    def allocate(self, thrust_n: float, mx: float, my: float, mz: float) -> list[float]:
        """(total thrust, moments about V in FRD) -> rotor thrusts, clamped to the rotors'
        range (no desaturation priority: yaw is clamped along with the rest)."""
        a, c = self._a, self._km_kf
        x, y, z = mx / a, my / a, mz / c
        lo, hi = self.p.thrust_min_n, self.p.thrust_max_n
        raw = (0.25 * (thrust_n - x + y + z), 0.25 * (thrust_n + x - y + z),
               0.25 * (thrust_n + x + y - z), 0.25 * (thrust_n - x - y - z))
        return [lo if f < lo else (hi if f > hi else f) for f in raw]

    def command_thrusts(self, thrusts_n: list[float]) -> None:
        """Rotor speed commands for these thrusts (the ESCs' input)."""
        kf = self._kf
        self.rotor_cmd = [math.sqrt(f / kf) if f > 0.0 else 0.0 for f in thrusts_n]

    # -- stepping ----------------------------------------------------------------------------
    def step(self, h: float) -> None:
        """Advance h seconds: rotor lag, forces, the body (midpoint for the rates, the exact
        rotation of the step for the attitude, semi-implicit Euler for the COM).

        Scalar Python, unrolled (it runs every plant step: docs/simulator.md, "Cost")."""
        if h != self._h:
            self._h = h
            self._alpha = 1.0 - math.exp(-h / self._tau_m)
        al, kf = self._alpha, self._kf
        wmax, wmin = self._wmax, self._wmin
        wr = self.rotor_w
        c1, c2, c3, c4 = self.rotor_cmd
        w1, w2, w3, w4 = wr
        c1 = wmax if c1 > wmax else (wmin if c1 < wmin else c1)
        c2 = wmax if c2 > wmax else (wmin if c2 < wmin else c2)
        c3 = wmax if c3 > wmax else (wmin if c3 < wmin else c3)
        c4 = wmax if c4 > wmax else (wmin if c4 < wmin else c4)
        w1 = w1 + (c1 - w1) * al
        w2 = w2 + (c2 - w2) * al
        w3 = w3 + (c3 - w3) * al
        w4 = w4 + (c4 - w4) * al
        wr[0], wr[1], wr[2], wr[3] = w1, w2, w3, w4
        t1, t2, t3, t4 = kf * w1 * w1, kf * w2 * w2, kf * w3 * w3, kf * w4 * w4
        thr = self.thrust_n
        thr[0], thr[1], thr[2], thr[3] = t1, t2, t3, t4
        a = self._a
        ft = t1 + t2 + t3 + t4
        cx, cy, cz = self.c_b
        # moments about the COM: rotors about V, then the thrust's lever arm (-c) x (0, 0, -T)
        mx = a * (-t1 + t2 + t3 - t4) + cy * ft
        my = a * (t1 - t2 + t3 - t4) - cx * ft
        mz = self._km_kf * (t1 + t2 - t3 - t4)
        fe = self.ext_force_ned
        push = fe[0] or fe[1] or fe[2]
        if push:
            r0, r1, r2 = self.rot
            # a push on the EE: its moment about the COM, in FRD
            fb0 = r0[0] * fe[0] + r1[0] * fe[1] + r2[0] * fe[2]
            fb1 = r0[1] * fe[0] + r1[1] * fe[1] + r2[1] * fe[2]
            fb2 = r0[2] * fe[0] + r1[2] * fe[1] + r2[2] * fe[2]
            tip = self.arm.tip_m
            lx, ly, lz = tip[0] - cx, tip[1] - cy, tip[2] - cz
            mx += ly * fb2 - lz * fb1
            my += lz * fb0 - lx * fb2
            mz += lx * fb1 - ly * fb0
        # body rates, midpoint rule on J dw = M - w x J w: two passes, unrolled
        j00, j01, j02, j11, j12, j22 = self._j6
        i00, i01, i02, i11, i12, i22 = self._i6
        wx, wy, wz = self.w_b
        hh = 0.5 * h
        hx = j00 * wx + j01 * wy + j02 * wz
        hy = j01 * wx + j11 * wy + j12 * wz
        hz = j02 * wx + j12 * wy + j22 * wz
        ex = mx - (wy * hz - wz * hy)
        ey = my - (wz * hx - wx * hz)
        ez = mz - (wx * hy - wy * hx)
        d0 = i00 * ex + i01 * ey + i02 * ez
        d1 = i01 * ex + i11 * ey + i12 * ez
        d2 = i02 * ex + i12 * ey + i22 * ez
        ox, oy, oz = wx + hh * d0, wy + hh * d1, wz + hh * d2
        hx = j00 * ox + j01 * oy + j02 * oz
        hy = j01 * ox + j11 * oy + j12 * oz
        hz = j02 * ox + j12 * oy + j22 * oz
        ex = mx - (oy * hz - oz * hy)
        ey = my - (oz * hx - ox * hz)
        ez = mz - (ox * hy - oy * hx)
        d0 = i00 * ex + i01 * ey + i02 * ez
        d1 = i01 * ex + i11 * ey + i12 * ez
        d2 = i02 * ex + i12 * ey + i22 * ez
        ox, oy, oz = wx + hh * d0, wy + hh * d1, wz + hh * d2  # the midpoint's rate
        self.dw_b = [d0, d1, d2]
        self.w_b = [wx + h * d0, wy + h * d1, wz + h * d2]
        # attitude: q <- q * exp(h w_mid / 2), w_mid = w + h/2 dw(w + h/2 dw(w))
        n = math.sqrt(ox * ox + oy * oy + oz * oz)
        if n > 1e-12:
            half = 0.5 * h * n
            s = math.sin(half) / n
            bw, bx, by, bz = math.cos(half), ox * s, oy * s, oz * s
            aw, ax, ay, az = self.q
            qw = aw * bw - ax * bx - ay * by - az * bz
            qx = aw * bx + ax * bw + ay * bz - az * by
            qy = aw * by - ax * bz + ay * bw + az * bx
            qz = aw * bz + ax * by - ay * bx + az * bw
            k = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            w, x, y, z = qw * k, qx * k, qy * k, qz * k
            self.q = (w, x, y, z)
        else:
            w, x, y, z = self.q
        # the last column of quat_to_rot(q): the thrust's direction
        r02, r12, r22 = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
        # translation of the COM: gravity + thrust along -z_FRD (+ the push)
        m = self.mass_kg
        k = -ft / m
        if push:
            ax = k * r02 + fe[0] / m
            ay = k * r12 + fe[1] / m
            az = k * r22 + fe[2] / m + self.g
        else:
            # (+ 0.0: a zero stays +0.0, as with a zero push added)
            ax, ay, az = k * r02 + 0.0, k * r12 + 0.0, k * r22 + self.g
        self.a_c = [ax, ay, az]
        v = self.v_c
        vx, vy, vz = v[0] + ax * h, v[1] + ay * h, v[2] + az * h
        v[0], v[1], v[2] = vx, vy, vz
        pc = self.p_c
        pc[0] += vx * h
        pc[1] += vy * h
        pc[2] += vz * h
        self.time_s += h

    def _wdot(self, w: list[float], mx: float, my: float, mz: float) -> list[float]:
        """J^-1 (M - w x J w)."""
        j, ji = self.j_c, self.j_c_inv
        wx, wy, wz = w
        hx = j[0][0] * wx + j[0][1] * wy + j[0][2] * wz
        hy = j[1][0] * wx + j[1][1] * wy + j[1][2] * wz
        hz = j[2][0] * wx + j[2][1] * wy + j[2][2] * wz
        ex, ey, ez = mx - (wy * hz - wz * hy), my - (wz * hx - wx * hz), mz - (wx * hy - wy * hx)
        return [ji[0][0] * ex + ji[0][1] * ey + ji[0][2] * ez,
                ji[1][0] * ex + ji[1][1] * ey + ji[1][2] * ez,
                ji[2][0] * ex + ji[2][1] * ey + ji[2][2] * ez]

    # -- the V frame (what the FC's IMU and the arm see) --------------------------------------
    def _body_to_ned(self, v: Vec3 | list[float]) -> Vec3:
        r = self.rot
        return (r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
                r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
                r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2])

    def position_v_ned(self) -> Vec3:
        """Origin of V (the FC, the UAV's own COM), NED."""
        c = self._body_to_ned(self.c_b)
        pc = self.p_c
        return (pc[0] - c[0], pc[1] - c[1], pc[2] - c[2])

    def _rel_terms(self) -> tuple[Vec3, Vec3]:
        """w x c and dw x c + w x (w x c), FRD (V relative to the COM, negated)."""
        cx, cy, cz = self.c_b
        wx, wy, wz = self.w_b
        dx, dy, dz = self.dw_b
        u = (wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx)
        acc = (dy * cz - dz * cy + wy * u[2] - wz * u[1], dz * cx - dx * cz + wz * u[0] - wx * u[2],
               dx * cy - dy * cx + wx * u[1] - wy * u[0])
        return u, acc

    def velocity_v_ned(self) -> Vec3:
        """Velocity of V's origin, NED."""
        u, _ = self._rel_terms()
        du = self._body_to_ned(u)
        v = self.v_c
        return (v[0] - du[0], v[1] - du[1], v[2] - du[2])

    def accel_v_ned(self) -> Vec3:
        """Acceleration of V's origin, NED (the arm's base moves with it)."""
        _, acc = self._rel_terms()
        da = self._body_to_ned(acc)
        a = self.a_c
        return (a[0] - da[0], a[1] - da[1], a[2] - da[2])

    def specific_force_frd(self) -> Vec3:
        """What an accelerometer at V reads (FRD): a_V - g, in the body."""
        a = self.accel_v_ned()
        d = (a[0], a[1], a[2] - self.g)
        r = self.rot
        return (r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
                r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
                r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2])

    def base_state(self) -> BaseState:
        """The arm's BaseState: W = ENU, V = FLU (REP-103). Inlined (it runs every feed)."""
        w, dw = self.w_b, self.dw_b
        r = self.rot
        cx, cy, cz = self.c_b
        wx, wy, wz = w
        dx, dy, dz = dw
        ux, uy, uz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
        bx = dy * cz - dz * cy + wy * uz - wz * uy
        by = dz * cx - dx * cz + wz * ux - wx * uz
        bz = dx * cy - dy * cx + wx * uy - wy * ux
        r0, r1, r2 = r
        a, pc = self.a_c, self.p_c
        an = a[0] - (r0[0] * bx + r0[1] * by + r0[2] * bz)
        ae = a[1] - (r1[0] * bx + r1[1] * by + r1[2] * bz)
        ad = a[2] - (r2[0] * bx + r2[1] * by + r2[2] * bz)
        pn = pc[0] - (r0[0] * cx + r0[1] * cy + r0[2] * cz)
        pe = pc[1] - (r1[0] * cx + r1[1] * cy + r1[2] * cz)
        pd = pc[2] - (r2[0] * cx + r2[1] * cy + r2[2] * cz)
        qw, qx, qy, qz = self.q
        s = _S2
        if qw + qz >= 0.0:
            quat = (s * (qw + qz), s * (qx + qy), s * (qx - qy), s * (qw - qz))
        else:
            quat = (-s * (qw + qz), -s * (qx + qy), -s * (qx - qy), -s * (qw - qz))
        b = _new(BaseState)  # BaseState(...) without the frozen dataclass's __init__
        sq, sw, sd, sa, sp = _BASE_STATE_SETTERS
        sq(b, quat)
        sw(b, (wx, -wy, -wz))
        sd(b, (dx, -dy, -dz))
        sa(b, (ae, an, -ad))
        sp(b, (pe, pn, -pd))
        return b

    # -- sanity quantities (tests) -----------------------------------------------------------
    def kinetic_energy_j(self) -> float:
        """Translational + rotational kinetic energy of the combined body."""
        v, w, j = self.v_c, self.w_b, self.j_c
        jw = [sum(j[i][k] * w[k] for k in range(3)) for i in range(3)]
        return 0.5 * self.mass_kg * sum(x * x for x in v) + 0.5 * sum(
            w[i] * jw[i] for i in range(3))

    def angular_momentum_ned(self) -> Vec3:
        """R J w about the COM, NED."""
        j, w = self.j_c, self.w_b
        return self._body_to_ned([sum(j[i][k] * w[k] for k in range(3)) for i in range(3)])
