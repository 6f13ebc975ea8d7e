"""A parameter sweep as `make bench` runs it: `aecom sweep` of the load scenario over the plant's
ranges (sim_board/plant_params.toml), 40 Latin-hypercube samples, all cores; prints the bands
and the wall time. By hand:

    .venv/bin/python bench/bench_sweep.py [--scenario load_300g] [--samples 40] [--jobs 2]
    .venv/bin/aecom sweep load_300g --samples 40 --out out/sweep_load_300g   (the same)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aecom.sweep import bands_markdown, run_sweep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="load_300g")
    ap.add_argument("--samples", type=int, default=40)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    os.environ.setdefault("MPLBACKEND", "Agg")
    out = args.out or Path("out") / f"sweep_{args.scenario}"
    t0 = time.monotonic()
    s = run_sweep(args.scenario, args.samples, args.seeds, 1, args.jobs, out)
    wall = time.monotonic() - t0
    print(bands_markdown(s))
    print(f"sweep of {args.scenario}: {s['runs']} runs ({s['ok']} ok) in {wall:.0f} s wall "
          f"with {args.jobs} jobs; output in {out}/")


if __name__ == "__main__":
    main()
