"""The simulated flight controller: eq. 14-16 (Lee et al.'s geometric control on SE(3)) in
NED/FRD as PX4, plus integral action and a feed-forward of the arm's moment.

Deviations from the printed equations (docs/simulator.md, "Flying base"):

- Signs. Eq. 15 defines every error as desired - actual (e_p = p_d - p, e_R = 1/2 (R^T R_d -
  R_d^T R)^v, e_w = R^T R_d w_d - w) but eq. 16 is Lee et al.'s law, written for actual -
  desired: with eq. 15 as printed every feedback term of eq. 16 pushes the wrong way. Here
  the errors are Lee's (the negatives of eq. 15): e_x = p - p_d, e_v = v - v_d,
  e_R = 1/2 (R_d^T R - R^T R_d)^v, e_w = w - R^T R_d w_d, and eq. 16 as printed with them:
  f = -(-k_x e_x - k_v e_v - m g e3 + m a_d) . R e3 (NED, e3 down, thrust along -R e3).
- R_d (not printed): b3d = -F_d/|F_d|, b1d from the yaw set-point projected (Lee et al.);
  w_d = dw_d = 0 (PX4 does not feed them either), so the last term of eq. 16 is zero.
- Integral action (not printed) on e_x (only within 0.1 m: no windup) and e_R, clamped:
  the printed law is PD and holds the arm's moment with a standing attitude error.
- Arm feed-forward (not printed; eq. 14 has tau_arm but eq. 16 no term for it): the arm
  moves the combined centre of mass by c = S/m (S: the arm's first mass moment, from the arm
  model), so the thrust f has a lever arm about it; the controller adds
  `arm_feedforward * (-c_y f, c_x f, 0)` to the moment it asks of the rotors.
- A tilt limit on the position loop's demand (PX4's MPC_TILTMAX_AIR).

Gains are per unit mass / inertia (`[fc]` of uav_params.toml): k_u,p = m k_p, k_u,R = J k_R.
The controller reads the true state (the FC's estimator is taken as perfect in the loop; the
MAVLink stream adds latency and noise to what it publishes).
"""

from __future__ import annotations

import csv
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

from protocol.frames import enu_yaw_to_ned
from sim_board.quadrotor import ArmMass, Quadrotor, Vec3
from sim_board.uav_params import FcGains

#: the position integral runs only while the error is below this (no windup over a step)
INTEGRATE_WITHIN_M = 0.1


