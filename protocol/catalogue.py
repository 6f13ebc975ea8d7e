"""The message catalogue: loads `catalogue.toml`, the single source of truth of the wire format.

Nothing here encodes bytes: the codecs in `messages.py` are generated from these specs by
`protocol.generate`, and a test checks that they, the spec tables and the golden vectors match.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

CATALOGUE_PATH = Path(__file__).with_name("catalogue.toml")

#: struct codes and integer ranges of the catalogue's field types (little-endian on the wire).
FIELD_TYPES: dict[str, tuple[str, int, int, int]] = {
    # name: (struct code, size in bytes, min, max)
    "u8": ("B", 1, 0, 0xFF),
    "i8": ("b", 1, -0x80, 0x7F),
    "u16": ("H", 2, 0, 0xFFFF),
    "i16": ("h", 2, -0x8000, 0x7FFF),
    "u32": ("I", 4, 0, 0xFFFF_FFFF),
    "i32": ("i", 4, -0x8000_0000, 0x7FFF_FFFF),
}


class CatalogueError(ValueError):
    """The catalogue file is inconsistent (duplicate id, unknown type, bad range...)."""


class Direction(Enum):
    """Who sends a message."""

    BOARD_TO_HOST = "board_to_host"
    HOST_TO_BOARD = "host_to_board"


@dataclass(frozen=True)
class FieldSpec:
    """One payload field: `count` values of `type`; physical = raw * scale, in `unit`."""

    name: str
    type: str
    count: int
    unit: str
    scale: float
    min: int
    max: int
    doc: str
    enum: str | None = None
    flags: str | None = None

    @property
    def struct_code(self) -> str:
        return FIELD_TYPES[self.type][0]

    @property
    def size(self) -> int:
        return FIELD_TYPES[self.type][1] * self.count


@dataclass(frozen=True)
class MessageSpec:
    """One message of the catalogue."""

    name: str
    id: int
    direction: Direction
    doc: str
    fields: tuple[FieldSpec, ...]

    @property
    def struct_format(self) -> str:
        return "<" + "".join(
            (f"{f.count}{f.struct_code}" if f.count > 1 else f.struct_code) for f in self.fields
        )

    @property
    def payload_size(self) -> int:
        return sum(f.size for f in self.fields)

    @property
    def value_count(self) -> int:
        """Number of scalar values in the payload (arrays flattened)."""
        return sum(f.count for f in self.fields)


@dataclass(frozen=True)
class EnumMember:
    name: str
    value: int
    doc: str


@dataclass(frozen=True)
class EnumSpec:
    """A named table of values (`kind` = "enum") or of bit positions (`kind` = "flags")."""

    name: str
    kind: str
    doc: str
    members: tuple[EnumMember, ...]


@dataclass(frozen=True)
class ParameterLimit:
    """The hardware bounds and the boot default of one SET_PARAMETERS field (raw units)."""

    name: str
    default: int
    min: int
    max: int
    doc: str


@dataclass(frozen=True)
class Constant:
    """A named constant of the board design (raw units), e.g. the over-tension trip."""

    name: str
    value: int
    unit: str
    scale: float
    doc: str


@dataclass(frozen=True)
class Catalogue:
    """The whole catalogue, validated."""

    name: str
    version_major: int
    version_minor: int
    magic: int
    max_payload_size: int
    crc_name: str
    crc_check: int
    messages: tuple[MessageSpec, ...]
    enums: tuple[EnumSpec, ...]
    schema_hash: int
    parameter_limits: tuple[ParameterLimit, ...] = ()
    constants: tuple[Constant, ...] = ()
    #: the SET_MODE table: (current mode, the modes a SET_MODE may request), by mode name, in
    #: the mode enum's order (`[modes.transitions]`)
    mode_transitions: tuple[tuple[str, tuple[str, ...]], ...] = ()
    #: modes an accepted SET_MODE does not leave (`[modes] sticky`)
    sticky_modes: tuple[str, ...] = ()

    def transitions_by_value(self) -> dict[int, frozenset[int]]:
        """The SET_MODE table by mode value: current -> the requests answered ACK."""
        values = {x.name: x.value for x in self.enum("mode").members}
        return {values[cur]: frozenset(values[r] for r in allowed)
                for cur, allowed in self.mode_transitions}

    def limit(self, name: str) -> ParameterLimit:
        for p in self.parameter_limits:
            if p.name == name:
                return p
        raise KeyError(name)

    def constant(self, name: str) -> Constant:
        for k in self.constants:
            if k.name == name:
                return k
        raise KeyError(name)

    def message(self, name: str) -> MessageSpec:
        for m in self.messages:
            if m.name == name:
                return m
        raise KeyError(name)

    def enum(self, name: str) -> EnumSpec:
        for e in self.enums:
            if e.name == name:
                return e
        raise KeyError(name)


def _field(msg: str, raw: dict[str, Any],
           enum_values: dict[str, list[int]] | None = None) -> FieldSpec:
    where = f"message {msg} field {raw.get('name', '?')}"
    unknown = set(raw) - {"name", "type", "count", "unit", "scale", "min", "max", "doc", "enum",
                          "flags"}
    if unknown:
        raise CatalogueError(f"{where}: unknown keys {sorted(unknown)}")
    ftype = raw.get("type")
    if ftype not in FIELD_TYPES:
        raise CatalogueError(f"{where}: unknown type {ftype!r} (one of {sorted(FIELD_TYPES)})")
    _, _, tmin, tmax = FIELD_TYPES[ftype]
    lo = int(raw.get("min", tmin))
    hi = int(raw.get("max", tmax))
    if enum_values is not None and raw.get("enum") is not None:
        values = enum_values.get(str(raw["enum"]))
        if values is None:
            raise CatalogueError(f"{where}: no enum {raw['enum']!r}")
        # an enum field's default range is its table's values
        lo = int(raw.get("min", min(values)))
        hi = int(raw.get("max", max(values)))
    if not tmin <= lo <= hi <= tmax:
        raise CatalogueError(f"{where}: range [{lo}, {hi}] is not inside {ftype} [{tmin}, {tmax}]")
    count = int(raw.get("count", 1))
    if count < 1:
        raise CatalogueError(f"{where}: count must be >= 1")
    if "doc" not in raw:
        raise CatalogueError(f"{where}: every field needs a doc")
    return FieldSpec(
        name=str(raw["name"]), type=ftype, count=count, unit=str(raw.get("unit", "")),
        scale=float(raw.get("scale", 1.0)), min=lo, max=hi, doc=str(raw["doc"]),
        enum=raw.get("enum"), flags=raw.get("flags"),
    )


def _enum_table(kind: str, name: str, raw: dict[str, Any]) -> EnumSpec:
    key = "value" if kind == "enum" else "bit"
    members = []
    for mname, mraw in raw.items():
        if mname == "doc":
            continue
        members.append(EnumMember(mname, int(mraw[key]), str(mraw.get("doc", ""))))
    values = [m.value for m in members]
    if len(set(values)) != len(values):
        raise CatalogueError(f"{kind} {name}: duplicate {key}s")
    if kind == "flags" and any(not 0 <= v < 32 for v in values):
        raise CatalogueError(f"flags {name}: bits must be 0..31")
    return EnumSpec(name, kind, str(raw.get("doc", "")), tuple(members))


def schema_hash_of(canonical: dict[str, Any]) -> int:
    """First 4 bytes (little-endian) of SHA-256 over the canonical JSON of the wire data."""
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"))
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def canonical_form(messages: tuple[MessageSpec, ...], enums: tuple[EnumSpec, ...],
                   version_major: int, magic: int, crc_name: str,
                   parameter_limits: tuple[ParameterLimit, ...] = (),
                   constants: tuple[Constant, ...] = (),
                   mode_transitions: tuple[tuple[str, tuple[str, ...]], ...] = (),
                   sticky_modes: tuple[str, ...] = ()) -> dict[str, Any]:
    """What the schema hash covers: everything that changes bytes or their meaning, the
    board design's limits and defaults (both ends judge parameters by them) and the SET_MODE
    table (both ends judge a mode request by it); not the docs."""
    out: dict[str, Any] = {
        "version_major": version_major,
        "magic": magic,
        "crc": crc_name,
        "messages": [
            {
                "name": m.name, "id": m.id, "direction": m.direction.value,
                "fields": [[f.name, f.type, f.count, f.unit, repr(f.scale), f.min, f.max]
                           for f in m.fields],
            }
            for m in sorted(messages, key=lambda m: m.id)
        ],
        "enums": [
            {"name": e.name, "kind": e.kind,
             "members": [[x.name, x.value] for x in sorted(e.members, key=lambda x: x.value)]}
            for e in sorted(enums, key=lambda e: e.name)
        ],
    }
    if parameter_limits or constants:
        out["limits"] = {
            "parameters": [[p.name, p.default, p.min, p.max]
                           for p in sorted(parameter_limits, key=lambda p: p.name)],
            "constants": [[k.name, k.value, k.unit, repr(k.scale)]
                          for k in sorted(constants, key=lambda k: k.name)],
        }
    if mode_transitions:
        out["modes"] = {
            "transitions": [[cur, sorted(allowed)] for cur, allowed in sorted(mode_transitions)],
            "sticky": sorted(sticky_modes),
        }
    return out


def _limits(raw: dict[str, Any], messages: tuple[MessageSpec, ...]
            ) -> tuple[tuple[ParameterLimit, ...], tuple[Constant, ...]]:
    """The `[limits]` tables, checked against SET_PARAMETERS' wire ranges."""
    try:
        set_params = next(m for m in messages if m.name == "SET_PARAMETERS")
    except StopIteration:
        return (), ()
    fields = {f.name: f for f in set_params.fields}
    params_raw = raw.get("parameters", {})
    missing = set(fields) - set(params_raw)
    if params_raw and missing:
        raise CatalogueError(f"limits.parameters: no entry for {sorted(missing)}")
    params = []
    for name, p in params_raw.items():
        f = fields.get(name)
        if f is None:
            raise CatalogueError(f"limits.parameters.{name}: SET_PARAMETERS has no such field")
        unknown = set(p) - {"default", "min", "max", "doc"}
        if unknown:
            raise CatalogueError(f"limits.parameters.{name}: unknown keys {sorted(unknown)}")
        lim = ParameterLimit(name, int(p["default"]), int(p["min"]), int(p["max"]),
                             str(p.get("doc", "")))
        if not f.min <= lim.min <= lim.default <= lim.max <= f.max:
            raise CatalogueError(
                f"limits.parameters.{name}: need wire min {f.min} <= min {lim.min} <= default "
                f"{lim.default} <= max {lim.max} <= wire max {f.max}")
        params.append(lim)
    order = list(fields)
    params.sort(key=lambda p: order.index(p.name))
    return tuple(params), _constants("limits.constants", raw.get("constants", {}))


