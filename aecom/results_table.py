"""The README's results table, generated from the output of `aecom run paper` (never typed).

    python -m aecom.results_table OUT            # print the table from OUT/results.json
    python -m aecom.results_table OUT --readme README.md   # rewrite it between the markers

The table sits between `<!-- results:begin -->` and `<!-- results:end -->`. Every figure comes
from OUT/results.json (the per-run result.json files merged by `aecom run`); a band over
seeds is its median with the 95th percentile (and the failing seeds where the paper gives a
bound). Scored against the ground truth where the paper used VICON; the controller's own error
(estimate vs target) is named as such.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

BEGIN = "<!-- results:begin -->"
END = "<!-- results:end -->"


def _by_name(results: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        if r.get("metrics"):
            out.setdefault(r["scenario"], []).append(r)
    return out


def _vals(runs: list[dict[str, Any]], key: str) -> list[float]:
    out = []
    for r in runs:
        v = r["metrics"].get(key)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
    return out


def _one(runs: list[dict[str, Any]] | None, key: str, fmt: str = "{:.2f}") -> str:
    if not runs:
        return "not run"
    v = _vals(runs, key)
    return fmt.format(v[0]) if v else "n/a"


def _band(runs: list[dict[str, Any]], key: str, unit: str, fmt: str = "{:.2f}") -> str:
    v = _vals(runs, key)
    if not v:
        return "n/a"
    a = np.asarray(v)
    return (f"median {fmt.format(float(np.median(a)))} {unit}, 95th pct "
            f"{fmt.format(float(np.percentile(a, 95)))}, max {fmt.format(float(a.max()))}")


def table(results: list[dict[str, Any]]) -> str:
    """The README's table (Markdown) from a results list."""
    by = _by_name(results)
    rows: list[tuple[str, str, str, str]] = []
    init = by.get("init", [])
    if init:
        conv = _vals(init, "converged_after_release_s")
        failing = [r["seed"] for r in init
                   if not (isinstance(x := r["metrics"].get("converged_after_release_s"),
                                      int | float) and x is not None and x < 10)]
        pushes = _vals(init, "push_s")
        rows.append((
            "Sec. V-A, Fig. 9",
            f"initialization under a push that starts during it ({len(init)} seeds: push "
            f"{min(pushes):.0f}-{max(pushes):.0f} s, random direction, 0-8 mm initial slack)",
            f"converged after the force is zero (daemon's criterion, tilt from truth): "
            f"{_band(init, 'converged_after_release_s', 's')}; "
            f"{sum(1 for x in conv if x < 10)}/{len(init)} within 10 s"
            + (f" (failing seeds: {', '.join(map(str, failing))})" if failing else "")
            + "; peak true bend during the push "
            + _band(init, "push_peak_true_theta_deg", "°", "{:.1f}")
            + "; final spread " + _band(init, "final_torque_spread_nm", "N·m", "{:.4f}"),
            "within 10 s of release, torques to one value, EE level; 20 runs"))
    lift = by.get("lift500")
    rows.append(("Sec. V-B, Fig. 11", "500 g lift, pitch 0→90°",
                 f"{_one(lift, 'final_true_pitch_deg', '{:.1f}')}° (truth), "
                 f"{_one(lift, 'final_pitch_deg', '{:.1f}')}° (IMU estimate), "
                 f"{_one(lift, 'slack_events', '{:.0f}')} slack events", "reaches 90°"))
    for c, label, paper in (("cascaded", "cascaded (eq. 23 + 25)", "error near 0, no slack"),
                            ("open_loop", "open loop (eq. 20)", "lags"),
                            ("config_pi", "configuration PI (eq. 21)", "loses tension")):
        runs = by.get(f"swings_{c}")
        cells = []
        for phase in ("pitch_swing", "roll_swing", "dual_swing"):
            cells.append(f"{_one(runs, f'{phase}.tracking_rmse_deg')}° "
                         f"({_one(runs, f'{phase}.controller_rmse_deg')}° own), "
                         f"{_one(runs, f'{phase}.slack_events', '{:.0f}')} slack, "
                         f"min tension {_one(runs, f'{phase}.min_tension_n', '{:.1f}')} N")
        rows.append(("Sec. V-C, Fig. 10, 12", f"±90° pitch / roll, 50° dual swing, 260 g, "
                     f"0.52 rad/s, {label}",
                     "tracking RMS vs truth (controller's own): pitch " + cells[0]
                     + "; roll " + cells[1] + "; dual " + cells[2], paper))
    grams = sorted(int(n[5:-1]) for n in by if re.fullmatch(r"load_\d+g", n))
    if grams:
        imu = ", ".join(_one(by[f"load_{g}g"], "imu_model_rmse_mm", "{:.0f}") for g in grams)
        ten = ", ".join(_one(by[f"load_{g}g"], "tendon_model_rmse_mm", "{:.0f}") for g in grams)
        rows.append(("Sec. V-D, Fig. 13, 14",
                     f"EE position RMSE vs truth under the ±90° swings, payload "
                     f"{', '.join(map(str, grams))} g",
                     f"IMU model {imu} mm; tendon-length model {ten} mm (`load_sweep.png`)",
                     "IMU ≤ 30 mm; tendon model ~350 mm at 300 g"))
    static = sorted(int(n[12:-1]) for n in by if re.fullmatch(r"load_static_\d+g", n))
    if static:
        imu = ", ".join(_one(by[f"load_static_{g}g"], "imu_model_rmse_mm", "{:.0f}")
                        for g in static)
        ten = ", ".join(_one(by[f"load_static_{g}g"], "tendon_model_rmse_mm", "{:.0f}")
                        for g in static)
        rows.append(("Sec. V-D (static)", f"the same at 4 static 30° poses, "
                     f"{', '.join(map(str, static))} g",
                     f"IMU model {imu} mm; tendon-length model {ten} mm", "(not in the paper)"))
    angles = [a for a in (15, 50, 80) if f"grasp_{a}deg" in by]
    if angles:
        pos = ", ".join(_one(by[f"grasp_{a}deg"], "final_position_error_mm", "{:.1f}")
                        for a in angles)
        ori = ", ".join(_one(by[f"grasp_{a}deg"], "final_true_orientation_error_deg", "{:.3f}")
                        for a in angles)
        own = ", ".join(_one(by[f"grasp_{a}deg"], "final_position_error_imu_model_mm",
                             "{:.2f}") for a in angles)
        rows.append(("Sec. V-E, Fig. 16", f"grasp approach at {', '.join(map(str, angles))}°",
                     f"position vs truth {pos} mm; orientation vs truth {ori}°; the IMU "
                     f"model's own position error {own} mm", "< 3 mm, < 0.05°"))
    lines = ["| paper | experiment | what we get | paper reports |", "| --- | --- | --- | --- |"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    sim_s = sum(float(r.get("board_s", 0.0)) for r in results)
    lines.append("")
    lines.append(f"_Generated by `python -m aecom.results_table` from {len(results)} runs "
                 f"({sim_s:.0f} s simulated)._")
    return "\n".join(lines)


def replace_between_markers(text: str, block: str) -> str:
    """`text` with what lies between BEGIN and END replaced by `block`."""
    if BEGIN not in text or END not in text:
        raise ValueError(f"the markers {BEGIN} and {END} are missing")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{block}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m aecom.results_table", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path, help="the --out folder of `aecom run paper`")
    ap.add_argument("--readme", type=Path, help="rewrite this file between the markers")
    args = ap.parse_args(argv)
    path = args.out / "results.json"
    try:
        results = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        print(f"aecom.results_table: {path}: {e}", file=sys.stderr)
        return 2
    block = table(results)
    if args.readme is None:
        print(block)
        return 0
    try:
        args.readme.write_text(replace_between_markers(args.readme.read_text(), block))
    except (OSError, ValueError) as e:
        print(f"aecom.results_table: {args.readme}: {e}", file=sys.stderr)
        return 2
    print(f"wrote the results table into {args.readme}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
