"""docs/safety.md's hazard table names, for every row, tests that exist: each `file::test` (or
`file::Class::test`) in the table is looked up by AST in its file. A renamed or removed test
fails here, and so does a row without one."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from tests import safe_ast

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "safety.md"
NODE = re.compile(r"`(tests/[\w/]+\.py)::([\w:]+)`")


def hazard_rows(text: str) -> list[tuple[str, list[tuple[str, str]]]]:
    """(row number, [(file, test)]) of every row of the hazard table."""
    body = text.split("## Hazard table", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in body.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 6 or not cells[0].isdigit():
            continue
        rows.append((cells[0], NODE.findall(cells[-1])))
    return rows


def defined_tests(path: Path) -> set[str]:
    """`name` and `Class::name` of every test function of a test file."""
    tree = safe_ast.parse(path.read_text())
    out: set[str] = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out.add(node.name)
        elif isinstance(node, ast.ClassDef):
            out |= {f"{node.name}::{f.name}" for f in node.body
                    if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))}
    return {n for n in out if n.split("::")[-1].startswith("test")}


def missing(text: str, root: Path) -> list[str]:
    """What the table names that does not exist (and rows naming nothing)."""
    out: list[str] = []
    cache: dict[str, set[str]] = {}
    for number, nodes in hazard_rows(text):
        if not nodes:
            out.append(f"row {number}: no test")
        for file, test in nodes:
            path = root / file
            if not path.exists():
                out.append(f"row {number}: {file} does not exist")
                continue
            names = cache.setdefault(file, defined_tests(path))
            if test not in names:
                out.append(f"row {number}: {file}::{test} does not exist")
    return out


def test_every_test_the_hazard_table_names_exists() -> None:
    text = DOC.read_text()
    rows = hazard_rows(text)
    assert len(rows) >= 20, "the table lost rows"
    assert [int(n) for n, _ in rows] == list(range(1, len(rows) + 1))
    assert missing(text, ROOT) == []


@pytest.mark.parametrize("cell, why", [
    ("`tests/firmware/test_safety.py::test_no_such_thing`", "does not exist"),
    ("`tests/firmware/no_such_file.py::test_x`", "does not exist"),
    ("no test named", "no test"),
])
def test_a_bad_reference_fails_the_check(cell: str, why: str) -> None:
    text = ("## Hazard table\n\n| # | hazard | cause | mitigation | where | tests |\n"
            f"| --- | --- | --- | --- | --- | --- |\n| 1 | h | c | m | firmware | {cell} |\n")
    problems = missing(text, ROOT)
    assert len(problems) == 1 and why in problems[0], problems


def test_the_page_states_the_measured_figures_and_the_residual_risks() -> None:
    text = DOC.read_text()
    assert "BENCH_FIGURES" not in text
    assert "bench/bench_safety.py" in text and "## What is not mitigated" in text
