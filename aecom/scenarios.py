"""The paper's experiments as scenarios: what the board is given, what the daemon is asked to
do, and how the run is scored (Sec. V; ARCHITECTURE.md's table of results to reproduce).

A scenario's steps run in the scenario process against a `Daemon` (they only reach the board
through its port); its evaluation runs afterwards on the recorded series and, when the board
is emulated, its ground-truth file. Nothing here is fitted to the paper's numbers.
"""

from __future__ import annotations

import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from aecom.series import FloatArray, tracking_error_deg, truth_at
from host_daemon.api import Daemon, DualSwing, Hold, PointToPoint, Swing, Target

Progress = Callable[[str, dict[str, Any]], None]
Steps = Callable[[Daemon, "RunContext"], Awaitable[None]]


@dataclass
class RunContext:
    """What the steps may use besides the daemon."""

    progress: Progress
    params: dict[str, Any] = field(default_factory=dict)
    set_phase: Callable[[str], None] = lambda phase: None

    async def until(self, daemon: Daemon, board_s: float, timeout_wall_s: float = 600) -> None:
        """Waits until the board clock reaches `board_s`."""
        ok = await daemon.wait_for(lambda: daemon.state.time_s >= board_s, timeout_wall_s)
        if not ok:
            raise TimeoutError(f"board time did not reach {board_s:.1f} s")

    async def hold_for(self, daemon: Daemon, seconds: float) -> None:
        await self.until(daemon, daemon.state.time_s + seconds)

    async def initialize(self, daemon: Daemon) -> float:
        """Sec. V-A initialization; returns its duration (board s)."""
        t0 = daemon.state.time_s
        self.set_phase("init")
        await daemon.set_run_mode("init")
        ok = await daemon.wait_for(lambda: daemon.initialized, 300)
        if not ok:
            raise TimeoutError("the initialization did not converge")
        self.progress("initialized", {"after_s": round(daemon.state.time_s - t0, 2)})
        return daemon.state.time_s - t0

    async def follow(self, daemon: Daemon, target: Target, phase: str,
                     settle_s: float = 1.0) -> None:
        """Runs a target to its end (plus settle_s)."""
        self.set_phase(phase)
        daemon.set_target(target)
        self.progress("target", {"phase": phase, "duration_s": round(target.duration_s, 2)})
        await self.hold_for(daemon, target.duration_s + settle_s)


@dataclass
class Scenario:
    name: str
    title: str
    paper: str
    board_args: list[str]
    steps: Steps
    evaluate: Callable[[dict[str, FloatArray], dict[str, FloatArray] | None], dict[str, Any]]
    #: rows of the summary: (metric key, label, the paper's figure)
    summary: list[tuple[str, str, str]]
    controller: str = "cascaded"
    params: dict[str, Any] = field(default_factory=dict)
    #: run-time launch hook: the run's folder -> (extra board args, extra scenario-process
    #: args), e.g. a flight path file and a MAVLink port (aecom.scenarios_aerial)
    launch: Callable[[Any], tuple[list[str], list[str]]] | None = None
    #: extra figures after the evaluation: (series, truth, the run's folder) -> files written
    figures: Callable[[dict[str, FloatArray], dict[str, FloatArray] | None, Any],
                      list[Any]] | None = None


# ------------------------------------------------------------------------------------------------
# shared metrics
# ------------------------------------------------------------------------------------------------

def _phase_mask(series: dict[str, FloatArray], *phases: str) -> Any:
    return np.isin(series["phase"], list(phases))


