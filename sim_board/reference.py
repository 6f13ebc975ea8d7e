"""Fine-step reference of the plant model: the same equations, no linearisation, RK4.

Used only to measure the accuracy of ``ArmPlant``'s fast integrator (tests and
``bench/bench_plant.py``). Every right-hand-side evaluation recomputes the exact
forward kinematics, mass matrix M(q), gravity and Euler torques, tendon path
lengths and Jacobians, capstan factors and the joint stop, and integrates the
motors' first-order speed response continuously. The base state is constant
during a reference run; faults are not modelled here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from sim_board.geometry import N_TENDONS, ArmModel
from sim_board.plant_params import PlantParams

FloatArray = NDArray[np.float64]
CommandFn = Callable[[float], FloatArray]


class ReferenceArm:
    """State x = [q (2n), v (2n), motor angle (4), motor speed (4)], integrated by RK4."""

    def __init__(
        self,
        params: PlantParams,
        g_eff_b: FloatArray | None = None,
        payload_kg: float | None = None,
        q0: FloatArray | None = None,
        motor_angle0: FloatArray | None = None,
    ) -> None:
        self.params = params
        self.model = ArmModel(params, payload_kg)
        n2 = self.model.ndof
        self.n2 = n2
        self.g_b = (
            np.array([0.0, 0.0, params.gravity_m_s2]) if g_eff_b is None else np.asarray(g_eff_b)
        )
        self.l0 = self.model.straight_tendon_length_m() - np.asarray(
            params.tendon_initial_stretch_m
        )
        self.x = np.zeros(2 * n2 + 8)
        if q0 is not None:
            self.x[:n2] = q0
        if motor_angle0 is not None:
            self.x[2 * n2:2 * n2 + 4] = motor_angle0
        self.time_s = 0.0

    def tensions(self, x: FloatArray) -> FloatArray:
        """Tendon tensions at state x (same slack/damping law as the plant)."""
        p = self.params
        n2 = self.n2
        q, v = x[:n2], x[n2:2 * n2]
        th_m, w_m = x[2 * n2:2 * n2 + 4], x[2 * n2 + 4:]
        tg = self.model.tendons(q)
        s = tg.length_m - self.l0 + p.pulley_radius_m * th_m
        sd = tg.jacobian @ v + p.pulley_radius_m * w_m
        t = p.tendon_stiffness_n_per_m * s + p.tendon_damping_ns_per_m * sd
        out: FloatArray = np.where(s > 0.0, np.maximum(t, 0.0), 0.0)
        return out

    def rhs(self, x: FloatArray, cmd: FloatArray) -> FloatArray:
        """dx/dt of the full nonlinear model (velocity-product terms excluded, as in the plant)."""
        p = self.params
        m = self.model
        n2 = self.n2
        q, v = x[:n2], x[n2:2 * n2]
        w_m = x[2 * n2 + 4:]
        kin = m.kinematics(q)
        pts, masses, bodies = m.mass_points(kin)
        jac = m.point_jacobians(kin, pts, bodies)
        mass = m.mass_matrix(kin, jac, masses)
        pmap, _, _ = m.gravity_maps(kin, jac, pts, masses, self.g_b)
        tg = m.tendons(q)
        atten = np.repeat(m.friction_attenuation(q), 2)
        tension = self.tensions(x)
        tau_lim, _ = m.joint_limit(q)
        tau = (
            -p.joint_stiffness_nm_per_rad * q
            - p.joint_damping_nms_per_rad * v
            + tau_lim
            + pmap @ self.g_b
            - (tg.jacobian * atten[None, :]).T @ tension
        )
        acc = np.linalg.solve(mass, tau)
        w0 = p.motor_no_load_speed_rad_s
        v_hi = w0 * (1.0 - tension * p.pulley_radius_m / p.motor_stall_torque_nm)
        tgt = np.minimum(np.clip(cmd, -w0, w0), v_hi)
        dw_m = (tgt - w_m) / p.motor_time_constant_s
        return np.concatenate([v, acc, w_m, dw_m])

    def run(self, duration_s: float, h_s: float, cmd_fn: CommandFn, record_every: int = 1
            ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Integrate for ``duration_s``; the command is held over each step of ``h_s``.

        Returns (times, states, tensions) sampled every ``record_every`` steps.
        """
        n_steps = round(duration_s / h_s)
        ts, xs, tens = [], [], []
        x = self.x
        for k in range(n_steps):
            t = self.time_s
            u = np.asarray(cmd_fn(t), dtype=float)
            k1 = self.rhs(x, u)
            k2 = self.rhs(x + 0.5 * h_s * k1, u)
            k3 = self.rhs(x + 0.5 * h_s * k2, u)
            k4 = self.rhs(x + h_s * k3, u)
            x = x + (h_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            self.time_s = (k + 1) * h_s
            if (k + 1) % record_every == 0:
                ts.append(self.time_s)
                xs.append(x.copy())
                tens.append(self.tensions(x))
        self.x = x
        return np.array(ts), np.array(xs), np.array(tens)


__all__ = ["N_TENDONS", "ReferenceArm"]


def scripted_command(t_s: float) -> FloatArray:
    """The scripted motor motion of the accuracy check (held over each 1 ms tick).

    0-0.6 s: M1 winds in / M3 pays out (bend toward T1); 0.6-1.2 s: M2 in / M4 out;
    then hold and let the payload swing out.
    """
    t = np.floor(t_s * 1000.0 + 1e-9) / 1000.0
    s = np.sin(np.pi * t / 0.6) ** 2
    if t < 0.6:
        return np.array([3.0 * s, 0.0, -3.0 * s, 0.0])
    if t < 1.2:
        return np.array([0.0, 3.0 * s, 0.0, -3.0 * s])
    return np.zeros(4)


def accuracy_check(
    params: PlantParams,
    duration_s: float = 2.0,
    ref_step_s: float = 5e-5,
    plant_step_s: float = 0.001,
    pitch_rad: float = 0.5,
) -> dict[str, float]:
    """Run ``ArmPlant`` and ``ReferenceArm`` on the scripted motion; return the max errors.

    The base is pitched by ``pitch_rad`` (constant) so that gravity bends the arm too.
    """
    from sim_board.base_motion import BaseState, euler_zyx_to_quat
    from sim_board.plant import ArmPlant

    base = BaseState(quat_wv_wxyz=euler_zyx_to_quat(0.0, pitch_rad, 0.0))
    plant = ArmPlant(params, seed=0)
    plant.step(plant_step_s, np.zeros(4), base)  # apply the base, then restart the comparison
    g_b = plant._z[plant._ig:plant._ig + 3].copy()
    ref = ReferenceArm(params, g_eff_b=g_b, q0=plant.truth().joint_angles_rad,
                       motor_angle0=plant.truth().motor_angle_rad)
    ref.x[ref.n2:2 * ref.n2] = plant.truth().joint_rates_rad_s
    ref.x[2 * ref.n2 + 4:] = plant.truth().motor_speed_rad_s
    t_start = plant.time_s
    n = round(duration_s / plant_step_s)
    q_pl, t_pl = [], []
    for _ in range(n):
        plant.step(plant_step_s, scripted_command(plant.time_s - t_start))
        tr = plant.truth()
        q_pl.append(tr.joint_angles_rad)
        t_pl.append(tr.tension_n)
    every = round(plant_step_s / ref_step_s)
    _, xs, tens = ref.run(duration_s, ref_step_s, scripted_command, record_every=every)
    q_ref = xs[:, :ref.n2]
    err_q = np.abs(np.array(q_pl) - q_ref)
    err_t = np.abs(np.array(t_pl) - tens)
    return {
        "max_joint_angle_error_rad": float(err_q.max()),
        "max_joint_angle_rad": float(np.abs(q_ref).max()),
        "max_tension_error_n": float(err_t.max()),
        "max_tension_n": float(tens.max()),
        "rms_tension_error_n": float(np.sqrt(np.mean(err_t**2))),
        "max_tip_angle_rad": float(np.abs(q_ref.reshape(len(q_ref), -1, 2).sum(axis=1)).max()),
        "n_relinearizations": float(plant.n_relinearizations),
    }
