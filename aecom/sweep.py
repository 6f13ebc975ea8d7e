"""`aecom sweep SCENARIO`: the scenario over the plant's uncertain parameters, as bands.

    aecom sweep demo --samples 40 --seeds 1 --jobs 2 --out out/sweep_demo

The ranges come from the board's parameter file (`sim_board/plant_params.toml`, read here as
TOML, never imported: aecom's room): every `range.KEY = {lo, hi, source}` beside its default.
A Latin hypercube over those ranges (one dimension per scalar, or per component of a vector)
gives `--samples` parameter sets; each runs with `--seeds` seeds, every run its own board and
scenario processes exactly as `aecom run` makes them (`aecom.cli.run_one`; the set reaches the
board as `aecom-board --params FILE`), `--jobs` at a time. Each metric of the runs' result.json
becomes a band (median and the 5-95 % interval; fewer than 40 values are flagged), and the
Spearman rank correlation of every parameter with every metric is the sensitivity figure.
Written to --out: samples.json (every run: its parameters and metrics), bands.json, bands.md,
sensitivity.png, and per run its folder (params.toml, result.json, board.log, run.log, ...).

`--dask local|local:N|ADDRESS` runs the same jobs on Dask distributed instead of the local
process pool (the `[dask]` extra): a LocalCluster of --jobs (or N) single-threaded worker
processes, or the workers of a running scheduler. Each job is the same function, so each run
is still its own board and scenario processes, started by the worker, and the rows (their
order included) are the local pool's for the same samples and seeds. With a remote scheduler
the per-run folders are written on the workers' machines (the same --out path: give it a
shared filesystem to keep them); samples.json and the bands are written here.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import math
import multiprocessing
import os
import sys
import tomllib
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.argtypes import dask_cluster, int_range, new_dir, one_of

FloatArray = NDArray[np.float64]
#: the board's parameter file (data, not code: nothing of sim_board is imported)
PARAMS_TOML = Path(__file__).resolve().parents[1] / "sim_board" / "plant_params.toml"
#: fewer values than this make a band that is flagged
MIN_BAND_SAMPLES = 40
RANGE_TABLE = "range"
#: how long `--dask ADDRESS` tries to reach the scheduler (s)
DASK_CONNECT_TIMEOUT_S = 20.0


# ------------------------------------------------------------------------------------------------
# parameters, ranges and the Latin hypercube
# ------------------------------------------------------------------------------------------------

def read_params(path: Path = PARAMS_TOML) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """The defaults (key -> value) and the ranges (key -> {lo, hi, source}) of a params TOML."""
    with path.open("rb") as fh:
        raw = tomllib.load(fh)
    defaults: dict[str, Any] = {}
    ranges: dict[str, dict[str, Any]] = {}
    for section, table in raw.items():
        if not isinstance(table, dict):
            defaults[section] = table
            continue
        for key, value in table.items():
            if key == RANGE_TABLE and isinstance(value, dict):
                ranges.update(value)
            else:
                defaults[key] = value
    return defaults, ranges


def dimensions(defaults: dict[str, Any], ranges: dict[str, dict[str, Any]]
               ) -> list[tuple[str, int | None, float, float]]:
    """One (key, component or None, lo, hi) per sampled dimension, in file order."""
    dims: list[tuple[str, int | None, float, float]] = []
    for key, r in ranges.items():
        lo, hi = float(r["lo"]), float(r["hi"])
        if hi <= lo:
            continue
        value = defaults[key]
        if isinstance(value, list):
            dims += [(key, j, lo, hi) for j in range(len(value))]
        else:
            dims.append((key, None, lo, hi))
    return dims


def dim_name(key: str, comp: int | None) -> str:
    return key if comp is None else f"{key}[{comp}]"


def latin_hypercube(n: int, d: int, rng: np.random.Generator) -> FloatArray:
    """n points in [0, 1)^d, one in each of the n equal strata of every dimension."""
    u = rng.random((n, d))
    strata = np.array([rng.permutation(n) for _ in range(d)]).T  # (n, d)
    out: FloatArray = (strata + u) / n
    return out


def sample_sets(defaults: dict[str, Any], dims: list[tuple[str, int | None, float, float]],
                unit: FloatArray) -> list[dict[str, Any]]:
    """The parameter overrides of each hypercube point (vectors as whole lists)."""
    sets = []
    for row in unit:
        over: dict[str, Any] = {}
        for (key, comp, lo, hi), x in zip(dims, row, strict=True):
            v = lo + float(x) * (hi - lo)
            if comp is None:
                over[key] = v
            else:
                vec = over.setdefault(key, [float(c) for c in defaults[key]])
                vec[comp] = v
        sets.append(over)
    return sets


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v)


def params_toml(defaults: dict[str, Any], overrides: dict[str, Any]) -> str:
    """A complete params file for `aecom-board --params` (one section, every key)."""
    lines = ["# written by aecom sweep: the defaults with the sampled values", "[sampled]"]
    lines += [f"{k} = {_toml_value(overrides.get(k, v))}" for k, v in defaults.items()]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# bands and rank correlation
# ------------------------------------------------------------------------------------------------

def rankdata(a: FloatArray) -> FloatArray:
    """Ranks 1..n, ties given their average rank."""
    a = np.asarray(a, dtype=float)
    sorter = np.argsort(a, kind="mergesort")
    inv = np.empty_like(sorter)
    inv[sorter] = np.arange(len(a))
    s = a[sorter]
    obs = np.r_[True, s[1:] != s[:-1]]
    dense = obs.cumsum()[inv]
    count = np.r_[np.nonzero(obs)[0], len(obs)]
    out: FloatArray = 0.5 * (count[dense] + count[dense - 1] + 1)
    return out


def spearman(x: FloatArray, y: FloatArray) -> float:
    """Spearman's rank correlation over the pairs where both are finite (nan if < 3 pairs or
    either side is constant)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return math.nan
    rx, ry = rankdata(x[ok]), rankdata(y[ok])
    rx, ry = rx - rx.mean(), ry - ry.mean()
    den = math.sqrt(float(rx @ rx) * float(ry @ ry))
    return float(rx @ ry) / den if den > 0.0 else math.nan


