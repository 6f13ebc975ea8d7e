"""The aerial scenarios (docs/aerial_scenarios.md): a shortened Fig. 15 end to end from the
CLI (board with the flying base and its MAVLink link, the daemon on --fc), its lockstep
repeatability, a hover variant of a swing, and the scoring from the truth (never the
estimate). The Fig. 15 bound was stated in docs/aerial_scenarios.md before this test ran."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap_ros2.decoder import DecoderFactory

from aecom.scenarios import all_scenarios
from aecom.scenarios_aerial import (
    FIG15_QUICK,
    FlightPlan,
    WorldEeTarget,
    ee_world_truth,
    reach,
    tracking_world_metrics,
)
from aecom.series import load_series, load_truth
from host_daemon.api import forward_kinematics, inverse_kinematics, iter_messages, load_config
from protocol.truth import parse_truth_line
from sim_board.board import EmulatedBoard
from sim_board.flight_controller import FlightPath
from sim_board.runner import truth_record

#: docs/aerial_scenarios.md, stated before the test
FIG15_RMSE_BOUND_MM = 60.0
FIG15_MAX_BOUND_MM = 150.0


def _run(name: str, out: Path) -> dict[str, Any]:
    proc = subprocess.run([sys.executable, "-m", "aecom.cli", "run", name, "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result: dict[str, Any] = json.loads((out / name / "result.json").read_text())
    return result


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def fig15_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("fig15")
    return out / "fig15_quick", _run("fig15_quick", out)


# ------------------------------------------------------------------------------------------
# end to end
# ------------------------------------------------------------------------------------------
def test_fig15_quick_end_to_end(fig15_run: tuple[Path, dict[str, Any]]) -> None:
    where, result = fig15_run
    assert result["status"] == "ok" and result["ground_truth"]
    m = result["metrics"]
    assert m["ee_world_rmse_mm"] <= FIG15_RMSE_BOUND_MM, m
    assert m["ee_world_max_mm"] <= FIG15_MAX_BOUND_MM, m
    assert m["path_length_m"] > 0.8  # the EE really travelled
    assert m["uav_tilt_max_deg"] > 0.1  # the base really flew
    for png in ("run.png", "fig15_xyz.png", "fig15_paths3d.png"):
        data = (where / png).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 20_000, png


def test_fig15_mcap_has_w_to_v_from_the_fc_link(fig15_run: tuple[Path, dict[str, Any]]) -> None:
    where, _ = fig15_run
    dec: dict[int, Any] = {}
    factory = DecoderFactory()
    v: list[tuple[float, float, float]] = []
    v_truth: list[tuple[float, float, float]] = []
    for schema, channel, msg in iter_messages(where / "recording.mcap"):
        if channel.topic != "/tf" or schema is None:
            continue
        if schema.id not in dec:
            found = factory.decoder_for(channel.message_encoding, schema)
            assert found is not None
            dec[schema.id] = found
        for tf in dec[schema.id](msg.data).transforms:
            tr = tf.transform.translation
            if (tf.header.frame_id, tf.child_frame_id) == ("W", "V"):
                v.append((tr.x, tr.y, tr.z))
            elif (tf.header.frame_id, tf.child_frame_id) == ("W", "V_truth"):
                v_truth.append((tr.x, tr.y, tr.z))
    pv, pt = np.array(v), np.array(v_truth)
    assert len(pv) > 1000 and len(pt) > 100
    # the FC's pose (not the identity of a setup without one): hovering at 1 m, then flying
    assert np.median(pv[:, 2]) == pytest.approx(1.0, abs=0.1)
    assert np.ptp(pv[:, 1]) > 0.4 and np.ptp(pt[:, 1]) > 0.4
    assert np.ptp(pv[:, 1]) == pytest.approx(np.ptp(pt[:, 1]), abs=0.03)


def test_fig15_lockstep_repeats_bit_for_bit(fig15_run: tuple[Path, dict[str, Any]],
                                            tmp_path: Path) -> None:
    """The same seed twice: the MAVLink stream over UDP is consumed by board time (the FC
    link's "board" clock), so the series and the truth are identical."""
    where, _ = fig15_run
    _run("fig15_quick", tmp_path)
    again = tmp_path / "fig15_quick"
    assert _sha(again / "series.json") == _sha(where / "series.json")
    assert _sha(again / "truth.jsonl") == _sha(where / "truth.jsonl")


def test_hover_variant_of_a_swing_runs(tmp_path: Path) -> None:
    result = _run("swings_cascaded_hover_quick", tmp_path)
    assert result["status"] == "ok"
    m = result["metrics"]
    assert m["pitch_swing.slack_events"] == 0
    assert m["pitch_swing.tracking_rmse_deg"] < 5.0
    # the swing moves the free base (a fixed base would report no flight metrics at all)
    assert 0.05 < m["uav_tilt_max_deg"] < 5.0
    assert 0.0 < m["uav_pos_dev_max_mm"] < 100.0
    assert (tmp_path / "swings_cascaded_hover_quick" / "flight.png").exists()


# ------------------------------------------------------------------------------------------
# scoring from the truth
# ------------------------------------------------------------------------------------------
def test_fig15_rmse_is_from_the_truth_not_the_estimate(
        fig15_run: tuple[Path, dict[str, Any]]) -> None:
    where, result = fig15_run
    series = load_series(where / "series.json")
    truth = load_truth(where / "truth.jsonl")
    assert truth is not None
    base = tracking_world_metrics(series, truth, FIG15_QUICK)
    assert base["ee_world_rmse_mm"] == result["metrics"]["ee_world_rmse_mm"]
    # the daemon's estimate and its target: wrecked, the score does not move
    wrecked = dict(series)
    rng = np.random.default_rng(0)
    for k in ("theta_rad", "phi_rad", "theta_d_rad", "phi_d_rad"):
        wrecked[k] = series[k] + rng.normal(0, 0.5, series[k].shape)
    wrecked["ee_pos_imu_m"] = series["ee_pos_imu_m"] + 0.3
    assert tracking_world_metrics(wrecked, truth, FIG15_QUICK) == base
    # the truth's UAV 100 mm higher: the EE's world error follows it
    lifted = dict(truth)
    lifted["uav_pos_w_m"] = truth["uav_pos_w_m"] + np.array([0.0, 0.0, 0.1])
    up = tracking_world_metrics(series, lifted, FIG15_QUICK)
    assert up["ee_world_rmse_z_mm"] > 80.0 and up["ee_world_rmse_mm"] > 80.0
    # the composition (UAV pose + the plant's EE in B) is the plant's own world EE within the
    # base's 4 ms zero-order hold
    d = np.linalg.norm(ee_world_truth(truth, 0.05) - truth["ee_pos_w_m"], axis=1)
    assert float(d.max()) < 0.005


def test_a_fixed_base_truth_has_no_uav_and_old_lines_still_parse() -> None:
    rec = truth_record(EmulatedBoard(lockstep=True))
    assert rec["uav_pos_w_m"] is None and rec["uav_rotor_thrust_n"] is None
    old = {k: v for k, v in rec.items() if not k.startswith("uav_")}
    parsed = parse_truth_line(json.dumps(old))
    assert parsed is not None and parsed["uav_quat_w_wxyz"] is None
    board = EmulatedBoard(lockstep=True)
    board.fly()
    board.step(10)
    flying = truth_record(board)
    assert flying["uav_pos_w_m"] == pytest.approx([0.0, 0.0, 1.0], abs=1e-3)
    assert flying["uav_quat_w_wxyz"] == pytest.approx([math.sqrt(0.5), 0, 0, math.sqrt(0.5)],
                                                      abs=1e-3)  # facing north
    assert len(flying["uav_rotor_thrust_n"] or []) == 4


# ------------------------------------------------------------------------------------------
# the pieces
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("theta_deg,phi_deg", [(0, 0), (0.3, 40), (20, -120), (60, 170), (95, 5)])
def test_reach_inverts_the_forward_kinematics(theta_deg: float, phi_deg: float) -> None:
    th, ph = math.radians(theta_deg), math.radians(phi_deg)
    p = np.asarray(forward_kinematics(th, ph, 0.4))
    got = reach(p, 0.4)
    assert np.linalg.norm(np.asarray(forward_kinematics(*got, 0.4)) - p) < 1e-6
    # off the workspace surface: the closest tip, nearer than the plain eq. 13 direction
    off = p + np.array([0.02, -0.01, 0.03])
    q = reach(off, 0.4)
    eq13 = inverse_kinematics(off)
    best = np.linalg.norm(np.asarray(forward_kinematics(*q, 0.4)) - off)
    assert best <= np.linalg.norm(np.asarray(forward_kinematics(*eq13, 0.4)) - off) + 1e-9
    assert best <= np.linalg.norm(off - p)


class _StandIn:
    def __init__(self, plan: FlightPlan, t_s: float) -> None:
        self.cfg = load_config(None)
        self.target_t0 = 0.0
        self.uav_position_m = plan.uav_enu_m(t_s)
        self.uav_quat_wxyz = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))

        class St:
            time_s = 0.0

        self.state = St()


