"""The CRC: catalogue check value, and cross-checks against independent implementations."""

from __future__ import annotations

import crcmod.predefined
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.generator.mavcrc import x25crc

from protocol import messages as m
from protocol.framing import crc16


def bitwise_mcrf4xx(data: bytes) -> int:
    """The spec's bit-at-a-time C reference, transcribed."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
    return crc


def test_check_value_matches_catalogue_and_crcmod() -> None:
    assert crc16(b"123456789") == m.CRC_CHECK == 0x6F91
    ref = crcmod.predefined.PredefinedCrc(m.CRC_NAME)
    ref.update(b"123456789")
    assert ref.crcValue == m.CRC_CHECK


@given(st.binary(max_size=300))
def test_matches_pymavlink_x25(data: bytes) -> None:
    assert crc16(data) == x25crc(data).crc == bitwise_mcrf4xx(data)


@given(st.binary(min_size=1, max_size=200))
def test_zero_residue_over_data_and_crc(data: bytes) -> None:
    assert crc16(data + crc16(data).to_bytes(2, "little")) == 0