def _rms(x: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def slack_events(series: dict[str, FloatArray], mask: Any) -> int:
    s = np.asarray(series["slack"], dtype=bool)[mask]
    if not len(s):
        return 0
    rising = s[1:] & ~s[:-1]
    return int(rising.sum() + s[0].sum())


def tracking_metrics(series: dict[str, FloatArray], truth: dict[str, FloatArray] | None,
                     *phases: str) -> dict[str, Any]:
    mask = _phase_mask(series, *phases)
    err = tracking_error_deg(series, mask)
    out: dict[str, Any] = {
        "tracking_rmse_deg": round(_rms(err), 3),
        "tracking_max_deg": round(float(err.max()), 3) if err.size else math.nan,
        "slack_events": slack_events(series, mask),
    }
    if truth is not None and mask.any():
        t = series["t_s"][mask]
        tension = truth_at(truth, t, "tension_n")
        out["min_tension_n"] = round(float(tension.min()), 3)
        out["true_slack_fraction"] = round(float(np.mean(tension.min(axis=1) <= 0.0)), 4)
        th_true = truth_at(truth, t, "theta_rad")
        out["estimate_theta_rmse_deg"] = round(
            _rms(np.degrees(series["theta_rad"][mask] - th_true)), 3)
    return out


def position_rmse(series: dict[str, FloatArray], truth: dict[str, FloatArray] | None,
                  mask: Any) -> dict[str, Any]:
    if truth is None or not mask.any():
        return {}
    t = series["t_s"][mask]
    p_true = truth_at(truth, t, "ee_pos_b_m")
    out = {}
    for key, name in (("ee_pos_imu_m", "imu_model_rmse_mm"),
                      ("ee_pos_tendon_m", "tendon_model_rmse_mm")):
        p = np.asarray(series[key], dtype=float)[mask]
        ok = np.isfinite(p).all(axis=1)
        d = np.linalg.norm(p[ok] - p_true[ok], axis=1) * 1000
        out[name] = round(_rms(d), 2)
    return out


# ------------------------------------------------------------------------------------------------
# demo (the default of `make run`)
# ------------------------------------------------------------------------------------------------

async def _demo_steps(d: Daemon, ctx: RunContext) -> None:
    await ctx.initialize(d)
    await ctx.follow(d, PointToPoint((0.0, 0.0), (math.radians(40), math.radians(90)), 3.0),
                     "point_to_point")
    await ctx.follow(d, PointToPoint((math.radians(40), math.radians(90)), (0.0, 0.0), 3.0),
                     "point_to_point")
    await ctx.follow(d, Swing("pitch", math.radians(60), 0.52), "pitch_swing")


def _demo_eval(series: dict[str, FloatArray], truth: dict[str, FloatArray] | None
               ) -> dict[str, Any]:
    out = tracking_metrics(series, truth, "point_to_point", "pitch_swing")
    out.update(position_rmse(series, truth, _phase_mask(series, "point_to_point", "pitch_swing")))
    return out


DEMO = Scenario(
    "demo", "initialization, a point-to-point move and a 60 deg pitch swing, 260 g gripper",
    "Sec. V-A, V-C", ["--payload-kg", "0.26"], _demo_steps, _demo_eval,
    [("tracking_rmse_deg", "tracking error RMS (deg)", "near 0"),
     ("tracking_max_deg", "tracking error max (deg)", "-"),
     ("slack_events", "slack events", "0"),
     ("imu_model_rmse_mm", "EE position RMSE, IMU model (mm)", "<= 30 (Fig. 13)"),
     ("tendon_model_rmse_mm", "EE position RMSE, tendon-length model (mm)", "grows with load")])


# ------------------------------------------------------------------------------------------------
# Sec. V-A, Fig. 9: initialization under a 30 s disturbance
# ------------------------------------------------------------------------------------------------

PUSH_START_S = 2.0
PUSH_S = 30.0


async def _init_steps(d: Daemon, ctx: RunContext) -> None:
    ctx.set_phase("init")
    await d.set_run_mode("init")
    ctx.set_phase("disturbance")
    # the push fades out over its last second (a person letting go): count from there
    await ctx.until(d, PUSH_START_S + PUSH_S - 1.0)
    ctx.set_phase("released")
    ctx.progress("released", {"t_s": round(d.state.time_s, 2)})
    await ctx.hold_for(d, 12.0)


def _init_eval(series: dict[str, FloatArray], truth: dict[str, FloatArray] | None,
               torque_tol_nm: float = 0.01, level_tol_deg: float = 2.0) -> dict[str, Any]:
    mask = _phase_mask(series, "released")
    t = series["t_s"][mask]
    tq = np.asarray(series["torque_nm"], dtype=float)[mask]
    spread = np.abs(tq - tq.mean(axis=1, keepdims=True)).max(axis=1)
    tilt = np.degrees(np.hypot(series["ee_roll_rad"][mask], series["ee_pitch_rad"][mask]))
    good = (spread <= torque_tol_nm) & (tilt <= level_tol_deg)
    converged_at = math.nan
    # the first instant from which it stays converged to the end
    bad = np.nonzero(~good)[0]
    if good.any() and (not bad.size or bad[-1] < len(good) - 1):
        first = 0 if not bad.size else bad[-1] + 1
        converged_at = float(t[first] - t[0])
    return {
        "converged_after_release_s": round(converged_at, 2),
        "final_torque_spread_nm": round(float(spread[-1]), 4) if spread.size else math.nan,
        "final_tilt_deg": round(float(tilt[-1]), 3) if tilt.size else math.nan,
        "final_torques_nm": [round(float(x), 4) for x in tq[-1]] if tq.size else [],
    }


INIT = Scenario(
    "init", "automatic initialization under a 30 s external disturbance", "Sec. V-A, Fig. 9",
    ["--fault", f"disturbance:s={PUSH_S},n=1.5@{PUSH_START_S}"], _init_steps, _init_eval,
    [("converged_after_release_s", "converged after release (s)", "< 10"),
     ("final_torque_spread_nm", "torque spread at the end (N*m)", "one value"),
     ("final_tilt_deg", "EE tilt at the end (deg)", "near 0")])


# ------------------------------------------------------------------------------------------------
# Sec. V-B, Fig. 11: 500 g lift
# ------------------------------------------------------------------------------------------------

async def _lift_steps(d: Daemon, ctx: RunContext) -> None:
    await ctx.initialize(d)
    await ctx.follow(d, PointToPoint((0.0, 0.0), (math.radians(90), 0.0), 8.0), "lift",
                     settle_s=8.0)


def _lift_eval(series: dict[str, FloatArray], truth: dict[str, FloatArray] | None
               ) -> dict[str, Any]:
    mask = _phase_mask(series, "lift")
    th = np.degrees(series["theta_rad"][mask])
    out: dict[str, Any] = {"final_pitch_deg": round(float(th[-1]), 2) if th.size else math.nan,
                           "slack_events": slack_events(series, mask)}
    if truth is not None and mask.any():
        out["final_true_pitch_deg"] = round(float(np.degrees(
            truth_at(truth, series["t_s"][mask][-1:], "theta_rad")[0])), 2)
    return out


LIFT = Scenario(
    "lift500", "500 g lift, pitch 0 to 90 deg", "Sec. V-B, Fig. 11", ["--payload-kg", "0.5"],
    _lift_steps, _lift_eval,
    [("final_pitch_deg", "pitch reached, IMU estimate (deg)", "90"),
     ("final_true_pitch_deg", "pitch reached, ground truth (deg)", "90"),
     ("slack_events", "slack events", "0")])


# ------------------------------------------------------------------------------------------------
# Sec. V-C, Fig. 10, 12: swings for the three controllers
# ------------------------------------------------------------------------------------------------

async def _swing_steps(d: Daemon, ctx: RunContext) -> None:
    await ctx.initialize(d)
    controller = str(ctx.params.get("controller", "cascaded"))
    if controller != d.controller_name:
        await d.set_controller(controller)
        await d.set_run_mode("run")
    await ctx.follow(d, Swing("pitch", math.radians(90), 0.52), "pitch_swing")
    await ctx.follow(d, Swing("roll", math.radians(90), 0.52), "roll_swing")
    await ctx.follow(d, DualSwing(math.radians(50), 0.52), "dual_swing")


def _swing_eval(series: dict[str, FloatArray], truth: dict[str, FloatArray] | None
                ) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for phase in ("pitch_swing", "roll_swing", "dual_swing"):
        for k, v in tracking_metrics(series, truth, phase).items():
            out[f"{phase}.{k}"] = v
    return out


def swing_scenario(controller: str) -> Scenario:
    return Scenario(
        f"swings_{controller}",
        f"+-90 deg pitch and roll swings and a 50 deg dual swing at 0.52 rad/s, 260 g, "
        f"controller {controller}", "Sec. V-C, Fig. 10, 12", ["--payload-kg", "0.26"],
        _swing_steps, _swing_eval,
        [(f"{p}.{k}", f"{p.replace('_', ' ')}: {label}", paper)
         for p in ("pitch_swing", "roll_swing", "dual_swing")
         for k, label, paper in (("tracking_rmse_deg", "tracking RMS (deg)",
                                  "near 0 (cascaded)"),
                                 ("slack_events", "slack events", "0 (cascaded)"),
                                 ("min_tension_n", "lowest true tension (N)", "> 0"))],
        controller=controller, params={"controller": controller})


# ------------------------------------------------------------------------------------------------
# Sec. V-D, Fig. 13, 14: EE position error against load
# ------------------------------------------------------------------------------------------------

POSES = [(math.radians(30), math.radians(a)) for a in (0, 90, 180, 270)]


async def _load_steps(d: Daemon, ctx: RunContext) -> None:
    await ctx.initialize(d)
    for k, (theta, phi) in enumerate(POSES):
        await ctx.follow(d, PointToPoint((d.state.theta_rad, d.state.phi_rad), (theta, phi),
                                         2.0), f"move{k}", settle_s=0.0)
        ctx.set_phase("hold")
        d.set_target(Hold(theta, phi))
        await ctx.hold_for(d, 3.0)


def _load_eval(series: dict[str, FloatArray], truth: dict[str, FloatArray] | None
               ) -> dict[str, Any]:
    out = position_rmse(series, truth, _phase_mask(series, "hold"))
    if truth is not None:
        out["payload_kg"] = float(truth["payload_kg"][-1])
    return out


def load_scenario(payload_kg: float) -> Scenario:
    return Scenario(
        f"load_{round(payload_kg * 1000)}g", f"EE position at 4 poses, payload {payload_kg} kg",
        "Sec. V-D, Fig. 13, 14", ["--payload-kg", str(payload_kg)], _load_steps, _load_eval,
        [("imu_model_rmse_mm", "EE RMSE, IMU model (mm)", "<= 30"),
         ("tendon_model_rmse_mm", "EE RMSE, tendon-length model (mm)",
          "grows to ~350 at 300 g")])


# ------------------------------------------------------------------------------------------------
# Sec. V-E, Fig. 16: grasp approach
# ------------------------------------------------------------------------------------------------

async def _grasp_steps(d: Daemon, ctx: RunContext) -> None:
    await ctx.initialize(d)
    angle = math.radians(float(ctx.params.get("angle_deg", 50)))
    await ctx.follow(d, PointToPoint((0.0, 0.0), (angle, 0.0), 4.0), "approach", settle_s=0.0)
    ctx.set_phase("grasp")
    d.set_target(Hold(angle, 0.0))
    await ctx.hold_for(d, 4.0)


def _grasp_eval(series: dict[str, FloatArray], truth: dict[str, FloatArray] | None
                ) -> dict[str, Any]:
    mask = _phase_mask(series, "grasp")
    if not mask.any():
        return {}
    last = np.nonzero(mask)[0][-1]
    theta_d = float(series["theta_d_rad"][last])
    out: dict[str, Any] = {
        "final_orientation_error_deg": round(abs(math.degrees(
            float(series["theta_rad"][last]) - theta_d)), 3)}
    if truth is not None:
        from host_daemon.api import forward_kinematics

        t = series["t_s"][last:last + 1]
        p_true = truth_at(truth, t, "ee_pos_b_m")[0]
        length = float(np.linalg.norm(truth["ee_pos_b_m"][0]))
        p_goal = np.asarray(forward_kinematics(theta_d, 0.0, length))
        out["final_position_error_mm"] = round(float(np.linalg.norm(p_true - p_goal)) * 1000, 2)
        p_est = np.asarray(series["ee_pos_imu_m"][last], dtype=float)
        out["final_position_error_imu_model_mm"] = round(
            float(np.linalg.norm(p_est - p_goal)) * 1000, 2)
        out["final_true_orientation_error_deg"] = round(abs(math.degrees(
            float(truth_at(truth, t, "theta_rad")[0]) - theta_d)), 3)
    return out


def grasp_scenario(angle_deg: int) -> Scenario:
    return Scenario(
        f"grasp_{angle_deg}deg", f"grasp approach to an object at {angle_deg} deg, 260 g gripper",
        "Sec. V-E, Fig. 16", ["--payload-kg", "0.26"], _grasp_steps, _grasp_eval,
        [("final_position_error_mm", "final EE position error vs truth (mm)", "< 3"),
         ("final_position_error_imu_model_mm", "final EE position error, IMU model (mm)", "-"),
         ("final_true_orientation_error_deg", "final orientation error vs truth (deg)",
          "< 0.05"),
         ("final_orientation_error_deg", "final orientation error, IMU estimate (deg)", "-")],
        params={"angle_deg": angle_deg})


def all_scenarios() -> dict[str, Scenario]:
    out = {s.name: s for s in (DEMO, INIT, LIFT)}
    for c in ("cascaded", "open_loop", "config_pi"):
        s = swing_scenario(c)
        out[s.name] = s
    for kg in (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3):
        s = load_scenario(kg)
        out[s.name] = s
    for a in (15, 50, 80):
        s = grasp_scenario(a)
        out[s.name] = s
    out.update(__import__("aecom.scenarios_aerial", fromlist=["_"]).aerial_scenarios())
    return out


#: groups `aecom run NAME` accepts besides single scenarios
GROUPS: dict[str, list[str]] = {
    "swings": ["swings_cascaded", "swings_open_loop", "swings_config_pi"],
    "load_sweep": [f"load_{g}g" for g in (0, 50, 100, 150, 200, 250, 300)],
    "grasp": ["grasp_15deg", "grasp_50deg", "grasp_80deg"],
    "paper": ["init", "lift500", "swings_cascaded", "swings_open_loop", "swings_config_pi",
              *[f"load_{g}g" for g in (0, 50, 100, 150, 200, 250, 300)],
              "grasp_15deg", "grasp_50deg", "grasp_80deg"],
}