@pytest.mark.parametrize("t_s", [0.0, 8.0, 11.0, 14.5])
def test_world_target_is_the_plan_when_the_uav_is_on_it(t_s: float) -> None:
    plan = FIG15_QUICK
    d: Any = _StandIn(plan, plan.t0_s + t_s)
    target = WorldEeTarget(d, plan, plan.end_s)
    th, ph = target.at(plan.t0_s + t_s)
    want = plan.arm_config(plan.t0_s + t_s)
    p = np.asarray(forward_kinematics(th, ph, 0.4))
    assert np.linalg.norm(p - np.asarray(forward_kinematics(*want, 0.4))) < 1e-6
    # the UAV 5 cm east of its plan: the arm reaches back west, i.e. toward -y_B (y_B is
    # the right of a north-facing UAV: east)
    d.uav_position_m = (d.uav_position_m[0] + 0.05, *d.uav_position_m[1:])
    th2, ph2 = target.at(plan.t0_s + t_s)
    shift = np.asarray(forward_kinematics(th2, ph2, 0.4)) - p
    assert shift[1] < -0.03 and abs(shift[0]) < 0.01


def test_the_plan_is_what_the_board_flies() -> None:
    plan = FIG15_QUICK
    path = FlightPath([tuple(float(x) for x in row.split(","))  # type: ignore[misc]
                       for row in plan.csv().splitlines()[1:]])
    for t in (0.0, plan.t0_s - 1, plan.t0_s + 3.33, plan.t0_s + 9.1, plan.end_s + 2):
        sp = path.setpoint(t)
        x, y, z = plan.uav_enu_m(t)
        assert sp.pos_ned_m == pytest.approx((y, x, -z), abs=2e-3), t
        assert sp.yaw_rad == pytest.approx(0.0, abs=1e-9)  # north, as the UAV takes off


def test_every_aerial_scenario_is_registered_and_launches_a_flying_base(tmp_path: Path) -> None:
    names = set(all_scenarios())
    for n in ("fig15", "swings_cascaded_hover", "swings_open_loop_hover",
              "swings_config_pi_hover", "lift500_hover", "grasp_50deg_hover"):
        assert n in names
        sc = all_scenarios()[n]
        assert sc.launch is not None
        board, proc = sc.launch(tmp_path)
        assert "--base" in board and board[board.index("--base") + 1] == "flying"
        assert proc[0] == "--fc" and proc[1].startswith("udp:127.0.0.1:")