def band(values: list[float]) -> dict[str, Any]:
    """Median and the 5-95 % interval of the finite values; `few` when < 40 of them."""
    v = np.array([x for x in values if isinstance(x, int | float) and math.isfinite(x)],
                 dtype=float)
    if not v.size:
        return {"n": 0, "median": math.nan, "p5": math.nan, "p95": math.nan, "few": True}
    p5, med, p95 = np.percentile(v, [5, 50, 95])
    return {"n": int(v.size), "median": float(med), "p5": float(p5), "p95": float(p95),
            "few": bool(v.size < MIN_BAND_SAMPLES)}


def numeric_metrics(metrics: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in metrics.items()
            if isinstance(v, int | float) and not isinstance(v, bool)}


# ------------------------------------------------------------------------------------------------
# running
# ------------------------------------------------------------------------------------------------

def _run_job(job: dict[str, Any]) -> dict[str, Any]:
    """One run in a worker process: board + scenario processes via `aecom.cli.run_one`."""
    import dataclasses

    from aecom.cli import run_one
    from aecom.scenarios import all_scenarios

    os.environ.setdefault("MPLBACKEND", "Agg")
    out = Path(job["out"])
    out.mkdir(parents=True, exist_ok=True)
    params = out / "params.toml"
    params.write_text(job["params_toml"])
    sc = all_scenarios()[job["scenario"]]
    sc = dataclasses.replace(sc, board_args=[*sc.board_args, "--params", str(params)])
    args = argparse.Namespace(port=None, mqtt=None, config=None, realtime=False, foxglove=None,
                              no_recording=True, no_figures=True)
    with (out / "run.log").open("w") as log, contextlib.redirect_stdout(log), \
            contextlib.redirect_stderr(log):
        try:
            result = run_one(args, sc, int(job["seed"]), out)
        except (SystemExit, Exception) as e:  # one failed run is a row, not the sweep's end
            result = {"status": "failed", "reason": f"{type(e).__name__}: {e}", "metrics": {}}
    return {"sample": job["sample"], "seed": job["seed"], "params": job["overrides"],
            "status": result.get("status", "failed"), "reason": result.get("reason"),
            "metrics": numeric_metrics(result.get("metrics", {}))}


class DaskMissingError(RuntimeError):
    """--dask without the `[dask]` extra installed."""


