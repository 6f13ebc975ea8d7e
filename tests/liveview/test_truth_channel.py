"""`aecom run --foxglove`: the scenario process serves the daemon's channels and, on its own
channels, the emulated board's ground truth read from the board's truth file (never through
the daemon)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from mcap_ros2._dynamic import generate_dynamic

from aecom.scenario_process import TruthTail
from tests.host_daemon.conftest import start_board
from tests.liveview.client import FoxgloveClient

ROOT = Path(__file__).resolve().parents[2]


def test_truth_tail_returns_complete_lines_once(tmp_path: Path) -> None:
    path = tmp_path / "truth.jsonl"
    tail = TruthTail(path)
    assert tail.read() == []  # not written yet
    path.write_text('{"t_s": 0.1}\n{"t_s": 0.2}\n{"t_s"')
    assert [r["t_s"] for r in tail.read()] == [0.1, 0.2]
    with path.open("a") as f:
        f.write(': 0.3}\nnot json\n{"x": 1}\n')
    assert [r["t_s"] for r in tail.read()] == [0.3]  # the torn line, completed
    assert tail.read() == []


def test_the_scenario_process_serves_the_truth_on_its_own_channel(tmp_path: Path) -> None:
    board = start_board(tmp_path, "--clock", "lockstep", "--seed", "7")
    proc = subprocess.Popen([sys.executable, "-m", "aecom.scenario_process", "--port",
                             board.url, "--scenario", "load_0g", "--out", str(tmp_path / "out"),
                             "--truth", str(board.truth), "--seed", "7",
                             "--foxglove", "127.0.0.1:0"],
                            stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert proc.stdout is not None
        url = None
        for line in proc.stdout:
            ev = json.loads(line)
            if ev.get("event") == "liveview":
                url = ev["url"]
                break
        assert url is not None
        with FoxgloveClient(url) as client:
            client.wait(lambda: {"/aecom/truth", "/aecom/truth/ee_pose"} <= set(client.channels),
                        60, "the truth channels")
            client.subscribe(["/aecom/truth", "/aecom/truth/ee_pose", "/aecom/controller"])
            client.wait(lambda: len(client.on("/aecom/truth")) >= 20
                        and len(client.on("/aecom/controller")) >= 20, 60, "truth messages")
    finally:
        proc.kill()
        proc.wait(10)
        board.stop()
    ch = client.channels["/aecom/truth"]
    assert ch["schemaName"] == "aecom_msgs/msg/GroundTruth"
    decode = generate_dynamic(ch["schemaName"], ch["schema"])[ch["schemaName"]]
    lines = {round(json.loads(x)["t_s"], 6): json.loads(x)
             for x in board.truth.read_text().splitlines() if x.endswith("}")}
    got = [decode(r.data) for r in client.on("/aecom/truth")]
    for msg in got:
        want = lines[round(msg.t_s, 6)]
        assert msg.theta == want["theta_rad"] and list(msg.ee_pos_b_m) == want["ee_pos_b_m"]
