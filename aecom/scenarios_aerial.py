"""The aerial scenarios (issue 15, item 4; docs/aerial_scenarios.md): the arm under the flying
base, the daemon taking the UAV's pose from the flight controller over MAVLink.

- `fig15`: a predefined tracking flight where the UAV and the arm move together; the EE
  follows a world-frame path (`WorldEeTarget`), scored from the truth (the truth's UAV pose
  composed with the plant's EE) against the desired path;
- `<fixed-base scenario>_hover`: the swings (Fig. 10, 12), the 500 g lift (Fig. 11, with its
  rotor thrust margin) and the grasp (Fig. 16, after an approach flight) with the base free.

Each scenario's `launch` hook writes the run's flight path (the board's `--flight-path`, so a
lockstep run repeats bit for bit) and picks the UDP port of the FC's MAVLink link
(`aecom-board --fc-url udpout:...`, the scenario process's `--fc udp:...`).
"""

from __future__ import annotations

import dataclasses
import math
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aecom.scenarios import (
    LIFT,
    Plan,
    Row,
    RunContext,
    Scenario,
    Steps,
    grasp_scenario,
    swing_scenario,
)
from aecom.series import FloatArray, truth_at
from host_daemon.api import (
    Daemon,
    Swing,
    Target,
    forward_kinematics,
    inverse_kinematics,
    load_config,
    transform_v_b,
    transform_w_v,
)

Vec3 = tuple[float, float, float]
Truth = dict[str, FloatArray] | None
#: take-off and hover point (uav_params.toml start_height_m), ENU; yaw north (ENU pi/2)
HOVER_ENU_M: Vec3 = (0.0, 0.0, 1.0)
YAW_NORTH_ENU_RAD = 0.5 * math.pi
#: board time at which the flights start (the initialization in hover takes ~1-2 s)
FLIGHT_T0_S = 6.0
#: the board's --lockstep-timeout in these runs (wall s; see `launcher`)
FIRST_ANSWER_WAIT_S = 4.0
#: a rotor's maximum thrust, k_f w_max^2 of uav_params.toml (8e-6 * 1000^2)
ROTOR_THRUST_MAX_N = 8.0
#: R_V^B (z_B down the backbone) and t_V^B of the daemon's model (eq. 2)
_R_VB = np.diag([1.0, -1.0, -1.0])


def _min_jerk(u: float) -> float:
    u = min(1.0, max(0.0, u))
    return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)


