"""The catalogue is consistent and the generated files are current."""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol import generate
from protocol import messages as m
from protocol.catalogue import CATALOGUE_PATH, CatalogueError, load_catalogue


def test_generated_files_are_current() -> None:
    assert generate.main(["--check"]) == 0, "run: python -m protocol.generate"


def test_generated_module_matches_catalogue() -> None:
    cat = load_catalogue()
    assert m.SCHEMA_HASH == cat.schema_hash
    assert (m.PROTOCOL_VERSION_MAJOR, m.PROTOCOL_VERSION_MINOR) == (
        cat.version_major, cat.version_minor)
    for spec in cat.messages:
        cls = m.MESSAGES_BY_ID[spec.id]
        assert cls.NAME == spec.name and cls.PAYLOAD_SIZE == spec.payload_size
        assert cls.STRUCT.format == spec.struct_format
        assert cls.FIELD_NAMES == tuple(f.name for f in spec.fields)
    assert len(m.MESSAGES_BY_ID) == len(cat.messages)


def test_spec_tables_list_every_message_and_field() -> None:
    text = (Path(generate.SPEC_MD)).read_text()
    for spec in load_catalogue().messages:
        assert f"### {spec.name}" in text
        for f in spec.fields:
            assert f"`{f.name}`" in text


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "cat.toml"
    p.write_text(text)
    return p


BASE = CATALOGUE_PATH.read_text()


@pytest.mark.parametrize(
    ("change", "error"),
    [
        (('id = 0x02', 'id = 0x01'), "duplicate message ids"),
        (('type = "u32", unit = "us", doc = "Board clock at the sample',
          'type = "u33", unit = "us", doc = "Board clock at the sample'), "unknown type 'u33'"),
        (('min = 5, max = 10000', 'min = 5, max = 70000'), "range"),
        (('flags = "status"', 'flags = "nope"'), "no flags 'nope'"),
    ],
)
def test_inconsistent_catalogue_is_refused(tmp_path: Path, change: tuple[str, str],
                                           error: str) -> None:
    old, new = change
    assert old in BASE
    with pytest.raises(CatalogueError, match=error):
        load_catalogue(_write(tmp_path, BASE.replace(old, new, 1)))


def test_schema_hash_covers_wire_data_not_docs(tmp_path: Path) -> None:
    base = load_catalogue().schema_hash
    doc_only = BASE.replace('doc = "Why."', 'doc = "Why it was refused."')
    assert load_catalogue(_write(tmp_path, doc_only)).schema_hash == base
    scale = BASE.replace("scale = 0.1, min = 1", "scale = 0.2, min = 1")
    assert load_catalogue(_write(tmp_path, scale)).schema_hash != base
    renamed = BASE.replace('name = "token", type = "u32", doc = "Echoed in PONG."',
                           'name = "cookie", type = "u32", doc = "Echoed in PONG."')
    assert load_catalogue(_write(tmp_path, renamed)).schema_hash != base


def test_enum_fields_default_to_their_table_range() -> None:
    cls = m.Telemetry
    i = cls.FIELD_NAMES.index("mode")
    value_index = sum(cls.FIELD_COUNTS[:i])
    assert cls.VALUE_MAX[value_index] == max(m.Mode) == m.Mode.LOCKOUT


def test_hardware_limits_cover_every_parameter_and_lie_inside_the_wire_range() -> None:
    cat = load_catalogue()
    sp = cat.message("SET_PARAMETERS")
    assert [p.name for p in cat.parameter_limits] == [f.name for f in sp.fields]
    for p, f in zip(cat.parameter_limits, sp.fields, strict=True):
        assert f.min <= p.min <= p.default <= p.max <= f.max, p.name
        assert m.PARAMETER_LIMITS[p.name] == (p.min, p.max)
        assert m.PARAMETER_DEFAULTS[p.name] == p.default
    assert m.OVER_TENSION_TRIP == cat.constant("OVER_TENSION_TRIP").value
    # the trip is the largest ceiling plus the margin: a board at its limits never trips early
    assert m.OVER_TENSION_TRIP == m.PARAMETER_LIMITS["torque_ceiling"][1] + m.OVER_TENSION_MARGIN


def test_a_limit_outside_the_wire_range_is_refused(tmp_path: Path) -> None:
    text = CATALOGUE_PATH.read_text().replace(
        "[limits.parameters.watchdog_timeout_ms]\ndefault = 100\nmin = 10\nmax = 500",
        "[limits.parameters.watchdog_timeout_ms]\ndefault = 100\nmin = 10\nmax = 20000")
    bad = tmp_path / "catalogue.toml"
    bad.write_text(text)
    with pytest.raises(CatalogueError, match="watchdog_timeout_ms"):
        load_catalogue(bad)
