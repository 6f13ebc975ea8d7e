"""Generates the codecs, the spec's tables and the golden vectors from the catalogue.

    python -m protocol.generate          # rewrite protocol/messages.py, the tables of
                                         # protocol/PROTOCOL.md, protocol/vectors/golden.json
                                         # and the C codec protocol/c/ (protocol.generate_c)
    python -m protocol.generate --check  # exit 1 if any of them is stale (CI and a test run it)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from protocol.catalogue import (
    FIELD_TYPES,
    Catalogue,
    EnumSpec,
    FieldSpec,
    MessageSpec,
    load_catalogue,
)
from protocol.generate_c import c_outputs

HERE = Path(__file__).parent
MESSAGES_PY = HERE / "messages.py"
SPEC_MD = HERE / "PROTOCOL.md"
VECTORS_JSON = HERE / "vectors" / "golden.json"
TABLES_BEGIN = "<!-- BEGIN GENERATED TABLES (python -m protocol.generate) -->"
TABLES_END = "<!-- END GENERATED TABLES -->"
MODE_TABLE_BEGIN = "<!-- BEGIN GENERATED MODE TABLE (python -m protocol.generate) -->"
MODE_TABLE_END = "<!-- END GENERATED MODE TABLE -->"


def class_name(msg_name: str) -> str:
    return "".join(part.capitalize() for part in msg_name.split("_"))


def enum_class_name(e: EnumSpec) -> str:
    base = "".join(part.capitalize() for part in e.name.split("_"))
    return base + ("Flag" if e.kind == "flags" else "")


# ------------------------------------------------------------------------------------------------
# messages.py
# ------------------------------------------------------------------------------------------------

def _gen_message(m: MessageSpec) -> list[str]:
    cls = class_name(m.name)
    lines = [f"class {cls}(Message):", f'    """{m.doc} (id 0x{m.id:02X})."""', ""]
    lines += [
        "    __slots__ = ()",
        f"    MSG_ID: ClassVar[int] = 0x{m.id:02X}",
        f'    NAME: ClassVar[str] = "{m.name}"',
        f"    DIRECTION: ClassVar[Direction] = Direction.{m.direction.name}",
        f"    PAYLOAD_SIZE: ClassVar[int] = {m.payload_size}",
        f'    STRUCT: ClassVar[struct.Struct] = struct.Struct("{m.struct_format}")',
        f'    FRAME_STRUCT: ClassVar[struct.Struct] = struct.Struct("<BBBB{m.struct_format[1:]}")',
        "    FIELD_NAMES: ClassVar[tuple[str, ...]] = ("
        + "".join(f'"{f.name}", ' for f in m.fields) + ")",
        "    FIELD_COUNTS: ClassVar[tuple[int, ...]] = ("
        + "".join(f"{f.count}, " for f in m.fields) + ")",
        "    SCALE: ClassVar[dict[str, float]] = {"
        + ", ".join(f'"{f.name}": {f.scale!r}' for f in m.fields) + "}",
        "    UNIT: ClassVar[dict[str, str]] = {"
        + ", ".join(f'"{f.name}": "{f.unit}"' for f in m.fields) + "}",
    ]
    mins: list[str] = []
    maxs: list[str] = []
    labels: list[str] = []
    narrow: list[str] = []
    for fi, f in enumerate(m.fields):
        _, _, tmin, tmax = FIELD_TYPES[f.type]
        for k in range(f.count):
            if (f.min, f.max) != (tmin, tmax):
                narrow.append(f"({len(mins)}, {f.min}, {f.max})")
            mins.append(str(f.min))
            maxs.append(str(f.max))
            label = f.name if f.count == 1 else f"{f.name}[{k}]"
            labels.append(f'("{label}", {fi})')
    lines += [
        "    VALUE_MIN: ClassVar[tuple[int, ...]] = (" + ", ".join(mins) + ",)",
        "    VALUE_MAX: ClassVar[tuple[int, ...]] = (" + ", ".join(maxs) + ",)",
        "    VALUE_LABELS: ClassVar[tuple[tuple[str, int], ...]] = ("
        + ", ".join(labels) + ",)",
        "    NARROW_RANGES: ClassVar[tuple[tuple[int, int, int], ...]] = ("
        + "".join(f"{x}, " for x in narrow) + ")",
        "",
    ]
    params = ", ".join(
        f"{f.name}: {'int' if f.count == 1 else 'Sequence[int]'}" for f in m.fields
    )
    lines.append(f"    def __new__(cls, {params}) -> {cls}:")
    parts = []
    for f in m.fields:
        if f.count == 1:
            parts.append(f.name)
        else:
            lines.append(f"        if len({f.name}) != {f.count}:")
            lines.append(
                f'            raise ValueError(f"{m.name}.{f.name} needs {f.count} values, '
                f'got {{len({f.name})}}")'
            )
            parts.append(f"*{f.name}")
    lines.append(f"        return tuple.__new__(cls, ({', '.join(parts)},))")
    lines.append("")
    i = 0
    for f in m.fields:
        lines.append("    @property")
        if f.count == 1:
            lines.append(f"    def {f.name}(self) -> int:")
            lines.append(f'        """{f.doc}"""')
            lines.append(f"        return self[{i}]")
        else:
            lines.append(f"    def {f.name}(self) -> tuple[int, ...]:")
            lines.append(f'        """{f.doc}"""')
            lines.append(f"        return self[{i}:{i + f.count}]")
        lines.append("")
        i += f.count
    return lines


def _const_literal(value: int) -> str:
    """Hex for a magic word, decimal for a quantity."""
    return f"0x{value:08X}" if value > 0xFFFF else str(value)


def converter_names(m: MessageSpec, f: FieldSpec) -> tuple[str, str]:
    """The generated physical -> raw and raw -> physical functions of a field with a unit."""
    base = f"{m.name.lower()}_{f.name}"
    return f"to_raw_{base}", f"from_raw_{base}"


def _gen_converters(cat: Catalogue) -> tuple[list[str], list[str]]:
    """Per field with a unit: `to_raw_<message>_<field>(x)` (physical -> raw: x / scale,
    rounded half to even, saturated to the field's range) and `from_raw_<message>_<field>(raw)`
    (raw * scale), with the constants inlined, and the CONVERTERS table of them."""
    lines = [
        "class FieldConverter(NamedTuple):",
        '    """Physical <-> raw of one field: physical = raw * scale (in unit); to_raw rounds'
        " (half to even) and saturates to [min, max]; NaN raises ValueError, an infinity"
        ' OverflowError."""',
        "",
        "    to_raw: Callable[[float], int]",
        "    from_raw: Callable[[int], float]",
        "    unit: str",
        "    scale: float",
        "    min: int",
        "    max: int",
        "",
        "",
    ]
    table = ["CONVERTERS: dict[str, dict[str, FieldConverter]] = {"]
    names: list[str] = ["FieldConverter", "CONVERTERS"]
    for m in cat.messages:
        fields = [f for f in m.fields if f.unit]
        if not fields:
            continue
        table.append(f'    "{m.name}": {{')
        for f in fields:
            to_raw, from_raw = converter_names(m, f)
            names += [to_raw, from_raw]
            lo, hi = f.min, f.max
            lines += [
                f"def {to_raw}(x: float) -> int:",
                f'    """{m.name}.{f.name}: {f.unit} -> raw (1 LSB = {f.scale!r} {f.unit}), '
                f'saturated to [{lo}, {hi}]."""',
                f"    v = round(x / {f.scale!r})",
                f"    return {lo} if v < {lo} else ({hi} if v > {hi} else v)",
                "",
                "",
                f"def {from_raw}(raw: int) -> float:",
                f'    """{m.name}.{f.name}: raw -> {f.unit}."""',
                f"    return raw * {f.scale!r}",
                "",
                "",
            ]
            table.append(f'        "{f.name}": FieldConverter({to_raw}, {from_raw}, '
                         f'"{f.unit}", {f.scale!r}, {lo}, {hi}),')
        table.append("    },")
    table += ["}", '"""Message name -> field -> its converter (every field with a unit)."""', ""]
    return lines + table, names


