"""What the generator derives from the catalogue beyond the codecs: the wire types' ranges, the
SET_MODE table, the protocol constants and the physical <-> raw converters."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import generate
from protocol import messages as m
from protocol.catalogue import (
    CATALOGUE_PATH,
    FIELD_TYPES,
    Catalogue,
    CatalogueError,
    load_catalogue,
)

BASE = CATALOGUE_PATH.read_text()
CAT = load_catalogue()


def _load(tmp_path: Path, text: str) -> Catalogue:
    p = tmp_path / "catalogue.toml"
    p.write_text(text)
    return load_catalogue(p)


def test_type_range_is_the_catalogue_field_types_by_struct_code() -> None:
    assert m.TYPE_RANGE == {code: (lo, hi) for code, _, lo, hi in FIELD_TYPES.values()}


@pytest.mark.parametrize("cls", list(m.MESSAGES_BY_ID.values()), ids=lambda c: c.NAME)
def test_wire_ranges_cover_every_value_and_contain_the_catalogue_range(cls: type) -> None:
    ranges = m.WIRE_RANGES[cls.MSG_ID]
    assert len(ranges) == len(cls.VALUE_MIN) == len(cls.STRUCT.unpack(bytes(cls.STRUCT.size)))
    for (lo, hi), vmin, vmax in zip(ranges, cls.VALUE_MIN, cls.VALUE_MAX, strict=True):
        assert lo <= vmin <= vmax <= hi
    # the struct packs exactly the wire range
    cls.STRUCT.pack(*[lo for lo, _ in ranges])
    cls.STRUCT.pack(*[hi for _, hi in ranges])


def test_mode_transitions_are_the_catalogue_table_by_value() -> None:
    assert m.MODE_TRANSITIONS == CAT.transitions_by_value()
    assert list(m.MODE_TRANSITIONS) == sorted(m.Mode)
    assert m.STICKY_MODES == {m.Mode.LOCKOUT}


def test_spec_mode_table_is_generated_from_the_catalogue() -> None:
    text = generate.SPEC_MD.read_text()
    assert generate.generate_mode_table_md(CAT) in text
    # an edited catalogue changes the page's table
    edited = load_catalogue()
    object.__setattr__(edited, "mode_transitions", tuple(
        (cur, ("ESTOP",)) for cur, _ in edited.mode_transitions))
    assert generate.generate_mode_table_md(edited) not in text


@pytest.mark.parametrize(("old", "new", "error"), [
    ('LOCKOUT = ["ESTOP"]\n', "", "one row per mode"),
    ('FAULT = ["IDLE", "ESTOP"]', 'FAULT = ["IDLE", "RUN"]', "list of mode names"),
    ('FAULT = ["IDLE", "ESTOP"]', 'FAULT = ["IDLE", "IDLE"]', "listed twice"),
    ('sticky = ["LOCKOUT"]', 'sticky = ["NAP"]', "modes.sticky"),
    ("[constants.RESET_MAGIC]", "[constants.OVER_TENSION_TRIP]", "defined twice"),
])
def test_a_bad_modes_or_constants_table_is_refused(tmp_path: Path, old: str, new: str,
                                                   error: str) -> None:
    assert old in BASE
    with pytest.raises(CatalogueError, match=error):
        _load(tmp_path, BASE.replace(old, new, 1))


def test_schema_hash_covers_the_mode_table_and_the_reset_magic(tmp_path: Path) -> None:
    base = CAT.schema_hash
    fewer = BASE.replace('FAULT = ["IDLE", "ESTOP"]', 'FAULT = ["ESTOP"]', 1)
    assert _load(tmp_path, fewer).schema_hash != base
    magic = BASE.replace("value = 0x52535421", "value = 0x52535422", 1)
    assert _load(tmp_path, magic).schema_hash != base


def test_reset_magic_is_generated() -> None:
    assert m.RESET_MAGIC == 0x52535421 == CAT.constant("RESET_MAGIC").value
    assert "RESET_MAGIC" in m.__all__


# --- converters -------------------------------------------------------------------------------


def test_every_field_with_a_unit_has_a_converter_pair() -> None:
    for spec in CAT.messages:
        table = m.CONVERTERS.get(spec.name, {})
        assert set(table) == {f.name for f in spec.fields if f.unit}, spec.name
        for f in spec.fields:
            if not f.unit:
                continue
            conv = table[f.name]
            to_raw, from_raw = generate.converter_names(spec, f)
            assert conv.to_raw is getattr(m, to_raw) and conv.from_raw is getattr(m, from_raw)
            assert (conv.unit, conv.scale, conv.min, conv.max) == (f.unit, f.scale, f.min, f.max)


def _raw16(x: float, scale: float) -> int:
    """The daemon's hand-written setpoint conversion the generated ones replace."""
    v = round(x / scale)
    return -32768 if v < -32768 else (32767 if v > 32767 else v)


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(finite)
def test_torque_and_velocity_to_raw_are_bit_identical_to_the_daemons(x: float) -> None:
    s_t = m.TorqueSetpoint.SCALE["tendon_torque"]
    s_v = m.VelocityCommand.SCALE["motor_velocity"]
    assert m.to_raw_torque_setpoint_tendon_torque(x) == _raw16(x, s_t)
    assert m.to_raw_velocity_command_motor_velocity(x) == _raw16(x, s_v)


@given(st.integers(-0x8000, 0x7FFF))
def test_from_raw_is_raw_times_scale_and_round_trips(raw: int) -> None:
    # the board's `x * 1e-3` (mrad/s -> rad/s) and the daemon's `raw * TORQUE_SCALE`
    assert m.from_raw_telemetry_motor_velocity(raw) == raw * 1e-3
    assert m.from_raw_telemetry_tendon_torque(raw) == raw * m.Telemetry.SCALE["tendon_torque"]
    assert m.to_raw_torque_setpoint_tendon_torque(m.from_raw_telemetry_tendon_torque(raw)) == raw


def test_to_raw_saturates_to_the_field_range_and_refuses_nan() -> None:
    assert m.to_raw_set_parameters_torque_ceiling(-1.0) == 0  # catalogue min = 0
    assert m.to_raw_set_parameters_torque_ceiling(99.0) == 0x7FFF
    assert m.to_raw_set_parameters_telemetry_rate_hz(5000.0) == 1000
    assert m.to_raw_set_parameters_telemetry_rate_hz(0.2) == 1
    assert m.to_raw_torque_setpoint_tendon_torque(-1e9) == -0x8000
    with pytest.raises(ValueError):
        m.to_raw_torque_setpoint_tendon_torque(math.nan)
    with pytest.raises(OverflowError):
        m.to_raw_torque_setpoint_tendon_torque(math.inf)


def test_set_parameters_converters_match_the_hand_written_rounding_within_range() -> None:
    """host_daemon.config.BoardConfig.set_parameters rounds x / scale: the same, in range."""
    s = m.SetParameters.SCALE
    for name, x in (("inner_gain", 60.0), ("torque_ceiling", 0.35), ("pretension_floor", 0.02),
                    ("velocity_limit", 8.0), ("slew_limit", 200.0)):
        assert m.CONVERTERS["SET_PARAMETERS"][name].to_raw(x) == round(x / s[name]), name
