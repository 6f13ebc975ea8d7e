"""End-to-end lockstep benchmark: board + daemon as the two processes `aecom run` starts.

    make bench            (or: .venv/bin/python bench/bench_e2e.py [--no-paper] [--jobs N])

Prints, for the demo (250 Hz loop, 1 kHz board tick, lockstep): the real-time factor of the
running part (the scenario's `start` to `done`, process start-up excluded) and of the whole
run, and the CPU time both processes spent per simulated second (start-up included; on a
machine shared with other work the CPU figure is the steadier one). Target: RTF >= 12.
Then it runs the paper set (`aecom run paper --jobs N --no-recording --no-figures`, default
--jobs 2; `--no-paper` skips it) and prints its wall time beside the simulated seconds it
contains (target: within 3 minutes with --jobs 2). No figure here is asserted: on a machine
shared with other work compare before and after in the same minute.
"""

from __future__ import annotations

import argparse
import json
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAMP = re.compile(r"\[\s*([0-9.]+) s\] (start|done)")


def children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def demo(out: Path, recording: bool = True) -> dict[str, float]:
    cpu0, t0 = children_cpu_s(), time.monotonic()
    cmd = [sys.executable, "-m", "aecom.cli", "run", "demo", "--jobs", "1", "--out", str(out)]
    if not recording:
        cmd.append("--no-recording")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise SystemExit(f"bench_e2e: the demo failed: {proc.stdout}{proc.stderr}")
    stamps = dict((k, float(v)) for v, k in STAMP.findall(proc.stdout))
    result = json.loads((out / "demo" / "result.json").read_text())
    board_s = float(result["board_s"])
    running = stamps["done"] - stamps["start"]
    return {"board_s": board_s, "running_s": running, "rtf": board_s / running,
            "rtf_whole": board_s / wall, "cpu_per_sim_s": (children_cpu_s() - cpu0) / board_s}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-paper", action="store_true", help="do not time the paper set")
    ap.add_argument("--jobs", type=int, default=2, help="--jobs of the paper set (default 2)")
    ap.add_argument("--repeat", type=int, default=3, help="demo runs per variant (default 3)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for recording in (True, False):
            runs = [demo(Path(tmp) / f"demo{recording}{i}", recording)
                    for i in range(args.repeat)]
            best = max(runs, key=lambda r: r["rtf"])
            label = "with the MCAP recording" if recording else "--no-recording        "
            print(f"e2e lockstep demo {label}: {best['board_s']:.1f} s simulated, RTF "
                  f"{best['rtf']:5.1f} running ({best['running_s']:.2f} s), "
                  f"{best['rtf_whole']:4.1f} whole run; "
                  f"{best['cpu_per_sim_s'] * 1e3:4.0f} ms CPU per simulated s "
                  f"(best of {len(runs)}; target RTF >= 12)")
        if not args.no_paper:
            t0 = time.monotonic()
            proc = subprocess.run([sys.executable, "-m", "aecom.cli", "run", "paper",
                                   "--jobs", str(args.jobs), "--no-recording",
                                   "--no-figures", "--out", str(Path(tmp) / "paper")],
                                  capture_output=True, text=True, timeout=3600)
            wall = time.monotonic() - t0
            results = json.loads((Path(tmp) / "paper" / "results.json").read_text())
            board_s = sum(float(r.get("board_s", 0.0)) for r in results)
            ok = sum(r.get("status") == "ok" for r in results)
            print(f"paper set, --jobs {args.jobs}: {len(results)} runs ({ok} ok), "
                  f"{board_s:.0f} s simulated in {wall:.0f} s of wall time "
                  f"(exit {proc.returncode}; target <= 180 s)")


if __name__ == "__main__":
    main()