def _gen_tables(cat: Catalogue) -> tuple[list[str], list[str]]:
    """The wire types' ranges, each message's flattened wire ranges, the SET_MODE table."""
    out = ["TYPE_RANGE: dict[str, tuple[int, int]] = {"]
    for _, (code, _, lo, hi) in FIELD_TYPES.items():
        out.append(f'    "{code}": ({lo}, {hi}),')
    out += ["}", '"""struct code -> (min, max) of the wire type (what a frame can carry)."""', ""]
    out.append("WIRE_RANGES: dict[int, tuple[tuple[int, int], ...]] = {")
    for m in cat.messages:
        ranges = []
        for f in m.fields:
            _, _, lo, hi = FIELD_TYPES[f.type]
            ranges += [f"({lo}, {hi})"] * f.count
        out.append(f"    0x{m.id:02X}: (" + ", ".join(ranges) + ",),")
    out += ["}", '"""Message id -> the wire type\'s (min, max) of every value (arrays flattened), '
            'in payload order; the catalogue ranges are VALUE_MIN / VALUE_MAX."""', ""]
    names = ["TYPE_RANGE", "WIRE_RANGES"]
    if cat.mode_transitions:
        out.append("MODE_TRANSITIONS: dict[int, frozenset[int]] = {")
        for cur, allowed in cat.mode_transitions:
            inner = ", ".join(f"Mode.{a}" for a in allowed)
            out.append(f"    Mode.{cur}: frozenset({{{inner}}}),")
        out += ["}", '"""Current mode -> the modes a SET_MODE may request (ACK); any other: NACK '
                'INVALID_TRANSITION."""', ""]
        inner = ", ".join(f"Mode.{x}" for x in cat.sticky_modes)
        out += [f"STICKY_MODES: frozenset[int] = frozenset({{{inner}}})",
                '"""Modes an accepted SET_MODE does not leave."""', ""]
        names += ["MODE_TRANSITIONS", "STICKY_MODES"]
    return out, names


