"""protocol.argtypes.check_mavlink_url: the one checker behind the daemon's --fc and the
emulated board's --fc-url (which differ only in the schemes that may omit the host)."""

from __future__ import annotations

import pytest

from host_daemon.fc_link import check_fc_url
from protocol.argtypes import check_mavlink_url
from sim_board.mavlink_fc import mavlink_url


@pytest.mark.parametrize("url", ["udp:127.0.0.1:14550", "udpout:127.0.0.1:14540",
                                 "tcp:localhost:5760", "tcpin::5760", "udp::14550",
                                 "/dev/ttyUSB1", "/dev/ttyUSB1,921600"])
def test_good_urls_pass_both(url: str) -> None:
    assert check_mavlink_url(url) is None and check_fc_url(url) is None
    assert mavlink_url(url) == url


@pytest.mark.parametrize(("url", "needle"), [
    ("udp:127.0.0.1:0", "port 1..65535"), ("udp:127.0.0.1:x", "port 1..65535"),
    ("udpout::14540", "needs a host"), ("/dev/ttyUSB1,-5", "positive integer"),
    ("http://x", "is not a MAVLink URL"), ("", "is not a MAVLink URL")])
def test_bad_urls_name_the_fault(url: str, needle: str) -> None:
    for why in (check_mavlink_url(url), check_fc_url(url)):
        assert why is not None and needle in why


def test_only_the_daemon_listens_on_udpin_without_a_host() -> None:
    assert check_fc_url("udpin::14550") is None
    why = check_mavlink_url("udpin::14550")
    assert why is not None and "needs a host" in why
