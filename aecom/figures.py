"""Every figure of the tools, as PNG files: the one plotting module (matplotlib, Agg).

From a loaded recording (`aecom.replay.load_recording`, `aecom replay`) and from a scenario
run's series (`aecom run`: run.png, the load sweep, the initialization over seeds). Each
function takes the arrays and an output path and returns the path. They all draw on their own
`matplotlib.figure.Figure` with the Agg canvas (never pyplot's global state, no display
needed) with one style: the same tendon colours, torques in mN·m, angles in degrees, time in
seconds of the board clock.

- `plot_configuration`: theta and phi against their targets (Fig. 10, 12), and the eq. 17-19
  error; the ground truth's theta and phi when the recording has it.
- `plot_torques`: the four tendon torques (Fig. 9), slack onsets marked (the board's slack
  bits; the truth's slack tendons too when present).
- `plot_ee_position`: the EE position in B from the IMU model (eq. 9-13) against the ground
  truth, and the error norm with its RMSE (Fig. 13, 14).
- `run_figure`: a scenario run's bending angle (estimate, target, truth), pitch/roll
  components and tendon torques (run.png).
- `load_sweep_figure`: Fig. 13/14, the EE position RMSE of both models against the payload.
- `init_repeatability_figure`: Fig. 9 over seeds, time to converge after the release.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

Arrays = dict[str, np.ndarray]
FloatArray = np.ndarray
TENDON_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def _new(rows: int, height: float = 2.4, width: float = 8.0) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(width, 0.6 + height * rows), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, 1, i + 1) for i in range(rows)]
    for ax in axes[1:]:
        ax.sharex(axes[0])
    return fig, axes


def _save(fig: Figure, out: str | os.PathLike[str]) -> Path:
    p = Path(out)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    return p


def _has(rec: Arrays, *keys: str) -> bool:
    return all(k in rec and len(rec[k]) > 0 for k in keys)


def _no_data(ax: Axes, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in this recording", ha="center", va="center",
            transform=ax.transAxes)


def plot_configuration(rec: Arrays, out: str | os.PathLike[str]) -> Path:
    """theta, phi (deg) and their targets vs time; the e_x, e_y error below."""
    fig, (a_th, a_ph, a_e) = _new(3)
    if _has(rec, "controller.t"):
        t = rec["controller.t"]
        deg = np.degrees
        a_th.plot(t, deg(rec["controller.theta"]), label="θ (IMU, eq. 9-11)")
        a_th.plot(t, deg(rec["controller.theta_d"]), "--", label="θ_d")
        a_ph.plot(t, deg(rec["controller.phi"]), label="φ (IMU)")
        a_ph.plot(t, deg(rec["controller.phi_d"]), "--", label="φ_d")
        if _has(rec, "truth.t"):
            a_th.plot(rec["truth.t"], deg(rec["truth.theta"]), ":", color="k", label="θ truth")
            a_ph.plot(rec["truth.t"], deg(rec["truth.phi"]), ":", color="k", label="φ truth")
        a_e.plot(t, rec["controller.e_x"], label="e_x (T1/T3)")
        a_e.plot(t, rec["controller.e_y"], label="e_y (T2/T4)")
        a_e.axhline(0.0, color="0.6", lw=0.8)
        for ax in (a_th, a_ph, a_e):
            ax.legend(loc="upper right", fontsize="small")
            ax.grid(True, alpha=0.3)
    else:
        _no_data(a_th, "controller state")
    a_th.set_ylabel("θ [deg]")
    a_ph.set_ylabel("φ [deg]")
    a_e.set_ylabel("error (eq. 17-19)")
    a_e.set_xlabel("board time [s]")
    a_th.set_title("configuration vs target")
    return _save(fig, out)


def slack_onsets(slack: np.ndarray) -> list[np.ndarray]:
    """Per tendon, the sample indices where its slack bit rises."""
    s = np.asarray(slack, dtype=bool).reshape(len(slack), -1)
    prev = np.vstack([np.zeros((1, s.shape[1]), dtype=bool), s[:-1]])
    return [np.flatnonzero(s[:, i] & ~prev[:, i]) for i in range(s.shape[1])]


def plot_torques(rec: Arrays, out: str | os.PathLike[str]) -> Path:
    """The four tendon torques vs time, slack onsets marked (x on the board's bits, v on the
    truth's slack tendons), and the tensions of the ground truth below when present."""
    truth = _has(rec, "truth.t", "truth.tension_n")
    fig, axes = _new(2 if truth else 1, 3.0)
    ax = axes[0]
    if _has(rec, "tendons.t"):
        t = rec["tendons.t"]
        tq = rec["tendons.torque_nm"]
        n_slack = 0
        for i in range(tq.shape[1]):
            ax.plot(t, tq[:, i] * 1e3, color=TENDON_COLORS[i], label=f"T{i + 1}")
        for i, idx in enumerate(slack_onsets(rec["tendons.slack"])):
            n_slack += len(idx)
            ax.plot(t[idx], tq[idx, i] * 1e3, "x", color=TENDON_COLORS[i], ms=8, mew=2)
        ax.set_title(f"tendon torques ({n_slack} slack onsets marked x)")
        ax.legend(loc="upper right", fontsize="small", ncol=4)
        ax.grid(True, alpha=0.3)
    else:
        _no_data(ax, "tendon state")
    ax.set_ylabel("torque [mN·m]")
    if truth:
        a2 = axes[1]
        tt = rec["truth.t"]
        ten = rec["truth.tension_n"]
        for i in range(ten.shape[1]):
            a2.plot(tt, ten[:, i], color=TENDON_COLORS[i], label=f"T{i + 1} truth")
        if "truth.slack" in rec:
            for i, idx in enumerate(slack_onsets(rec["truth.slack"])):
                a2.plot(tt[idx], ten[idx, i], "v", color=TENDON_COLORS[i], ms=7)
        a2.set_ylabel("tension (truth) [N]")
        a2.legend(loc="upper right", fontsize="small", ncol=4)
        a2.grid(True, alpha=0.3)
    axes[-1].set_xlabel("board time [s]")
    return _save(fig, out)


def ee_error(rec: Arrays) -> tuple[np.ndarray, np.ndarray] | None:
    """(truth times, |p_est - p_truth| in m) with the estimate interpolated to the truth's
    times, or None without both."""
    if not (_has(rec, "ee_pose.t", "truth.t") and "truth.ee_pos_b_m" in rec):
        return None
    t_e, p_e = rec["ee_pose.t"], rec["ee_pose.position"]
    t_g, p_g = rec["truth.t"], rec["truth.ee_pos_b_m"]
    keep = (t_g >= t_e[0]) & (t_g <= t_e[-1])
    if not keep.any():
        return None
    t_g, p_g = t_g[keep], p_g[keep]
    est = np.column_stack([np.interp(t_g, t_e, p_e[:, k]) for k in range(3)])
    return t_g, np.linalg.norm(est - p_g, axis=1)


def plot_ee_position(rec: Arrays, out: str | os.PathLike[str]) -> Path:
    """EE position in B (mm): the IMU model (eq. 9-13) against the ground truth, and the
    error norm with its RMSE."""
    fig, axes = _new(4, 2.0)
    if _has(rec, "ee_pose.t"):
        t, p = rec["ee_pose.t"], rec["ee_pose.position"]
        for k, name in enumerate("xyz"):
            axes[k].plot(t, p[:, k] * 1e3, label=f"{name} IMU model")
            if _has(rec, "truth.t"):
                axes[k].plot(rec["truth.t"], rec["truth.ee_pos_b_m"][:, k] * 1e3, ":",
                             color="k", label=f"{name} truth")
            axes[k].set_ylabel(f"{name}_B [mm]")
            axes[k].legend(loc="upper right", fontsize="small")
            axes[k].grid(True, alpha=0.3)
        err = ee_error(rec)
        if err is not None:
            rmse = math.sqrt(float(np.mean(err[1] ** 2)))
            axes[3].plot(err[0], err[1] * 1e3, color="tab:red")
            axes[3].set_title(f"position error, RMSE {rmse * 1e3:.1f} mm", fontsize="medium")
            axes[3].grid(True, alpha=0.3)
        else:
            _no_data(axes[3], "ground truth")
    else:
        _no_data(axes[0], "EE pose")
    axes[3].set_ylabel("|error| [mm]")
    axes[3].set_xlabel("board time [s]")
    axes[0].set_title("end-effector position in B")
    return _save(fig, out)


def make_figures(rec: Arrays, out_dir: str | os.PathLike[str]) -> list[Path]:
    """All figures into out_dir: configuration.png, torques.png, ee_position.png."""
    d = Path(out_dir)
    return [plot_configuration(rec, d / "configuration.png"),
            plot_torques(rec, d / "torques.png"),
            plot_ee_position(rec, d / "ee_position.png")]


# ------------------------------------------------------------------------------------------
# a scenario run's series (aecom run)
# ------------------------------------------------------------------------------------------

def run_figure(series: Arrays, truth: Arrays | None, title: str,
               out: str | os.PathLike[str]) -> Path:
    """Three panels of a run (run.png): bending angle (IMU estimate, target, ground truth),
    the pitch and roll components theta*cos(phi), theta*sin(phi) (continuous where phi wraps)
    against their targets, and the tendon torques with the samples where one was slack."""
    from aecom.series import truth_at

    fig, (a_th, a_pr, a_tq) = _new(3, 2.5, width=9.0)
    t = series["t_s"] - series["t_s"][0]
    deg = np.degrees
    a_th.plot(t, deg(series["theta_rad"]), label="θ (IMU estimate)")
    a_th.plot(t, deg(series["theta_d_rad"]), "--", label="θ_d")
    if truth is not None:
        a_th.plot(t, deg(truth_at(truth, series["t_s"], "theta_rad")), ":", color="k",
                  label="θ truth")
    a_th.set_ylabel("θ [deg]")
    for name, f in (("pitch", np.cos), ("roll", np.sin)):
        a_pr.plot(t, deg(series["theta_rad"] * f(series["phi_rad"])), label=f"{name}")
        a_pr.plot(t, deg(series["theta_d_rad"] * f(series["phi_d_rad"])), "--",
                  label=f"{name} target")
    a_pr.set_ylabel("EE pitch / roll [deg]")
    tq = np.asarray(series["torque_nm"], dtype=float)
    for i in range(tq.shape[1]):
        a_tq.plot(t, tq[:, i] * 1e3, color=TENDON_COLORS[i], label=f"T{i + 1}")
    slack = np.asarray(series["slack"], dtype=bool).reshape(len(t), -1).any(axis=1)
    if slack.any():
        a_tq.plot(t[slack], np.zeros(int(slack.sum())), "rx", label="slack")
    a_tq.set_ylabel("torque [mN·m]")
    a_tq.set_xlabel("board time [s]")
    for ax in (a_th, a_pr, a_tq):
        ax.legend(loc="upper right", fontsize="small", ncol=5 if ax is a_tq else 1)
        ax.grid(True, alpha=0.3)
    a_th.set_title(title, fontsize="medium")
    return _save(fig, out)


def load_sweep_figure(rows: list[dict[str, Any]], out: str | os.PathLike[str]) -> Path:
    """Fig. 13/14: EE position RMSE of both models (vs the ground truth) against the payload."""
    rows = sorted(rows, key=lambda r: r.get("payload_kg", 0.0))
    grams = [1000 * r.get("payload_kg", 0.0) for r in rows]
    fig, (ax,) = _new(1, 3.4, width=6.0)
    ax.plot(grams, [r.get("imu_model_rmse_mm", np.nan) for r in rows], "o-",
            label="IMU model (eq. 9-12)")
    ax.plot(grams, [r.get("tendon_model_rmse_mm", np.nan) for r in rows], "s-",
            label="tendon-length model (eq. 3)")
    ax.set_xlabel("payload [g]")
    ax.set_ylabel("EE position RMSE vs truth [mm]")
    ax.legend(fontsize="small")
    ax.grid(True, alpha=0.3)
    return _save(fig, out)


def init_repeatability_figure(times_s: list[float], out: str | os.PathLike[str]) -> Path:
    """Fig. 9 over seeds: the time to converge after the disturbance is released."""
    fig, (ax,) = _new(1, 2.9, width=6.0)
    ax.bar(range(1, len(times_s) + 1), times_s)
    ax.axhline(10.0, color="r", ls="--", label="paper: within 10 s")
    ax.set_xlabel("run (seed)")
    ax.set_ylabel("converged after release [s]")
    ax.legend(fontsize="small")
    ax.grid(True, axis="y", alpha=0.3)
    return _save(fig, out)


def _subplots(rows: int, size: tuple[float, float]) -> tuple[Figure, Any]:
    """`rows` stacked axes sharing x, on an Agg canvas (no pyplot)."""
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, 1, i + 1) for i in range(rows)]
    for ax in axes[1:]:
        ax.sharex(axes[0])
    return fig, np.array(axes)