def generate_messages_py(cat: Catalogue) -> str:
    out = [
        f'"""Codecs of the {cat.name} protocol v{cat.version_major}.{cat.version_minor}.',
        "",
        "GENERATED by `python -m protocol.generate` from protocol/catalogue.toml: do not edit.",
        '"""',
        "",
        "from __future__ import annotations",
        "",
        "import struct",
        "from collections.abc import Callable, Sequence",
        "from enum import IntEnum, IntFlag",
        "from typing import ClassVar, NamedTuple",
        "",
        "from protocol.base import Message",
        "from protocol.catalogue import Direction",
        "",
        f"PROTOCOL_NAME = \"{cat.name}\"",
        f"PROTOCOL_VERSION_MAJOR = {cat.version_major}",
        f"PROTOCOL_VERSION_MINOR = {cat.version_minor}",
        f"SCHEMA_HASH = 0x{cat.schema_hash:08X}",
        f"MAGIC = 0x{cat.magic:02X}",
        f"MAX_PAYLOAD_SIZE = {cat.max_payload_size}",
        f'CRC_NAME = "{cat.crc_name}"',
        f"CRC_CHECK = 0x{cat.crc_check:04X}",
        "HEADER_SIZE = 4",
        "CRC_SIZE = 2",
        "FRAME_OVERHEAD = HEADER_SIZE + CRC_SIZE",
        "",
        "",
    ]
    for e in cat.enums:
        base = "IntFlag" if e.kind == "flags" else "IntEnum"
        out.append(f"class {enum_class_name(e)}({base}):")
        out.append(f'    """{e.doc}"""')
        out.append("")
        for mem in e.members:
            value = f"1 << {mem.value}" if e.kind == "flags" else str(mem.value)
            out.append(f"    {mem.name} = {value}")
            out.append(f'    """{mem.doc}"""')
        out += ["", ""]
    for m in cat.messages:
        out += _gen_message(m)
        out.append("")
    out.append("MESSAGES_BY_ID: dict[int, type[Message]] = {")
    for m in cat.messages:
        out.append(f"    0x{m.id:02X}: {class_name(m.name)},")
    out.append("}")
    out.append('"""Every message class by its id."""')
    out.append("")
    out.append("PARAMETER_DEFAULTS: dict[str, int] = {")
    for p in cat.parameter_limits:
        out.append(f'    "{p.name}": {p.default},')
    out.append("}")
    out.append('"""SET_PARAMETERS / PARAMETERS field -> the board\'s value after boot (raw)."""')
    out.append("")
    out.append("PARAMETER_LIMITS: dict[str, tuple[int, int]] = {")
    for p in cat.parameter_limits:
        out.append(f'    "{p.name}": ({p.min}, {p.max}),')
    out.append("}")
    out.append('"""SET_PARAMETERS field -> (min, max) of this board design (raw); the board NACKs '
               'OUT_OF_RANGE beyond them."""')
    out.append("")
    for k in cat.constants:
        out.append(f"{k.name} = {_const_literal(k.value)}")
        out.append(f'"""{k.doc}"""')
    out.append("")
    tables, table_names = _gen_tables(cat)
    out += tables
    out.append("")
    converters, converter_names_ = _gen_converters(cat)
    out += converters
    out.append("__all__ = [")
    names = ["MESSAGES_BY_ID", "SCHEMA_HASH", "MAGIC", "MAX_PAYLOAD_SIZE", "CRC_NAME",
             "CRC_CHECK", "HEADER_SIZE", "CRC_SIZE", "FRAME_OVERHEAD", "PROTOCOL_NAME",
             "PROTOCOL_VERSION_MAJOR", "PROTOCOL_VERSION_MINOR", "PARAMETER_DEFAULTS",
             "PARAMETER_LIMITS"]
    names += [k.name for k in cat.constants] + table_names + converter_names_
    names += [enum_class_name(e) for e in cat.enums] + [class_name(m.name) for m in cat.messages]
    out += [f'    "{n}",' for n in sorted(names)]
    out.append("]")
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------------------------
# PROTOCOL.md tables
# ------------------------------------------------------------------------------------------------

