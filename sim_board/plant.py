"""Plant physics of the emulated AeCoM board: arm, tendons, motors, sensors, faults, truth.

Model (see ``docs/simulator.md``): a 5-gimbal pseudo-rigid-body chain (10 DOF, ``Rx(alpha) @
Ry(beta)`` per joint, springs and dampers per axis), gravity and the base's inertial forces on
every segment and on the payload, four elastic tendons whose exact 3-D path lengths give the
joint torques by virtual work (``tau = -J_l^T T``, attenuated by capstan friction in the disk
holes), four velocity-commanded servos with a first-order response and a linear torque-speed
limit, torque sensors on a 12-bit ADC and two IMUs following eq. 4.

Integrator: a linearised theta-method (``integrator_theta``; 0.5 = trapezoidal)

    (M + th*h*C + th^2*h^2*K) dv = h*f(q, v, u) - th*h^2*K v,   dq = h*(v + th*dv)

with the mass matrix M, Jacobians, gravity Hessian and tendon geometric stiffness frozen at a
linearisation point that is refreshed whenever a joint has moved more than
``relinearize_threshold_rad`` (or after ``relinearize_max_interval_s``).
The sensors and the ground truth are in ``sim_board.plant_readout`` (a mixin of the same
object). Between refreshes the whole step is one affine map, precomputed as a matrix, so
a 1 ms step is a single 43x41 mat-vec plus ~40 lines of scalar Python for the
motors and the tendon tensions (which stay nonlinear: slack, damping, stall).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from sim_board.base_motion import BaseMotion, BaseState, PushDisturbance
from sim_board.geometry import N_TENDONS, ArmModel
from sim_board.plant_api import PlantFactory
from sim_board.plant_params import PlantParams, load_plant_params
from sim_board.plant_readout import RX_PI, GroundTruth, PlantReadout
from sim_board.sensors import make_sensors
from sim_board.tendon import TendonRoute

__all__ = [
    "ArmPlant",
    "BaseMotion",
    "BaseState",
    "GroundTruth",
    "PlantParams",
    "PushDisturbance",
    "load_plant_params",
]

FloatArray = NDArray[np.float64]
_RX_PI = RX_PI


class ArmPlant(PlantReadout):
    """The emulated arm. Call ``step`` once per firmware tick; read sensors in between.

    Conventions: motor velocity > 0 winds the tendon in (free length shrinks by
    ``pulley_radius_m * angle``). Tendon/motor indices are 0..3 = T1..T4 / M1..M4.
    """

    def __init__(self, params: PlantParams | None = None, seed: int = 0) -> None:
        p = load_plant_params() if params is None else params
        self.params = p
        self.model = ArmModel(p)
        n2 = self.model.ndof
        self._n2 = n2
        # z = [q, v, T(4), w_motor(4), g_eff(3), dw_base(3), F_ext(3), M_ext(3), 1]
        self._iT = 2 * n2
        self._iw = self._iT + 4
        self._ig = self._iw + 4
        self._idw = self._ig + 3
        self._iF = self._idw + 3
        self._iM = self._iF + 3
        self._nz = self._iM + 3 + 1
        # out = [q', v', L(4), p_tip(3), dth_tip(3), Ldot(4), v_tip(3), w_tip(3), a_tip(3)]
        self._nout = 2 * n2 + 23
        self._z = np.zeros(self._nz)
        self._z[-1] = 1.0
        self._out = np.zeros(self._nout)
        self._aux: list[float] = [0.0] * 23

        self._torque_adc, self._imu_ee, self._imu_base = make_sensors(p, seed)

        # motors and tendons (plain Python lists: 4 scalars are cheaper than numpy)
        self._rp = p.pulley_radius_m
        self._kt = p.tendon_stiffness_n_per_m
        self._ct = p.tendon_damping_ns_per_m
        self._w0 = p.motor_no_load_speed_rad_s
        self._stall = p.motor_stall_torque_nm
        l_straight = self.model.straight_tendon_length_m()
        self._l0 = [l_straight - s for s in p.tendon_initial_stretch_m]
        self._theta_m = [0.0] * 4
        self._omega_m = [0.0] * 4
        self._tension = [0.0] * 4
        self._taut = [False] * 4
        self._stalled = [False] * 4
        self._snapped = [False] * 4
        self._cmd = [0.0] * 4
        self._route = (TendonRoute(p, l_straight, self.model.n) if p.tendon_route_model == 1
                       else None)
        self._t_arm = self._tension if self._route is None else self._route.t_arm
        self._time_s = 0.0
        self._payload_kg = p.payload_kg

        # base
        self._base = BaseState()
        self._base_rot_wv: list[list[float]] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        self._g_b = [0.0, 0.0, p.gravity_m_s2]  # (g - a_V) in B
        self._w_b = [0.0, 0.0, 0.0]
        self._dw_b = [0.0, 0.0, 0.0]
        self._f_base_v = [0.0, 0.0, p.gravity_m_s2]
        self._w_base_v = [0.0, 0.0, 0.0]
        # disturbance
        self._dist_force = (0.0, 0.0, 0.0)
        self._dist_torque = (0.0, 0.0, 0.0)
        self._dist_frame: Literal["B", "W"] = "B"
        self._dist_body: int | None = None
        self._dist_until_s = math.inf

        # linearisation state
        self._h = 0.0
        self._alpha_m = 0.0
        self._step_cache: dict[tuple[int, float], FloatArray] = {}
        self._mask = 0
        self._y = np.zeros((self._nout, self._nz))
        self._eye = np.eye(n2)
        self._diag = np.diag_indices(n2)
        blk = [(2 * k + a, 2 * k + b) for k in range(self.model.n) for a in (0, 1) for b in (0, 1)]
        self._blk_rows = np.array([r for r, _ in blk])
        self._blk_cols = np.array([c for _, c in blk])
        self._q0, self._q0_list = np.zeros(n2), [0.0] * n2
        self._since_lin_s = 0.0
        self._check_count = 0
        self._lin_stale = False
        self._lin_threshold = p.relinearize_threshold_rad
        self._lin_g_threshold2 = (p.relinearize_threshold_rad * p.gravity_m_s2) ** 2
        self._gravity = p.gravity_m_s2
        self._lin_max_interval = p.relinearize_max_interval_s
        self._g0 = [0.0, 0.0, p.gravity_m_s2]
        self._n2x2 = 2 * n2
        self._last_dt = -1.0
        self._last_split = (1, 0.0)
        self._enc_scale = p.encoder_counts_per_rev / (2.0 * math.pi)
        self._kload = p.motor_no_load_speed_rad_s * p.pulley_radius_m / p.motor_stall_torque_nm
        self.n_relinearizations = 0
        self._apply_base(self._base)
        self._relinearize()

    # ================================================================== properties
    @property
    def time_s(self) -> float:
        """Simulated time since construction."""
        return self._time_s

    @property
    def payload_kg(self) -> float:
        """Current payload mass at the EE."""
        return self._payload_kg

    # ================================================================== faults / inputs
    def set_payload(self, mass_kg: float) -> None:
        """Change the EE payload (0 .. payload_max_kg); takes effect immediately."""
        if not 0.0 <= mass_kg <= self.params.payload_max_kg:
            raise ValueError(f"payload must be in [0, {self.params.payload_max_kg}] kg")
        self._payload_kg = float(mass_kg)
        self.model.payload_kg = float(mass_kg)
        self._relinearize()

    def snap_tendon(self, i: int) -> None:
        """Tendon i (0..3 = T1..T4) breaks: its tension is 0 from now on, forever."""
        self._check_index(i)
        self._snapped[i] = True
        mask = self._update_tensions()
        if self._h > 0.0:
            self._select(mask, self._h)
        else:
            self._mask = mask

    def stall_motor(self, i: int, stalled: bool = True) -> None:
        """Motor i (0..3) sticks (speed 0, holds its angle against any load) or is freed."""
        self._check_index(i)
        self._stalled[i] = bool(stalled)
        if stalled:
            self._omega_m[i] = 0.0

    def set_disturbance(
        self,
        force_n: Sequence[float] | NDArray[np.float64] | None = None,
        torque_nm: Sequence[float] | NDArray[np.float64] | None = None,
        *,
        frame: Literal["B", "W"] = "B",
        body: int | None = None,
        duration_s: float | None = None,
    ) -> None:
        """External force (N) and torque (N*m) on the arm, e.g. a person pushing it.

        Applied at the EE (``body=None``) or at the centre of body ``body`` (0..n-1,
        the rigid piece after gimbal ``body``), expressed in B or in W. It stays
        until changed, cleared, or ``duration_s`` has elapsed.
        """
        f = (0.0, 0.0, 0.0) if force_n is None else tuple(float(x) for x in force_n)
        t = (0.0, 0.0, 0.0) if torque_nm is None else tuple(float(x) for x in torque_nm)
        if len(f) != 3 or len(t) != 3:
            raise ValueError("force_n and torque_nm must have 3 components")
        if body is not None and not 0 <= body < self.params.n_segments:
            raise ValueError(f"body must be None or 0..{self.params.n_segments - 1}")
        if frame not in ("B", "W"):
            raise ValueError("frame must be 'B' or 'W'")
        self._dist_force = (f[0], f[1], f[2])
        self._dist_torque = (t[0], t[1], t[2])
        self._dist_frame = frame
        self._dist_until_s = math.inf if duration_s is None else self._time_s + duration_s
        if body != self._dist_body:
            self._dist_body = body
            self._relinearize()
        self._write_disturbance()

    def clear_disturbance(self) -> None:
        """Remove the external force and torque."""
        self.set_disturbance(None, None, body=self._dist_body)

    @staticmethod
    def _check_index(i: int) -> None:
        if not 0 <= i < N_TENDONS:
            raise ValueError("tendon/motor index must be 0..3 (T1..T4)")

    # ================================================================== base
    def _apply_base(self, base: BaseState) -> None:
        """Store the UAV state and write the uniform inertial field into z."""
        self._base = base
        w, x, y, z = base.quat_wv_wxyz
        nq = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w * nq, x * nq, y * nq, z * nq
        r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
        r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
        r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
        self._base_rot_wv = [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]
        g = self._gravity
        ax, ay, az = base.accel_w_m_s2
        d0, d1, d2 = -ax, -ay, -g - az  # g_W - a_W, then in V:
        v0 = r00 * d0 + r10 * d1 + r20 * d2
        v1 = r01 * d0 + r11 * d1 + r21 * d2
        v2 = r02 * d0 + r12 * d1 + r22 * d2
        self._f_base_v = [-v0, -v1, -v2]  # specific force of the base IMU
        wx, wy, wz = base.omega_v_rad_s
        ex, ey, ez = base.omega_dot_v_rad_s2
        self._w_base_v = [float(wx), float(wy), float(wz)]
        wb = [float(wx), -float(wy), -float(wz)]  # R_B^V = diag(1, -1, -1)
        dwb = [float(ex), -float(ey), -float(ez)]
        self._g_b = [v0, -v1, -v2]
        self._w_b = wb
        self._dw_b = dwb
        rotating = wx != 0.0 or wy != 0.0 or wz != 0.0 or ex != 0.0 or ey != 0.0 or ez != 0.0
        self._base_rotating = rotating
        # uniform part of g - a_point:  g - a_V + dw x o_V + w x (w x o_V), o_V = (0, 0, oz)
        gu = [v0, -v1, -v2]
        if rotating:
            oz = -self.params.d_base_m
            bx, by, bz = wb
            wo0, wo1 = by * oz, -bx * oz
            gu[0] += dwb[1] * oz - bz * wo1
            gu[1] += -dwb[0] * oz + bz * wo0
            gu[2] += bx * wo1 - by * wo0
        ig = self._ig
        self._z[ig:ig + 6] = gu + dwb
        g0 = self._g0
        dg2 = (gu[0] - g0[0]) ** 2 + (gu[1] - g0[1]) ** 2 + (gu[2] - g0[2]) ** 2
        if dg2 > self._lin_g_threshold2:
            self._lin_stale = True  # gravity Hessian is taken at the linearisation's g
        if self._dist_frame == "W":
            self._write_disturbance()

    def _write_disturbance(self) -> None:
        f, t = self._dist_force, self._dist_torque
        if self._dist_frame == "W":
            r = self._base_rot_wv

            def to_b(v: tuple[float, float, float]) -> list[float]:
                vv = [r[0][j] * v[0] + r[1][j] * v[1] + r[2][j] * v[2] for j in range(3)]
                return [vv[0], -vv[1], -vv[2]]

            fb, tb = to_b(f), to_b(t)
        else:
            fb, tb = list(f), list(t)
        self._z[self._iF:self._iF + 3] = fb
        self._z[self._iM:self._iM + 3] = tb

    # ================================================================== linearisation
    def _relinearize(self) -> None:
        """Recompute geometry, mass matrix, gravity maps and the step matrices at q."""
        m = self.model
        p = self.params
        n, n2 = m.n, self._n2
        z = self._z
        q = z[:n2].copy()
        v = z[n2:2 * n2]
        kin = m.kinematics(q)
        dist_body = n - 1 if self._dist_body is None else self._dist_body
        dist_pt = kin.tip_pos if self._dist_body is None else kin.body_com[self._dist_body]
        # mass points (body centres, payload), then the tip and the disturbance point
        all_pts = np.vstack([kin.body_com, kin.payload_pos, kin.tip_pos, dist_pt])
        all_bodies = np.array([*range(n), n - 1, n - 1, dist_body])
        pts = all_pts[: n + 1]
        masses = np.append(m.body_mass, m.payload_kg)
        jac_all = m.point_jacobians(kin, all_pts, all_bodies)
        jac = jac_all[:, :, : n + 1]
        j_tip = jac_all[:, :, n + 1].T  # (3, n2)
        j_dist = jac_all[:, :, n + 2].T
        j_w_tip = kin.axes.T  # (3, n2): every axis turns the EE
        j_w_dist = (kin.axes * m.axis_body_mask[:, dist_body][:, None]).T
        g_unif = z[self._ig:self._ig + 3].copy()
        mass = m.mass_matrix(kin, jac, masses)
        pmap, hess_g, emap = m.gravity_maps(kin, jac, pts, masses, g_unif)
        tg = m.tendons(q)
        route = self._route
        if route is None:
            atten = np.tile(m.friction_attenuation(q), (N_TENDONS, 1))
            self._a_dir = [tg.jacobian * np.repeat(atten[0], 2)[None, :]] * 2
        else:  # capstan profile per slip direction (relative to the tension entering the arm)
            route.relinearize(m.joint_wraps(q), tg.length_m.tolist())
            c_dir = [np.repeat(np.array(c), 2)[None, :] for c in route.c_dir]
            self._a_dir = [tg.jacobian * c for c in c_dir]
            atten = np.array([route.c_dir[d] for d in route.dirn])
        a_t = self._a_dir[0]  # friction-attenuated dL/dq
        tau_lim, k_lim = m.joint_limit(q)

        self._q0 = q
        self._q0_list = q.tolist()
        self._j_l = tg.jacobian
        self._a_t = a_t
        self._l_lin = tg.length_m
        self._atten = atten
        self._rot_se0 = (kin.rot[-1] @ _RX_PI).T.tolist()  # R_S^B at q0 (S = EE IMU)
        self._j_tip = j_tip
        self._tip0 = kin.tip_pos.tolist()
        self._j_w_tip = j_w_tip
        self._mass = mass
        # exact aux at the new linearisation point, then tensions from exact lengths
        self._j_aux = np.vstack([tg.jacobian, j_tip, j_w_tip])  # rows of L, p_tip, dth_tip
        self._aux0 = np.concatenate([tg.length_m, kin.tip_pos, np.zeros(3)]) - self._j_aux @ q
        aux = np.concatenate(
            [tg.length_m, kin.tip_pos, np.zeros(3), self._j_aux @ v, np.asarray(self._aux[20:23])]
        )
        self._aux = aux.tolist()
        mask = self._update_tensions()

        # tendon geometric stiffness at the current tensions: sum_i T_i c_ik d2L_i/dq_k^2
        tc = np.array(self._t_arm)[:, None] * atten  # (4, n)
        blocks = np.einsum("ik,ikab->kab", tc, tg.hessian_blocks)
        k_geo = k_lim - hess_g  # stiffness of the stop, gravity and tendon geometry
        k_geo[self._blk_rows, self._blk_cols] += blocks.ravel()
        kj = p.joint_stiffness_nm_per_rad
        cj = p.joint_damping_nms_per_rad
        # f = F_q q + F_v v + B u + c  (u = [T, w_m, g, dw, F, M]); stiffness without tendons:
        k_lin = k_geo.copy()
        k_lin[self._diag] += kj
        self._k_lin = k_lin
        self._c_lin = cj
        # h-independent blocks of the right-hand side  h*f(q, v, u) (times 1/h)
        base = np.zeros((n2, self._nz))
        base[:, :n2] = -k_lin
        base[self._diag[0], n2 + self._diag[1]] = -cj
        base[:, self._iT:self._iT + 4] = -a_t.T
        base[:, self._ig:self._ig + 3] = pmap
        base[:, self._idw:self._idw + 3] = emap
        base[:, self._iF:self._iF + 3] = j_dist.T
        base[:, self._iM:self._iM + 3] = j_w_dist.T
        base[:, -1] = tau_lim + k_geo @ q
        self._rhs_base = base
        self._step_cache = {}
        self._since_lin_s = 0.0
        self._check_count = 0
        self._lin_stale = False
        self._g0 = g_unif.tolist()
        self.n_relinearizations += 1
        self._mask = mask
        if self._h > 0.0:
            self._select(mask, self._h)

    def _build_step(self, mask: int, h: float) -> FloatArray:
        """The affine step map out = Y @ z for a taut-tendon pattern and a step h.

        theta-method: (M + th h C + th^2 h^2 K) dv = h f - th h^2 K v, dq = h (v + th dv),
        where K, C include the axial stiffness/damping of the taut tendons, and the
        tension change from the motors over th*h is added to f.
        With the route model (`sim_board.tendon`), ``mask`` is its state code: the stiffness,
        motor coupling and capstan profile of each tendon follow its stick/slip state.
        """
        n2 = self._n2
        th = self.params.integrator_theta
        if self._route is None:
            taut = [float((mask >> i) & 1) for i in range(N_TENDONS)]
            kk = km = [self._kt * t for t in taut]
            a_t = self._a_dir[0].T
        else:
            kk, km, taut, dirs = self._route.coefficients(mask)
            a_t = np.stack([self._a_dir[d][i] for i, d in enumerate(dirs)], axis=1)
        aj = (a_t * np.array(taut)[None, :]) @ self._j_l
        k_eff = self._k_lin + (a_t * np.array(kk)[None, :]) @ self._j_l
        c_eff = self._ct * aj
        c_eff[self._diag] += self._c_lin
        s = np.linalg.inv(self._mass + (th * h) * c_eff + (th * h) ** 2 * k_eff)
        rhs = h * self._rhs_base
        rhs[:, self._iT:self._iT + 4] = -h * a_t
        rhs[:, n2:2 * n2] -= (th * h * h) * k_eff
        rhs[:, self._iw:self._iw + 4] = -(th * h * h * self._rp) * (a_t * np.array(km)[None, :])
        x = s @ rhs  # dv = X @ z
        acc_rows = (self._j_tip / h) @ x
        y_q = (th * h) * x
        y_q[:, :n2] += self._eye
        y_q[:, n2:2 * n2] += h * self._eye
        y_v = x
        y_v[:, n2:2 * n2] += self._eye
        aux_q = self._j_aux @ y_q
        aux_q[:, -1] += self._aux0
        return np.vstack([y_q, y_v, aux_q, self._j_aux @ y_v, acc_rows])

    def _select(self, mask: int, h: float) -> None:
        key = (mask, h)
        y = self._step_cache.get(key)
        if y is None:
            y = self._build_step(mask, h)
            self._step_cache[key] = y
        self._y = y
        self._mask = mask
        if h != self._h:
            self._h = h
            self._alpha_m = 1.0 - math.exp(-h / self.params.motor_time_constant_s)

    # ================================================================== stepping
    def _update_tensions(self) -> int:
        """Tendon tensions from the current path lengths and motor angles; returns the taut mask."""
        aux = self._aux
        kt, ct, rp = self._kt, self._ct, self._rp
        route = self._route
        if route is not None:
            for i in range(N_TENDONS):
                self._tension[i] = route.resolve(i, aux[i], aux[10 + i], rp * self._omega_m[i],
                                                 self._snapped[i])
                self._taut[i] = self._t_arm[i] > 0.0 and self._tension[i] > 0.0
            return route.code()
        mask = 0
        for i in range(N_TENDONS):
            s = aux[i] - self._l0[i] + rp * self._theta_m[i]
            if self._snapped[i] or s <= 0.0:
                self._tension[i] = 0.0
                self._taut[i] = False
            else:
                t = kt * s + ct * (aux[10 + i] + rp * self._omega_m[i])
                self._tension[i] = t if t > 0.0 else 0.0
                self._taut[i] = True
                mask |= 1 << i
        return mask

    def step(
        self,
        dt_s: float,
        motor_velocity_cmd_rad_s: Sequence[float] | NDArray[np.float64],
        base: BaseState | None = None,
    ) -> None:
        """Advance the plant by ``dt_s`` with the motor speed commands (rad/s, >0 = wind in).

        ``base`` (optional) is the UAV state for this step; ``None`` keeps the last one.
        Steps longer than ``max_substep_s`` are split into equal sub-steps.
        """
        if base is not None and base is not self._base:
            self._apply_base(base)
        c = motor_velocity_cmd_rad_s  # unrolled for the 4 motors: no list comprehensions
        if len(c) != N_TENDONS:
            raise ValueError("motor_velocity_cmd_rad_s must have 4 entries")
        c0, c1, c2, c3 = c.tolist() if isinstance(c, np.ndarray) else map(float, c)
        w0, nw0 = self._w0, -self._w0
        self._cmd = [w0 if c0 > w0 else (nw0 if c0 < nw0 else c0),
                     w0 if c1 > w0 else (nw0 if c1 < nw0 else c1),
                     w0 if c2 > w0 else (nw0 if c2 < nw0 else c2),
                     w0 if c3 > w0 else (nw0 if c3 < nw0 else c3)]
        if dt_s == self._last_dt:
            n_sub, h = self._last_split
        else:
            if not dt_s > 0.0:
                raise ValueError("dt_s must be > 0")
            max_h = self.params.max_substep_s
            n_sub = 1 if dt_s <= max_h * (1.0 + 1e-9) else math.ceil(dt_s / max_h - 1e-9)
            h = dt_s / n_sub
            self._last_dt = dt_s
            self._last_split = (n_sub, h)
        if h != self._h:
            self._select(self._mask, h)
        if n_sub == 1:
            self._substep(h)
        else:
            for _ in range(n_sub):
                self._substep(h)

    def _substep(self, h: float) -> None:
        """One step: the affine mechanics map, then motors and tensions in scalar Python."""
        z = self._z
        tension = self._tension
        omega = self._omega_m
        z[self._iT:self._iw + 4] = self._t_arm + omega
        out = self._out
        np.dot(self._y, z, out=out)
        n4 = self._n2x2
        z[:n4] = out[:n4]
        aux = out[n4:].tolist()
        self._aux = aux
        if self._route is not None:
            mask = self._route.substep(aux, h, self._alpha_m, self._w0, self._kload,
                                       self._theta_m, omega, self._cmd, self._stalled,
                                       self._snapped, tension, self._taut)
            if mask != self._mask:
                self._select(mask, h)
            self._after_substep(h)
            return
        # motors: first-order speed response, linear torque-speed limit; then tensions
        rp, w0, kload, am = self._rp, self._w0, self._kload, self._alpha_m
        kt, ct = self._kt, self._ct
        theta, cmd, l0 = self._theta_m, self._cmd, self._l0
        stalled, snapped, taut = self._stalled, self._snapped, self._taut
        mask = 0
        for i in range(N_TENDONS):
            w_old = omega[i]
            if stalled[i]:
                w_new = 0.0
            else:
                v_hi = w0 - kload * tension[i]
                tgt = cmd[i]
                if tgt > v_hi:
                    tgt = v_hi
                w_new = w_old + (tgt - w_old) * am
                theta[i] += 0.5 * (w_old + w_new) * h
            omega[i] = w_new
            s = aux[i] - l0[i] + rp * theta[i]
            if s <= 0.0 or snapped[i]:
                tension[i] = 0.0
                taut[i] = False
            else:
                t = kt * s + ct * (aux[10 + i] + rp * w_new)
                tension[i] = t if t > 0.0 else 0.0
                taut[i] = True
                mask |= 1 << i
        if mask != self._mask:
            self._select(mask, h)
        self._after_substep(h)

    def _after_substep(self, h: float) -> None:
        """Clock, the end of a timed disturbance, creep and the re-linearisation check."""
        z = self._z
        self._time_s += h
        if self._dist_until_s <= self._time_s:
            self._dist_until_s = math.inf
            self._dist_force = (0.0, 0.0, 0.0)
            self._dist_torque = (0.0, 0.0, 0.0)
            self._write_disturbance()
        self._check_count += 1
        if self._check_count >= 4:
            self._check_count = 0
            self._since_lin_s += 4 * h
            if self._route is not None:
                self._route.creep(4 * h)
            if self._lin_stale or self._since_lin_s >= self._lin_max_interval or self._moved(z):
                self._relinearize()

    def _moved(self, z: FloatArray) -> bool:
        """max |q - q0| > threshold, scanned in scalars (cheaper than 3 numpy calls); on a hit
        numpy's own max decides, so a NaN gives the same answer as before."""
        thr, nthr = self._lin_threshold, -self._lin_threshold
        for a, b in zip(z[: self._n2].tolist(), self._q0_list, strict=True):
            if (d := a - b) > thr or d < nthr:
                return float(np.abs(z[: self._n2] - self._q0).max()) > thr
        return False

    # ================================================================== helpers for tests
    def set_joint_state(
        self,
        q_rad: Sequence[float] | FloatArray,
        qd_rad_s: Sequence[float] | FloatArray | None = None,
    ) -> None:
        """Teleport the arm to a configuration (tests, scenario set-up)."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self._n2,):
            raise ValueError(f"q_rad must have shape ({self._n2},)")
        self._z[: self._n2] = q
        self._z[self._n2:2 * self._n2] = 0.0 if qd_rad_s is None else np.asarray(qd_rad_s, float)
        self._relinearize()

    def set_motor_angles(self, angles_rad: Sequence[float] | FloatArray) -> None:
        """Set the motor angles (e.g. to pretension the tendons at start-up in tests)."""
        a = [float(x) for x in angles_rad]
        if len(a) != N_TENDONS:
            raise ValueError("need 4 motor angles")
        if self._route is not None:  # wound in at once, the stretch shared without friction
            for i in range(N_TENDONS):
                self._route.settle(i, self._rp * (a[i] - self._theta_m[i]), self._aux[i])
        self._theta_m = a
        self._relinearize()


#: ArmPlant is a `sim_board.plant_api.Plant` (checked by mypy)
_FACTORY: PlantFactory = ArmPlant
