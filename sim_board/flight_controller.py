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


def enu_yaw_to_ned(yaw_enu_rad: float) -> float:
    """REP-103 yaw (from east, counter-clockwise) -> NED yaw (from north, clockwise)."""
    return math.remainder(0.5 * math.pi - yaw_enu_rad, 2.0 * math.pi)


class FlightPath:
    """A path in the world frame W (ENU, REP-103): knots (t_s, x, y, z, yaw), linear between
    them (velocity feed-forward = the segment's slope), held after the last knot."""

    def __init__(self, knots: list[tuple[float, float, float, float, float]]) -> None:
        if not knots:
            raise ValueError("a flight path needs at least one knot")
        for a, b in itertools.pairwise(knots):
            if not b[0] > a[0]:
                raise ValueError(f"flight path times must increase (t = {b[0]:g} after {a[0]:g})")
        if any(not all(math.isfinite(v) for v in k) for k in knots):
            raise ValueError("flight path values must be finite")
        self.knots = knots
        self._i = 0

    @classmethod
    def load(cls, path: Path | str) -> FlightPath:
        """CSV: `t_s,x_m,y_m,z_m[,yaw_rad]` per line (ENU; a header line and # comments are
        skipped); ValueError naming the line."""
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
                        vals.append(0.0)
                    knots.append((vals[0], vals[1], vals[2], vals[3], vals[4]))
        except OSError as e:
            raise ValueError(f"{path}: {e.strerror or e}") from None
        return cls(knots)

    def setpoint(self, t_s: float) -> Setpoint:
        """The NED set-point at time t_s (board seconds)."""
        k = self.knots
        if t_s <= k[0][0] or len(k) == 1:
            return _sp(k[0], (0.0, 0.0, 0.0))
        if t_s >= k[-1][0]:
            return _sp(k[-1], (0.0, 0.0, 0.0))
        i = self._i if k[self._i][0] <= t_s else 0
        while k[i + 1][0] < t_s:
            i += 1
        self._i = i
        a, b = k[i], k[i + 1]
        u = (t_s - a[0]) / (b[0] - a[0])
        span = b[0] - a[0]
        pt = tuple(a[j] + u * (b[j] - a[j]) for j in range(5))
        vel = ((b[1] - a[1]) / span, (b[2] - a[2]) / span, (b[3] - a[3]) / span)
        return _sp((pt[0], pt[1], pt[2], pt[3], pt[4]), vel)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _sp(k: tuple[float, float, float, float, float], vel_enu: Vec3) -> Setpoint:
    return Setpoint((k[2], k[1], -k[3]), (vel_enu[1], vel_enu[0], -vel_enu[2]), (0.0, 0.0, 0.0),
                    enu_yaw_to_ned(k[4]))


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: Vec3) -> Vec3:
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    return (a[0] / n, a[1] / n, a[2] / n)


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

    def reset_integrators(self) -> None:
        self.int_x = [0.0, 0.0, 0.0]
        self.int_r = [0.0, 0.0, 0.0]

    def update(self, sp: Setpoint, dt_s: float) -> None:
        """One control step toward `sp`: thrust and moments, then the rotor commands."""
        q, k = self.quad, self.k
        m, g = q.mass_kg, q.g
        x = q.position_v_ned()
        v = q.velocity_v_ned()
        ex = (x[0] - sp.pos_ned_m[0], x[1] - sp.pos_ned_m[1], x[2] - sp.pos_ned_m[2])
        ev = (v[0] - sp.vel_ned_m_s[0], v[1] - sp.vel_ned_m_s[1], v[2] - sp.vel_ned_m_s[2])
        self.e_x = ex
        a_cmd = [0.0, 0.0, 0.0]
        for i in range(3):
            ki = k.k_i_per_s3[i]
            if ki > 0.0 and abs(ex[i]) < INTEGRATE_WITHIN_M:  # conditional: no windup
                lim = k.i_limit_m_s2 / ki
                self.int_x[i] = max(-lim, min(lim, self.int_x[i] + ex[i] * dt_s))
            a_cmd[i] = (-k.k_p_per_s2[i] * ex[i] - k.k_v_per_s[i] * ev[i] - ki * self.int_x[i]
                        + sp.acc_ned_m_s2[i])
        a_cmd[2] -= g  # -g e3: the thrust holds the weight
        # tilt limit: at most max_tilt from the vertical, never pushing down
        az = min(a_cmd[2], -0.2 * g)
        h = math.hypot(a_cmd[0], a_cmd[1])
        hmax = -az * math.tan(k.max_tilt_rad)
        if h > hmax:
            a_cmd[0] *= hmax / h
            a_cmd[1] *= hmax / h
        fd: Vec3 = (m * a_cmd[0], m * a_cmd[1], m * az)
        r = q.rot
        re3 = (r[0][2], r[1][2], r[2][2])
        f = -(fd[0] * re3[0] + fd[1] * re3[1] + fd[2] * re3[2])
        b3 = _unit((-fd[0], -fd[1], -fd[2]))
        b1c = (math.cos(sp.yaw_rad), math.sin(sp.yaw_rad), 0.0)
        b2 = _unit(_cross(b3, b1c))
        b1 = _cross(b2, b3)
        rd = [[b1[0], b2[0], b3[0]], [b1[1], b2[1], b3[1]], [b1[2], b2[2], b3[2]]]
        # e_R = 1/2 (Rd^T R - R^T Rd)^v, A = Rd^T R: only its off-diagonal terms are needed
        def a_(i: int, j: int) -> float:
            return rd[0][i] * r[0][j] + rd[1][i] * r[1][j] + rd[2][i] * r[2][j]

        er = (0.5 * (a_(2, 1) - a_(1, 2)), 0.5 * (a_(0, 2) - a_(2, 0)),
              0.5 * (a_(1, 0) - a_(0, 1)))
        self.e_r = er
        wx, wy, wz = q.w_b  # e_w = w - R^T Rd w_d, w_d = 0
        j = self.j_fc
        kr, kw, kir_ = k.k_r_per_s2, k.k_w_per_s, k.k_ir_per_s3
        ir = self.int_r
        al = [0.0, 0.0, 0.0]
        for i, ew_i in enumerate((wx, wy, wz)):
            kir = kir_[i]
            if kir > 0.0:
                lim = k.ir_limit_rad_s2 / kir
                v_ = ir[i] + er[i] * dt_s
                ir[i] = lim if v_ > lim else (-lim if v_ < -lim else v_)
            al[i] = -kr[i] * er[i] - kw[i] * ew_i - kir * ir[i]
        j0, j1, j2 = j
        hx = j0[0] * wx + j0[1] * wy + j0[2] * wz
        hy = j1[0] * wx + j1[1] * wy + j1[2] * wz
        hz = j2[0] * wx + j2[1] * wy + j2[2] * wz
        mom = [j0[0] * al[0] + j0[1] * al[1] + j0[2] * al[2] + wy * hz - wz * hy,
               j1[0] * al[0] + j1[1] * al[1] + j1[2] * al[2] + wz * hx - wx * hz,
               j2[0] * al[0] + j2[1] * al[1] + j2[2] * al[2] + wx * hy - wy * hx]
        ff = k.arm_feedforward
        if ff:
            s = self.arm.moment_kg_m
            mom[0] += ff * (-s[1] / m) * f
            mom[1] += ff * (s[0] / m) * f
        self.thrust_n = f
        self.moment_nm = (mom[0], mom[1], mom[2])
        q.command_thrusts(q.allocate(f, mom[0], mom[1], mom[2]))
