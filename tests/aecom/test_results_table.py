"""The README's generated tables (aecom.results_table) from small synthetic results lists: the
aerial block puts each hover variant beside its fixed-base scenario, reports Fig. 15's
world-frame RMSE per axis and the lift's thrust margin, and replaces only its own markers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from aecom import results_table as rt


def run(name: str, metrics: dict[str, Any], board_s: float = 10.0,
        wall_s: float | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"scenario": name, "title": f"title of {name}", "seed": 1,
                           "status": "ok", "board_s": board_s, "metrics": metrics}
    if wall_s is not None:
        out["wall_s"] = wall_s
    return out


def swing_metrics(rmse: float, slack: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for p in ("pitch_swing", "roll_swing", "dual_swing"):
        out.update({f"{p}.tracking_rmse_deg": rmse, f"{p}.slack_events": slack,
                    f"{p}.min_tension_n": 1.25})
    return out


FLIGHT = {"uav_tilt_max_deg": 0.312, "uav_pos_dev_max_mm": 16.09}
FIXED = [run("lift500", {"final_true_pitch_deg": 90.1, "final_pitch_deg": 90.0,
                         "slack_events": 0}),
         run("swings_cascaded", swing_metrics(1.29, 0)),
         run("grasp_50deg", {"final_position_error_mm": 57.39,
                             "final_true_orientation_error_deg": 0.247})]
AERIAL = [run("fig15", {"ee_world_rmse_mm": 26.16, "ee_world_rmse_x_mm": 16.6,
                        "ee_world_rmse_y_mm": 18.5, "ee_world_rmse_z_mm": 8.2,
                        "ee_world_max_mm": 47.45, "path_length_m": 3.56,
                        "uav_tracking_rmse_mm": 10.99, "uav_tilt_max_deg": 0.855},
              board_s=37.0, wall_s=34.8),
          run("lift500_hover", {"final_true_pitch_deg": 89.7, "final_pitch_deg": 90.0,
                                "slack_events": 1, "rotor_thrust_min_n": 0.904,
                                "rotor_thrust_max_n": 5.54, "rotor_thrust_min_over_max": 0.1631,
                                "rotor_headroom": 0.693, **FLIGHT}, board_s=17.0, wall_s=16.0),
          run("swings_cascaded_hover", {**swing_metrics(1.31, 2), **FLIGHT}, board_s=52.5),
          run("grasp_50deg_hover", {"final_position_error_mm": 51.77,
                                    "final_true_orientation_error_deg": 0.12,
                                    "final_world_position_error_mm": 50.45, **FLIGHT})]


def row(text: str, start: str) -> list[str]:
    """The cells of the table row whose first cells start with `start`."""
    for line in text.splitlines():
        if line.startswith(f"| {start}"):
            return [c.strip() for c in line.strip("|").split("|")]
    raise AssertionError(f"no row {start!r} in\n{text}")


def test_fig15_row_has_the_world_rmse_per_axis_and_the_paper_gives_no_number() -> None:
    cells = row(rt.aerial_table(AERIAL, FIXED), "Sec. V-D, Fig. 15")
    assert cells[1] == "title of fig15"
    assert "x 16.6, y 18.5, z 8.2, 3D 26.2 mm" in cells[3]
    assert "max 47.5 mm over a 3.56 m EE path" in cells[3]
    assert "UAV path RMSE 11.0 mm" in cells[3]
    assert "no number" in cells[4]


def test_hover_values_sit_beside_the_fixed_base_ones() -> None:
    text = rt.aerial_table(AERIAL, FIXED)
    lift = row(text, "Sec. V-B, Fig. 11")
    assert lift[2].startswith("90.1° (truth)") and "0 slack" in lift[2]
    assert lift[3].startswith("89.7° (truth)") and "1 slack" in lift[3]
    assert "UAV peak tilt 0.31°, peak drift 16 mm" in lift[3]
    assert "most-loaded peak 5.54 N of the 8 N maximum (thrust margin 31 %)" in lift[3]
    assert "least-loaded min 0.90 N (min/max 0.16)" in lift[3]
    casc = row(text, "Sec. V-C, Fig. 10, 12 | ±90° pitch / roll, 50° dual swing, 260 g, "
                     "0.52 rad/s, cascaded")
    assert "pitch 1.29°, 0 slack" in casc[2]
    assert "pitch 1.31°, 2 slack" in casc[3] and "UAV peak tilt 0.31°" in casc[3]
    grasp = row(text, "Sec. V-E, Fig. 16")
    assert "position vs truth not run, 57.4, not run mm" in grasp[2]
    assert "position vs truth not run, 51.8, not run mm" in grasp[3]
    assert "EE to the object in W (truth) not run, 50.5, not run mm" in grasp[3]


def test_a_variant_not_run_says_so_on_both_sides() -> None:
    cells = row(rt.aerial_table(AERIAL, []), "Sec. V-C, Fig. 10, 12 | ±90° pitch / roll, "
                                             "50° dual swing, 260 g, 0.52 rad/s, open loop")
    assert cells[2].count("not run") == 9 and cells[3].startswith("tracking RMS vs truth: "
                                                                  "pitch not run")


def test_footer_counts_runs_and_lists_wall_times() -> None:
    foot = rt.aerial_table(AERIAL, FIXED).splitlines()[-1]
    assert "from 4 runs (116 s simulated), the fixed base from 3 runs" in foot
    assert "fig15 35, lift500_hover 16._" in foot


def write(folder: Path, results: list[dict[str, Any]]) -> Path:
    folder.mkdir()
    (folder / "results.json").write_text(json.dumps(results))
    return folder


README = (f"head\n{rt.BEGIN}\nold paper\n{rt.END}\nmiddle\n{rt.BEGIN_AERIAL}\nold aerial\n"
          f"{rt.END_AERIAL}\ntail\n")


def test_main_rewrites_only_the_aerial_block_detected_from_the_runs(tmp_path: Path) -> None:
    out, fixed = write(tmp_path / "a", AERIAL), write(tmp_path / "f", FIXED)
    readme = tmp_path / "README.md"
    readme.write_text(README)
    assert rt.main([str(out), "--readme", str(readme), "--fixed", str(fixed)]) == 0
    text = readme.read_text()
    assert "old paper" in text and "old aerial" not in text
    assert text.startswith("head\n") and text.endswith(f"{rt.END_AERIAL}\ntail\n")
    assert "x 16.6, y 18.5, z 8.2" in text.split(rt.BEGIN_AERIAL)[1]
    # the paper block from a paper-set folder leaves the aerial one
    assert rt.main([str(fixed), "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert "old paper" not in text and "x 16.6, y 18.5" in text


def test_main_refuses_mixed_runs_missing_markers_and_bad_files(tmp_path: Path,
                                                                capsys: Any) -> None:
    mixed = write(tmp_path / "m", AERIAL + FIXED)
    fixed = write(tmp_path / "f", FIXED)
    assert rt.main([str(mixed), "--fixed", str(fixed)]) == 2
    assert "pass --block" in capsys.readouterr().err
    assert rt.main([str(mixed), "--block", "aerial", "--fixed", str(fixed)]) == 0
    capsys.readouterr()
    readme = tmp_path / "README.md"
    readme.write_text(f"{rt.BEGIN}\n{rt.END}\n")
    assert rt.main([str(mixed), "--block", "aerial", "--fixed", str(fixed),
                    "--readme", str(readme)]) == 2
    err = capsys.readouterr().err
    assert rt.BEGIN_AERIAL in err and len(err.strip().splitlines()) == 1
    assert readme.read_text() == f"{rt.BEGIN}\n{rt.END}\n"
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "results.json").write_text("{}")
    assert rt.main([str(mixed), "--block", "aerial", "--fixed", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "--fixed" in err and "not a list of results" in err
    assert rt.main([str(fixed), "--block", "paper", "--fixed", str(fixed)]) == 2
    assert "--block aerial only" in capsys.readouterr().err


def test_the_aerial_group_is_fig15_and_every_hover_variant_but_the_quick_ones() -> None:
    from aecom.scenarios import GROUPS, all_scenarios

    names = set(all_scenarios())
    want = {n for n in names if rt.is_aerial(n) and not n.endswith("_quick")}
    assert set(GROUPS["aerial"]) == want and "fig15" in want
    assert not set(GROUPS["aerial"]) & set(GROUPS["paper"])
    # every hover variant's fixed-base scenario is in the paper set (the block's other column)
    assert {n.removesuffix("_hover") for n in want - {"fig15"}} <= set(GROUPS["paper"])
