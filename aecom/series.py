"""What a scenario run keeps: a time series of the daemon's view, and the board's ground
truth (when the board is emulated) aligned to it. Host-side: the truth comes from the file the
emulated board writes (the paper's VICON), never from the board's code."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from host_daemon.api import CycleSample, Daemon, forward_kinematics, tendon_model_config
from protocol.truth import TRUTH_KEYS, TruthRecord, read_truth

FloatArray = NDArray[np.float64]


@dataclass
class SeriesRecorder:
    """Samples the daemon's `CycleSample`s at `rate_hz` (board time) into lists."""

    daemon: Daemon
    rate_hz: float = 50.0
    rows: dict[str, list[Any]] = field(default_factory=dict)
    #: motor angles of the straight, pretensioned arm (set when initialization converges);
    #: the tendon-length model (eq. 3) measures from them
    tendon_zero: tuple[float, float, float, float] | None = None
    _next_t: float = -math.inf
    phase: str = ""

    def attach(self) -> None:
        self.daemon.subscribe(self.sample)
        self.daemon.event_listeners.append(self._on_event)

    def _on_event(self, name: str, payload: dict[str, Any]) -> None:
        if name == "initialized":
            self.tendon_zero = self.daemon.state.motor_angle_rad

    def sample(self, s: CycleSample) -> None:
        st = s.state
        if st.time_s < self._next_t:
            return
        self._next_t = st.time_s + 1.0 / self.rate_hz
        theta_d, phi_d = s.target_or_nan
        arm = self.daemon.cfg.arm
        tm = (math.nan, math.nan, math.nan)
        if self.tendon_zero is not None:
            t_theta, t_phi = tendon_model_config(st, self.tendon_zero, arm.pulley_radius_m,
                                                 arm.disk_radius_m)
            tm = forward_kinematics(t_theta, t_phi, arm.length_m)
        row = {
            "t_s": st.time_s, "theta_rad": st.theta_rad, "phi_rad": st.phi_rad,
            "theta_d_rad": theta_d, "phi_d_rad": phi_d,
            "torque_nm": list(st.torque_nm), "motor_angle_rad": list(st.motor_angle_rad),
            "slack": list(s.slack),
            "board_mode": st.mode, "run_mode": s.run_mode, "phase": self.phase,
            "initialized": s.initialized,
            "ee_pos_imu_m": list(st.ee_pos_b_m), "ee_pos_tendon_m": list(tm),
            "ee_roll_rad": st.ee_roll_rad, "ee_pitch_rad": st.ee_pitch_rad,
        }
        for k, v in row.items():
            self.rows.setdefault(k, []).append(v)

    def save(self, path: Path) -> None:
        """Strict JSON: a NaN (no target yet, no tendon model before initialization) is null."""
        path.write_text(json.dumps(strict_json(self.rows), allow_nan=False))


def strict_json(obj: Any) -> Any:
    """`obj` with every non-finite float (NaN, inf) replaced by None (JSON null)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict_json(v) for v in obj]
    return obj


def load_series(path: Path) -> dict[str, FloatArray]:
    """series.json as arrays; null (and a bare NaN of an older file) reads as NaN."""
    raw = json.loads(path.read_text())
    out: dict[str, Any] = {}
    for k, v in raw.items():
        if k in ("run_mode", "phase"):
            out[k] = np.asarray(v, dtype=object)
            continue
        arr = np.asarray(v)
        out[k] = np.asarray(v, dtype=float) if arr.dtype == object else arr  # nulls
    return out


def truth_arrays(rows: list[TruthRecord]) -> dict[str, FloatArray]:
    """Truth records as one float array per key of `protocol.truth.TRUTH_FIELDS` ((N,) or
    (N, k); slack as 0/1, mode as its number)."""
    plain: list[dict[str, Any]] = [dict(r) for r in rows]
    return {k: np.asarray([r[k] for r in plain], dtype=float) for k in TRUTH_KEYS}


def load_truth(path: Path) -> dict[str, FloatArray] | None:
    """The emulated board's truth file as arrays, or None (a real board has none)."""
    rows = read_truth(path)
    return truth_arrays(rows) if rows else None


