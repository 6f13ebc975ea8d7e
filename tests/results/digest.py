"""The committed digest of the results (tests/results/digest.json): the metrics of the
digest scenarios, every number rounded to 1e-6, so that a change of the results is a visible
diff and the same numbers are expected on every machine.

    .venv/bin/python -m tests.results.digest            # compare (exit 1 and a diff if changed)
    .venv/bin/python -m tests.results.digest --update   # regenerate digest.json

Whoever changes the firmware or the plant runs `--update` in the same commit and says why.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

DIGEST = Path(__file__).with_name("digest.json")
#: scenario, seed: short runs that cover initialization, a swing and the truth scoring
RUNS: list[tuple[str, int]] = [("determinism", 1), ("determinism", 2)]


def rounded(x: Any) -> Any:
    """Every float rounded to 1e-6 (nested), NaN and infinities as strings."""
    if isinstance(x, float):
        return round(x, 6) if x == x and abs(x) != float("inf") else str(x)
    if isinstance(x, dict):
        return {k: rounded(v) for k, v in sorted(x.items())}
    if isinstance(x, list | tuple):
        return [rounded(v) for v in x]
    return x


def run(scenario: str, seed: int, out: Path) -> dict[str, Any]:
    """`aecom run SCENARIO --seed SEED` into `out`; its result.json."""
    proc = subprocess.run([sys.executable, "-m", "aecom.cli", "run", scenario, "--seed",
                           str(seed), "--seeds", "1", "--jobs", "1", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"aecom run {scenario} failed: {proc.stdout}{proc.stderr}")
    result: dict[str, Any] = json.loads((out / scenario / "result.json").read_text())
    return result


def compute() -> dict[str, Any]:
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for scenario, seed in RUNS:
            result = run(scenario, seed, Path(tmp) / f"{scenario}-{seed}")
            out[f"{scenario}/seed{seed}"] = rounded(result["metrics"])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--update", action="store_true", help="rewrite digest.json")
    args = ap.parse_args(argv)
    now = compute()
    if args.update:
        DIGEST.write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
        print(f"wrote {DIGEST}")
        return 0
    then = json.loads(DIGEST.read_text())
    if now == then:
        print("digest unchanged")
        return 0
    for key in sorted(set(now) | set(then)):
        a, b = then.get(key, {}), now.get(key, {})
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                print(f"{key} {k}: committed {a.get(k)!r}, now {b.get(k)!r}")
    return 1


if __name__ == "__main__":
    raise SystemExit(main())