def _fmt_num(x: float) -> str:
    return f"{x:.10g}"


def generate_tables_md(cat: Catalogue) -> str:
    lines = [
        TABLES_BEGIN,
        "",
        f"Catalogue `{cat.name}` version {cat.version_major}.{cat.version_minor}, "
        f"schema hash `0x{cat.schema_hash:08X}`, magic `0x{cat.magic:02X}`, "
        f"largest payload {cat.max_payload_size} bytes, CRC `{cat.crc_name}` "
        f"(check `0x{cat.crc_check:04X}`).",
        "",
        "### Message overview",
        "",
        "| id | name | direction | payload bytes | frame bytes |",
        "| --- | --- | --- | ---: | ---: |",
    ]
    for m in cat.messages:
        arrow = "board → host" if m.direction.value == "board_to_host" else "host → board"
        lines.append(f"| `0x{m.id:02X}` | [{m.name}](#{m.name.lower()}) | {arrow} | "
                     f"{m.payload_size} | {m.payload_size + 6} |")
    lines.append("")
    for m in cat.messages:
        lines += [f"### {m.name}", "", f"Id `0x{m.id:02X}`, {m.direction.value.replace('_', ' ')}, "
                  f"payload {m.payload_size} bytes. {m.doc}", "",
                  "| offset | field | type | unit | scale (1 LSB) | raw range | physical range "
                  "| meaning |",
                  "| ---: | --- | --- | --- | --- | --- | --- | --- |"]
        offset = 0
        for f in m.fields:
            t = f.type if f.count == 1 else f"{f.type}[{f.count}]"
            unit = f.unit or "-"
            scale = _fmt_num(f.scale) if f.unit else "-"
            rng = f"{f.min} … {f.max}"
            phys = (f"{_fmt_num(f.min * f.scale)} … {_fmt_num(f.max * f.scale)} {f.unit}"
                    if f.unit else "-")
            meaning = f.doc
            if f.enum:
                meaning += f" Values: [{f.enum}](#enum-{f.enum.replace('_', '-')})."
            if f.flags:
                meaning += f" Bits: [{f.flags}](#flags-{f.flags.replace('_', '-')})."
            lines.append(f"| {offset} | `{f.name}` | {t} | {unit} | {scale} | {rng} | {phys} | "
                         f"{meaning} |")
            offset += f.size
        lines.append("")
    if cat.parameter_limits:
        lines += ["### Hardware limits and defaults", "",
                  "The parameters' bounds of this board design and their values after boot. "
                  "`SET_PARAMETERS` outside them is answered `NACK OUT_OF_RANGE` with the "
                  "field's index, even where the wire range allows the value.", "",
                  "| field | default | min | max | physical default | physical range | why |",
                  "| --- | ---: | ---: | ---: | --- | --- | --- |"]
        sp = cat.message("SET_PARAMETERS")
        for p in cat.parameter_limits:
            f = next(x for x in sp.fields if x.name == p.name)
            unit = f" {f.unit}" if f.unit else ""
            lines.append(
                f"| `{p.name}` | {p.default} | {p.min} | {p.max} | "
                f"{_fmt_num(p.default * f.scale)}{unit} | {_fmt_num(p.min * f.scale)} … "
                f"{_fmt_num(p.max * f.scale)}{unit} | {p.doc} |")
        lines.append("")
    if cat.constants:
        lines += ["### Board constants", "",
                  "| name | raw value | physical | meaning |", "| --- | ---: | --- | --- |"]
        for k in cat.constants:
            phys = f"{_fmt_num(k.value * k.scale)} {k.unit}" if k.unit else "-"
            lines.append(f"| `{k.name}` | {_const_literal(k.value)} | {phys} | {k.doc} |")
        lines.append("")
    for e in cat.enums:
        lines += [f"### {e.kind} {e.name}", "", e.doc, "",
                  f"| {'value' if e.kind == 'enum' else 'bit'} | name | meaning |",
                  "| ---: | --- | --- |"]
        for mem in e.members:
            lines.append(f"| {mem.value} | `{mem.name}` | {mem.doc} |")
        lines.append("")
    lines.append(TABLES_END)
    return "\n".join(lines)