# ------------------------------------------------------------------------------------------------
# the aerial scenarios (Fig. 15 and the hover variants) and the sweep's sensitivity
# ------------------------------------------------------------------------------------------------

def _track_window(series: dict[str, FloatArray], truth: dict[str, FloatArray]) -> Any:
    t = series["t_s"][np.isin(series["phase"], ["track"])]
    if not t.size:
        return np.ones(len(truth["t_s"]), dtype=bool)
    return (truth["t_s"] >= t[0] - 1.0) & (truth["t_s"] <= t[-1] + 1.0)


def fig15_figures(series: dict[str, FloatArray], truth: dict[str, FloatArray], plan: Any,
                  base_offset_m: float, length_m: float,
                  ee_world: Callable[[dict[str, FloatArray], float], FloatArray],
                  out: Path) -> list[Path]:
    """fig15_xyz.png (as the paper's Fig. 15(c): desired red dashed, actual blue solid) and
    fig15_paths3d.png (the UAV's and the EE's paths, actual and desired)."""
    w = _track_window(series, truth)
    t = truth["t_s"][w]
    ee = ee_world(truth, base_offset_m)[w]
    want = np.array([plan.ee_w_m(x, base_offset_m, length_m) for x in t])
    uav = truth["uav_pos_w_m"][w]
    uav_plan = np.array([plan.uav_enu_m(x) for x in t])
    fig, ax = _subplots(4, (9, 9))
    for k, name in enumerate("XYZ"):
        ax[k].plot(t, want[:, k], "r--", label="desired EE")
        ax[k].plot(t, ee[:, k], "b-", label="EE (truth)")
        ax[k].set_ylabel(f"{name} (m)")
        ax[k].legend(loc="upper right", fontsize=8)
    err = np.linalg.norm(ee - want, axis=1) * 1000
    ax[3].plot(t, err, "k-", label="|EE - desired|")
    ax[3].plot(t, np.linalg.norm(uav - uav_plan, axis=1) * 1000, "g:", label="|UAV - plan|")
    ax[3].set_ylabel("error (mm)")
    ax[3].set_xlabel("board time (s)")
    ax[3].legend(loc="upper right", fontsize=8)
    fig.suptitle("Fig. 15: EE translation in the world frame W (ENU)")
    fig.tight_layout()
    xyz = out / "fig15_xyz.png"
    fig.savefig(xyz, dpi=110)

    fig = Figure(figsize=(8, 7))
    FigureCanvasAgg(fig)
    a3: Any = fig.add_subplot(projection="3d")
    a3.plot(*uav_plan.T, "c--", lw=1, label="UAV plan")
    a3.plot(*uav.T, "g-", label="UAV (truth)")
    a3.plot(*want.T, "r--", lw=1, label="desired EE")
    a3.plot(*ee.T, "b-", label="EE (truth)")
    a3.set_xlabel("x east (m)")
    a3.set_ylabel("y north (m)")
    a3.set_zlabel("z up (m)")
    a3.legend(loc="upper left", fontsize=8)
    a3.set_title("Fig. 15: the UAV's and the EE's paths")
    paths = out / "fig15_paths3d.png"
    fig.savefig(paths, dpi=110)
    return [xyz, paths]


