"""docs/mqtt.md embeds exactly the schemas the daemon validates with."""

from __future__ import annotations

import json
import re
from pathlib import Path

from host_daemon.commands import COMMAND_KINDS, COMMAND_SCHEMAS, schemas_markdown

DOC = Path(__file__).resolve().parents[2] / "docs" / "mqtt.md"
BLOCK = re.compile(r"<!-- schema:(\w+) -->\s*```json\n(.*?)\n```", re.S)


def test_doc_embeds_every_schema_verbatim() -> None:
    text = DOC.read_text()
    found = {kind: json.loads(body) for kind, body in BLOCK.findall(text)}
    assert list(found) == list(COMMAND_KINDS)
    for kind in COMMAND_KINDS:
        assert found[kind] == COMMAND_SCHEMAS[kind], (
            f"docs/mqtt.md schema for {kind!r} is stale: regenerate the section between the "
            "GENERATED SCHEMAS markers with `python -m host_daemon.commands`"
        )


def test_generated_section_is_current() -> None:
    text = DOC.read_text()
    section = text.split("<!-- BEGIN GENERATED SCHEMAS -->\n", 1)[1]
    section = section.split("<!-- END GENERATED SCHEMAS -->", 1)[0]
    assert section.strip() == schemas_markdown().strip()


def test_doc_lists_every_topic() -> None:
    text = DOC.read_text()
    for topic in (
        "<base>/availability",
        "<base>/state",
        "<base>/event/<name>",
        "<base>/command/<kind>",
        "<base>/command/<kind>/result",
    ):
        assert f"`{topic}`" in text
