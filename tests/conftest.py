"""Shared pytest configuration, and the board the end-to-end tests talk to.

Hardware in the loop: `pytest --board-port /dev/ttyACM0` (or AECOM_BOARD_PORT=/dev/ttyACM0)
runs the end-to-end suite (tests/hil) against a real board; without it the same tests start
the emulated board (`python -m sim_board.cli`) and reach it the same way, through pyserial.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", max_examples=100, deadline=None)
settings.load_profile("ci")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--board-port", default=os.environ.get("AECOM_BOARD_PORT"),
                     help="a real board's port (e.g. /dev/ttyACM0) for the HIL tests; "
                          "default: the emulated board (env AECOM_BOARD_PORT)")
    parser.addoption("--board-baud", type=int,
                     default=int(os.environ.get("AECOM_BOARD_BAUD", "921600")))


@pytest.fixture(scope="session")
def real_board_port(request: pytest.FixtureRequest) -> str | None:
    port: str | None = request.config.getoption("--board-port")
    return port
