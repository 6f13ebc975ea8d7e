"""Tendon route model of the emulated arm: what makes the tendon-length model (eq. 3) fail.

Each tendon runs from the motor spool (where the torque sensor and the encoder sit) through a
routing wrap to the base disk and on through the holes of the five gimbals. The host turns the
encoder into a length change ``r_nominal * angle``; the arm bends by the *path* length. This
module keeps, per tendon, the state that separates the two (docs/simulator.md, "Tendon route"):

* two elastic sections in series, proximal (spool, sensor flexure, routing) with stretch ``sp``
  and distal (through the arm) with stretch ``sd = L(q) - md``; the distal section's stiffness
  is its per-segment series compliance weighted by the capstan tension profile along the arm
  (``EA / sum_k c_k l_k``), so the stretch of every segment is counted;
* the routing point between them, with direction-dependent capstan friction plus a
  tension-independent breakaway (Euler-Eytelwein: ``T_out = T_in exp(+-mu wrap)``): while
  ``T_a exp(-mu w) - F0 <= T_m <= T_a exp(mu w) + F0`` the tendon sticks there (each section
  keeps its material), beyond it slips until the bound holds. That is stick-slip hysteresis:
  the distal section can go slack while the spool still reads up to ``F0`` of tension;
* in the arm the tension falls toward the tip when the tendon last slid toward the spool and
  rises toward it when it last slid toward the tip (``c_k = exp(-+mu w_k)``);
* viscoelastic creep of the UHMWPE line: a Kelvin-Voigt primary term (bounded) plus a
  Norton power-law secondary term (unbounded), both lengthening the distal material;
* the spool: layering (the radius grows with the wound angle, wound length
  ``r theta + g theta^2 / 2``) and a load-dependent slip while winding in (the length wound in
  falls short by ``slip_per_n * T_m`` of it); the encoder sees only the motor angle.

State codes per tendon (the step matrix of the plant is built and cached per code):
0 distal slack, 1 stick, 2 slipping toward the spool, 3 slipping toward the tip;
bit 2 is the direction of the last slip (0 toward the spool, 1 toward the tip).
"""

from __future__ import annotations

import math

from sim_board.plant_params import PlantParams

N = 4
SLACK, STICK, SLIP_IN, SLIP_OUT = 0, 1, 2, 3


