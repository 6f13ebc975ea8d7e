"""The board options Fig. 9 needs: an initial bend and slack, a push along a direction that is
exactly zero from its end on."""

from __future__ import annotations

import math

import pytest

from sim_board.board import EmulatedBoard
from sim_board.cli import main as board_main


def test_initial_bend_and_slack() -> None:
    board = EmulatedBoard(seed=3)
    board.set_initial_condition(math.radians(15), math.radians(90), [0.004, 0.0, 0.008, 0.002])
    t = board.truth()
    assert math.degrees(t.theta_rad) == pytest.approx(15, abs=1e-6)
    assert math.degrees(t.phi_rad) == pytest.approx(90, abs=1e-6)
    assert t.slack.all() and not t.tension_n.any()  # slack (or just taut) in the bent pose
    straight = EmulatedBoard(seed=3)
    straight.set_initial_condition(0.0, 0.0, [0.0, 0.0, 0.0, 0.0])
    assert straight.truth().theta_rad == pytest.approx(0.0, abs=1e-12)


def test_directed_push_is_along_its_azimuth_and_ends_exactly() -> None:
    board = EmulatedBoard(seed=3)
    board.inject("disturbance", s=5.0, n=4.0, dir=90.0)
    d = board.disturbance
    assert d is not None
    fx, fy, _ = d.force_at(2.5)
    assert fy > 1.0 and abs(fx) < fy  # mostly +y (azimuth 90 deg)
    assert d.force_at(5.0) == (0.0, 0.0, 0.0) and d.force_at(7.0) == (0.0, 0.0, 0.0)


def test_board_cli_takes_the_initial_condition(capsys: pytest.CaptureFixture[str]) -> None:
    assert board_main(["--clock", "fast", "--duration", "0.01", "--initial-slack-mm",
                       "1,2,3,4", "--initial-bend-deg", "10,45"]) == 0