def flight_figure(truth: dict[str, FloatArray], plan: Any, path: Path) -> Path:
    """The base during a hover variant: tilt, distance from the set-point, rotor thrusts."""
    t = truth["t_s"]
    q = truth["uav_quat_w_wxyz"]
    tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1)))
    want = np.array([plan.uav_enu_m(x) for x in t]) if plan is not None else \
        np.tile((0.0, 0.0, 1.0), (len(t), 1))
    dev = np.linalg.norm(truth["uav_pos_w_m"] - want, axis=1) * 1000
    fig, ax = _subplots(3, (9, 7))
    ax[0].plot(t, tilt)
    ax[0].set_ylabel("UAV tilt (deg)")
    ax[1].plot(t, dev)
    ax[1].set_ylabel("|UAV - set-point| (mm)")
    thr = truth["uav_rotor_thrust_n"]
    for i in range(thr.shape[1]):
        ax[2].plot(t, thr[:, i], label=f"M{i + 1}")
    ax[2].set_ylabel("rotor thrust (N)")
    ax[2].set_xlabel("board time (s)")
    ax[2].legend(loc="upper right", fontsize=8)
    fig.suptitle("the flying base during the run (truth)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def sensitivity_figure(s: dict[str, Any], path: Path) -> Path:
    """Heat map of the Spearman correlation, parameters x metrics."""
    params = list(s["spearman"])
    metrics = list(s["bands"])
    grid = np.array([[s["spearman"][p].get(m, math.nan) for m in metrics] for p in params])
    fig = Figure(figsize=(2.0 + 1.1 * max(len(metrics), 1), 1.5 + 0.28 * max(len(params), 1)))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(grid if grid.size else np.zeros((1, 1)), cmap="coolwarm", vmin=-1, vmax=1,
                   aspect="auto")
    ax.set_xticks(range(len(metrics)), metrics, rotation=40, ha="right", fontsize=7)
    ax.set_yticks(range(len(params)), params, fontsize=7)
    for (i, j), v in np.ndenumerate(grid):
        if math.isfinite(v):
            ax.text(j, i, f"{v:+.2f}", ha="center", va="center", fontsize=6)
    ax.set_title(f"{s['scenario']}: Spearman rank correlation ({s['ok']} runs)")
    fig.colorbar(im, ax=ax, shrink=0.6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
