"""The paper's experiments as scenarios: what the board is given, what the daemon is asked to
do, and how the run is scored (Sec. V; ARCHITECTURE.md's table of results to reproduce).

A scenario's steps run in the scenario process against a `Daemon` (they only reach the board
through its port); its evaluation runs afterwards on the recorded series and, when the board
is emulated, its ground-truth file. Nothing here is fitted to the paper's numbers.
"""

from __future__ import annotations

import math
import random
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from aecom.series import (
    FloatArray,
    tracking_error_deg,
    true_slack_events,
    true_tracking_error_deg,
    truth_at,
)
from host_daemon.api import Daemon, DualSwing, Hold, PointToPoint, Swing, Target

Progress = Callable[[str, dict[str, Any]], None]
Steps = Callable[[Daemon, "RunContext"], Awaitable[None]]
Series = dict[str, FloatArray]
Truth = dict[str, FloatArray] | None
#: what a scenario draws per seed (board options, what the steps and the scoring need)
Plan = dict[str, Any]
Evaluate = Callable[[Series, Truth, Plan], dict[str, Any]]
#: a bound of the paper: (operator, value); the verdict compares a band's median with it
Bound = tuple[str, float]
#: one row of the summary: (metric key, label, the paper's figure, its bound or None)
Row = tuple[str, str, str, Bound | None]


def meets(value: float, bound: Bound) -> bool:
    """`value` within the paper's `bound` ("<", "<=", ">=", "==")."""
    op, x = bound
    return {"<": value < x, "<=": value <= x, ">=": value >= x, "==": value == x}[op]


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


def _no_plan(seed: int) -> Plan:
    return {}


@dataclass
class Scenario:
    name: str
    title: str
    paper: str
    board_args: list[str]
    steps: Steps
    evaluate: Evaluate
    #: rows of the summary
    summary: list[Row]
    controller: str = "cascaded"
    params: dict[str, Any] = field(default_factory=dict)
    #: run-time launch hook: the run's folder -> (extra board args, extra scenario-process
    #: args), e.g. a flight path file and a MAVLink port (aecom.scenarios_aerial)
    launch: Callable[[Any], tuple[list[str], list[str]]] | None = None
    #: extra figures after the evaluation: (series, truth, the run's folder) -> files written
    figures: Callable[[dict[str, FloatArray], dict[str, FloatArray] | None, Any],
                      list[Any]] | None = None
    #: what is drawn per seed: `plan(seed)["board_args"]` is appended to board_args
    plan: Callable[[int], Plan] = _no_plan
    #: runs of `aecom run NAME` without --seeds (the paper's repetitions)
    seeds: int = 1

    def board_args_for(self, seed: int) -> list[str]:
        return [*self.board_args, *self.plan(seed).get("board_args", [])]


# ------------------------------------------------------------------------------------------------
# shared metrics
# ------------------------------------------------------------------------------------------------

def _phase_mask(series: dict[str, FloatArray], *phases: str) -> Any:
    return np.isin(series["phase"], list(phases))