@dataclass(frozen=True)
class Setpoint:
    """A position set-point in NED (as SET_POSITION_TARGET_LOCAL_NED), yaw from north."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    acc_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0


#: the take-off heading (north) in REP-103 yaw: a path that gives no yaw keeps it
YAW_NORTH_ENU_RAD = 0.5 * math.pi
INTERPOLATIONS = ("linear", "cubic")


class FlightPath:
    """A path in the world frame W (ENU, REP-103): knots (t_s, x, y, z, yaw), held after the
    last knot. Position between knots:

    - "linear" (the default): straight segments, velocity feed-forward = the segment's slope,
      no acceleration feed-forward (it would be an impulse at each knot);
    - "cubic": C1 cubic Hermite through the knots, Catmull-Rom tangents (zero at the first and
      last knot: from and into a hover); its velocity and acceleration are the set-point's
      feed-forwards (the m a_d term of eq. 16).

    Yaw is interpolated linearly along the shorter arc (a path from 3.1 to -3.1 rad turns
    0.08 rad, not 6.2)."""

    def __init__(self, knots: list[tuple[float, float, float, float, float]],
                 interpolation: str = "linear") -> None:
        if not knots:
            raise ValueError("a flight path needs at least one knot")
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}")
        for a, b in itertools.pairwise(knots):
            if not b[0] > a[0]:
                raise ValueError(f"flight path times must increase (t = {b[0]:g} after {a[0]:g})")
        if any(not all(math.isfinite(v) for v in k) for k in knots):
            raise ValueError("flight path values must be finite")
        self.knots = knots
        self.interpolation = interpolation
        self._i = 0
        # unwrapped yaws (each knot's within pi of the previous one) and cubic tangents
        self._yaw = [knots[0][4]]
        for k in knots[1:]:
            self._yaw.append(self._yaw[-1] + math.remainder(k[4] - self._yaw[-1], 2 * math.pi))
        n = len(knots)
        self._tan: list[Vec3] = [(0.0, 0.0, 0.0)] * n
        for i in range(1, n - 1):
            a, b = knots[i - 1], knots[i + 1]
            dt = b[0] - a[0]
            self._tan[i] = ((b[1] - a[1]) / dt, (b[2] - a[2]) / dt, (b[3] - a[3]) / dt)

    @classmethod
    def load(cls, path: Path | str, interpolation: str = "linear") -> FlightPath:
        """CSV: `t_s,x_m,y_m,z_m[,yaw_rad]` per line (ENU; a header line and # comments are
        skipped); ValueError naming the line. A row without a yaw keeps the previous row's
        (the first: north, YAW_NORTH_ENU_RAD, the take-off heading)."""
        knots: list[tuple[float, float, float, float, float]] = []
        try:
            with Path(path).open(newline="") as fh:
                for n, row in enumerate(csv.reader(fh), start=1):
                    if not row or row[0].lstrip().startswith("#"):
                        continue
                    if n == 1 and not _is_number(row[0]):
                        continue
                    if len(row) not in (4, 5):
                        raise ValueError(f"{path}:{n}: needs t_s,x_m,y_m,z_m[,yaw_rad]")
                    try:
                        vals = [float(x) for x in row]
                    except ValueError:
                        raise ValueError(f"{path}:{n}: not a number") from None
                    if len(vals) == 4:
                        vals.append(knots[-1][4] if knots else YAW_NORTH_ENU_RAD)
                    knots.append((vals[0], vals[1], vals[2], vals[3], vals[4]))
        except OSError as e:
            raise ValueError(f"{path}: {e.strerror or e}") from None
        return cls(knots, interpolation)

    def setpoint(self, t_s: float) -> Setpoint:
        """The NED set-point at time t_s (board seconds)."""
        k = self.knots
        zero = (0.0, 0.0, 0.0)
        if t_s <= k[0][0] or len(k) == 1:
            return _sp(k[0][1:4], zero, zero, k[0][4])
        if t_s >= k[-1][0]:
            return _sp(k[-1][1:4], zero, zero, k[-1][4])
        i = self._i if k[self._i][0] <= t_s else 0
        while k[i + 1][0] < t_s:
            i += 1
        self._i = i
        a, b = k[i], k[i + 1]
        span = b[0] - a[0]
        u = (t_s - a[0]) / span
        yaw = self._yaw[i] + u * (self._yaw[i + 1] - self._yaw[i])
        if self.interpolation == "linear":
            pt = (a[1] + u * (b[1] - a[1]), a[2] + u * (b[2] - a[2]), a[3] + u * (b[3] - a[3]))
            vel = ((b[1] - a[1]) / span, (b[2] - a[2]) / span, (b[3] - a[3]) / span)
            return _sp(pt, vel, zero, yaw)
        ma, mb = self._tan[i], self._tan[i + 1]
        u2, u3 = u * u, u * u * u
        h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
        d00, d10, d01, d11 = 6 * u2 - 6 * u, 3 * u2 - 4 * u + 1, -6 * u2 + 6 * u, 3 * u2 - 2 * u
        s00, s10, s01, s11 = 12 * u - 6, 6 * u - 4, -12 * u + 6, 6 * u - 2
        pj: list[float] = []
        vj: list[float] = []
        aj: list[float] = []
        for j in range(3):
            pa, pb, ta, tb = a[j + 1], b[j + 1], span * ma[j], span * mb[j]
            pj.append(h00 * pa + h10 * ta + h01 * pb + h11 * tb)
            vj.append((d00 * pa + d10 * ta + d01 * pb + d11 * tb) / span)
            aj.append((s00 * pa + s10 * ta + s01 * pb + s11 * tb) / (span * span))
        return _sp(tuple(pj), tuple(vj), tuple(aj), yaw)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _sp(p_enu: tuple[float, ...], vel_enu: tuple[float, ...], acc_enu: tuple[float, ...],
        yaw_enu_rad: float) -> Setpoint:
    """An ENU point, velocity, acceleration and yaw -> the NED set-point."""
    return Setpoint((p_enu[1], p_enu[0], -p_enu[2]), (vel_enu[1], vel_enu[0], -vel_enu[2]),
                    (acc_enu[1], acc_enu[0], -acc_enu[2]), enu_yaw_to_ned(yaw_enu_rad))


class GeometricController:
    """Eq. 14-16 on a `Quadrotor` (NED/FRD); `update()` once per controller period."""

    def __init__(self, gains: FcGains, quad: Quadrotor) -> None:
        self.k = gains
        self.quad = quad
        #: the inertia the FC is tuned for: the vehicle as it took off (arm hanging)
        self.j_fc = [row[:] for row in quad.j_c]
        self.int_x = [0.0, 0.0, 0.0]
        self.int_r = [0.0, 0.0, 0.0]
        #: what the FC knows of the arm (for the feed-forward)
        self.arm = ArmMass.none()
        #: last outputs (thrust N, moments about V N*m, desired attitude rows, attitude error)
        self.thrust_n = quad.mass_kg * quad.g
        self.moment_nm: Vec3 = (0.0, 0.0, 0.0)
        self.e_r: Vec3 = (0.0, 0.0, 0.0)
        self.e_x: Vec3 = (0.0, 0.0, 0.0)
        # constants of update()
        k = gains
        self._kp, self._kv, self._ki = (tuple(k.k_p_per_s2), tuple(k.k_v_per_s),
                                        tuple(k.k_i_per_s3))
        self._kr, self._kw, self._kir = (tuple(k.k_r_per_s2), tuple(k.k_w_per_s),
                                         tuple(k.k_ir_per_s3))
        self._ff = k.arm_feedforward
        self._thrust_lo, self._thrust_hi = quad.p.thrust_min_n, quad.p.thrust_max_n
        self._i_lim = [k.i_limit_m_s2 / ki if ki > 0.0 else 0.0 for ki in k.k_i_per_s3]
        self._ir_lim = [k.ir_limit_rad_s2 / ki if ki > 0.0 else 0.0 for ki in k.k_ir_per_s3]
        self._tan_tilt = math.tan(k.max_tilt_rad)
        self._yaw = math.nan
        self._cy = self._sy = 0.0

    def reset_integrators(self) -> None:
        self.int_x = [0.0, 0.0, 0.0]
        self.int_r = [0.0, 0.0, 0.0]

    def update(self, sp: Setpoint, dt_s: float) -> None:
        """One control step toward `sp`: thrust and moments, then the rotor commands.

        Scalar Python, unrolled per axis (docs/simulator.md, "Cost"); the operations and
        their order are those of the vector form in the module docstring (and of
        `Quadrotor.allocate` / `command_thrusts` for the rotors)."""
        q = self.quad
        m, g = q.mass_kg, q.g
        r0, r1, r2 = q.rot
        r00, r01, r02 = r0
        r10, r11, r12 = r1
        r20, r21, r22 = r2
        cx, cy, cz = q.c_b
        wx, wy, wz = q.w_b
        # V's origin: the COM minus R c; its velocity: v_c minus R (w x c)
        pc, vc = q.p_c, q.v_c
        ux, uy, uz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
        p_d, v_d, a_d = sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2
        e0 = pc[0] - (r00 * cx + r01 * cy + r02 * cz) - p_d[0]
        e1 = pc[1] - (r10 * cx + r11 * cy + r12 * cz) - p_d[1]
        e2 = pc[2] - (r20 * cx + r21 * cy + r22 * cz) - p_d[2]
        ev0 = vc[0] - (r00 * ux + r01 * uy + r02 * uz) - v_d[0]
        ev1 = vc[1] - (r10 * ux + r11 * uy + r12 * uz) - v_d[1]
        ev2 = vc[2] - (r20 * ux + r21 * uy + r22 * uz) - v_d[2]
        self.e_x = (e0, e1, e2)
        (kp0, kp1, kp2), (kv0, kv1, kv2), (ki0, ki1, ki2) = self._kp, self._kv, self._ki
        ix = self.int_x
        i0, i1, i2 = ix
        if ki0 > 0.0 and abs(e0) < INTEGRATE_WITHIN_M:  # conditional: no windup
            lim = self._i_lim[0]
            u = i0 + e0 * dt_s
            u = u if u < lim else lim
            i0 = ix[0] = u if u > -lim else -lim
        if ki1 > 0.0 and abs(e1) < INTEGRATE_WITHIN_M:
            lim = self._i_lim[1]
            u = i1 + e1 * dt_s
            u = u if u < lim else lim
            i1 = ix[1] = u if u > -lim else -lim
        if ki2 > 0.0 and abs(e2) < INTEGRATE_WITHIN_M:
            lim = self._i_lim[2]
            u = i2 + e2 * dt_s
            u = u if u < lim else lim
            i2 = ix[2] = u if u > -lim else -lim
        a0 = -kp0 * e0 - kv0 * ev0 - ki0 * i0 + a_d[0]
        a1 = -kp1 * e1 - kv1 * ev1 - ki1 * i1 + a_d[1]
        az = -kp2 * e2 - kv2 * ev2 - ki2 * i2 + a_d[2] - g  # -g e3: the thrust holds the weight
        # tilt limit: at most max_tilt from the vertical, never pushing down
        az_min = -0.2 * g
        if az > az_min:
            az = az_min
        h = math.hypot(a0, a1)
        hmax = -az * self._tan_tilt
        if h > hmax:
            a0 *= hmax / h
            a1 *= hmax / h
        f0, f1, f2 = m * a0, m * a1, m * az
        f = -(f0 * r02 + f1 * r12 + f2 * r22)
        # R_d: b3 = -F_d/|F_d|, b2 = b3 x b1c / |.|, b1 = b2 x b3
        n = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        b30, b31, b32 = -f0 / n, -f1 / n, -f2 / n
        yaw = sp.yaw_rad
        if yaw != self._yaw:
            self._yaw = yaw
            self._cy, self._sy = math.cos(yaw), math.sin(yaw)
        c1, c2 = self._cy, self._sy
        u0, u1, u2 = b31 * 0.0 - b32 * c2, b32 * c1 - b30 * 0.0, b30 * c2 - b31 * c1
        n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        b20, b21, b22 = u0 / n, u1 / n, u2 / n
        b10, b11, b12 = b21 * b32 - b22 * b31, b22 * b30 - b20 * b32, b20 * b31 - b21 * b30
        # e_R = 1/2 (Rd^T R - R^T Rd)^v; (Rd^T R)_ij = b_i . (column j of R)
        er0 = 0.5 * ((b30 * r01 + b31 * r11 + b32 * r21) - (b20 * r02 + b21 * r12 + b22 * r22))
        er1 = 0.5 * ((b10 * r02 + b11 * r12 + b12 * r22) - (b30 * r00 + b31 * r10 + b32 * r20))
        er2 = 0.5 * ((b20 * r00 + b21 * r10 + b22 * r20) - (b10 * r01 + b11 * r11 + b12 * r21))
        self.e_r = (er0, er1, er2)
        # e_w = w - R^T Rd w_d, w_d = 0
        (kr0, kr1, kr2), (kw0, kw1, kw2), (kj0, kj1, kj2) = self._kr, self._kw, self._kir
        ir = self.int_r
        j0, j1, j2 = self._ir_lim
        if kj0 > 0.0:
            u = ir[0] + er0 * dt_s
            ir[0] = j0 if u > j0 else (-j0 if u < -j0 else u)
        if kj1 > 0.0:
            u = ir[1] + er1 * dt_s
            ir[1] = j1 if u > j1 else (-j1 if u < -j1 else u)
        if kj2 > 0.0:
            u = ir[2] + er2 * dt_s
            ir[2] = j2 if u > j2 else (-j2 if u < -j2 else u)
        l0 = -kr0 * er0 - kw0 * wx - kj0 * ir[0]
        l1 = -kr1 * er1 - kw1 * wy - kj1 * ir[1]
        l2 = -kr2 * er2 - kw2 * wz - kj2 * ir[2]
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self.j_fc
        hx = j00 * wx + j01 * wy + j02 * wz
        hy = j10 * wx + j11 * wy + j12 * wz
        hz = j20 * wx + j21 * wy + j22 * wz
        m0 = j00 * l0 + j01 * l1 + j02 * l2 + wy * hz - wz * hy
        m1 = j10 * l0 + j11 * l1 + j12 * l2 + wz * hx - wx * hz
        m2 = j20 * l0 + j21 * l1 + j22 * l2 + wx * hy - wy * hx
        ff = self._ff
        if ff:
            s = self.arm.moment_kg_m
            m0 += ff * (-s[1] / m) * f
            m1 += ff * (s[0] / m) * f
        self.thrust_n = f
        self.moment_nm = (m0, m1, m2)
        # Quadrotor.allocate + command_thrusts, inlined
        a, c, kf = q._a, q._km_kf, q._kf
        x, y, z = m0 / a, m1 / a, m2 / c
        lo, hi = self._thrust_lo, self._thrust_hi
        t1 = 0.25 * (f - x + y + z)
        t2 = 0.25 * (f + x - y + z)
        t3 = 0.25 * (f + x + y - z)
        t4 = 0.25 * (f - x - y - z)
        t1 = lo if t1 < lo else (hi if t1 > hi else t1)
        t2 = lo if t2 < lo else (hi if t2 > hi else t2)
        t3 = lo if t3 < lo else (hi if t3 > hi else t3)
        t4 = lo if t4 < lo else (hi if t4 > hi else t4)
        sqrt = math.sqrt
        q.rotor_cmd = [sqrt(t1 / kf) if t1 > 0.0 else 0.0, sqrt(t2 / kf) if t2 > 0.0 else 0.0,
                       sqrt(t3 / kf) if t3 > 0.0 else 0.0, sqrt(t4 / kf) if t4 > 0.0 else 0.0]
