"""Figures of the aerial scenarios (matplotlib, Agg): Fig. 15's world-frame X-Y-Z of the EE
against the desired path and a 3D plot of the UAV's and the EE's paths; the base's motion
(tilt, distance from the set-point, rotor thrusts) of a hover variant. All from the truth."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from aecom.series import FloatArray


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
    fig, ax = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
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
    plt.close(fig)

    fig = plt.figure(figsize=(8, 7))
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
    plt.close(fig)
    return [xyz, paths]


def flight_figure(truth: dict[str, FloatArray], plan: Any, path: Path) -> Path:
    """The base during a hover variant: tilt, distance from the set-point, rotor thrusts."""
    t = truth["t_s"]
    q = truth["uav_quat_w_wxyz"]
    tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1)))
    want = np.array([plan.uav_enu_m(x) for x in t]) if plan is not None else \
        np.tile((0.0, 0.0, 1.0), (len(t), 1))
    dev = np.linalg.norm(truth["uav_pos_w_m"] - want, axis=1) * 1000
    fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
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
    plt.close(fig)
    return path