def _rms(x: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def board_slack_onsets(series: Series, mask: Any) -> int:
    """Onsets of the board's slack flags (torque below the firmware's threshold) in the
    sampled series: the controller's view, not the slack count (`true_slack_events`)."""
    s = np.asarray(series["slack"], dtype=bool)[mask]
    if not len(s):
        return 0
    rising = s[1:] & ~s[:-1]
    return int(rising.sum() + s[0].sum())


def tracking_metrics(series: Series, truth: Truth, *phases: str) -> dict[str, Any]:
    """Tracking error against the truth (the paper's VICON) and the controller's own
    (estimate vs target), the slack count and the lowest true tension over `phases`."""
    mask = _phase_mask(series, *phases)
    own = tracking_error_deg(series, mask)
    out: dict[str, Any] = {
        "controller_rmse_deg": round(_rms(own), 3),
        "controller_max_deg": round(float(own.max()), 3) if own.size else math.nan,
        "board_slack_onsets": board_slack_onsets(series, mask),
    }
    if truth is not None and mask.any():
        err = true_tracking_error_deg(series, truth, mask)
        out["tracking_rmse_deg"] = round(_rms(err), 3)
        out["tracking_max_deg"] = round(float(err.max()), 3)
        out["slack_events"] = true_slack_events(series, truth, mask)
        t = series["t_s"][mask]
        tension = truth_at(truth, t, "tension_n")
        out["min_tension_n"] = round(float(tension.min()), 3)
        th_true = truth_at(truth, t, "theta_rad")
        out["estimate_theta_rmse_deg"] = round(
            _rms(np.degrees(series["theta_rad"][mask] - th_true)), 3)
    return out


def position_rmse(series: Series, truth: Truth, mask: Any) -> dict[str, Any]:
    """EE position RMSE of both kinematic models against the true EE position (mm)."""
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


def _demo_eval(series: Series, truth: Truth, plan: Plan) -> dict[str, Any]:
    out = tracking_metrics(series, truth, "point_to_point", "pitch_swing")
    out.update(position_rmse(series, truth, _phase_mask(series, "point_to_point", "pitch_swing")))
    return out


DEMO = Scenario(
    "demo", "initialization, a point-to-point move and a 60 deg pitch swing, 260 g gripper",
    "Sec. V-A, V-C", ["--payload-kg", "0.26"], _demo_steps, _demo_eval,
    [("tracking_rmse_deg", "tracking error vs truth, RMS (deg)", "near 0", None),
     ("tracking_max_deg", "tracking error vs truth, max (deg)", "-", None),
     ("controller_rmse_deg", "controller's own error (estimate vs target), RMS (deg)", "-",
      None),
     ("slack_events", "slack events (truth, after init)", "0", ("==", 0)),
     ("imu_model_rmse_mm", "EE position RMSE, IMU model (mm)", "<= 30 (Fig. 13)", ("<=", 30)),
     ("tendon_model_rmse_mm", "EE position RMSE, tendon-length model (mm)", "grows with load",
      None)])


# ------------------------------------------------------------------------------------------------
# Sec. V-A, Fig. 9: initialization under a disturbance, as the paper ran it
# ------------------------------------------------------------------------------------------------

#: the push starts before initialization can finish (it takes >= 1 s of settled torques)
PUSH_START_S = 0.3
PUSH_S_RANGE = (5.0, 30.0)
#: the bend the push aims at (deg) and the newtons per degree it takes on this arm (the
#: measured peak is reported: push_peak_true_theta_deg)
PUSH_BEND_DEG_RANGE = (5.0, 25.0)
PUSH_N_PER_DEG = 0.37
INITIAL_SLACK_MM = (0.0, 8.0)
INITIAL_BEND_DEG = (0.0, 20.0)
#: the daemon's own criterion (host_daemon default_config [init]); tilt from the truth
INIT_TORQUE_TOL_NM = 0.01
INIT_TILT_TOL_DEG = 2.0
INIT_HOLD_S = 1.0
AFTER_RELEASE_S = 12.0


def init_plan(seed: int) -> Plan:
    """Seed -> the push (duration 5-30 s, seed 1: 30 s; aimed at a 5-25 deg bend; a random
    azimuth), the initial slack (0-8 mm per tendon) and bend. `random.Random` is the same on
    every platform."""
    rng = random.Random(0xF19 * 1000 + seed)
    push_s = 30.0 if seed == 1 else round(rng.uniform(*PUSH_S_RANGE), 2)
    bend_deg = round(rng.uniform(*PUSH_BEND_DEG_RANGE), 2)
    push_n = round(bend_deg * PUSH_N_PER_DEG, 3)
    azimuth = round(rng.uniform(0.0, 360.0), 1)
    slack = [round(rng.uniform(*INITIAL_SLACK_MM), 2) for _ in range(4)]
    bend0 = (round(rng.uniform(*INITIAL_BEND_DEG), 1), round(rng.uniform(0.0, 360.0), 1))
    return {
        "push_start_s": PUSH_START_S, "push_s": push_s, "push_n": push_n,
        "push_aim_deg": bend_deg, "push_azimuth_deg": azimuth, "initial_slack_mm": slack,
        "initial_bend_deg": list(bend0), "release_s": PUSH_START_S + push_s,
        "board_args": ["--fault", f"disturbance:s={push_s},n={push_n},dir={azimuth}"
                       f"@{PUSH_START_S}",
                       "--initial-slack-mm", ",".join(f"{x:g}" for x in slack),
                       "--initial-bend-deg", f"{bend0[0]:g},{bend0[1]:g}"],
    }


async def _init_steps(d: Daemon, ctx: RunContext) -> None:
    release = float(ctx.params["release_s"])
    ctx.set_phase("init")
    await d.set_run_mode("init")
    await ctx.until(d, float(ctx.params["push_start_s"]))
    ctx.set_phase("disturbance")
    await ctx.until(d, release)  # the force is exactly zero from here on
    ctx.set_phase("released")
    ctx.progress("released", {"t_s": round(d.state.time_s, 3)})
    await ctx.hold_for(d, AFTER_RELEASE_S)


def converged_after(t: FloatArray, good: Any, hold_s: float) -> float:
    """The first instant of `t` from which `good` holds for `hold_s` (relative to t[0]);
    nan if it never does."""
    run_start: float | None = None
    for ti, ok in zip(t, good, strict=True):
        if not ok:
            run_start = None
            continue
        if run_start is None:
            run_start = float(ti)
        if ti - run_start >= hold_s:
            return run_start - float(t[0])
    return math.nan


def _init_eval(series: Series, truth: Truth, plan: Plan) -> dict[str, Any]:
    release = float(plan.get("release_s", PUSH_START_S))
    mask = series["t_s"] >= release - 1e-9
    t = series["t_s"][mask]
    tq = np.asarray(series["torque_nm"], dtype=float)[mask]
    spread = np.abs(tq - tq.mean(axis=1, keepdims=True)).max(axis=1) if tq.size else tq
    if truth is not None:
        tilt = np.degrees(truth_at(truth, t, "theta_rad"))
    else:  # a real board: the estimate is all there is
        tilt = np.degrees(np.hypot(series["ee_roll_rad"][mask], series["ee_pitch_rad"][mask]))
    good = (spread <= INIT_TORQUE_TOL_NM) & (tilt <= INIT_TILT_TOL_DEG)
    out: dict[str, Any] = {
        "converged_after_release_s": round(converged_after(np.concatenate(([release], t)),
                                                           np.concatenate(([False], good)),
                                                           INIT_HOLD_S), 3),
        "final_torque_spread_nm": round(float(spread[-1]), 4) if spread.size else math.nan,
        "final_tilt_deg": round(float(tilt[-1]), 3) if tilt.size else math.nan,
        "final_torques_nm": [round(float(x), 4) for x in tq[-1]] if tq.size else [],
        "push_s": plan.get("push_s"), "push_n": plan.get("push_n"),
    }
    if truth is not None:
        # from the end of the push's ramp-in (the initial bend has decayed by then)
        during = (truth["t_s"] >= PUSH_START_S + 1.0) & (truth["t_s"] <= release)
        out["push_peak_true_theta_deg"] = round(float(np.degrees(
            truth["theta_rad"][during].max())), 2) if during.any() else math.nan
        t_init = series["t_s"][np.asarray(series.get("initialized", []), dtype=bool)]
        out["daemon_initialized_at_s"] = round(float(t_init[0]), 3) if t_init.size else math.nan
    return out


INIT = Scenario(
    "init", "automatic initialization under a 5-30 s push that starts during it, random initial "
    "slack and bend", "Sec. V-A, Fig. 9", [], _init_steps, _init_eval,
    [("converged_after_release_s", "converged after the force is zero (s; the daemon's "
      "criterion, tilt from the truth)", "< 10", ("<", 10.0)),
     ("push_peak_true_theta_deg", "peak true bend during the push (deg)", "-", None),
     ("final_torque_spread_nm", "torque spread at the end (N*m)", "one value", ("<=", 0.01)),
     ("final_tilt_deg", "true EE tilt at the end (deg)", "near 0", ("<=", 2.0))],
    plan=init_plan, seeds=20)


# ------------------------------------------------------------------------------------------------
# Sec. V-B, Fig. 11: 500 g lift
# ------------------------------------------------------------------------------------------------

async def _lift_steps(d: Daemon, ctx: RunContext) -> None:
    await ctx.initialize(d)
    await ctx.follow(d, PointToPoint((0.0, 0.0), (math.radians(90), 0.0), 8.0), "lift",
                     settle_s=8.0)


def _lift_eval(series: Series, truth: Truth, plan: Plan) -> dict[str, Any]:
    mask = _phase_mask(series, "lift")
    th = np.degrees(series["theta_rad"][mask])
    out: dict[str, Any] = {"final_pitch_deg": round(float(th[-1]), 2) if th.size else math.nan}
    if truth is not None and mask.any():
        out["slack_events"] = true_slack_events(series, truth, mask)
        out["final_true_pitch_deg"] = round(float(np.degrees(
            truth_at(truth, series["t_s"][mask][-1:], "theta_rad")[0])), 2)
    return out


LIFT = Scenario(
    "lift500", "500 g lift, pitch 0 to 90 deg", "Sec. V-B, Fig. 11", ["--payload-kg", "0.5"],
    _lift_steps, _lift_eval,
    [("final_true_pitch_deg", "pitch reached, ground truth (deg)", "90", None),
     ("final_pitch_deg", "pitch reached, IMU estimate (deg)", "90", None),
     ("slack_events", "slack events (truth, after init)", "0", ("==", 0))])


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


def _swing_eval(series: Series, truth: Truth, plan: Plan) -> dict[str, Any]:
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
        [(f"{p}.{k}", f"{p.replace('_', ' ')}: {label}", paper, bound)
         for p in ("pitch_swing", "roll_swing", "dual_swing")
         for k, label, paper, bound in (
             ("tracking_rmse_deg", "tracking RMS vs truth (deg)", "near 0 (cascaded)", None),
             ("controller_rmse_deg", "controller's own RMS, estimate vs target (deg)", "-",
              None),
             ("slack_events", "slack events (truth, after init)", "0 (cascaded)",
              ("==", 0) if controller == "cascaded" else None),
             ("min_tension_n", "lowest true tension (N)", "> 0 (cascaded)", None))],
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


def _load_eval(series: Series, truth: Truth, plan: Plan) -> dict[str, Any]:
    out = position_rmse(series, truth, _phase_mask(series, "hold"))
    if truth is not None:
        out["payload_kg"] = float(truth["payload_kg"][-1])
    return out


def load_static_scenario(payload_kg: float) -> Scenario:
    return Scenario(
        f"load_static_{round(payload_kg * 1000)}g",
        f"EE position at 4 static 30 deg poses, payload {payload_kg} kg",
        "Sec. V-D, Fig. 14 (static)", ["--payload-kg", str(payload_kg)], _load_steps,
        _load_eval,
        [("imu_model_rmse_mm", "EE RMSE, IMU model (mm)", "<= 30", ("<=", 30.0)),
         ("tendon_model_rmse_mm", "EE RMSE, tendon-length model (mm)",
          "grows to ~350 at 300 g", None)])


async def _load_swing_steps(d: Daemon, ctx: RunContext) -> None:
    await ctx.initialize(d)
    await ctx.follow(d, Swing("pitch", math.radians(90), 0.52), "pitch_swing")
    await ctx.follow(d, Swing("roll", math.radians(90), 0.52), "roll_swing")


def _load_swing_eval(series: Series, truth: Truth, plan: Plan) -> dict[str, Any]:
    out = position_rmse(series, truth, _phase_mask(series, "pitch_swing", "roll_swing"))
    if truth is not None:
        out["payload_kg"] = float(truth["payload_kg"][-1])
        out.update({k: v for k, v in tracking_metrics(
            series, truth, "pitch_swing", "roll_swing").items()
            if k in ("tracking_rmse_deg", "slack_events")})
    return out


def load_scenario(payload_kg: float) -> Scenario:
    """Fig. 14 as the paper ran it: the EE position error under the +-90 deg swings."""
    return Scenario(
        f"load_{round(payload_kg * 1000)}g",
        f"EE position under +-90 deg pitch and roll swings at 0.52 rad/s, payload "
        f"{payload_kg} kg", "Sec. V-D, Fig. 13, 14", ["--payload-kg", str(payload_kg)],
        _load_swing_steps, _load_swing_eval,
        [("imu_model_rmse_mm", "EE RMSE, IMU model (mm)", "<= 30", ("<=", 30.0)),
         ("tendon_model_rmse_mm", "EE RMSE, tendon-length model (mm)",
          "grows to ~350 at 300 g", None),
         ("tracking_rmse_deg", "tracking RMS vs truth (deg)", "near 0", None)])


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


def _grasp_eval(series: Series, truth: Truth, plan: Plan) -> dict[str, Any]:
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
        [("final_position_error_mm", "final EE position error vs truth (mm)", "< 3",
          ("<", 3.0)),
         ("final_position_error_imu_model_mm", "final EE position error, IMU model (mm)", "-",
          None),
         ("final_true_orientation_error_deg", "final orientation error vs truth (deg)",
          "< 0.05", ("<", 0.05)),
         ("final_orientation_error_deg", "final orientation error, IMU estimate (deg)", "-",
          None)],
        params={"angle_deg": angle_deg})