def generate_mode_table_md(cat: Catalogue) -> str:
    """The SET_MODE table of section 5.1: "yes" where a request is answered ACK."""
    names = [x.name for x in cat.enum("mode").members]
    rows = dict(cat.mode_transitions)
    lines = [MODE_TABLE_BEGIN, "",
             "| from \\ to | " + " | ".join(f"`{n}`" for n in names) + " |",
             "| --- |" + " :---: |" * len(names)]
    for cur in names:
        lines.append(f"| `{cur}` | " + " | ".join(
            "yes" if n in rows.get(cur, ()) else "no" for n in names) + " |")
    lines += ["", MODE_TABLE_END]
    return "\n".join(lines)


def splice_tables(spec_text: str, tables: str, begin: str = TABLES_BEGIN,
                  end: str = TABLES_END) -> str:
    if begin not in spec_text or end not in spec_text:
        raise SystemExit(f"{SPEC_MD} lacks the generated-table markers {begin!r}")
    head, rest = spec_text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return head + tables + tail


def generate_spec_md(cat: Catalogue, spec_text: str) -> str:
    """PROTOCOL.md with its generated parts replaced: the tables and the SET_MODE table."""
    text = splice_tables(spec_text, generate_tables_md(cat))
    if cat.mode_transitions:
        text = splice_tables(text, generate_mode_table_md(cat), MODE_TABLE_BEGIN,
                             MODE_TABLE_END)
    return text


# ------------------------------------------------------------------------------------------------
# golden vectors
# ------------------------------------------------------------------------------------------------

def _vector_values(m: MessageSpec, pattern: str) -> dict[str, Any]:
    """Deterministic field values: all minimum, all maximum, or a mixed mid-range pattern."""
    out: dict[str, Any] = {}
    k = 0
    for f in m.fields:
        vals = []
        for _ in range(f.count):
            if pattern == "min":
                v = f.min
            elif pattern == "max":
                v = f.max
            else:  # "mixed": distinct, non-trivial, alternating sign where signed
                span = f.max - f.min
                v = f.min + (span * (37 + 23 * k) // 101) % (span + 1)
                k += 1
            vals.append(v)
        out[f.name] = vals[0] if f.count == 1 else vals
    return out


def generate_vectors(cat: Catalogue) -> dict[str, Any]:
    # Imported here: the codecs must exist (and be current) to build the vectors.
    from protocol import framing, messages

    vectors = []
    for m in cat.messages:
        cls = messages.MESSAGES_BY_ID[m.id]
        for n, pattern in enumerate(("mixed", "min", "max")):
            fields = _vector_values(m, pattern)
            msg = cls(**fields)
            seq = (m.id * 7 + n * 85) & 0xFF
            frame = framing.encode_frame(msg, seq)
            vectors.append({
                "message": m.name, "id": m.id, "case": pattern, "seq": seq,
                "fields": fields, "hex": frame.hex(),
            })
    return {
        "protocol": cat.name,
        "version": f"{cat.version_major}.{cat.version_minor}",
        "schema_hash": f"0x{cat.schema_hash:08X}",
        "crc": {"name": cat.crc_name, "check_input": "123456789",
                "check": f"0x{cat.crc_check:04X}"},
        "note": "Each hex string is one whole frame: magic, length, seq, id, payload, CRC "
                "(little-endian). Decode every frame and compare the fields; encode the fields "
                "with the seq and compare the bytes.",
        "vectors": vectors,
    }


# ------------------------------------------------------------------------------------------------

def outputs(cat: Catalogue, *, with_vectors: bool = True) -> dict[Path, str]:
    files = {
        MESSAGES_PY: generate_messages_py(cat),
        SPEC_MD: generate_spec_md(cat, SPEC_MD.read_text()),
    }
    if with_vectors:
        files[VECTORS_JSON] = json.dumps(generate_vectors(cat), indent=1) + "\n"
    files.update(c_outputs(cat))
    return files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--check", action="store_true", help="fail if a generated file is stale")
    args = ap.parse_args(argv)
    cat = load_catalogue()
    if args.check:
        stale = [p for p, text in outputs(cat).items()
                 if not p.exists() or p.read_text() != text]
        for p in stale:
            print(f"stale: {p.relative_to(HERE.parent)} (run: python -m protocol.generate)")
        return 1 if stale else 0
    # messages.py first: the vectors are encoded with the freshly generated codecs.
    MESSAGES_PY.write_text(generate_messages_py(cat))
    for path, text in outputs(cat).items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(f"wrote {path.relative_to(HERE.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

