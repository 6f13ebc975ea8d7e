"""Scenario figures like the paper's (matplotlib, Agg): configuration and torques against
time, the load sweep's RMSE against load, the initialization repeatability."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from aecom.series import FloatArray, truth_at


def run_figure(series: dict[str, FloatArray], truth: dict[str, FloatArray] | None,
               title: str, path: Path) -> Path:
    """Three panels: bending angle (estimate, target, truth), direction, tendon torques."""
    t = series["t_s"] - series["t_s"][0]
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(t, np.degrees(series["theta_rad"]), label="theta, IMU estimate")
    ax[0].plot(t, np.degrees(series["theta_d_rad"]), "--", label="theta target")
    if truth is not None:
        ax[0].plot(t, np.degrees(truth_at(truth, series["t_s"], "theta_rad")), ":",
                   label="theta, ground truth")
    ax[0].set_ylabel("bending angle (deg)")
    ax[0].legend(loc="upper right", fontsize=8)
    # pitch and roll components theta*cos(phi), theta*sin(phi): continuous where phi wraps
    for name, f in (("pitch", np.cos), ("roll", np.sin)):
        ax[1].plot(t, np.degrees(series["theta_rad"] * f(series["phi_rad"])),
                   label=f"{name}, IMU estimate")
        ax[1].plot(t, np.degrees(series["theta_d_rad"] * f(series["phi_d_rad"])), "--",
                   label=f"{name} target")
    ax[1].set_ylabel("EE pitch / roll (deg)")
    ax[1].legend(loc="upper right", fontsize=8)
    tq = np.asarray(series["torque_nm"], dtype=float)
    for i in range(4):
        ax[2].plot(t, tq[:, i], label=f"T{i + 1}")
    slack = np.asarray(series["slack"], dtype=bool).any(axis=1)
    if slack.any():
        ax[2].plot(t[slack], np.zeros(int(slack.sum())), "rx", label="slack")
    ax[2].set_ylabel("tendon torque (N*m)")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(loc="upper right", fontsize=8, ncol=5)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def load_sweep_figure(rows: list[dict[str, Any]], path: Path) -> Path:
    """Fig. 13/14: EE position RMSE of both models against the payload."""
    rows = sorted(rows, key=lambda r: r.get("payload_kg", 0.0))
    kg = [1000 * r.get("payload_kg", 0.0) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(kg, [r.get("imu_model_rmse_mm", np.nan) for r in rows], "o-",
            label="IMU model (eq. 9-12)")
    ax.plot(kg, [r.get("tendon_model_rmse_mm", np.nan) for r in rows], "s-",
            label="tendon-length model (eq. 3)")
    ax.set_xlabel("payload (g)")
    ax.set_ylabel("EE position RMSE vs ground truth (mm)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def init_repeatability_figure(times_s: list[float], path: Path) -> Path:
    """Fig. 9 over seeds: time to converge after the disturbance is released."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.bar(range(1, len(times_s) + 1), times_s)
    ax.axhline(10.0, color="r", ls="--", label="paper: within 10 s")
    ax.set_xlabel("run (seed)")
    ax.set_ylabel("converged after release (s)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
