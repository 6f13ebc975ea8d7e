"""bench/safety_windows.py: the bands of (b)'s missed-cycles ratio (exact binomial, bootstrap
over window pairs) and the verdict against the target."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import pytest


def _load() -> ModuleType:
    path = Path(__file__).resolve().parents[2] / "bench" / "safety_windows.py"
    spec = importlib.util.spec_from_file_location("safety_windows", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["safety_windows"] = mod
    spec.loader.exec_module(mod)
    return mod


w = _load()


@pytest.mark.parametrize(("x", "n", "lo", "hi"), [
    (5, 20, 0.1041, 0.4556),   # textbook 90 % Clopper-Pearson values
    (0, 10, 0.0, 1 - 0.05 ** 0.1),
    (10, 10, 0.05 ** 0.1, 1.0),
])
def test_clopper_pearson_matches_the_exact_interval(x: int, n: int, lo: float, hi: float) -> None:
    got = w.clopper_pearson(x, n, 0.90)
    assert got == pytest.approx((lo, hi), abs=2e-4)


def test_rate_ratio_and_its_poisson_band() -> None:
    assert w.rate_ratio(10, 1000, 5, 1000) == 2.0
    assert w.rate_ratio(0, 1000, 0, 1000) == 1.0 and w.rate_ratio(3, 1000, 0, 1000) == math.inf
    lo, hi = w.poisson_band(10, 1000, 5, 1000)
    assert lo < 2.0 < hi and lo > 0.5
    # more cycles, same rates: a narrower band around the same ratio
    lo2, hi2 = w.poisson_band(1000, 100_000, 500, 100_000)
    assert lo < lo2 < 2.0 < hi2 < hi
    assert w.poisson_band(0, 100, 0, 100) == (0.0, math.inf)


def test_the_bootstrap_band_holds_the_pairs_spread() -> None:
    even = [(5, 1000, 5, 1000)] * 8
    assert w.bootstrap_band(even) == (1.0, 1.0)
    mixed = [(1, 1000, 2, 1000), (0, 1000, 3, 1000), (2, 1000, 1, 1000), (1, 1000, 1, 1000)]
    lo, hi = w.bootstrap_band(mixed)
    assert lo <= w.rate_ratio(7, 4000, 4, 4000) <= hi and lo < hi


def test_the_verdict_needs_the_whole_band_on_one_side() -> None:
    assert w.verdict(0.8, 1.4, 1.5) == "met"
    assert w.verdict(1.6, 3.0, 1.5) == "NOT met"
    assert w.verdict(1.2, 2.0, 1.5).startswith("undecided")
