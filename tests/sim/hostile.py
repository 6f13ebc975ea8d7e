"""The emulated board as a process for the hostile-host tests: start it, read its truth file and
its BOARD_STATS line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from protocol import messages as m
from sim_board.plant_params import load_plant_params

#: the largest torque ceiling of the board design, N*m (0.35)
CEILING_MAX_NM = m.PARAMETER_LIMITS["torque_ceiling"][1] * m.SetParameters.SCALE["torque_ceiling"]
#: the hardware limit of a tendon: that ceiling over the spool radius (70 N)
TENSION_LIMIT_N = CEILING_MAX_NM / load_plant_params().pulley_radius_m
#: what the issue's "done when" allows the plant's true tension to reach: 10 % above it
TENSION_BOUND_N = 1.1 * TENSION_LIMIT_N


class BoardProcess:
    """`python -m sim_board.cli` with a truth file; `stop()` returns its BOARD_STATS."""

    def __init__(self, tmp_path: Path, *args: str, truth_rate_hz: int = 250) -> None:
        self.truth_path = tmp_path / "truth.jsonl"
        self.stderr_path = tmp_path / "board.stderr"
        self._stderr = self.stderr_path.open("w")
        cmd = [sys.executable, "-m", "sim_board.cli", "--truth", str(self.truth_path),
               "--truth-rate", str(truth_rate_hz), *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._stderr, text=True)
        assert self.proc.stdout is not None
        self.url = self.proc.stdout.readline().strip()
        assert self.url, "the board printed no URL"

    def stop(self) -> dict[str, Any]:
        """Stops the board; its BOARD_STATS (the board's own counters)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=15)
        self._stderr.close()
        for line in self.stderr_path.read_text().splitlines():
            if line.startswith("BOARD_STATS "):
                stats: dict[str, Any] = json.loads(line[len("BOARD_STATS "):])
                return stats
        raise AssertionError("the board printed no BOARD_STATS")

    def stderr_lines(self) -> list[str]:
        return self.stderr_path.read_text().splitlines()

    def truth(self) -> list[dict[str, Any]]:
        rows = []
        for line in self.truth_path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # the last line, cut by the stop
                continue
        return rows


def peak_tension_n(rows: list[dict[str, Any]]) -> float:
    """The highest true tendon tension of a truth file."""
    return max(max(r["tension_n"]) for r in rows)