# ------------------------------------------------------------------------------------------
# the plan: the UAV's path and the arm's configuration, in board time
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FlightPlan:
    """`figure8`: a figure-eight (north `size_m`, east `east_m`, up `rise_m`) on a
    minimum-jerk phase 0..2pi while the arm sweeps (pitch A sin, roll A (1 - cos)/2);
    `approach`: a minimum-jerk flight by `approach_m`, the arm straight. Held before t0_s and
    after t0_s + duration_s. Yaw north throughout."""

    kind: str = "figure8"
    t0_s: float = FLIGHT_T0_S
    duration_s: float = 30.0
    size_m: float = 0.6
    east_m: float = 0.2
    rise_m: float = 0.2
    arm_amplitude_rad: float = math.radians(35)
    approach_m: Vec3 = (0.0, 1.0, 0.0)

    @property
    def end_s(self) -> float:
        return self.t0_s + self.duration_s

    def _s(self, t_s: float) -> float:
        return _min_jerk((t_s - self.t0_s) / self.duration_s)

    def uav_enu_m(self, t_s: float) -> Vec3:
        h, s = HOVER_ENU_M, self._s(t_s)
        if self.kind == "approach":
            a = self.approach_m
            return (h[0] + s * a[0], h[1] + s * a[1], h[2] + s * a[2])
        ph = 2.0 * math.pi * s
        return (h[0] + self.east_m * math.sin(2.0 * ph), h[1] + self.size_m * math.sin(ph),
                h[2] + 0.5 * self.rise_m * (1.0 - math.cos(ph)))

    def arm_config(self, t_s: float) -> tuple[float, float]:
        """(theta, phi) planned for the arm (B frame)."""
        if self.kind == "approach":
            return (0.0, 0.0)
        ph = 2.0 * math.pi * self._s(t_s)
        a = self.arm_amplitude_rad
        pitch, roll = a * math.sin(ph), 0.5 * a * (1.0 - math.cos(ph))
        theta = math.hypot(pitch, roll)
        return theta, (math.atan2(roll, pitch) if theta > 0.0 else 0.0)

    def ee_w_m(self, t_s: float, base_offset_m: float, length_m: float) -> FloatArray:
        """The desired EE position in W: eq. 1-2 through the planned UAV pose (level, north)."""
        p_b = np.asarray(forward_kinematics(*self.arm_config(t_s), length_m))
        p_v = _R_VB @ p_b + np.array([0.0, 0.0, -base_offset_m])
        # R_W^V for yaw north: x_V (forward) -> north (ENU y), y_V (left) -> west
        p_w: FloatArray = np.array([-p_v[1], p_v[0], p_v[2]]) + np.asarray(self.uav_enu_m(t_s))
        return p_w

    def csv(self, step_s: float = 0.1) -> str:
        """The board's --flight-path: t_s,x_m,y_m,z_m,yaw_rad (ENU), knots every step_s."""
        n = max(1, round(self.duration_s / step_s))
        times = [0.0] + [self.t0_s + k * self.duration_s / n for k in range(n + 1)]
        rows = ["t_s,x_m,y_m,z_m,yaw_rad"]
        for t in times:
            x, y, z = self.uav_enu_m(t)
            rows.append(f"{t:.4f},{x:.6f},{y:.6f},{z:.6f},{YAW_NORTH_ENU_RAD:.9f}")
        return "\n".join(rows) + "\n"


# ------------------------------------------------------------------------------------------
# the world-frame target
# ------------------------------------------------------------------------------------------
def reach(p_b: Any, length_m: float, iterations: int = 3) -> tuple[float, float]:
    """The arm configuration whose tip (eq. 12) is closest to `p_b` (B frame): eq. 13 as the
    start, then Gauss-Newton on (a, b) = theta (cos phi, sin phi) (smooth through theta = 0)."""
    try:
        theta, phi = inverse_kinematics(p_b, max_theta=math.pi)
    except ValueError:
        theta, phi = 0.0, 0.0
    ab = np.array([theta * math.cos(phi), theta * math.sin(phi)])
    target = np.asarray(p_b, dtype=float)

    def tip(v: FloatArray) -> FloatArray:
        th = float(math.hypot(v[0], v[1]))
        ph = math.atan2(v[1], v[0]) if th > 0.0 else 0.0
        return np.asarray(forward_kinematics(th, ph, length_m))

    h = 1e-6
    for _ in range(iterations):
        f0 = tip(ab)
        jac = np.stack([(tip(ab + np.array([h, 0.0])) - f0) / h,
                        (tip(ab + np.array([0.0, h])) - f0) / h], axis=1)
        step, *_ = np.linalg.lstsq(jac, target - f0, rcond=None)
        ab = ab + step
    theta = float(math.hypot(ab[0], ab[1]))
    return theta, (math.atan2(ab[1], ab[0]) if theta > 0.0 else 0.0)


class WorldEeTarget(Target):
    """The EE on a world-frame path: at each cycle the desired world point of the plan at that
    board time, mapped into B with the UAV pose the daemon has (from the FC link), and the
    closest arm configuration (`reach`)."""

    def __init__(self, daemon: Daemon, plan: FlightPlan, until_s: float) -> None:
        self.daemon = daemon
        self.plan = plan
        arm = daemon.cfg.arm
        self.length_m = float(arm.length_m)
        self.base_offset_m = float(arm.base_offset_m)
        self._t_v_b = transform_v_b(self.base_offset_m)
        self.duration_s = max(0.0, until_s - daemon.state.time_s)

    def at(self, t_s: float) -> tuple[float, float]:
        d = self.daemon
        t = d.target_t0 + t_s  # board time
        if t < self.plan.t0_s:
            # before the flight: exactly Hold(0, 0), so the frame it was set at (asyncio's,
            # not the board's) cannot change a lockstep run
            return (0.0, 0.0)
        p_w = self.plan.ee_w_m(t, self.base_offset_m, self.length_m)
        t_w_b = transform_w_v(d.uav_position_m, d.uav_quat_wxyz) @ self._t_v_b
        p_b = t_w_b[:3, :3].T @ (p_w - t_w_b[:3, 3])
        return reach(p_b, self.length_m)