LOADS_KG = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
LOAD_GRAMS = tuple(round(kg * 1000) for kg in LOADS_KG)


async def _determinism_steps(d: Daemon, ctx: RunContext) -> None:
    await ctx.initialize(d)
    await ctx.follow(d, Swing("pitch", math.radians(40), 1.5), "pitch_swing", settle_s=0.2)


def all_scenarios() -> dict[str, Scenario]:
    out = {s.name: s for s in (DEMO, INIT, LIFT)}
    for c in ("cascaded", "open_loop", "config_pi"):
        s = swing_scenario(c)
        out[s.name] = s
    for kg in LOADS_KG:
        for s in (load_scenario(kg), load_static_scenario(kg)):
            out[s.name] = s
    s = Scenario("determinism", "initialization and a short pitch swing (the determinism test)",
                 "-", ["--payload-kg", "0.26"], _determinism_steps, _demo_eval, [])
    out[s.name] = s
    for a in (15, 50, 80):
        s = grasp_scenario(a)
        out[s.name] = s
    out.update(__import__("aecom.scenarios_aerial", fromlist=["_"]).aerial_scenarios())
    return out


#: groups `aecom run NAME` accepts besides single scenarios
GROUPS: dict[str, list[str]] = {
    "swings": ["swings_cascaded", "swings_open_loop", "swings_config_pi"],
    "load_sweep": [f"load_{g}g" for g in LOAD_GRAMS],
    "load_static": [f"load_static_{g}g" for g in LOAD_GRAMS],
    "grasp": ["grasp_15deg", "grasp_50deg", "grasp_80deg"],
    #: the paper set (README "The paper set"): init over its 20 seeds, one seed of the rest
    "paper": ["init", "lift500", "swings_cascaded", "swings_open_loop", "swings_config_pi",
              *[f"load_{g}g" for g in LOAD_GRAMS], *[f"load_static_{g}g" for g in LOAD_GRAMS],
              "grasp_15deg", "grasp_50deg", "grasp_80deg"],
    #: the aerial set (issue 15; README "The aerial half"): Fig. 15 and every hover variant
    #: (not the *_quick ones of the tests); not part of the paper set's time target
    "aerial": ["fig15", "swings_cascaded_hover", "swings_open_loop_hover",
               "swings_config_pi_hover", "lift500_hover", "grasp_15deg_hover",
               "grasp_50deg_hover", "grasp_80deg_hover"],
}
