"""The main job: `aecom run` starts the board and the daemon as processes over a pty, runs a
scenario, and leaves results, a summary and figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from aecom.cli import summary_table
from aecom.scenarios import GROUPS, all_scenarios


def test_aecom_run_demo_end_to_end(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "aecom.cli", "run", "demo", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "initialized" in proc.stdout and "| demo |" in proc.stdout
    # one line per event: "initialized" once; the done line's slack count is the summary's
    assert proc.stdout.count("] initialized") == 1
    assert "slack_events_after_init=0" in proc.stdout
    result = json.loads((tmp_path / "demo" / "result.json").read_text())
    assert result["status"] == "ok" and result["ground_truth"]
    metrics = result["metrics"]
    assert metrics["slack_events"] == 0  # the truth's count, after initialization
    assert metrics["tracking_rmse_deg"] < 10  # a closed loop, not a fit: see the README table
    # scored against the truth (the paper's VICON), the controller's own error beside it
    assert metrics["controller_rmse_deg"] != metrics["tracking_rmse_deg"]
    assert "wall_s" not in result  # result.json is the same file for the same seed
    assert 0 < metrics["imu_model_rmse_mm"] < 100
    png = (tmp_path / "demo" / "run.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 20_000
    assert (tmp_path / "summary.md").read_text().startswith("| scenario |")


def test_unknown_scenario_is_a_clear_error(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "aecom.cli", "run", "nope", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "unknown scenario 'nope'" in proc.stderr


def test_groups_name_real_scenarios_and_the_table_handles_failures() -> None:
    names = set(all_scenarios())
    for members in GROUPS.values():
        assert set(members) <= names
    table = summary_table([{"scenario": "init", "status": "failed", "metrics": {}}])
    assert "| init |" in table and "failed" in table
    rows = summary_table([{"scenario": "init", "status": "ok",
                           "metrics": {"converged_after_release_s": v}} for v in (2.0, 4.0)])
    assert "median 3, p95 3.9 (mean 3, 2-4, 2 runs)" in rows
    assert "pass (median); every seed meets it" in rows


def _fake_result(name: str, seed: int, value: float) -> dict[str, object]:
    return {"scenario": name, "seed": seed, "status": "ok", "board_s": 10.0,
            "metrics": {"tracking_rmse_deg": value, "slack_events": 0,
                        "imu_model_rmse_mm": value * 10}}


def test_a_second_run_into_the_same_out_adds_its_scenarios(tmp_path: Path, monkeypatch: Any,
                                                           capsys: Any) -> None:
    from aecom import cli

    values = {"demo": 1.0, "lift500": 2.0}
    monkeypatch.setattr(cli, "run_one", lambda args, sc, seed, where, say=None:
                        _fake_result(sc.name, seed, values[sc.name]))
    assert cli.main(["run", "demo", "--out", str(tmp_path)]) == 0
    assert cli.main(["run", "lift500", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert [r["scenario"] for r in results] == ["demo", "lift500"]
    values["demo"] = 5.0  # run again: it replaces its own entry, in place
    assert cli.main(["run", "demo", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert [(r["scenario"], r["metrics"]["tracking_rmse_deg"]) for r in results] == [
        ("demo", 5.0), ("lift500", 2.0)]
    summary = (tmp_path / "summary.md").read_text()
    assert "| demo |" in summary and "| lift500 |" in summary and "| 5 |" in summary
    out = capsys.readouterr().out
    # not a terminal: plain progress lines with the count and an ETA
    assert "1/1 runs" in out and "ETA" in out and "\r" not in out


def test_verdicts_against_the_papers_bound() -> None:
    single = summary_table([_fake_result("demo", 1, 4.0)])
    assert "pass (single run)" in single  # 40 mm is not <= 30: see the next row
    row = next(ln for ln in single.splitlines() if "IMU model" in ln)
    assert "fail (single run)" in row and "[<= 30]" in row
    band = summary_table([_fake_result("demo", s, v) for s, v in ((1, 1.0), (2, 2.0), (3, 5.0))])
    row = next(ln for ln in band.splitlines() if "IMU model" in ln)
    assert "median 20" in row and "pass (median); seeds missing it: 3" in row


def test_the_papers_init_plan() -> None:
    from aecom.scenarios import init_plan

    plans = [init_plan(seed) for seed in range(1, 21)]
    assert plans[0]["push_s"] == 30.0
    assert all(5.0 <= p["push_s"] <= 30.0 for p in plans)
    assert len({p["push_s"] for p in plans}) > 10  # varied, as the paper did
    assert all(0.0 <= x <= 8.0 for p in plans for x in p["initial_slack_mm"])
    assert all(p["push_start_s"] < 1.0 < p["release_s"] for p in plans)  # during init
    assert init_plan(7) == init_plan(7)
    assert any("dir=" in a for a in plans[3]["board_args"])


def test_true_slack_count_and_convergence_criterion() -> None:
    import numpy as np

    from aecom.scenarios import converged_after
    from aecom.series import true_slack_events

    t = np.arange(0.0, 2.0, 0.02)
    series = {"t_s": t, "initialized": t >= 0.5}
    slack = np.zeros((len(t), 4))
    slack[10:15, 0] = 1  # before initialization: not counted
    slack[40:45, 1] = 1  # two onsets after it
    slack[60:61, 1] = 1
    truth = {"t_s": t, "slack": slack}
    assert true_slack_events(series, truth, np.ones(len(t), dtype=bool)) == 2
    good = t >= 0.3
    good[30] = False  # broken once, 0.3 s in: the 0.5 s hold starts after it
    assert converged_after(t, good, 0.5) == pytest.approx(t[31])
    assert np.isnan(converged_after(t, np.zeros(len(t), dtype=bool), 0.5))


def test_the_port_lost_under_a_request_fails_the_scenario_without_a_traceback(
        tmp_path: Path) -> None:
    """The board gone while the initialization's SET_MODE waits for its answer: the request
    raises the transport's error (not the daemon's failure), which the scenario process turns
    into its "failed" event and exit 1. It escaped as a traceback when the launcher's kill of
    a dead board's daemon side came late (tests/cli/test_launcher.py, on a loaded host)."""
    import os

    from tests.host_daemon.fakeboard import FakeBoard

    def hang_up(board: FakeBoard, _seq: int, msg: object) -> None:
        from protocol import messages as m

        if isinstance(msg, m.SetMode):  # the first: the initialization's
            board._stop.set()
            os.close(board.master)

    board = FakeBoard(on_frame=hang_up)
    with board:
        proc = subprocess.run([sys.executable, "-m", "aecom.scenario_process", "--port",
                               board.path, "--scenario", "demo", "--out", str(tmp_path),
                               "--no-recording", "--board-lost-timeout-s", "1"],
                              capture_output=True, text=True, timeout=60)
    events = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    failed = [e for e in events if e.get("event") == "failed"]
    assert failed and "lost" in failed[0]["error"], events