# ------------------------------------------------------------------------------------------
# metrics from the truth
# ------------------------------------------------------------------------------------------
def _window(series: dict[str, FloatArray], truth: dict[str, FloatArray], *phases: str
            ) -> Any:
    """The truth rows within the time span of the series' `phases`."""
    t = series["t_s"][np.isin(series["phase"], list(phases))]
    if not t.size:
        return np.zeros(len(truth["t_s"]), dtype=bool)
    return (truth["t_s"] >= t[0]) & (truth["t_s"] <= t[-1])


def _rot_of(q: FloatArray) -> FloatArray:
    """(N, 4) [w, x, y, z] -> (N, 3, 3)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r: FloatArray = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1),
    ], axis=1)
    return r


def ee_world_truth(truth: dict[str, FloatArray], base_offset_m: float) -> FloatArray:
    """The EE in W from the truth: the UAV's true pose composed with the plant's EE in B
    (eq. 1-2), (N, 3)."""
    p_v = truth["ee_pos_b_m"] @ _R_VB.T + np.array([0.0, 0.0, -base_offset_m])
    out: FloatArray = truth["uav_pos_w_m"] + np.einsum(
        "nij,nj->ni", _rot_of(truth["uav_quat_w_wxyz"]), p_v)
    return out


def _flies(truth: Truth) -> bool:
    return truth is not None and truth["uav_pos_w_m"].ndim == 2


def _tilt_deg(q: FloatArray) -> FloatArray:
    c = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    out: FloatArray = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
    return out


def flight_metrics(series: dict[str, FloatArray], truth: Truth, plan: FlightPlan | None,
                   *phases: str) -> dict[str, Any]:
    """The base's motion over `phases` (truth): peak tilt, peak distance from the set-point."""
    if not _flies(truth) or truth is None:
        return {}
    w = _window(series, truth, *phases)
    if not w.any():
        return {}
    t = truth["t_s"][w]
    want = np.array([plan.uav_enu_m(x) for x in t]) if plan is not None else \
        np.tile(HOVER_ENU_M, (len(t), 1))
    dev = np.linalg.norm(truth["uav_pos_w_m"][w] - want, axis=1) * 1000
    return {"uav_tilt_max_deg": round(float(_tilt_deg(truth["uav_quat_w_wxyz"][w]).max()), 3),
            "uav_pos_dev_max_mm": round(float(dev.max()), 2),
            "uav_pos_dev_rms_mm": round(float(np.sqrt(np.mean(dev ** 2))), 2)}


def thrust_metrics(series: dict[str, FloatArray], truth: Truth, *phases: str) -> dict[str, Any]:
    """The rotors over `phases` (truth): the least and most loaded rotor, their ratio, and the
    headroom to the rotor's maximum thrust."""
    if not _flies(truth) or truth is None:
        return {}
    w = _window(series, truth, *phases)
    thr = truth["uav_rotor_thrust_n"][w]
    if not thr.size:
        return {}
    lo, hi = float(thr.min()), float(thr.max())
    return {"rotor_thrust_min_n": round(lo, 3), "rotor_thrust_max_n": round(hi, 3),
            "rotor_thrust_min_over_max": round(lo / hi, 4) if hi > 0 else math.nan,
            "rotor_headroom": round(hi / ROTOR_THRUST_MAX_N, 3)}