def truth_at(truth: dict[str, FloatArray], t: FloatArray, key: str) -> FloatArray:
    """Truth `key` interpolated at times `t` (column-wise for vectors)."""
    tt = truth["t_s"]
    v = truth[key]
    if v.ndim == 1:
        out: FloatArray = np.interp(t, tt, v)
        return out
    cols: FloatArray = np.stack([np.interp(t, tt, v[:, j]) for j in range(v.shape[1])], axis=1)
    return cols


def wrap_angle(a: FloatArray) -> FloatArray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def tracking_error_deg(series: dict[str, FloatArray], mask: NDArray[np.bool_]) -> FloatArray:
    """The controller's own tracking error: the angle between the estimated and the desired EE
    normals (deg; it does not depend on phi being ill-defined near theta = 0)."""
    return normal_angle_deg(series["theta_rad"][mask], series["phi_rad"][mask],
                            series["theta_d_rad"][mask], series["phi_d_rad"][mask])


def true_tracking_error_deg(series: dict[str, FloatArray], truth: dict[str, FloatArray],
                            mask: NDArray[np.bool_]) -> FloatArray:
    """The tracking error the paper measured with VICON: the angle between the TRUE EE normal
    (the truth file at the series' instants) and the desired one (deg)."""
    t = series["t_s"][mask]
    n = true_normal_at(truth, t)
    thd, phd = series["theta_d_rad"][mask], series["phi_d_rad"][mask]
    nd = np.stack([np.sin(thd) * np.cos(phd), np.sin(thd) * np.sin(phd), np.cos(thd)], axis=1)
    err: FloatArray = np.degrees(np.arccos(np.clip(np.sum(n * nd, axis=1), -1.0, 1.0)))
    return err


def true_normal_at(truth: dict[str, FloatArray], t: FloatArray) -> FloatArray:
    """The true EE normal (unit z of E in B) at times `t`: the truth lines' normals
    interpolated component-wise and renormalised (interpolating phi itself would be wrong
    where it jumps: at theta = 0 and across +-pi)."""
    th, ph = truth["theta_rad"], truth["phi_rad"]
    normals = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=1)
    n: FloatArray = np.stack([np.interp(t, truth["t_s"], normals[:, j]) for j in range(3)],
                             axis=1)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    out: FloatArray = n / np.where(norm > 0, norm, 1.0)
    return out


def init_time_s(series: dict[str, FloatArray]) -> float:
    """Board time of the first sample after the daemon declared the arm initialized (inf if
    it never did)."""
    flags = np.asarray(series.get("initialized", []), dtype=bool)
    if not flags.any():
        return math.inf
    return float(series["t_s"][int(np.argmax(flags))])


def true_slack_events(series: dict[str, FloatArray], truth: dict[str, FloatArray],
                      mask: NDArray[np.bool_]) -> int:
    """THE slack count (docs/results.md): onsets of true slack (a tendon's tension reaching
    zero in the ground truth, per tendon, counted on every truth line) after initialization,
    within the scored phases' time span. A tendon slack when the window opens counts once."""
    t = series["t_s"][mask]
    if not t.size:
        return 0
    start = max(float(t[0]), init_time_s(series))
    rows = (truth["t_s"] >= start) & (truth["t_s"] <= float(t[-1]))
    slack = np.asarray(truth["slack"][rows], dtype=bool)
    if not len(slack):
        return 0
    return int(slack[0].sum() + (slack[1:] & ~slack[:-1]).sum())


def normal_angle_deg(th: FloatArray, ph: FloatArray, thd: FloatArray, phd: FloatArray
                     ) -> FloatArray:
    """Angle between the EE normals of configurations (th, ph) and (thd, phd), deg."""
    n = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=1)
    nd = np.stack([np.sin(thd) * np.cos(phd), np.sin(thd) * np.sin(phd), np.cos(thd)], axis=1)
    err: FloatArray = np.degrees(np.arccos(np.clip(np.sum(n * nd, axis=1), -1.0, 1.0)))
    return err
