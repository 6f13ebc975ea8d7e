"""The result model (an item, a check's result: PASS, FAIL or SKIP) and the text and JSON
report helpers."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, TextIO

from protocol import messages as m

Status = Literal["PASS", "FAIL", "SKIP"]



@dataclass
class Item:
    """One measured property inside a check."""

    what: str
    status: Status
    measured: str
    expected: str


@dataclass
class CheckResult:
    """A check's verdict: FAIL if an item failed, else SKIP if an item could not be judged (a
    probe unanswered, a case the board or the line cannot carry), else PASS."""

    name: str
    status: Status
    measured: str
    expected: str
    duration_s: float = 0.0
    items: list[Item] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)
    #: the requirement IDs the check verifies (docs/conformance.md)
    requirements: list[str] = field(default_factory=list)


class Recorder:
    """Collects a check's items; the check passes when every item passed."""

    def __init__(self, name: str, expected: str) -> None:
        self.name = name
        self.expected = expected
        self.items: list[Item] = []
        self.data: dict[str, Any] = {}

    def item(self, what: str, ok: bool | None, measured: str, expected: str) -> bool:
        """Records one item (ok None: skipped); returns ok (False when skipped)."""
        status: Status = "SKIP" if ok is None else ("PASS" if ok else "FAIL")
        self.items.append(Item(what, status, measured, expected))
        return bool(ok)

    def failed(self) -> list[Item]:
        return [i for i in self.items if i.status == "FAIL"]

    def result(self, measured: str) -> CheckResult:
        statuses = {i.status for i in self.items}
        status: Status = ("FAIL" if "FAIL" in statuses else
                          "SKIP" if "SKIP" in statuses or not statuses else "PASS")
        if status == "FAIL":
            bad = self.failed()
            measured = f"{len(bad)} of {len(self.items)} items failed, first: {bad[0].what}: " \
                       f"{bad[0].measured}; " + measured
        elif status == "SKIP":
            skipped = [i for i in self.items if i.status == "SKIP"]
            if skipped:
                measured = f"{len(skipped)} of {len(self.items)} items not judged, first: " \
                           f"{skipped[0].what}: {skipped[0].measured}; " + measured
        return CheckResult(self.name, status, measured, self.expected, items=self.items,
                           data=self.data)


def board_summary(info: m.BoardInfo | None) -> str:
    if info is None:
        return "board did not identify itself (no BOARD_INFO)"
    fw = info.firmware_version
    return (f"board 0x{info.board_id:08X}, firmware {fw >> 16 & 0xFF}.{fw >> 8 & 0xFF}."
            f"{fw & 0xFF}, protocol {info.protocol_major}.{info.protocol_minor}, schema "
            f"0x{info.schema_hash:08X}, tick {info.tick_rate_hz} Hz, capabilities "
            f"0x{info.capabilities:X}")


def print_report(results: list[CheckResult], out: TextIO, verbose: bool, width: int = 0) -> None:
    """One line per check (its failed and skipped items indented below it)."""
    width = max([width, *(len(r.name) for r in results)])
    for res in results:
        reqs = f" [{', '.join(res.requirements)}]" if res.requirements else ""
        print(f"{res.status} {res.name:<{width}} {res.duration_s:5.2f} s  measured: "
              f"{res.measured} | expected: {res.expected}{reqs}", file=out)
        for item in res.items:
            if verbose or item.status != "PASS":
                print(f"    {item.status} {item.what}: {item.measured} | expected: "
                      f"{item.expected}", file=out)


def json_default(obj: object) -> object:
    return str(obj)