def _constants(where: str, raw: dict[str, Any]) -> tuple[Constant, ...]:
    """A table of named integer constants (`[limits.constants]`, `[constants]`)."""
    consts = []
    for name, k in raw.items():
        unknown = set(k) - {"value", "unit", "scale", "doc"}
        if unknown:
            raise CatalogueError(f"{where}.{name}: unknown keys {sorted(unknown)}")
        if not name.isidentifier() or not name.isupper():
            raise CatalogueError(f"{where}.{name}: names are UPPER_CASE identifiers")
        consts.append(Constant(name, int(k["value"]), str(k.get("unit", "")),
                               float(k.get("scale", 1.0)), str(k.get("doc", ""))))
    return tuple(consts)


def _modes(raw: dict[str, Any], enums: tuple[EnumSpec, ...]
           ) -> tuple[tuple[tuple[str, tuple[str, ...]], ...], tuple[str, ...]]:
    """The `[modes]` table: the SET_MODE transitions (a row for every mode of the `mode`
    enum, naming its modes) and the sticky modes."""
    if not raw:
        return (), ()
    unknown = set(raw) - {"transitions", "sticky", "doc"}
    if unknown:
        raise CatalogueError(f"modes: unknown keys {sorted(unknown)}")
    try:
        names = [x.name for x in next(e for e in enums if e.name == "mode").members]
    except StopIteration:
        raise CatalogueError("modes: the catalogue has no mode enum") from None
    rows = raw.get("transitions", {})
    if set(rows) != set(names):
        raise CatalogueError(f"modes.transitions: need one row per mode, missing "
                             f"{sorted(set(names) - set(rows))}, unknown "
                             f"{sorted(set(rows) - set(names))}")
    table = []
    for cur in names:
        allowed = rows[cur]
        if not isinstance(allowed, list) or any(x not in names for x in allowed):
            raise CatalogueError(f"modes.transitions.{cur}: a list of mode names "
                                 f"(one of {names})")
        if len(set(allowed)) != len(allowed):
            raise CatalogueError(f"modes.transitions.{cur}: a mode is listed twice")
        table.append((cur, tuple(sorted(allowed, key=names.index))))
    sticky = raw.get("sticky", [])
    if not isinstance(sticky, list) or any(x not in names for x in sticky):
        raise CatalogueError(f"modes.sticky: a list of mode names (one of {names})")
    return tuple(table), tuple(sorted(sticky, key=names.index))


