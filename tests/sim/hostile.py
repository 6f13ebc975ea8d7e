"""The emulated board as a process for the hostile-host tests: start it, read its truth file and
its BOARD_STATS line."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from aecom.boardproc import launch_board
from protocol import messages as m
from protocol.truth import TruthRecord, read_truth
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
        self.board = launch_board("--truth-rate", str(truth_rate_hz), *args,
                                  truth=self.truth_path, log_path=self.stderr_path)
        self.proc = self.board.proc
        self.url = self.board.url

    def stop(self) -> dict[str, Any]:
        """Stops the board; its BOARD_STATS (the board's own counters)."""
        stats = self.board.stop()
        if stats is None:
            raise AssertionError("the board printed no BOARD_STATS")
        return stats

    def stderr_lines(self) -> list[str]:
        return self.board.stderr_lines()

    def truth(self) -> list[TruthRecord]:
        """The truth file's records (the last line, cut by the stop, skipped)."""
        return read_truth(self.truth_path)


def peak_tension_n(rows: Sequence[Mapping[str, Any]]) -> float:
    """The highest true tendon tension of a truth file."""
    return max(max(r["tension_n"]) for r in rows)
