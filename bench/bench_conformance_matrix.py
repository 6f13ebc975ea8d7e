"""The conformance cross product: the reference board and every defective board of
`sim_board.defects` against every check of `aecom-conformance`, compared with the expected
results committed in bench/conformance_matrix_expected.md.

    make bench        (or: .venv/bin/python bench/bench_conformance_matrix.py [--write])

Each board (a real-time process of its own) gets the full checker, then `--only stuck-sensor,
lockout` (the checks that need a board fault: SKIP on a board without one). Three boards run at
once. A cell is P (PASS), F (FAIL) or S (SKIP); the table's * is "not judged". A board that
differs from the table on an F cell is run again alone; a difference between F and not-F that
stays exits 1; a P/S difference (a timing item a loaded machine could not judge) is printed as
a warning.
`--write` rewrites the expected table from this run (review it before committing).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from aecom.conformance.registry import ALL_CHECKS
from sim_board.defects import BOARD_ARGS, DEFECTS, MUST_FAIL

ROOT = Path(__file__).resolve().parents[1]
EXPECTED = ROOT / "bench" / "conformance_matrix_expected.md"
WORKERS = 2
REFERENCE = "(reference)"
CHECKS = list(ALL_CHECKS)
LETTER = {"PASS": "P", "FAIL": "F", "SKIP": "S"}


def _checker(url: str, *args: str) -> dict[str, str]:
    proc = subprocess.run([sys.executable, "-m", "aecom.conformance", "--port", url, "--json",
                           "-", "--allow-skip", *args], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    if not proc.stdout.strip():
        return {}
    report = json.loads(proc.stdout)
    return {c["name"]: LETTER[c["status"]] for c in report["checks"]}


def run_board(name: str) -> tuple[str, dict[str, str], float]:
    """Every check against one board; returns (name, check -> letter, seconds)."""
    start = time.monotonic()
    args = [] if name == REFERENCE else ["--defect", name, *BOARD_ARGS.get(name, ())]
    proc = subprocess.Popen([sys.executable, "-m", "sim_board.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            cwd=ROOT)
    try:
        assert proc.stdout is not None
        url = proc.stdout.readline().strip()
        got = _checker(url)
        got.update(_checker(url, "--only", "stuck-sensor,lockout"))
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    return name, got, time.monotonic() - start


def table(results: dict[str, dict[str, str]]) -> str:
    head = "| board | " + " | ".join(f"`{c}`" for c in CHECKS) + " |"
    rows = [head, "| --- |" + " :---: |" * len(CHECKS)]
    for name, got in results.items():
        cells = " | ".join(got.get(c, "-") for c in CHECKS)
        rows.append(f"| `{name}` | {cells} |")
    return "\n".join(rows) + "\n"


def parse(text: str) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {}
    for line in text.splitlines():
        if line.startswith("| `") and not line.startswith("| `ping`"):
            cells = [c.strip(" `") for c in line.strip().strip("|").split("|")]
            out[cells[0]] = dict(zip(CHECKS, cells[1:], strict=True))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", action="store_true", help="rewrite the expected table")
    args = ap.parse_args(argv)
    boards = [REFERENCE, *DEFECTS]
    start = time.monotonic()
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        runs = list(pool.map(run_board, boards))
    took = time.monotonic() - start
    results = {name: got for name, got, _ in runs}
    print(f"conformance cross product: {len(boards)} boards x {len(CHECKS)} checks in "
          f"{took:.0f} s ({WORKERS} boards at a time; slowest board "
          f"{max(t for _, _, t in runs):.0f} s)")
    # the matrix's own rule, whatever the table says: each defect fails its row's checks
    missed = [f"{d}: {c} {results[d].get(c, '-')}" for d, checks in MUST_FAIL.items()
              for c in checks if results[d].get(c) != "F"]
    if args.write:
        EXPECTED.write_text(
            "# Expected results of bench/bench_conformance_matrix.py\n\n"
            "Every board (the reference, then each defect of `sim_board.defects`) against every "
            "check: P pass, F fail, S skip (the `stuck-sensor` and `lockout` checks need a "
            "board fault: S on a board without one). Written by `--write` from a run, "
            "reviewed; a defect must F the checks of its row in docs/conformance.md.\n\n"
            + table(results))
        print(f"wrote {EXPECTED.relative_to(ROOT)}")
    expected = parse(EXPECTED.read_text()) if EXPECTED.exists() else {}
    # a board that differs from the table on a FAIL cell is run once more, alone (this
    # machine's load makes timing checks fail now and then); its second result counts
    again = [name for name, got in results.items() if not args.write and any(
        "F" in (expected.get(name, {}).get(c, "?"), got.get(c, "-"))
        and expected.get(name, {}).get(c) not in (got.get(c), "*") for c in CHECKS)]
    for name in again:
        _, results[name], _ = run_board(name)
    if again:
        print(f"run again alone: {', '.join(again)}")
    missed = [f"{d}: {c} {results[d].get(c, '-')}" for d, checks in MUST_FAIL.items()
              for c in checks if results[d].get(c) != "F"]
    hard: list[str] = []
    soft: list[str] = []
    for name, got in results.items():
        want = expected.get(name, {})
        for check in CHECKS:
            a, b = want.get(check, "?"), got.get(check, "-")
            if a in (b, "*"):
                continue
            (hard if "F" in (a, b) or "?" in (a, b) or "-" in (a, b) else soft).append(
                f"{name} x {check}: expected {a}, got {b}")
    for line in soft:
        print(f"  warning (timing): {line}")
    for line in hard + [f"must fail: {x}" for x in missed]:
        print(f"  DIFFERENCE: {line}")
    print(f"{len(hard) + len(missed)} differences, {len(soft)} timing warnings")
    return 1 if hard or missed else 0


if __name__ == "__main__":
    sys.exit(main())
