"""Encode/decode round trips, range checks, golden vectors, the spec's worked example."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import messages as m
from protocol.base import FieldRangeError, Message
from protocol.framing import FrameEncoder, StreamDecoder, encode_frame
from tests.protocol.strategies import any_message, message_of

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("cls", list(m.MESSAGES_BY_ID.values()), ids=lambda c: c.NAME)
@given(data=st.data())
def test_round_trip_every_message_whole_range(cls: type[Message], data: st.DataObject) -> None:
    msg = data.draw(message_of(cls))
    seq = data.draw(st.integers(0, 255))
    frame = encode_frame(msg, seq)
    assert len(frame) == cls.PAYLOAD_SIZE + m.FRAME_OVERHEAD
    dec = StreamDecoder()
    assert dec.feed(frame) == [(seq, msg)]
    assert type(dec.feed(frame)[0][1]) is cls
    assert dec.stats.rejected == 0


@given(msgs=st.lists(any_message, min_size=1, max_size=30), data=st.data())
def test_any_chunking_of_a_stream(msgs: list[Message], data: st.DataObject) -> None:
    enc = FrameEncoder(first_seq=data.draw(st.integers(0, 255)))
    stream = b"".join(enc.encode(x) for x in msgs)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=40)))
    dec = StreamDecoder()
    got: list[Message] = []
    prev = 0
    for c in [*cuts, len(stream)]:
        got += [msg for _, msg in dec.feed(stream[prev:c])]
        prev = c
    assert got == msgs
    assert dec.stats.rejected == 0 and dec.stats.sequence_gaps == 0
    assert dec.stats.garbage_bytes == 0


def test_byte_at_a_time() -> None:
    enc = FrameEncoder()
    msgs = [m.SetMode(mode=m.Mode.TORQUE), m.Ping(token=0xA5A5A5A5),
            m.TorqueSetpoint(telemetry_seq=0xA5, tendon_torque=[0xA5, -0x5B5B, 0, 7])]
    stream = b"".join(enc.encode(x) for x in msgs)
    dec = StreamDecoder()
    got = [msg for b in stream for _, msg in dec.feed(bytes([b]))]
    assert got == msgs


@pytest.mark.parametrize("cls", list(m.MESSAGES_BY_ID.values()), ids=lambda c: c.NAME)
def test_out_of_range_refused_naming_the_field(cls: type[Message]) -> None:
    for idx, (lo, hi) in enumerate(zip(cls.VALUE_MIN, cls.VALUE_MAX, strict=True)):
        label, _ = cls.VALUE_LABELS[idx]
        for bad in (lo - 1, hi + 1):
            values = list(cls.VALUE_MIN)
            values[idx] = bad
            msg = cls.from_values(values)
            with pytest.raises(FieldRangeError, match=re.escape(f"{cls.NAME}.{label} = {bad}")):
                encode_frame(msg, 0)


def test_range_error_carries_field_index_for_nack() -> None:
    msg = m.SetParameters(inner_gain=1, torque_ceiling=100, pretension_floor=10,
                          velocity_limit=100, slew_limit=10, telemetry_rate_hz=2000,
                          watchdog_timeout_ms=100)
    err = msg.out_of_range()
    assert err is not None and err.field == "telemetry_rate_hz" and err.field_index == 5
    assert err.lo == 1 and err.hi == 1000


def test_wrong_array_length_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"TORQUE_SETPOINT.tendon_torque needs 4 values, got 3"):
        m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[1, 2, 3])


def test_unchecked_encode_lets_conformance_send_bad_values() -> None:
    msg = m.SetMode.from_values([9])
    frame = encode_frame(msg, 3, check=False)
    ((_, got),) = StreamDecoder().feed(frame)
    assert got.mode == 9 and got.out_of_range() is not None


def test_named_accessors_and_physical_units() -> None:
    t = m.TorqueSetpoint(telemetry_seq=9, tendon_torque=[500, -1, 1200, 32767])
    assert t.telemetry_seq == 9 and t.tendon_torque == (500, -1, 1200, 32767)
    phys = t.physical()
    assert phys["tendon_torque"] == pytest.approx([0.05, -0.0001, 0.12, 3.2767])
    assert t.to_dict() == {"telemetry_seq": 9, "tendon_torque": [500, -1, 1200, 32767]}
    assert "tendon_torque=[500, -1, 1200, 32767]" in repr(t)


def test_golden_vectors() -> None:
    data = json.loads((ROOT / "protocol" / "vectors" / "golden.json").read_text())
    assert data["schema_hash"] == f"0x{m.SCHEMA_HASH:08X}"
    names = {v["message"] for v in data["vectors"]}
    assert names == {cls.NAME for cls in m.MESSAGES_BY_ID.values()}
    for v in data["vectors"]:
        frame = bytes.fromhex(v["hex"])
        ((seq, msg),) = StreamDecoder().feed(frame)
        assert seq == v["seq"] and msg.NAME == v["message"] and msg.MSG_ID == v["id"]
        assert msg.to_dict() == v["fields"], v["message"]
        cls = m.MESSAGES_BY_ID[v["id"]]
        assert encode_frame(cls(**v["fields"]), v["seq"]) == frame


def test_worked_example_in_the_spec() -> None:
    spec = (ROOT / "protocol" / "PROTOCOL.md").read_text()
    example = spec.split("### One frame worked through", 1)[1]
    hex_line = re.search(r"```\n([0-9a-f ]+)\n```", example)
    assert hex_line is not None
    frame = bytes.fromhex(hex_line.group(1))
    expect = m.TorqueSetpoint(telemetry_seq=42, tendon_torque=[500, -1, 1200, 32767])
    assert encode_frame(expect, 0x11) == frame


def test_equality_is_by_type_and_value() -> None:
    assert m.Heartbeat(telemetry_seq=1) != m.SetMode(mode=1)
    assert m.Heartbeat(telemetry_seq=1) == m.Heartbeat(telemetry_seq=1)
    assert len({m.Heartbeat(telemetry_seq=1), m.SetMode(mode=1)}) == 2