def load_catalogue(path: Path = CATALOGUE_PATH) -> Catalogue:
    """Read and validate a catalogue file."""
    with path.open("rb") as fh:
        raw = tomllib.load(fh)
    proto = raw["protocol"]
    enums: list[EnumSpec] = []
    for kind, tables in (("enum", raw.get("enums", {})), ("flags", raw.get("flags", {}))):
        for name, table in tables.items():
            enums.append(_enum_table(kind, name, table))
    enum_names = {e.name: e.kind for e in enums}
    messages: list[MessageSpec] = []
    max_payload = int(proto["max_payload_size"])
    for mraw in raw["message"]:
        name = str(mraw["name"])
        enum_values = {e.name: [x.value for x in e.members] for e in enums if e.kind == "enum"}
        fields = tuple(_field(name, f, enum_values) for f in mraw["fields"])
        for f in fields:
            if f.enum is not None and enum_names.get(f.enum) != "enum":
                raise CatalogueError(f"message {name} field {f.name}: no enum {f.enum!r}")
            if f.flags is not None and enum_names.get(f.flags) != "flags":
                raise CatalogueError(f"message {name} field {f.name}: no flags {f.flags!r}")
        if len({f.name for f in fields}) != len(fields):
            raise CatalogueError(f"message {name}: duplicate field names")
        spec = MessageSpec(name, int(mraw["id"]), Direction(mraw["direction"]),
                           str(mraw.get("doc", "")), fields)
        if not 0 <= spec.id <= 0xFF:
            raise CatalogueError(f"message {name}: id must fit a byte")
        if spec.payload_size > max_payload:
            raise CatalogueError(f"message {name}: payload {spec.payload_size} > {max_payload}")
        messages.append(spec)
    ids = [m.id for m in messages]
    if len(set(ids)) != len(ids):
        raise CatalogueError("duplicate message ids")
    if len({m.name for m in messages}) != len(messages):
        raise CatalogueError("duplicate message names")
    msgs = tuple(messages)
    ens = tuple(enums)
    major = int(proto["version_major"])
    magic = int(proto["magic"])
    crc_name = str(proto["crc"])
    limits, constants = _limits(raw.get("limits", {}), msgs)
    constants += _constants("constants", raw.get("constants", {}))
    if len({k.name for k in constants}) != len(constants):
        raise CatalogueError("constants: a name is defined twice")
    transitions, sticky = _modes(raw.get("modes", {}), ens)
    return Catalogue(
        name=str(proto["name"]), version_major=major, version_minor=int(proto["version_minor"]),
        magic=magic, max_payload_size=max_payload, crc_name=crc_name,
        crc_check=int(proto["crc_check"]), messages=msgs, enums=ens,
        schema_hash=schema_hash_of(canonical_form(msgs, ens, major, magic, crc_name,
                                                  limits, constants, transitions, sticky)),
        parameter_limits=limits, constants=constants, mode_transitions=transitions,
        sticky_modes=sticky,
    )
