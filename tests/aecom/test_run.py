"""The main job: `aecom run` starts the board and the daemon as processes over a pty, runs a
scenario, and leaves results, a summary and figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
    assert metrics["slack_events"] == 0
    assert metrics["tracking_rmse_deg"] < 10  # a closed loop, not a fit: see the README table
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
    assert "mean 3, max 4 over 2 runs" in rows
