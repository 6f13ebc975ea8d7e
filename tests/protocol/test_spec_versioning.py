"""The versioning rule of PROTOCOL.md section 6 (BRD-VER-1, HST-VER-1, HST-VER-2) on both ends:
protocol.handshake.version_error, the firmware's HELLO, the daemon's identity check, and a
receiver that keeps frames with enum values and flag bits it does not know."""

from __future__ import annotations

import pytest

from host_daemon.session import version_mismatch
from protocol import messages as m
from protocol.framing import StreamDecoder, encode_frame
from protocol.handshake import version_error
from tests.firmware.test_firmware import booted, run

MAJOR, MINOR, HASH = m.PROTOCOL_VERSION_MAJOR, m.PROTOCOL_VERSION_MINOR, m.SCHEMA_HASH
E = m.Error


@pytest.mark.parametrize(("major", "minor", "schema", "error"), [
    (MAJOR, MINOR, HASH, E.NONE),
    (MAJOR, MINOR, HASH ^ 1, E.SCHEMA_MISMATCH),      # one version, two catalogues
    (MAJOR, MINOR + 1, HASH ^ 1, E.NONE),             # a newer minor: hashes not compared
    (MAJOR, MINOR - 1, 0x12345678, E.NONE),           # an older minor
    (MAJOR + 1, MINOR, HASH, E.VERSION_MISMATCH),
    (MAJOR - 1, MINOR + 3, HASH ^ 7, E.VERSION_MISMATCH),
])
def test_the_rule(major: int, minor: int, schema: int, error: int) -> None:
    assert version_error(major, minor, schema) == error


def _board_info(minor: int, schema: int, major: int = MAJOR) -> m.BoardInfo:
    return m.BoardInfo(protocol_major=major, protocol_minor=minor, schema_hash=schema,
                       firmware_version=0x10000, board_id=1, capabilities=0, tick_rate_hz=1000,
                       telemetry_rate_hz=250, watchdog_timeout_ms=100, reset_cause=0)


def test_the_host_takes_another_minor_of_its_major() -> None:
    """HST-VER-1: the daemon's identity check applies the same rule."""
    assert version_mismatch(_board_info(MINOR, HASH)) is None
    assert version_mismatch(_board_info(MINOR + 1, HASH ^ 0xFF)) is None
    refused = version_mismatch(_board_info(MINOR, HASH ^ 0xFF))
    assert refused is not None and "schema hash" in refused
    refused = version_mismatch(_board_info(MINOR, HASH, major=MAJOR + 1))
    assert refused is not None and "major" in refused


def test_the_board_takes_another_minor_of_its_major() -> None:
    """BRD-VER-1 on firmware_py: a newer host's HELLO opens the session."""
    fw, hal = booted()
    hal.send(m.Hello(protocol_major=MAJOR, protocol_minor=MINOR + 1, schema_hash=HASH ^ 0xAB))
    msgs = [x for x in run(fw, hal, 1) if not isinstance(x, m.Telemetry)]
    assert [type(x) for x in msgs] == [m.BoardInfo, m.Parameters, m.Ack]
    assert fw.session_open


def test_unknown_enum_values_and_flag_bits_are_decoded() -> None:
    """HST-VER-2: a newer board's mode 200 and every status bit set still reach the host."""
    tel = m.Telemetry.from_values((7, *[0] * 24, 200, 0xFFFF, 0xFFFF, 0, 0, 0, 0, 0))
    assert tel.mode == 200 and tel.out_of_range() is not None  # beyond this minor's table
    ((seq, got),) = StreamDecoder().feed(encode_frame(tel, 9, check=False))
    assert seq == 9 and isinstance(got, m.Telemetry)
    assert got.mode == 200 and got.status_flags == 0xFFFF
