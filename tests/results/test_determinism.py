"""Bit-for-bit determinism in lockstep: the same seed and command give identical series,
truth and result.json, with a CPU hog beside one of the runs; and the committed digest of the
metrics (tests/results/digest.py) still holds."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from tests.results import digest

FILES = ("series.json", "truth.jsonl", "result.json")


def _run(out: Path, seed: int = 1) -> dict[str, str]:
    proc = subprocess.run([sys.executable, "-m", "aecom.cli", "run", "determinism", "--seed",
                           str(seed), "--jobs", "1", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    folder = out / "determinism"
    return {f: hashlib.sha256((folder / f).read_bytes()).hexdigest() for f in FILES}


def test_two_runs_are_identical_with_a_cpu_hog_beside_one(tmp_path: Path) -> None:
    quiet = _run(tmp_path / "quiet")
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(os.cpu_count() or 1)]
    try:
        loaded = _run(tmp_path / "loaded")
    finally:
        for h in hogs:
            os.kill(h.pid, signal.SIGKILL)
            h.wait()
    assert loaded == quiet
    series = json.loads((tmp_path / "quiet" / "determinism" / "series.json").read_text())
    # initialization and the swing both happened (the divergence used to start right after
    # initialization)
    assert any(series["initialized"]) and "pitch_swing" in series["phase"]


def test_another_seed_gives_other_results(tmp_path: Path) -> None:
    a = json.loads((Path(__file__).with_name("digest.json")).read_text())
    assert a["determinism/seed1"] != a["determinism/seed2"]


def test_the_committed_digest_holds() -> None:
    """Regenerate with `python -m tests.results.digest --update` when the firmware or the
    plant changes (in the same commit, saying why)."""
    assert digest.compute() == json.loads(digest.DIGEST.read_text())