def tracking_world_metrics(series: dict[str, FloatArray], truth: Truth, plan: FlightPlan,
                           base_offset_m: float | None = None) -> dict[str, Any]:
    """Fig. 15 from the truth only: the EE in W (the truth's UAV pose + the plant's EE)
    against the desired path, over the tracking phase."""
    if not _flies(truth) or truth is None:
        return {}
    arm = load_config(None).arm
    offset = float(arm.base_offset_m if base_offset_m is None else base_offset_m)
    length = float(arm.length_m)
    w = _window(series, truth, "track")
    if not w.any():
        return {}
    t = truth["t_s"][w]
    p = ee_world_truth(truth, offset)[w]
    want = np.array([plan.ee_w_m(x, offset, length) for x in t])
    err = p - want
    dist = np.linalg.norm(err, axis=1) * 1000
    uav = np.linalg.norm(truth["uav_pos_w_m"][w] - np.array([plan.uav_enu_m(x) for x in t]),
                         axis=1) * 1000
    out = {"ee_world_rmse_mm": round(float(np.sqrt(np.mean(dist ** 2))), 2),
           "ee_world_max_mm": round(float(dist.max()), 2),
           "uav_tracking_rmse_mm": round(float(np.sqrt(np.mean(uav ** 2))), 2),
           "path_length_m": round(float(np.linalg.norm(np.diff(want, axis=0), axis=1).sum()), 3)}
    for k, axis in enumerate("xyz"):
        out[f"ee_world_rmse_{axis}_mm"] = round(float(np.sqrt(np.mean(err[:, k] ** 2))) * 1000, 2)
    return out


# ------------------------------------------------------------------------------------------
# launch: the flight path file and the FC's UDP port
# ------------------------------------------------------------------------------------------
def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def launcher(plan: FlightPlan | None) -> Any:
    """The Scenario.launch hook: the flying base (flying `plan`, or hovering), its MAVLink
    link on a free UDP port, the daemon's --fc on it."""

    def launch(out: Path) -> tuple[list[str], list[str]]:
        port = free_udp_port()
        # a lockstep board waits its lockstep timeout for each unanswered telemetry, also for
        # its first, sent before the daemon's process exists (no daemon ever answers it): the
        # board time at which the daemon starts is one telemetry period per timeout that
        # elapsed before the daemon was up (0.9-2.5 s, pymavlink included). With the default
        # 1 s that varies from run to run; with FIRST_ANSWER_WAIT_S it is one period whenever
        # the daemon is up within it. (The general fix belongs in sim_board.runner: end the
        # wait for a telemetry nobody was connected to see when the host first talks.)
        board = ["--base", "flying", "--fc-url", f"udpout:127.0.0.1:{port}",
                 "--lockstep-timeout", f"{FIRST_ANSWER_WAIT_S:g}"]
        if plan is not None:
            path = Path(out) / "flight_path.csv"
            path.write_text(plan.csv())
            board += ["--flight-path", str(path)]
        return board, ["--fc", f"udp:127.0.0.1:{port}"]

    return launch


# ------------------------------------------------------------------------------------------
# Fig. 15
# ------------------------------------------------------------------------------------------
def phases_at(d: Daemon, ctx: RunContext, switches: list[tuple[float, str]]) -> None:
    """Sets the series' phase at fixed board times, from the daemon's per-frame listener
    (before the frame is published), so a lockstep run labels the same frames every time
    (a step that sets it after an await resumes a frame or two late, as asyncio schedules)."""
    todo = sorted(switches)

    def listener(st: Any) -> None:
        while todo and st.time_s >= todo[0][0]:
            ctx.set_phase(todo.pop(0)[1])
        if not todo:
            d.state_listeners.remove(listener)

    d.state_listeners.append(listener)


def _fig15_steps(plan: FlightPlan) -> Steps:
    async def steps(d: Daemon, ctx: RunContext) -> None:
        await ctx.initialize(d)
        if d.state.time_s > plan.t0_s - 0.5:
            raise RuntimeError(f"initialized at {d.state.time_s:.1f} s, after the flight's "
                               f"start at {plan.t0_s:.1f} s")
        ctx.set_phase("hover")
        # set now, effective from t0 (Hold(0, 0) before): every change is on board time
        target = WorldEeTarget(d, plan, plan.end_s + 1.0)
        d.set_target(target)
        phases_at(d, ctx, [(plan.t0_s, "track"), (plan.end_s, "settle")])
        ctx.progress("target", {"phase": "track", "from_s": plan.t0_s,
                                "duration_s": round(plan.duration_s, 2)})
        await ctx.until(d, plan.end_s + 1.0)

    return steps