def _pool_map(jobs: int, todo: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        yield from pool.map(_run_job, todo)


def _dask_map(target: str, jobs: int, todo: list[dict[str, Any]],
              processes: bool = True) -> Iterator[dict[str, Any]]:
    """`_run_job` over `todo` on Dask distributed, results in `todo`'s order: a LocalCluster
    (`local`: `jobs` workers, `local:N`: N) of single-threaded workers, or a scheduler's
    address. `processes=False` (tests): the workers are threads of this process."""
    try:  # untyped and optional: through Any
        dist: Any = importlib.import_module("distributed")
    except ImportError:
        raise DaskMissingError("--dask needs Dask distributed: pip install -e '.[dask]'") \
            from None
    with contextlib.ExitStack() as stack:
        if target == "local" or target.startswith("local:"):
            n = int(target.partition(":")[2] or jobs)
            cluster = stack.enter_context(dist.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=processes,
                dashboard_address=None, silence_logs=40))
            client = stack.enter_context(dist.Client(cluster))
        else:
            client = stack.enter_context(dist.Client(target, timeout=DASK_CONNECT_TIMEOUT_S))
        futures = client.map(_run_job, todo, pure=False)
        for fut in futures:
            yield fut.result()


def run_sweep(scenario: str, samples: int, seeds: int, first_seed: int, jobs: int,
              out: Path, params_path: Path = PARAMS_TOML, dask: str | None = None,
              dask_processes: bool = True) -> dict[str, Any]:
    """Samples, runs and summarises; returns bands.json's content. `dask`: run on Dask
    distributed (`_dask_map`) instead of the local process pool."""
    defaults, ranges = read_params(params_path)
    dims = dimensions(defaults, ranges)
    unit = latin_hypercube(samples, len(dims), np.random.default_rng(first_seed))
    sets = sample_sets(defaults, dims, unit)
    out.mkdir(parents=True, exist_ok=True)
    todo = [{"scenario": scenario, "sample": k, "seed": first_seed + j, "overrides": over,
             "params_toml": params_toml(defaults, over),
             "out": str(out / f"sample{k:03d}" / f"seed{first_seed + j}")}
            for k, over in enumerate(sets) for j in range(seeds)]
    where = f"{jobs} at a time" if dask is None else f"on Dask {dask}"
    print(f"aecom sweep: {scenario}, {samples} samples x {seeds} seeds = {len(todo)} runs over "
          f"{len(dims)} parameters, {where}", flush=True)
    rows: list[dict[str, Any]] = []
    results = _pool_map(jobs, todo) if dask is None else \
        _dask_map(dask, jobs, todo, processes=dask_processes)
    for row in results:
        rows.append(row)
        shown = ", ".join(f"{k}={v:g}" for k, v in list(row["metrics"].items())[:3])
        print(f"  [{len(rows)}/{len(todo)}] sample {row['sample']} seed {row['seed']}: "
              f"{row['status']} {shown}", flush=True)
    (out / "samples.json").write_text(json.dumps(rows, indent=1))
    summary = summarise(scenario, rows, dims, ranges)
    (out / "bands.json").write_text(json.dumps(summary, indent=1))
    (out / "bands.md").write_text(bands_markdown(summary))
    from aecom.figures import sensitivity_figure

    sensitivity_figure(summary, out / "sensitivity.png")
    return summary


def _dim_value(row: dict[str, Any], key: str, comp: int | None) -> float:
    v = row["params"].get(key)
    if v is None:
        return math.nan
    return float(v) if comp is None else float(v[comp])


