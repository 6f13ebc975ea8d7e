"""The schema hash rebuilt from PROTOCOL.md section 6.1's description alone (this file does not
use protocol.catalogue's canonical form): the catalogue's hash, and the page's worked example."""

from __future__ import annotations

import hashlib
import json
import re
import tomllib
from pathlib import Path
from typing import Any

from protocol import messages as m

ROOT = Path(__file__).resolve().parents[2]
SPEC = (ROOT / "protocol" / "PROTOCOL.md").read_text()
TYPE_RANGE = {"u8": (0, 255), "i8": (-128, 127), "u16": (0, 65535), "i16": (-32768, 32767),
              "u32": (0, 2**32 - 1), "i32": (-2**31, 2**31 - 1)}


def scale_text(raw: Any) -> str:
    """The shortest decimal that reads back as the same double, ".0" on an integer."""
    return repr(float(raw))


def canonical_text(cat: dict[str, Any]) -> str:
    """Section 6.1, step by step."""
    enum_values = {name: [v["value"] for k, v in t.items() if k != "doc"]
                   for name, t in cat.get("enums", {}).items()}
    messages = []
    for msg in sorted(cat.get("message", []), key=lambda x: x["id"]):
        fields = []
        for f in msg["fields"]:
            lo, hi = TYPE_RANGE[f["type"]]
            if "enum" in f:
                lo, hi = min(enum_values[f["enum"]]), max(enum_values[f["enum"]])
            fields.append([f["name"], f["type"], f.get("count", 1), f.get("unit", ""),
                           scale_text(f.get("scale", 1.0)), f.get("min", lo), f.get("max", hi)])
        messages.append({"direction": msg["direction"], "fields": fields, "id": msg["id"],
                         "name": msg["name"]})
    enums = []
    for kind, key, section in (("enum", "value", "enums"), ("flags", "bit", "flags")):
        for name, table in cat.get(section, {}).items():
            members = sorted(([k, v[key]] for k, v in table.items() if k != "doc"),
                             key=lambda x: x[1])
            enums.append({"kind": kind, "members": members, "name": name})
    value: dict[str, Any] = {
        "crc": cat["protocol"]["crc"],
        "enums": sorted(enums, key=lambda e: e["name"]),
        "magic": cat["protocol"]["magic"],
        "messages": messages,
        "version_major": cat["protocol"]["version_major"],
    }
    if "limits" in cat or "constants" in cat:
        lim = cat.get("limits", {})
        constants = {**lim.get("constants", {}), **cat.get("constants", {})}
        value["limits"] = {
            "constants": sorted([k, v["value"], v.get("unit", ""), scale_text(v.get("scale", 1.0))]
                                for k, v in constants.items()),
            "parameters": sorted([k, v["default"], v["min"], v["max"]]
                                 for k, v in lim.get("parameters", {}).items()),
        }
    if "modes" in cat:
        modes = cat["modes"]
        value["modes"] = {
            "sticky": sorted(modes.get("sticky", [])),
            "transitions": sorted([k, sorted(v)] for k, v in modes.get("transitions", {}).items()),
        }
    return _dump(value)


def _dump(value: Any) -> str:
    """JSON without whitespace, every object's keys sorted, ASCII only."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def schema_hash(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode("ascii")).digest()[:4], "little")


def test_the_catalogue_hash_from_the_description() -> None:
    cat = tomllib.loads((ROOT / "protocol" / "catalogue.toml").read_text())
    text = canonical_text(cat)
    assert schema_hash(text) == m.SCHEMA_HASH
    stated = re.search(r"version \d+\.\d+, schema hash `0x([0-9A-F]{8})`", SPEC)
    assert stated is not None and int(stated.group(1), 16) == m.SCHEMA_HASH
    assert text.isascii() and " " not in text.replace('" "', "")


def test_the_worked_example() -> None:
    part = SPEC.split("**Worked example.**", 1)[1]
    toml_text = re.search(r"```toml\n(.*?)```", part, re.S)
    json_text = re.search(r"```json\n(.*?)\n```", part, re.S)
    stated = re.search(r"schema hash `0x([0-9A-F]{8})`", part)
    length = re.search(r"canonical text \((\d+) bytes\)", part)
    digest = re.search(r"SHA-256 begins `([0-9a-f ]+)`", part)
    assert toml_text and json_text and stated and length and digest
    text = canonical_text(tomllib.loads(toml_text.group(1)))
    assert text == json_text.group(1)
    assert len(text) == int(length.group(1))
    assert hashlib.sha256(text.encode()).digest()[:4] == bytes.fromhex(digest.group(1))
    assert schema_hash(text) == int(stated.group(1), 16)


def test_a_wire_change_changes_the_hash() -> None:
    cat = tomllib.loads((ROOT / "protocol" / "catalogue.toml").read_text())
    before = schema_hash(canonical_text(cat))
    cat["message"][0]["fields"][0]["type"] = "u16"
    assert schema_hash(canonical_text(cat)) != before
