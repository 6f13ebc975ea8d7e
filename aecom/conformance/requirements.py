"""The numbered requirements of protocol/PROTOCOL.md, read from the page itself, and the
generated requirement -> check (board) / daemon test (host) table of docs/conformance.md.

    python -m aecom.conformance.requirements      # prints the table

A requirement is a list item of the page that starts with its bold ID: ``- **BRD-WDG-2** ...``
(continuation lines indented). One with a MUST needs a check (board), a daemon test (host) or
the page's mark "*Not observable on the wire:* <reason>".
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

#: the spec (a source checkout; an installed wheel without it has no requirement texts)
SPEC_PATH = Path(__file__).resolve().parents[2] / "protocol" / "PROTOCOL.md"
ID_RE = re.compile(r"^- \*\*((?:BRD|HST)-[A-Z]+-\d+)\*\*\s*(.*)$")
NOT_OBSERVABLE = "*Not observable on the wire:*"
MUST_RE = re.compile(r"\b(MUST|MUST NOT|REQUIRED|SHALL)\b")

#: host requirement -> the tests that prove the daemon (or the host library) meets it
HOST_TESTS: dict[str, tuple[str, ...]] = {
    "HST-SEQ-1": ("tests/protocol/test_decoder_fuzz.py::test_sequence_gaps_count_lost_frames",),
    "HST-TIME-1": ("tests/host_daemon/test_safety.py::test_reset_detection_follows_section_4_5",),
    "HST-VER-1": (
        "tests/host_daemon/test_daemon_board.py::"
        "test_version_mismatch_is_refused_naming_both_versions",
        "tests/host_daemon/test_safety.py::"
        "test_a_board_that_acks_hello_with_another_schema_is_refused",
        "tests/host_daemon/test_safety.py::"
        "test_an_unsolicited_foreign_board_info_ends_the_session",
        "tests/protocol/test_spec_versioning.py::test_the_host_takes_another_minor_of_its_major",
    ),
    "HST-VER-2": ("tests/protocol/test_spec_versioning.py::"
                  "test_unknown_enum_values_and_flag_bits_are_decoded",),
    "HST-WDG-1": ("tests/host_daemon/test_daemon_board.py::"
                  "test_wall_clock_cycles_answer_telemetry_and_deadlines_cover_a_silent_link",),
    "HST-RST-1": ("tests/host_daemon/test_safety.py::test_reset_detection_follows_section_4_5",),
    "HST-LATCH-1": (
        "tests/host_daemon/test_safety.py::"
        "test_a_faulted_board_refuses_every_start_and_no_idle_is_sent",
        "tests/host_daemon/test_safety.py::"
        "test_watchdog_hold_resumes_but_a_latch_is_never_resumed",
    ),
}


@dataclass(frozen=True)
class Requirement:
    """One numbered requirement of the page."""

    rid: str
    text: str  # the whole item, continuation lines joined

    @property
    def board(self) -> bool:
        return self.rid.startswith("BRD-")

    @property
    def must(self) -> bool:
        return MUST_RE.search(self.text) is not None

    @property
    def not_observable(self) -> str | None:
        """The reason given after the page's not-observable mark, or None."""
        if NOT_OBSERVABLE not in self.text:
            return None
        reason = self.text.split(NOT_OBSERVABLE, 1)[1].strip()
        return reason or None

    @property
    def summary(self) -> str:
        """The first sentence, for the table (markdown-safe)."""
        text = self.text.split("*Rationale", 1)[0].split(NOT_OBSERVABLE, 1)[0]
        text = re.split(r" \| | 1\. ", text, maxsplit=1)[0]
        first = re.split(r"(?<=[a-z0-9`)])\.\s", text, maxsplit=1)[0].strip().rstrip(".")
        first = re.sub(r"\s+", " ", first).replace("|", "\\|")
        return first if len(first) <= 160 else first[:157].rstrip() + "..."


def parse_requirements(text: str) -> dict[str, Requirement]:
    """Every requirement of the page, in page order. Raises ValueError on a duplicate ID."""
    out: dict[str, Requirement] = {}
    current: tuple[str, list[str]] | None = None

    def close() -> None:
        if current is not None:
            rid, parts = current
            if rid in out:
                raise ValueError(f"requirement {rid} is stated twice")
            out[rid] = Requirement(rid, " ".join(p.strip() for p in parts if p.strip()))

    for line in text.splitlines():
        match = ID_RE.match(line)
        if match:
            close()
            current = (match.group(1), [match.group(2)])
        elif current is not None and (line.startswith("  ") or not line.strip()) and \
                not line.startswith("- "):
            if not line.strip() and current[1] and current[1][-1] == "":
                close()
                current = None
            else:
                current[1].append(line)
        else:
            close()
            current = None
    close()
    return out


def load_requirements(path: Path = SPEC_PATH) -> dict[str, Requirement]:
    try:
        return parse_requirements(path.read_text())
    except FileNotFoundError:
        return {}


def requirements_table(checks: dict[str, tuple[tuple[str, ...], bool]],
                       reqs: dict[str, Requirement] | None = None) -> str:
    """The markdown table: requirement | what | checked by. `checks`: check name ->
    (requirement IDs, whether a plain run includes it)."""
    reqs = load_requirements() if reqs is None else reqs
    rows = ["| requirement | what (PROTOCOL.md) | checked by |", "| --- | --- | --- |"]
    for rid, req in reqs.items():
        if req.board:
            where = [f"`{name}`" + ("" if default else " (--only)")
                     for name, (ids, default) in checks.items() if rid in ids]
        else:
            where = [f"`{t}`" for t in HOST_TESTS.get(rid, ())]
        reason = req.not_observable
        if not where:
            where = [f"not observable on the wire: {reason}" if reason else
                     ("**nothing**" if req.must else "- (no MUST)")]
        rows.append(f"| {rid} | {req.summary} | {', '.join(where).replace('|', '/')} |")
    return "\n".join(rows) + "\n"
