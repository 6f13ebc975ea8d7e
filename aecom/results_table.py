"""The README's results tables, generated from the output of `aecom run` (never typed).

    python -m aecom.results_table OUT            # print the table from OUT/results.json
    python -m aecom.results_table OUT --readme README.md   # rewrite it between the markers
    python -m aecom.results_table results_aerial --readme README.md --fixed results

Two blocks. `paper` (the output of `aecom run paper`) sits between `<!-- results:begin -->`
and `<!-- results:end -->`; `aerial` (the output of `aecom run aerial`: Fig. 15 and the hover
variants) between `<!-- results-aerial:begin -->` and `<!-- results-aerial:end -->`, each hover
variant beside its fixed-base scenario read from `--fixed DIR`/results.json (default
`results`, the paper set's committed run). `--block` picks one; without it the block follows
from the runs in OUT (all aerial: `aerial`, none: `paper`). Every figure comes from
OUT/results.json (the per-run result.json files merged by `aecom run`); a band over seeds is
its median with the 95th percentile (and the failing seeds where the paper gives a bound).
Scored against the ground truth where the paper used VICON; the controller's own error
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

from aecom.scenarios_aerial import ROTOR_THRUST_MAX_N
from protocol.argtypes import ArgumentParser, existing_file, existing_path

BEGIN = "<!-- results:begin -->"
END = "<!-- results:end -->"
BEGIN_AERIAL = "<!-- results-aerial:begin -->"
END_AERIAL = "<!-- results-aerial:end -->"
#: block name -> its markers
MARKERS: dict[str, tuple[str, str]] = {"paper": (BEGIN, END),
                                       "aerial": (BEGIN_AERIAL, END_AERIAL)}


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


def is_aerial(name: str) -> bool:
    """A scenario of the aerial half (Fig. 15 or a hover variant, the tests' quick ones too)."""
    return name.startswith("fig15") or "_hover" in name


def _flight(runs: list[dict[str, Any]] | None) -> str:
    """The base's attitude excursion and drift of a hover run."""
    return (f"UAV peak tilt {_one(runs, 'uav_tilt_max_deg', '{:.2f}')}°, peak drift "
            f"{_one(runs, 'uav_pos_dev_max_mm', '{:.0f}')} mm")


def _thrust(runs: list[dict[str, Any]] | None) -> str:
    """The lift's thrust margin: the most-loaded rotor against its maximum, the least-loaded."""
    head = _vals(runs or [], "rotor_headroom")
    margin = f"{100 * (1 - head[0]):.0f} %" if head else "n/a"
    return (f"rotors: most-loaded peak {_one(runs, 'rotor_thrust_max_n')} N of the "
            f"{ROTOR_THRUST_MAX_N:g} N maximum (thrust margin {margin}), least-loaded min "
            f"{_one(runs, 'rotor_thrust_min_n')} N (min/max "
            f"{_one(runs, 'rotor_thrust_min_over_max')})")


def _swing_cells(runs: list[dict[str, Any]] | None) -> str:
    cells = []
    for phase in ("pitch_swing", "roll_swing", "dual_swing"):
        cells.append(f"{phase.split('_')[0]} {_one(runs, f'{phase}.tracking_rmse_deg')}°, "
                     f"{_one(runs, f'{phase}.slack_events', '{:.0f}')} slack, min tension "
                     f"{_one(runs, f'{phase}.min_tension_n', '{:.1f}')} N")
    return "tracking RMS vs truth: " + "; ".join(cells)


def _lift_cell(runs: list[dict[str, Any]] | None) -> str:
    return (f"{_one(runs, 'final_true_pitch_deg', '{:.1f}')}° (truth), "
            f"{_one(runs, 'final_pitch_deg', '{:.1f}')}° (IMU estimate), "
            f"{_one(runs, 'slack_events', '{:.0f}')} slack events")


def _grasp_cell(by: dict[str, list[dict[str, Any]]], suffix: str, world: bool) -> str:
    angles = (15, 50, 80)
    got = [by.get(f"grasp_{a}deg{suffix}") for a in angles]
    pos = ", ".join(_one(r, "final_position_error_mm", "{:.1f}") for r in got)
    ori = ", ".join(_one(r, "final_true_orientation_error_deg", "{:.3f}") for r in got)
    out = f"position vs truth {pos} mm; orientation vs truth {ori}°"
    if world:
        w = ", ".join(_one(r, "final_world_position_error_mm", "{:.1f}") for r in got)
        tilt = ", ".join(_one(r, "uav_tilt_max_deg", "{:.2f}") for r in got)
        out += f"; EE to the object in W (truth) {w} mm; UAV peak tilt {tilt}°"
    return out


def aerial_table(results: list[dict[str, Any]], fixed: list[dict[str, Any]]) -> str:
    """The README's aerial block (Markdown): Fig. 15, and each hover variant of `results`
    beside its fixed-base scenario of `fixed` (the paper set's results)."""
    by, base = _by_name(results), _by_name(fixed)
    rows: list[tuple[str, str, str, str, str]] = []
    f15 = by.get("fig15")
    title = f15[0].get("title", "fig15") if f15 else "EE tracking a world-frame path (fig15)"
    rows.append((
        "Sec. V-D, Fig. 15", title, "- (a flight)",
        "EE world-frame RMSE vs truth: x " + _one(f15, "ee_world_rmse_x_mm", "{:.1f}")
        + ", y " + _one(f15, "ee_world_rmse_y_mm", "{:.1f}")
        + ", z " + _one(f15, "ee_world_rmse_z_mm", "{:.1f}")
        + ", 3D " + _one(f15, "ee_world_rmse_mm", "{:.1f}") + " mm (max "
        + _one(f15, "ee_world_max_mm", "{:.1f}") + " mm over a "
        + _one(f15, "path_length_m", "{:.2f}") + " m EE path); UAV path RMSE "
        + _one(f15, "uav_tracking_rmse_mm", "{:.1f}") + " mm; UAV peak tilt "
        + _one(f15, "uav_tilt_max_deg", "{:.2f}") + "°",
        "curves only: desired vs real-time EE X-Y-Z in the world frame (Fig. 15c); "
        "no number"))
    lift = by.get("lift500_hover")
    rows.append(("Sec. V-B, Fig. 11", "500 g lift, pitch 0→90°, during hover",
                 _lift_cell(base.get("lift500")),
                 f"{_lift_cell(lift)}; {_flight(lift)}; {_thrust(lift)}",
                 "reaches 90° during hovering flight; no thrust figure"))
    for c, label, paper in (("cascaded", "cascaded", "error near 0, no slack"),
                            ("open_loop", "open loop", "lags"),
                            ("config_pi", "configuration PI", "loses tension")):
        runs = by.get(f"swings_{c}_hover")
        rows.append(("Sec. V-C, Fig. 10, 12", f"±90° pitch / roll, 50° dual swing, 260 g, "
                     f"0.52 rad/s, {label}, during hover",
                     _swing_cells(base.get(f"swings_{c}")),
                     f"{_swing_cells(runs)}; {_flight(runs)}", f"{paper} (during hover)"))
    rows.append(("Sec. V-E, Fig. 16", "grasp approach at 15, 50, 80°; hover: after a 1 m "
                 "approach flight", _grasp_cell(base, "", False), _grasp_cell(by, "_hover", True),
                 "< 3 mm, < 0.05° (at the end of the approach flight)"))
    lines = ["| paper | experiment | fixed base | base free (hover / flight) | paper reports |",
             "| --- | --- | --- | --- | --- |"]
    lines += [f"| {a} | {b} | {c} | {d} | {e} |" for a, b, c, d, e in rows]
    sim_s = sum(float(r.get("board_s", 0.0)) for r in results)
    walls = [f"{r['scenario']} {float(r['wall_s']):.0f}" for r in results
             if isinstance(r.get("wall_s"), int | float)]
    lines.append("")
    lines.append(f"_Generated by `python -m aecom.results_table --block aerial` from "
                 f"{len(results)} runs ({sim_s:.0f} s simulated), the fixed base from "
                 f"{len(fixed)} runs of the paper set._"
                 + (f" _Wall time per run (s; not part of the paper set's time target): "
                    f"{', '.join(walls)}._" if walls else ""))
    return "\n".join(lines)


def replace_between_markers(text: str, block: str, begin: str = BEGIN,
                            end: str = END) -> str:
    """`text` with what lies between `begin` and `end` replaced by `block`."""
    if begin not in text or end not in text:
        raise ValueError(f"the markers {begin} and {end} are missing")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{block}\n{end}{tail}"


def build_parser() -> argparse.ArgumentParser:
    ap = ArgumentParser(prog="python -m aecom.results_table", description=__doc__,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=existing_path, help="the --out folder of `aecom run`")
    ap.add_argument("--readme", type=existing_file, help="rewrite this file between the markers")
    ap.add_argument("--block", choices=sorted(MARKERS),
                    help="which table (default: from the runs in OUT: all aerial -> aerial)")
    ap.add_argument("--fixed", type=existing_path,
                    help="the aerial block's fixed-base runs: an `aecom run paper` folder "
                         "(default: results)")
    return ap


def _load(path: Path) -> list[dict[str, Any]]:
    """The results list of `path` (results.json); raises ValueError with a one-line reason."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: {' '.join(str(e).split())}") from None
    if not isinstance(data, list) or not all(isinstance(r, dict) and "scenario" in r
                                             for r in data):
        raise ValueError(f"{path}: not a list of results (the results.json of `aecom run`)")
    return data


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = "python -m aecom.results_table"
    try:
        results = _load(Path(args.out) / "results.json")
    except ValueError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    block = args.block
    if block is None:
        kinds = {is_aerial(str(r["scenario"])) for r in results}
        if kinds == {True, False}:
            print(f"{prog}: {args.out} holds both paper-set and aerial runs: pass --block",
                  file=sys.stderr)
            return 2
        block = "aerial" if kinds == {True} else "paper"
    if block == "aerial":
        try:
            fixed = _load(Path(args.fixed or "results") / "results.json")
        except ValueError as e:
            print(f"{prog}: --fixed: {e}", file=sys.stderr)
            return 2
        text = aerial_table(results, fixed)
    elif args.fixed is not None:
        print(f"{prog}: --fixed is for --block aerial only", file=sys.stderr)
        return 2
    else:
        text = table(results)
    if args.readme is None:
        print(text)
        return 0
    begin, end = MARKERS[block]
    try:
        args.readme.write_text(replace_between_markers(args.readme.read_text(), text,
                                                       begin, end))
    except (OSError, ValueError) as e:
        print(f"{prog}: {args.readme}: {e}", file=sys.stderr)
        return 2
    print(f"wrote the {block} results table into {args.readme}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