def _fig15_eval(plan: FlightPlan) -> Any:
    def evaluate(series: dict[str, FloatArray], truth: Truth, draw: Plan) -> dict[str, Any]:
        out = tracking_world_metrics(series, truth, plan)
        out.update(flight_metrics(series, truth, plan, "track"))
        out.pop("uav_pos_dev_rms_mm", None)
        return out

    return evaluate


def _fig15_figures(plan: FlightPlan) -> Any:
    def figures(series: dict[str, FloatArray], truth: Truth, out: Path) -> list[Path]:
        if not _flies(truth) or truth is None:
            return []
        from aecom.figures import fig15_figures

        cfg = load_config(None).arm
        return fig15_figures(series, truth, plan, float(cfg.base_offset_m),
                             float(cfg.length_m), ee_world_truth, Path(out))

    return figures


def fig15_scenario(name: str, plan: FlightPlan, note: str) -> Scenario:
    return Scenario(
        name, f"EE tracking a world-frame path while the UAV flies {note}, 260 g gripper",
        "Sec. V-D, Fig. 15", ["--payload-kg", "0.26"], _fig15_steps(plan), _fig15_eval(plan),
        [("ee_world_rmse_mm", "EE world-frame RMSE vs the desired path, truth (mm)",
          "EE tracks the path (no figure)", None),
         ("ee_world_max_mm", "EE world-frame error max, truth (mm)", "-", None),
         ("uav_tracking_rmse_mm", "UAV path tracking RMSE, truth (mm)", "-", None),
         ("uav_tilt_max_deg", "UAV peak tilt (deg)", "-", None)],
        launch=launcher(plan), figures=_fig15_figures(plan))


# ------------------------------------------------------------------------------------------
# the hover variants
# ------------------------------------------------------------------------------------------
FLIGHT_ROWS: list[Row] = [
    ("uav_tilt_max_deg", "UAV peak tilt during the run (deg)", "hover", None),
    ("uav_pos_dev_max_mm", "UAV peak distance from its set-point (mm)", "hover", None)]


def _hover_figures(plan: FlightPlan | None) -> Any:
    def figures(series: dict[str, FloatArray], truth: Truth, out: Path) -> list[Path]:
        if not _flies(truth) or truth is None:
            return []
        from aecom.figures import flight_figure

        return [flight_figure(truth, plan, Path(out) / "flight.png")]

    return figures


def hover_variant(base: Scenario, phases: tuple[str, ...], *, plan: FlightPlan | None = None,
                  steps: Steps | None = None, thrust: bool = False,
                  extra_eval: Any = None,
                  extra_rows: list[Row] | None = None) -> Scenario:
    """`base` with the base free in hover (or after `plan`'s flight): the same steps and
    metrics, plus the base's motion (and the rotors' thrusts) from the truth."""

    def evaluate(series: dict[str, FloatArray], truth: Truth, draw: Plan) -> dict[str, Any]:
        out = base.evaluate(series, truth, draw)
        out.update(flight_metrics(series, truth, plan, *phases))
        if thrust:
            out.update(thrust_metrics(series, truth, *phases))
        if extra_eval is not None:
            out.update(extra_eval(series, truth))
        return out

    rows: list[Row] = list(base.summary) + list(extra_rows or []) + FLIGHT_ROWS
    if thrust:
        rows += [("rotor_thrust_min_n", "least-loaded rotor's thrust, min (N)", "marginal", None),
                 ("rotor_thrust_max_n", "most-loaded rotor's thrust, max (N)", "-", None),
                 ("rotor_thrust_min_over_max", "rotor thrust min / max", "-", None),
                 ("rotor_headroom", "max rotor thrust / the rotor's 8 N", "< 1", None)]
    return dataclasses.replace(
        base, name=f"{base.name}_hover", title=f"{base.title}, during hover (base free)",
        steps=steps or base.steps, evaluate=evaluate, summary=rows,
        launch=launcher(plan), figures=_hover_figures(plan))