def summarise(scenario: str, rows: list[dict[str, Any]],
              dims: list[tuple[str, int | None, float, float]],
              ranges: dict[str, dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if r["status"] == "ok"]
    names = sorted({k for r in ok for k in r["metrics"]})
    bands = {k: band([r["metrics"].get(k, math.nan) for r in ok]) for k in names}
    sens: dict[str, dict[str, float]] = {}
    for key, comp, _, _ in dims:
        x = np.array([_dim_value(r, key, comp) for r in ok])
        sens[dim_name(key, comp)] = {
            k: spearman(x, np.array([r["metrics"].get(k, math.nan) for r in ok]))
            for k in names}
    return {"scenario": scenario, "runs": len(rows), "ok": len(ok),
            "failed": [{"sample": r["sample"], "seed": r["seed"], "reason": r["reason"]}
                       for r in rows if r["status"] != "ok"],
            "min_band_samples": MIN_BAND_SAMPLES, "bands": bands,
            "ranges": {dim_name(k, c): {"lo": lo, "hi": hi, "source": ranges[k]["source"]}
                       for k, c, lo, hi in dims},
            "spearman": sens}


def bands_markdown(s: dict[str, Any]) -> str:
    lines = [f"# aecom sweep {s['scenario']}: {s['ok']} of {s['runs']} runs ok", ""]
    if any(b["few"] for b in s["bands"].values()):
        lines += [f"**Warning:** some bands rest on fewer than {s['min_band_samples']} runs: "
                  "their 5-95 % interval is not reliable.", ""]
    lines += ["| metric | median | 5 % | 95 % | runs |", "| --- | ---: | ---: | ---: | ---: |"]
    for k, b in s["bands"].items():
        flag = " (few)" if b["few"] else ""
        lines.append(f"| {k} | {b['median']:.4g} | {b['p5']:.4g} | {b['p95']:.4g} | "
                     f"{b['n']}{flag} |")
    noise = 1.96 / math.sqrt(max(s["ok"] - 1, 1))
    lines += ["", "Strongest rank correlations (Spearman) per metric; with these runs "
              f"|rho| < {noise:.2f} is not distinguishable from 0 (95 %):", ""]
    for k in s["bands"]:
        pairs = sorted(((abs(v[k]), p, v[k]) for p, v in s["spearman"].items()
                        if math.isfinite(v.get(k, math.nan))), reverse=True)[:3]
        if pairs:
            lines.append(f"* {k}: " + ", ".join(f"{p} {r:+.2f}" for _, p, r in pairs))
    if s["failed"]:
        lines += ["", "Failed runs:", ""]
        lines += [f"* sample {f['sample']} seed {f['seed']}: {f['reason']}" for f in s["failed"]]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# the subcommand
# ------------------------------------------------------------------------------------------------

def add_parser(sub: Any, scenario_names: list[str]) -> None:
    """`aecom sweep` on `aecom`'s subparsers."""
    sw = sub.add_parser("sweep", help="a scenario over the plant's parameter ranges, as bands")
    sw.add_argument("scenario", type=one_of(scenario_names, "scenario"),
                    help="one scenario (aecom list)")
    sw.add_argument("--samples", type=int_range(1, 100_000), default=MIN_BAND_SAMPLES,
                    help=f"Latin-hypercube samples (default {MIN_BAND_SAMPLES})")
    sw.add_argument("--seeds", type=int_range(1, 1000), default=1,
                    help="seeds per sample (default 1)")
    sw.add_argument("--seed", type=int_range(0, 2**31 - 1), default=1,
                    help="first seed, also the hypercube's (default 1)")
    sw.add_argument("--jobs", type=int_range(1, 1024), default=os.cpu_count() or 1,
                    help="runs at a time (default: the cores)")
    sw.add_argument("--dask", type=dask_cluster, default=None, metavar="local|local:N|ADDRESS",
                    help="run on Dask distributed (the [dask] extra): a LocalCluster of --jobs "
                         "(or N) workers, or a scheduler's address [tcp://]HOST:PORT")
    sw.add_argument("--out", type=new_dir, default=Path("out/sweep"),
                    help="output folder (default ./out/sweep; its parent must exist)")
    sw.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    try:
        s = run_sweep(args.scenario, args.samples, args.seeds, args.seed, args.jobs,
                      Path(args.out), dask=args.dask)
    except DaskMissingError as e:
        print(f"aecom sweep: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a scheduler that cannot be reached
        print(f"aecom sweep: error: Dask scheduler {args.dask}: {e}", file=sys.stderr)
        return 2
    print()
    print(bands_markdown(s))
    if any(b["few"] for b in s["bands"].values()):
        print(f"aecom sweep: warning: fewer than {MIN_BAND_SAMPLES} runs per band",
              file=sys.stderr)
    print(f"bands, samples and the sensitivity figure in {args.out}/")
    return 0 if s["ok"] == s["runs"] else 1
