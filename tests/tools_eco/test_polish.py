"""First-contact polish: one log line per event, flags named with their units (old spellings
still accepted), --swing-cycles, the board's counters readable on a terminal, one plotting
module."""

from __future__ import annotations

import ast
import json
import math
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from aecom.boardproc import launch_board
from host_daemon import cli as daemon_cli
from tests import safe_ast

ROOT = Path(__file__).resolve().parents[2]


def test_old_and_unit_named_spellings_parse_alike() -> None:
    ap = daemon_cli.build_parser()
    old = ap.parse_args(["--port", "/dev/x", "--rate", "100", "--duration", "5", "--swing",
                         "roll", "--swing-rate", "0.3"])
    new = ap.parse_args(["--port", "/dev/x", "--rate-hz", "100", "--duration-s", "5",
                         "--swing", "roll", "--swing-rate-rad-s", "0.3"])
    assert vars(old) == vars(new)
    assert (new.rate, new.duration, new.swing_rate) == (100.0, 5.0, 0.3)


def test_swing_cycles_sets_the_swings_length() -> None:
    ap = daemon_cli.build_parser()
    args = ap.parse_args(["--port", "/dev/x", "--swing", "pitch", "--swing-rate-rad-s", "0.5",
                          "--swing-cycles", "3"])
    target = daemon_cli.target_from_args(args)
    assert target is not None
    # the rate is the peak angular rate: omega = rate / amplitude (90 deg by default)
    assert math.isclose(target.duration_s, 3 * 2 * math.pi * math.radians(90) / 0.5)
    dual = daemon_cli.target_from_args(ap.parse_args(
        ["--port", "/dev/x", "--swing", "dual", "--swing-cycles", "0.5"]))
    assert dual is not None and math.isclose(dual.duration_s,
                                             0.5 * 2 * math.pi * math.radians(90) / 0.52)
    default = daemon_cli.target_from_args(ap.parse_args(["--port", "/dev/x", "--swing", "roll"]))
    assert default is not None and math.isclose(default.duration_s,
                                                1000 * 2 * math.pi * math.radians(90) / 0.52)


def test_the_daemon_logs_session_ready_once_with_the_boards_details(tmp_path: Path) -> None:
    with launch_board("--clock", "lockstep", "--seed", "5", private_link=True) as board:
        run = subprocess.run([sys.executable, "-m", "host_daemon.cli", "--port", board.url,
                              "--init", "--duration-s", "3", "--log-format", "json"],
                             capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    events = [json.loads(line) for line in run.stderr.splitlines() if line.startswith("{")]
    ready = [e for e in events if e["event"] == "session_ready"]
    assert len(ready) == 1 and ready[0]["board_id"].startswith("0x")
    assert sum(e["event"] == "initialized" for e in events) == 1


def test_board_counters_are_readable_on_a_terminal() -> None:
    master, slave = os.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "sim_board.cli", "--clock", "fast",
                             "--duration", "0.05"], stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    text = b""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the board exited and closed the terminal
                break
            if not chunk:
                break
            text += chunk
        elif proc.poll() is not None:
            break
    proc.wait(timeout=30)
    os.close(master)
    out = text.decode()
    assert proc.returncode == 0
    assert "board counters: t_s 0.05" in out and "decoder.bad_crc 0" in out
    assert "BOARD_STATS" not in out


def _imports(path: Path) -> set[str]:
    tree = safe_ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_one_plotting_module() -> None:
    plotting = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "aecom").rglob("*.py")
                      if any(n.split(".")[0] == "matplotlib" for n in _imports(p)))
    assert plotting == ["aecom/figures.py"]
    assert not (ROOT / "aecom" / "plots.py").exists()


def test_run_figures_draw_without_pyplot(tmp_path: Path) -> None:
    code = f"""
import sys
import numpy as np
from aecom.figures import init_repeatability_figure, load_sweep_figure, run_figure
t = np.linspace(0, 10, 200)
series = {{"t_s": t, "theta_rad": 0.5 * np.sin(t), "phi_rad": np.zeros_like(t),
          "theta_d_rad": 0.5 * np.sin(t), "phi_d_rad": np.zeros_like(t),
          "torque_nm": np.full((200, 4), 0.06), "slack": np.zeros((200, 4), dtype=bool)}}
truth = {{"t_s": t, "theta_rad": 0.5 * np.sin(t)}}
run_figure(series, truth, "demo", {str(tmp_path / 'run.png')!r})
load_sweep_figure([{{"payload_kg": 0.1, "imu_model_rmse_mm": 4.0}}], {str(tmp_path / 's.png')!r})
init_repeatability_figure([0.5, 0.6], {str(tmp_path / 'i.png')!r})
assert "matplotlib.pyplot" not in sys.modules
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    for name in ("run.png", "s.png", "i.png"):
        data = (tmp_path / name).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 5000
    _ = np