def _after_flight(base_steps: Steps, plan: FlightPlan) -> Steps:
    """`base_steps` whose initialization is followed by the plan's flight (phase `flight`)
    and a settle in hover before the arm moves."""

    async def steps(d: Daemon, ctx: RunContext) -> None:
        outer = ctx

        class AfterFlight(RunContext):
            async def initialize(self, daemon: Daemon) -> float:
                took = await outer.initialize(daemon)
                outer.set_phase("flight")
                outer.progress("flight", {"until_s": round(plan.end_s + 2.0, 2)})
                await outer.until(daemon, plan.end_s + 2.0)
                return took

        await base_steps(d, AfterFlight(ctx.progress, ctx.params, ctx.set_phase))

    return steps


def _grasp_world(plan: FlightPlan, angle_deg: float) -> Any:
    """The EE's world-frame error to the object at the end of the grasp (truth): the object
    sits where the EE would be with the UAV exactly at the approach's end."""

    def evaluate(series: dict[str, FloatArray], truth: Truth) -> dict[str, Any]:
        mask = np.isin(series["phase"], ["grasp"])
        if not _flies(truth) or truth is None or not mask.any():
            return {}
        arm = load_config(None).arm
        t_end = series["t_s"][np.nonzero(mask)[0][-1]]
        p_b = np.asarray(forward_kinematics(math.radians(angle_deg), 0.0, float(arm.length_m)))
        p_v = _R_VB @ p_b + np.array([0.0, 0.0, -float(arm.base_offset_m)])
        obj = np.array([-p_v[1], p_v[0], p_v[2]]) + np.asarray(plan.uav_enu_m(plan.end_s))
        rows = {k: truth_at(truth, np.array([t_end]), k) for k in
                ("ee_pos_b_m", "uav_pos_w_m", "uav_quat_w_wxyz")}
        rows["uav_quat_w_wxyz"] /= np.linalg.norm(rows["uav_quat_w_wxyz"], axis=1, keepdims=True)
        p = ee_world_truth(rows, float(arm.base_offset_m))[0]
        return {"final_world_position_error_mm": round(float(np.linalg.norm(p - obj)) * 1000, 2)}

    return evaluate


APPROACH = FlightPlan("approach", duration_s=5.0)
FIG15 = FlightPlan()
FIG15_QUICK = FlightPlan(duration_s=16.0, size_m=0.25, east_m=0.08, rise_m=0.1)


async def _quick_swing_steps(d: Daemon, ctx: RunContext) -> None:
    await ctx.initialize(d)
    await ctx.follow(d, Swing("pitch", math.radians(90), 0.52, cycles=0.5), "pitch_swing")


def aerial_scenarios() -> dict[str, Scenario]:
    """Every aerial scenario by name (registered in aecom.scenarios.all_scenarios)."""
    out = [fig15_scenario("fig15", FIG15, "a 30 s figure-eight (1.2 x 0.4 m, 0.2 m up)"),
           fig15_scenario("fig15_quick", FIG15_QUICK,
                          "a 16 s figure-eight (0.5 x 0.16 m, 0.1 m up; tests)")]
    for c in ("cascaded", "open_loop", "config_pi"):
        out.append(hover_variant(swing_scenario(c), ("pitch_swing", "roll_swing", "dual_swing")))
    quick = hover_variant(swing_scenario("cascaded"), ("pitch_swing",),
                          steps=_quick_swing_steps)
    out.append(dataclasses.replace(quick, name="swings_cascaded_hover_quick",
                                   title="one 0 -> 90 -> 0 deg pitch swing during hover, "
                                         "260 g (tests)"))
    out.append(hover_variant(LIFT, ("lift",), thrust=True))
    for a in (15, 50, 80):
        base = grasp_scenario(a)
        out.append(hover_variant(base, ("approach", "grasp"), plan=APPROACH,
                                 steps=_after_flight(base.steps, APPROACH),
                                 extra_eval=_grasp_world(APPROACH, a),
                                 extra_rows=[("final_world_position_error_mm",
                                              "final EE error to the object in W, truth (mm)",
                                              "-", None)]))
    return {s.name: s for s in out}