class TendonRoute:
    """Per-tendon route state and its scalar update (called once per plant sub-step)."""

    def __init__(self, p: PlantParams, straight_length_m: float, n_joints: int) -> None:
        c_total = 1.0 / p.tendon_stiffness_n_per_m
        fp = p.tendon_proximal_fraction
        self.kp = 1.0 / (fp * c_total)
        self._c_distal = (1.0 - fp) * c_total
        self.mu = p.friction_coefficient
        self.rho = math.exp(p.friction_coefficient * p.base_routing_wrap_rad)
        self.f0 = p.tendon_breakaway_n
        self.ct = p.tendon_damping_ns_per_m
        self.rp = p.pulley_radius_m
        self.g_layer = p.spool_layer_growth_m_per_rad
        self.slip = p.spool_slip_per_n
        self.j_primary = p.creep_primary_m_per_n
        self.tau_primary = p.creep_primary_time_s
        self.creep_rate = p.creep_secondary_strain_rate_per_s * straight_length_m
        self.creep_ref = p.creep_reference_tension_n
        self.creep_n = p.creep_secondary_exponent
        self.n_joints = n_joints
        # the distal stiffness per slip direction (at the straight arm until relinearize)
        self.kd = [[1.0 / self._c_distal] * 2 for _ in range(N)]
        self.c_dir: list[list[float]] = [[1.0] * n_joints, [1.0] * n_joints]
        t0 = [p.tendon_stiffness_n_per_m * s for s in p.tendon_initial_stretch_m]
        self.sp = [t / self.kp for t in t0]
        self.md = [straight_length_m - t * self._c_distal for t in t0]
        self.state = [STICK if t > 0.0 else SLACK for t in t0]
        self.dirn = [0] * N
        self.creep_p = [0.0] * N  # primary creep elongation (m)
        self.creep_s = [0.0] * N  # secondary creep elongation (m)
        self.spool_slip_m = [0.0] * N  # length the spool failed to wind in (m)
        self.wound_m = [0.0] * N  # length actually wound in since t = 0 (m)
        self.t_arm = [0.0] * N  # tension entering the arm (after the routing), N

    # ------------------------------------------------------------------ linearisation
    def relinearize(self, wraps_rad: list[float], lengths_m: list[float]) -> None:
        """Capstan profile along the arm per direction, from the wrap at each gimbal (rad,
        from the base disk to the hole of that gimbal), and the distal stiffness it gives;
        the distal tension stays continuous across the new profile."""
        mu = self.mu
        c_in = [math.exp(-mu * w) for w in wraps_rad]
        c_out = [math.exp(mu * w) for w in wraps_rad]
        self.c_dir = [c_in, c_out]
        n = len(wraps_rad)
        k_new = (1.0 / (self._c_distal * sum(c_in) / n), 1.0 / (self._c_distal * sum(c_out) / n))
        for i in range(N):
            d = self.dirn[i]
            k_old = self.kd[i][d]
            sd = lengths_m[i] - self.md[i]
            if sd > 0.0 and k_old != k_new[d]:
                self.md[i] = lengths_m[i] - sd * k_old / k_new[d]
            self.kd[i] = [k_new[0], k_new[1]]

    def code(self) -> int:
        """The step-matrix key: state | dir << 2 per tendon, 4 bits each."""
        s, d = self.state, self.dirn
        return (s[0] | d[0] << 2) | (s[1] | d[1] << 2) << 4 | (s[2] | d[2] << 2) << 8 \
            | (s[3] | d[3] << 2) << 12

    def coefficients(self, code: int) -> tuple[list[float], list[float], list[float], list[int]]:
        """For a code: arm-side stiffness dT_a/dL, motor coupling dT_a/d(r theta), damping
        gate (1 while the distal section is taut) and the slip direction, per tendon."""
        kk, km, cc, dirs = [], [], [], []
        for i in range(N):
            s, d = (code >> 4 * i) & 3, (code >> (4 * i + 2)) & 1
            kd = self.kd[i][d]
            if s == SLACK:
                kk.append(0.0)
                km.append(0.0)
                cc.append(0.0)
            elif s == STICK:
                kk.append(kd)
                km.append(0.0)
                cc.append(1.0)
            else:
                k_eff = kd * self.kp / (self.kp + self.rho * kd) if s == SLIP_IN \
                    else kd * self.rho * self.kp / (kd + self.rho * self.kp)
                kk.append(k_eff)
                km.append(k_eff)
                cc.append(1.0)
            dirs.append(d)
        return kk, km, cc, dirs

    # ------------------------------------------------------------------ stepping
    def wind(self, i: int, theta_old: float, theta_new: float, tension_m: float) -> None:
        """The spool turns from theta_old to theta_new: wind in (or pay out) tendon i."""
        d = theta_new - theta_old
        dl = (self.rp + self.g_layer * 0.5 * (theta_old + theta_new)) * d
        if d > 0.0 and self.slip > 0.0 and tension_m > 0.0:
            lost = dl * min(1.0, self.slip * tension_m)
            dl -= lost
            self.spool_slip_m[i] += lost
        self.wound_m[i] += dl
        self.sp[i] += dl

    def resolve(self, i: int, length_m: float, ldot: float, omega_r: float,
                snapped: bool) -> float:
        """Stick or slip at the routing point; sets t_arm[i], returns the spool tension."""
        if snapped:
            self.state[i] = SLACK
            self.t_arm[i] = 0.0
            return 0.0
        sp = self.sp[i]
        d = self.dirn[i]
        kd = self.kd[i][d]
        kp, rho, f0 = self.kp, self.rho, self.f0
        sd = length_m - self.md[i]
        tm = kp * sp if sp > 0.0 else 0.0
        ta = kd * sd if sd > 0.0 else 0.0
        state = STICK
        if tm > rho * ta + f0:  # slides toward the spool
            if d:
                kd = self.kd[i][0]
                self.dirn[i] = 0
            s = sp + sd
            if kp * s <= f0:
                sp = f0 / kp
                sd = s - sp
            else:
                sd = (kp * s - f0) / (kp + rho * kd)
                sp = s - sd
            state = SLIP_IN
        elif ta > rho * tm + f0:  # slides toward the tip
            if not d:
                kd = self.kd[i][1]
                self.dirn[i] = 1
            s = sp + sd
            if kd * s <= f0:
                sd = f0 / kd
                sp = s - sd
            else:
                sp = (kd * s - f0) / (kd + rho * kp)
                sd = s - sp
            state = SLIP_OUT
        if state != STICK:
            self.sp[i] = sp
            self.md[i] = length_m - sd
            tm = kp * sp if sp > 0.0 else 0.0
        if sd > 0.0:
            ta = kd * sd + self.ct * (ldot + (omega_r if state >= SLIP_IN else 0.0))
            self.t_arm[i] = ta if ta > 0.0 else 0.0
            self.state[i] = state
        else:
            self.t_arm[i] = 0.0
            self.state[i] = SLACK
        return tm

    def substep(self, aux: list[float], h: float, am: float, w0: float, kload: float,
                theta: list[float], omega: list[float], cmd: list[float],
                stalled: list[bool], snapped: list[bool], tension: list[float],
                taut: list[bool]) -> int:
        """The motors (first-order speed response, linear torque-speed limit on the spool
        tension), the spool (`wind`), then stick or slip at the routing (`resolve`), inlined
        for speed; returns the state code. ``aux``: the plant's step output (path lengths
        0..3, their rates 10..13)."""
        rp, gl, slip, kp, rho, f0, ct = (self.rp, self.g_layer, self.slip, self.kp, self.rho,
                                         self.f0, self.ct)
        t_arm, sp_l, md_l, kd_l, dirn, state_l = (self.t_arm, self.sp, self.md, self.kd,
                                                  self.dirn, self.state)
        wound, slipped = self.wound_m, self.spool_slip_m
        slips = slip > 0.0
        code = 0
        for i in range(N):
            w_old = omega[i]
            if stalled[i]:
                w_new = 0.0
            else:
                v_hi = w0 - kload * tension[i]
                tgt = cmd[i]
                if tgt > v_hi:
                    tgt = v_hi
                w_new = w_old + (tgt - w_old) * am
                th_old = theta[i]
                d = 0.5 * (w_old + w_new) * h
                theta[i] = th_old + d
                dl = (rp + gl * (th_old + 0.5 * d)) * d
                if slips and d > 0.0:
                    lost = slip * tension[i]
                    lost = dl * (lost if lost < 1.0 else 1.0)
                    dl -= lost
                    slipped[i] += lost
                wound[i] += dl
                sp_l[i] += dl
            omega[i] = w_new
            if snapped[i]:
                state_l[i] = 0  # SLACK
                t_arm[i] = tension[i] = 0.0
                taut[i] = False
                code |= dirn[i] << (4 * i + 2)
                continue
            length = aux[i]
            sp = sp_l[i]
            di = dirn[i]
            kdi = kd_l[i]
            kd = kdi[di]
            sd = length - md_l[i]
            tm = kp * sp if sp > 0.0 else 0.0
            ta = kd * sd if sd > 0.0 else 0.0
            if tm > rho * ta + f0:  # slides toward the spool
                if di:
                    di = dirn[i] = 0
                    kd = kdi[0]
                s_tot = sp + sd
                if kp * s_tot <= f0:
                    sp = f0 / kp
                    sd = s_tot - sp
                else:
                    sd = (kp * s_tot - f0) / (kp + rho * kd)
                    sp = s_tot - sd
                st = 2  # SLIP_IN
            elif ta > rho * tm + f0:  # slides toward the tip
                if not di:
                    di = dirn[i] = 1
                    kd = kdi[1]
                s_tot = sp + sd
                if kd * s_tot <= f0:
                    sd = f0 / kd
                    sp = s_tot - sd
                else:
                    sp = (kd * s_tot - f0) / (kd + rho * kp)
                    sd = s_tot - sp
                st = 3  # SLIP_OUT
            else:
                st = 1  # STICK
            if st != 1:
                sp_l[i] = sp
                md_l[i] = length - sd
                tm = kp * sp if sp > 0.0 else 0.0
                if sd > 0.0:
                    ta = kd * sd + ct * (aux[10 + i] + rp * w_new)
                    ta = ta if ta > 0.0 else 0.0
                else:
                    ta = 0.0
                    st = 0  # SLACK
            elif sd > 0.0:
                ta = kd * sd + ct * (aux[10 + i] + 0.0)  # (+ 0.0: as before, -0.0 -> 0.0)
                ta = ta if ta > 0.0 else 0.0
            else:
                ta = 0.0
                st = 0
            t_arm[i] = ta
            state_l[i] = st
            tension[i] = tm
            taut[i] = tm > 0.0 and ta > 0.0
            code |= (st | di << 2) << (4 * i)
        return code

    def creep(self, dt_s: float) -> None:
        """Advance the creep of every tendon by dt_s (called every few sub-steps)."""
        jp, tau, rate, ref, nexp = (self.j_primary, self.tau_primary, self.creep_rate,
                                    self.creep_ref, self.creep_n)
        t_arm, cp, cs, md = self.t_arm, self.creep_p, self.creep_s, self.md
        primary = tau > 0.0
        k = dt_s / tau if primary else 0.0  # the same quotient as per tendon before
        for i in range(N):
            t = t_arm[i]
            dp = (jp * t - cp[i]) * k if primary else 0.0
            ds = rate * (t / ref) ** nexp * dt_s if rate > 0.0 and t > 0.0 else 0.0
            cp[i] += dp
            cs[i] += ds
            md[i] += dp + ds

    def settle(self, i: int, extra_wound_m: float, length_m: float) -> None:
        """Wind in ``extra_wound_m`` at once and share the stretch without friction (test and
        set-up helper: ``ArmPlant.set_motor_angles``)."""
        kd = self.kd[i][self.dirn[i]]
        sd = length_m - self.md[i]
        s = self.sp[i] + sd + extra_wound_m
        self.wound_m[i] += extra_wound_m
        t = s / (1.0 / self.kp + 1.0 / kd) if s > 0.0 else 0.0
        self.sp[i] = t / self.kp if s > 0.0 else s
        self.md[i] = length_m - (t / kd if s > 0.0 else 0.0)
        self.t_arm[i] = t
        self.state[i] = STICK if t > 0.0 else SLACK
