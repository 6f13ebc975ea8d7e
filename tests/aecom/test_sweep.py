"""`aecom sweep`: the Latin hypercube, bands and rank correlation on synthetic data, the
params file it hands the board, and one tiny sweep end to end (4 samples of demo, 2 jobs)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from aecom import sweep
from sim_board.plant_params import load_param_ranges, load_plant_params


def test_latin_hypercube_fills_every_stratum_once() -> None:
    n, d = 17, 5
    u = sweep.latin_hypercube(n, d, np.random.default_rng(3))
    assert u.shape == (n, d)
    assert ((u >= 0) & (u < 1)).all()
    for j in range(d):
        assert sorted(np.floor(u[:, j] * n).astype(int).tolist()) == list(range(n))
    v = sweep.latin_hypercube(n, d, np.random.default_rng(3))
    assert np.array_equal(u, v)  # seeded: repeatable
    assert not np.array_equal(u, sweep.latin_hypercube(n, d, np.random.default_rng(4)))


def test_spearman_sees_a_monotone_dependence_and_not_noise() -> None:
    rng = np.random.default_rng(1)
    x = rng.random(60)
    noise = rng.random(60)
    y = np.exp(5 * x) + 0.05 * noise  # monotone but far from linear
    assert sweep.spearman(x, y) > 0.95
    assert sweep.spearman(x, -y) < -0.95
    assert abs(sweep.spearman(x, noise)) < 0.35
    assert math.isnan(sweep.spearman(x, np.ones(60)))  # a constant metric has no correlation
    y_nan = y.copy()
    y_nan[:5] = np.nan  # failed runs are left out, not counted
    assert sweep.spearman(x, y_nan) > 0.95


def test_rankdata_averages_ties() -> None:
    assert sweep.rankdata(np.array([3.0, 1.0, 3.0, 2.0])).tolist() == [3.5, 1.0, 3.5, 2.0]


def test_band_is_median_and_5_95_and_flags_few_samples() -> None:
    b = sweep.band(list(np.arange(101.0)))
    assert (b["median"], b["p5"], b["p95"], b["n"], b["few"]) == (50.0, 5.0, 95.0, 101, False)
    few = sweep.band([1.0, 2.0, math.nan, 3.0])
    assert few["n"] == 3 and few["few"] and few["median"] == 2.0
    assert sweep.band([])["n"] == 0


def test_the_sampled_params_file_loads_on_the_board_side(tmp_path: Path) -> None:
    defaults, ranges = sweep.read_params()
    assert set(ranges) == set(load_param_ranges())
    dims = sweep.dimensions(defaults, ranges)
    assert ("torque_sensor_gain", 3, 0.97, 1.03) in dims  # a vector: one dimension each
    sets = sweep.sample_sets(defaults, dims, sweep.latin_hypercube(3, len(dims),
                                                                   np.random.default_rng(0)))
    for over in sets:
        path = tmp_path / "p.toml"
        path.write_text(sweep.params_toml(defaults, over))
        p = load_plant_params(path)
        for key, comp, lo, hi in dims:
            v = getattr(p, key) if comp is None else getattr(p, key)[comp]
            assert lo <= v <= hi, key
        assert p.tendon_stiffness_n_per_m == pytest.approx(over["tendon_stiffness_n_per_m"])


def test_summary_of_synthetic_runs() -> None:
    dims = [("a", None, 0.0, 1.0), ("b", None, 0.0, 1.0)]
    ranges = {"a": {"source": "assumption"}, "b": {"source": "assumption"}}
    rng = np.random.default_rng(2)
    rows = [{"sample": k, "seed": 1, "status": "ok", "reason": None,
             "params": {"a": float(a), "b": float(b)},
             "metrics": {"err_mm": 10 * float(a) ** 3 + 0.01 * float(b)}}
            for k, (a, b) in enumerate(rng.random((45, 2)))]
    rows.append({"sample": 45, "seed": 1, "status": "failed", "reason": "x", "params": {},
                 "metrics": {}})
    s = sweep.summarise("synthetic", rows, dims, ranges)
    assert s["ok"] == 45 and len(s["failed"]) == 1
    assert s["spearman"]["a"]["err_mm"] > 0.95
    assert abs(s["spearman"]["b"]["err_mm"]) < 0.4
    assert not s["bands"]["err_mm"]["few"]
    assert "err_mm" in sweep.bands_markdown(s)


def test_tiny_sweep_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    s = sweep.run_sweep("demo", samples=2, seeds=1, first_seed=1, jobs=2, out=out)
    assert s["runs"] == 2
    assert s["ok"] == 2, s["failed"]
    for name in ("bands.json", "bands.md", "sensitivity.png", "samples.json"):
        assert (out / name).stat().st_size > 0, name
    assert "Warning" in (out / "bands.md").read_text()  # 2 < 40 samples
    rows = json.loads((out / "samples.json").read_text())
    # every run got its own board with its own sampled parameters
    k = [r["params"]["tendon_stiffness_n_per_m"] for r in rows]
    assert len(set(k)) == 2
    board_params = (out / "sample000" / "seed1" / "params.toml").read_text()
    assert f"tendon_stiffness_n_per_m = {rows[0]['params']['tendon_stiffness_n_per_m']!r}" \
        in board_params
    assert s["bands"], "no metric came back"
