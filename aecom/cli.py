"""`aecom`: the main job. Runs the paper's experiments end to end, board and daemon as
separate processes talking over a pty, and writes results, figures and recordings.

    aecom run                      # the default scenario (demo) into ./out
    aecom run init                 # Fig. 9 over its 20 seeds (--seeds N for another count)
    aecom run paper --jobs 2       # the paper set, two runs at a time
    aecom run paper --out results  # every experiment of ARCHITECTURE.md's table
    aecom run demo --port /dev/ttyACM0   # a real board: no emulated board, no ground truth
    aecom summary out              # score out/'s runs again (after a scoring change)
    aecom list                     # the scenarios and groups
    aecom replay out/demo/recording.mcap  # figures from a recording
    aecom export out/demo/recording.mcap --csv csv/   # or --parquet run.parquet
    aecom campaign --quick         # the fault campaign (docs/campaign.md)
    aecom sweep demo --samples 40 --jobs 2   # over the plant's parameter ranges, as bands

This launcher never imports the board's code and does not run the daemon's loop: it starts
`python -m sim_board.cli` (unless --port names a real board; `aecom.boardproc`) and
`python -m aecom.scenario_process` (which runs the daemon) as child processes and reads their
outputs. It does import the daemon's public module (`host_daemon.api`, today still
host_daemon.config and, through aecom.scenarios, host_daemon.daemon and .trajectory) for the
scenario table and the validation of --config and --mqtt.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from aecom import boardproc, export
from aecom.scenarios import GROUPS, Scenario, all_scenarios, meets
from aecom.series import load_series, load_truth, strict_json
from host_daemon.api import LiveView, config_path, liveview_address, mqtt_url
from protocol.argtypes import (
    ArgumentParser,
    delegated,
    existing_path,
    existing_port,
    int_range,
    new_dir,
    new_file,
    one_of,
    validator,
)
from protocol.release import version_line

PAPER_ROWS_FILE = "summary.md"


def expand(names: list[str]) -> list[Scenario]:
    scenarios = all_scenarios()
    out: list[Scenario] = []
    for n in names:
        if n in GROUPS:
            out += [scenarios[x] for x in GROUPS[n]]
        elif n in scenarios:
            out.append(scenarios[n])
        else:
            known = ", ".join([*sorted(scenarios), *sorted(GROUPS)])
            raise SystemExit(f"aecom: unknown scenario {n!r} (known: {known})")
    return out


class BoardProcess(boardproc.BoardProcess):
    """The emulated board of one run (`aecom.boardproc.BoardProcess`): its pty reached only
    through a link in a private folder, watched (a death runs `on_death`: the launcher kills the
    daemon side); a board that does not start is one line and exit status 1."""

    def __init__(self, cmd: list[str], log_path: Path,
                 on_death: Callable[[], None] | None = None) -> None:
        try:
            super().__init__(cmd, log_path, on_death=on_death, private_link=True)
        except boardproc.BoardStartError as e:
            raise SystemExit(f"aecom: {e}") from None


def _board_cmd(args: argparse.Namespace, scenario: Scenario, seed: int, out: Path,
               extra: tuple[str, ...] = ()) -> list[str]:
    fw = getattr(args, "firmware", "py")
    return boardproc.board_command("--clock", "realtime" if args.realtime else "lockstep",
                                   "--seed", str(seed), "--truth", str(out / "truth.jsonl"),
                                   *(("--firmware", fw) if fw != "py" else ()),
                                   *scenario.board_args_for(seed), *extra)


def _failed(scenario: Scenario, seed: int, out: Path, reason: str) -> dict[str, Any]:
    result = {"scenario": scenario.name, "title": scenario.title, "paper": scenario.paper,
              "seed": seed, "status": "failed", "reason": reason}
    (out / "result.json").write_text(json.dumps(result, indent=1))
    return result


Say = Callable[[str], None]


def run_one(args: argparse.Namespace, scenario: Scenario, seed: int, out: Path,
            say: Say | None = None) -> dict[str, Any]:
    """One run: board + scenario process, then the evaluation. Returns the result (also in
    out/result.json); a board that dies during the run fails it at once with the reason.
    The run's progress lines go to `say` (default: stdout) and to out/events.log."""
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("truth.jsonl", "series.json", "result.json", "recording.mcap"):
        (out / stale).unlink(missing_ok=True)
    events = (out / "events.log").open("w")

    def tell(line: str) -> None:
        events.write(line + "\n")
        events.flush()
        (say or (lambda x: print(x, flush=True)))(line)

    board: BoardProcess | None = None
    proc: subprocess.Popen[str] | None = None

    def kill_daemon_side() -> None:
        if proc is not None and proc.poll() is None:
            proc.kill()

    t0 = time.monotonic()
    board_extra, process_extra = scenario.launch(out) if scenario.launch else ([], [])
    if args.port:
        url = args.port
    else:
        try:
            board = BoardProcess(_board_cmd(args, scenario, seed, out, tuple(board_extra)),
                                 out / "board.log", on_death=kill_daemon_side)
        except SystemExit as e:  # one run fails, the others go on
            events.close()
            print(e, file=sys.stderr, flush=True)
            return {**_failed(scenario, seed, out, str(e)), "board_s": 0.0}
        url = board.url
    cmd = [sys.executable, "-m", "aecom.scenario_process", "--port", url, "--scenario",
           scenario.name, "--out", str(out), "--seed", str(seed), *process_extra]
    if args.mqtt:
        cmd += ["--mqtt", args.mqtt]
    if args.foxglove:  # the live view (docs/liveview.md): the daemon's channels and the truth
        cmd += ["--foxglove", args.foxglove]
    if board is not None:
        cmd += ["--truth", str(out / "truth.jsonl")]
    if args.config:
        cmd += ["--config", str(args.config)]
    if getattr(args, "no_recording", False):
        cmd.append("--no-recording")
    status = "failed"
    reason: str | None = None
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        if board is not None and board.died:  # died while the daemon side was starting
            kill_daemon_side()
        assert proc.stdout is not None
        for line in proc.stdout:
            try:
                ev = json.loads(line)
            except json.JSONDecodeError:
                tell(f"    {line.rstrip()}")
                continue
            kind = ev.pop("event", "")
            if kind == "done":
                status = "ok"
            if kind == "failed":
                reason = f"the scenario failed: {ev.get('error', '?')}"
            if kind == "daemon":
                kind = ev.pop("name", "daemon")
            detail = ", ".join(f"{k}={v}" for k, v in ev.items()
                               if k not in ("title", "link", "scenario"))
            tell(f"    [{time.monotonic() - t0:6.1f} s] {kind} {detail}")
        proc.wait()
    finally:
        if proc is not None and proc.poll() is None:
            proc.terminate()
            proc.wait()
        if board is not None:
            board.stop()
        events.close()
    if board is not None and board.reason is not None:
        status, reason = "failed", board.reason
    elif proc.returncode != 0:
        status = "failed"
        reason = reason or f"the scenario process exited with code {proc.returncode}"
    if reason is not None:
        print(f"aecom: {scenario.name} (seed {seed}) failed: {reason}", file=sys.stderr,
              flush=True)
    series_path = out / "series.json"
    if not series_path.exists():
        return _failed(scenario, seed, out, reason or "no series written")
    series = load_series(series_path)
    truth = load_truth(out / "truth.jsonl")
    plan = {k: v for k, v in scenario.plan(seed).items() if k != "board_args"}
    metrics = scenario.evaluate(series, truth, plan) if len(series.get("t_s", [])) else {}
    result = {"scenario": scenario.name, "title": scenario.title, "paper": scenario.paper,
              "seed": seed, "status": status,
              "board_s": round(float(series["t_s"][-1] - series["t_s"][0]), 2)
              if len(series["t_s"]) else 0.0,
              "ground_truth": truth is not None, "plan": plan, "metrics": metrics}
    if reason is not None:
        result["reason"] = reason
    # result.json holds nothing of the wall clock (same seed, same command: the same file)
    (out / "result.json").write_text(json.dumps(strict_json(result), indent=1))
    if len(series["t_s"]) and not getattr(args, "no_figures", False):
        from aecom.figures import run_figure

        run_figure(series, truth, f"{scenario.name}: {scenario.title}", out / "run.png")
        if scenario.figures is not None:
            scenario.figures(series, truth, out)
    return {**result, "wall_s": round(time.monotonic() - t0, 1)}



def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return "n/a" if math.isnan(v) else f"{v:g}"
    return str(v)


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return None if math.isnan(v) else float(v)


def band(values: list[float]) -> dict[str, float]:
    """median, 95th percentile, mean, min, max of `values` (numpy's linear percentiles)."""
    a = np.asarray(values, dtype=float)
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "mean": float(a.mean()), "min": float(a.min()), "max": float(a.max())}


def summary_table(results: list[dict[str, Any]]) -> str:
    """The summary (summary.md): one row per metric of every scenario run; a band over the
    seeds when there are several (median and 95th percentile; mean, range), and the verdict
    against the paper's bound where the paper gives one: judged on the median, "single run"
    when there is one, and the seeds that miss it."""
    scenarios = all_scenarios()
    lines = ["| scenario | paper | metric | ours | paper reports | verdict |",
             "| --- | --- | --- | ---: | --- | --- |"]
    by_name: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        by_name.setdefault(r["scenario"], []).append(r)
    for name, runs in by_name.items():
        sc = scenarios.get(name)
        if sc is None:
            continue
        if all(r["status"] != "ok" and not r.get("metrics") for r in runs):
            lines.append(f"| {name} | {sc.paper} | run | failed | | |")
            continue
        for key, label, paper, bound in sc.summary:
            got = [(r.get("seed", "?"), r["metrics"].get(key)) for r in runs
                   if key in r.get("metrics", {})]
            if not got:
                continue
            nums = [(seed, x) for seed, v in got if (x := _num(v)) is not None]
            verdict = ""
            if len(got) == 1:
                ours = _fmt(got[0][1])
                if bound is not None:
                    verdict = ("n/a" if not nums else
                               ("pass" if meets(nums[0][1], bound) else "fail")
                               + " (single run)")
            elif nums:
                b = band([x for _, x in nums])
                missing = len(got) - len(nums)
                ours = (f"median {b['median']:.3g}, p95 {b['p95']:.3g} (mean {b['mean']:.3g}, "
                        f"{b['min']:.3g}-{b['max']:.3g}, {len(got)} runs"
                        + (f", {missing} without a value" if missing else "") + ")")
                if bound is not None:
                    bad = sorted([seed for seed, x in nums if not meets(x, bound)]
                                 + [seed for seed, v in got if _num(v) is None])
                    verdict = ("pass" if meets(b["median"], bound) else "fail") + \
                        " (median)" + (f"; seeds missing it: {', '.join(map(str, bad))}"
                                       if bad else "; every seed meets it")
            else:
                ours = "n/a"
            bound_text = "" if bound is None else f" [{bound[0]} {bound[1]:g}]"
            lines.append(f"| {name} | {sc.paper} | {label} | {ours} | {paper}{bound_text} | "
                         f"{verdict} |")
    return "\n".join(lines)


def merge_results(path: Path, new: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The results of `path` (an earlier run into the same --out) with those of the
    scenarios run now replacing theirs; new scenarios are appended."""
    old: list[dict[str, Any]] = []
    if path.exists():
        with contextlib.suppress(json.JSONDecodeError, OSError):
            loaded = json.loads(path.read_text())
            if isinstance(loaded, list):
                old = [r for r in loaded if isinstance(r, dict) and "scenario" in r]
    names = {r["scenario"] for r in new}
    merged: list[dict[str, Any]] = []
    placed = False
    for r in old:
        if r["scenario"] in names:
            if not placed:
                merged += new
                placed = True
            continue
        merged.append(r)
    if not placed:
        merged += new
    return merged


class Progress:
    """Runs done out of all, simulated seconds and an ETA: one redrawn line on a terminal,
    one plain line per finished run otherwise."""

    def __init__(self, total: int, tty: bool) -> None:
        self.total = total
        self.tty = tty
        self.done = 0
        self.failed = 0
        self.board_s = 0.0
        self.t0 = time.monotonic()
        self._lock = threading.Lock()

    def eta_s(self) -> float:
        if not self.done:
            return math.nan
        return (time.monotonic() - self.t0) / self.done * (self.total - self.done)

    def line(self, last: str = "") -> str:
        elapsed = time.monotonic() - self.t0
        eta = self.eta_s()
        width = 24
        filled = round(width * self.done / max(1, self.total))
        bar = "#" * filled + "-" * (width - filled)
        eta_text = "?" if math.isnan(eta) else f"{eta:.0f} s"
        return (f"[{bar}] {self.done}/{self.total} runs, {self.board_s:.0f} s simulated in "
                f"{elapsed:.0f} s, ETA {eta_text}" + (f", {self.failed} failed" if self.failed
                                                      else "") + (f"  {last}" if last else ""))

    def started(self, name: str) -> None:
        if self.tty:
            with self._lock:
                sys.stdout.write("\r\033[K" + self.line(f"running {name}"))
                sys.stdout.flush()

    def finished(self, name: str, result: dict[str, Any]) -> None:
        with self._lock:
            self.done += 1
            self.failed += result.get("status") != "ok"
            self.board_s += float(result.get("board_s", 0.0))
            what = f"{name}: {result.get('status')}"
            if self.tty:
                sys.stdout.write("\r\033[K" + self.line(what))
                if self.done == self.total:
                    sys.stdout.write("\n")
            else:
                sys.stdout.write(self.line(what) + "\n")
            sys.stdout.flush()


def cmd_run(args: argparse.Namespace) -> int:
    scenarios = expand(args.scenario or ["demo"])
    out_root = Path(args.out)
    out_root.mkdir(exist_ok=True)
    jobs: list[tuple[Scenario, int, Path]] = []
    for sc in scenarios:
        n = args.seeds or sc.seeds
        for seed in range(args.seed, args.seed + n):
            jobs.append((sc, seed, out_root / sc.name / (f"seed{seed}" if n > 1 else "")))
    workers = max(1, min(args.jobs or os.cpu_count() or 1, len(jobs)))
    if args.port:
        if args.firmware != "py":
            print("aecom run: --firmware is the emulated board's: not with --port", file=sys.stderr)
            return 2
        workers = 1  # one real board
    tty = sys.stdout.isatty()
    progress = Progress(len(jobs), tty)
    print_lock = threading.Lock()

    def say_for(name: str) -> Say:
        def say(line: str) -> None:
            if tty:
                return  # the bar; the lines are in the run's events.log
            with print_lock:
                print(line if workers == 1 else f"  {name}: {line.strip()}", flush=True)
        return say

    def one(job: tuple[Scenario, int, Path]) -> dict[str, Any]:
        sc, seed, where = job
        label = f"{sc.name} (seed {seed})"
        if not tty and workers == 1:
            print(f"== {label}: {sc.title} [{sc.paper}]", flush=True)
        progress.started(label)
        result = run_one(args, sc, seed, where, say_for(label))
        progress.finished(label, result)
        return result

    t0 = time.monotonic()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(one, jobs))
    wall_s = time.monotonic() - t0
    merged = merge_results(out_root / "results.json", results)
    table = write_summary(out_root, merged)
    board_s = sum(float(r.get("board_s", 0.0)) for r in results)
    print()
    print(table)
    print(f"\n{len(results)} runs, {board_s:.1f} s simulated in {wall_s:.1f} s of wall time "
          f"with --jobs {workers}")
    print(f"results, figures and recordings in {out_root}/ "
          f"(summary: {out_root / PAPER_ROWS_FILE})")
    return 0 if all(r["status"] == "ok" for r in results) else 1


def rescore(folder: Path) -> dict[str, Any] | None:
    """One run's result scored again from its series.json and truth.jsonl (no simulation):
    result.json rewritten; None if the folder holds no run of a known scenario."""
    try:
        old = json.loads((folder / "result.json").read_text())
        sc = all_scenarios()[old["scenario"]]
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        return None
    if not (folder / "series.json").exists():
        return dict(old)
    series = load_series(folder / "series.json")
    truth = load_truth(folder / "truth.jsonl")
    plan = {k: v for k, v in sc.plan(int(old.get("seed", 1))).items() if k != "board_args"}
    result = {**old, "plan": plan, "ground_truth": truth is not None,
              "metrics": sc.evaluate(series, truth, plan) if len(series.get("t_s", [])) else {}}
    (folder / "result.json").write_text(json.dumps(strict_json(result), indent=1))
    return result


def write_summary(out_root: Path, results: list[dict[str, Any]]) -> str:
    """summary.md, results.json and the summary figures of `out_root`; returns the table."""
    table = summary_table(results)
    loads = [r["metrics"] for r in results
             if r["scenario"].startswith("load_") and not r["scenario"].startswith("load_static")
             and r.get("metrics")]
    if len(loads) > 1:
        from aecom.figures import load_sweep_figure

        load_sweep_figure(loads, out_root / "load_sweep.png")
    inits = [r["metrics"].get("converged_after_release_s") for r in results
             if r["scenario"] == "init" and r.get("metrics")]
    if len(inits) > 1:
        from aecom.figures import init_repeatability_figure

        init_repeatability_figure([math.nan if v is None else v for v in inits],
                                  out_root / "init_seeds.png")
    (out_root / PAPER_ROWS_FILE).write_text(table + "\n")
    (out_root / "results.json").write_text(json.dumps(strict_json(results), indent=1))
    return table


def cmd_summary(args: argparse.Namespace) -> int:
    """`aecom summary OUT`: every run under OUT scored again from its files (after a change of
    the scoring; no simulation), then summary.md and results.json rewritten."""
    out_root = Path(args.out)
    folders = sorted({p.parent for p in out_root.rglob("result.json")})
    results = [r for f in folders if (r := rescore(f)) is not None]
    if not results:
        print(f"aecom: no runs under {out_root}", file=sys.stderr)
        return 1
    order = {n: i for i, n in enumerate(all_scenarios())}
    results.sort(key=lambda r: (order.get(r["scenario"], len(order)), r.get("seed", 0)))
    print(write_summary(out_root, results))
    print(f"\n{len(results)} runs scored again; summary: {out_root / PAPER_ROWS_FILE}")
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    for name, sc in all_scenarios().items():
        print(f"{name:20s} {sc.paper:24s} {sc.title}")
    for g, members in GROUPS.items():
        print(f"{g:20s} {'group':24s} {', '.join(members)}")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from aecom import replay

    return int(replay.main([str(args.file), "--out", str(args.out)]) or 0)


@validator("a new recording: FILE.mcap or a rosbag2 folder; its parent must exist")
def new_dir_or_mcap(text: str) -> Path:
    p = new_dir(text) if Path(text).suffix != ".mcap" else new_file(text)
    if p.exists() and (p.is_file() or any(p.iterdir())):
        raise argparse.ArgumentTypeError(f"{text} exists: recover never overwrites")
    return p


def cmd_recover(args: argparse.Namespace) -> int:
    from host_daemon.api import recover, resolve_paths

    src: Path = args.file
    out = args.out or src.with_name(f"{src.stem if src.suffix == '.mcap' else src.name}"
                                    f"_recovered{'.mcap' if src.suffix == '.mcap' else ''}")
    if out.exists():
        print(f"aecom recover: {out} exists: recover never overwrites (--out)", file=sys.stderr)
        return 2
    if not resolve_paths(src)[0].is_file():
        print(f"aecom recover: no MCAP file at {resolve_paths(src)[0]}", file=sys.stderr)
        return 2
    res = recover(src, out)
    state = "complete already" if res.complete else f"cut short ({res.error or 'no footer'})"
    print(f"{src}: {state}; {res.messages} messages in {res.chunks} chunks -> {out}")
    return 0


def cmd_campaign(args: argparse.Namespace) -> int:
    from aecom import campaign

    return int(campaign.main(args.campaign_args))


def build_parser() -> argparse.ArgumentParser:
    """`aecom`'s parser (run, list, replay; campaign hands its arguments to its own)."""
    names = [*all_scenarios(), *GROUPS]
    ap = ArgumentParser(prog="aecom", description=__doc__,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=version_line("aecom"))
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run scenarios (default: demo)")
    r.add_argument("scenario", nargs="*", type=one_of(names, "scenario"),
                   help="scenario or group names (aecom list)")
    r.add_argument("--out", type=new_dir, default="out",
                   help="output folder (default ./out; its parent must exist)")
    r.add_argument("--seed", type=int_range(0, 2**31 - 1), default=1,
                   help="first seed (default 1)")
    r.add_argument("--seeds", type=int_range(1, 10_000), default=None,
                   help="runs per scenario (default: the scenario's own, 20 for init, else 1)")
    r.add_argument("--jobs", type=int_range(1, 256), default=None,
                   help="runs in parallel, each its own board and daemon processes "
                   "(default: the cores)")
    r.add_argument("--port", type=existing_port,
                   help="a real board's port: no emulated board is started")
    r.add_argument("--mqtt", type=mqtt_url, help="also publish to this broker")
    r.add_argument("--config", type=config_path, help="daemon config TOML")
    r.add_argument("--no-recording", action="store_true",
                   help="no MCAP recording per run (faster: sweeps, the paper set's timing)")
    r.add_argument("--no-figures", action="store_true",
                   help="no run.png per run (the summary figures are still drawn)")
    r.add_argument("--realtime", action="store_true",
                   help="run the emulated board in real time instead of lockstep")
    r.add_argument("--firmware", type=one_of(boardproc.FIRMWARES, "firmware"), default="py",
                   help="the emulated board's firmware (aecom-board --firmware): py (the "
                   "default), c (firmware_c's Cortex-M4 ELF under unicorn) or c-host")
    r.add_argument("--foxglove", nargs="?", const=LiveView.DEFAULT_ADDRESS, metavar="HOST:PORT",
                   type=liveview_address, help="serve the run live to Foxglove on "
                   f"ws://HOST:PORT (default {LiveView.DEFAULT_ADDRESS}; docs/liveview.md)")
    r.set_defaults(func=cmd_run)
    sm = sub.add_parser("summary", help="score the runs of an --out folder again (no "
                        "simulation) and rewrite its summary.md and results.json")
    sm.add_argument("out", type=existing_path, help="an `aecom run` output folder")
    sm.set_defaults(func=cmd_summary)
    sub.add_parser("list", help="list scenarios").set_defaults(func=cmd_list)
    rp = sub.add_parser("replay", help="figures from a recording")
    rp.add_argument("file", type=existing_path)
    rp.add_argument("--out", type=new_dir, default=Path("."))
    rp.set_defaults(func=cmd_replay)
    rc = sub.add_parser("recover", help="rewrite a recording cut short (SIGKILL, power loss) "
                        "into a complete one that every reader opens")
    rc.add_argument("file", type=existing_path, help="the recording: FILE.mcap or a rosbag2 "
                    "folder")
    rc.add_argument("--out", type=new_dir_or_mcap,
                    help="where to write it (default: FILE_recovered.mcap or DIR_recovered)")
    rc.set_defaults(func=cmd_recover)
    from aecom import sweep

    sweep.add_parser(sub, list(all_scenarios()))
    export.add_subparser(sub)
    cp = sub.add_parser("campaign", add_help=False,
                        help="the fault campaign: every link and board fault at its levels, "
                             "one table (aecom campaign --help)")
    delegated(cp.add_argument("campaign_args", nargs=argparse.REMAINDER,
                              help="[--out DIR] [--quick] [--update-docs] ..."),
              "aecom.campaign.build_parser")
    cp.set_defaults(func=cmd_campaign)
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["campaign"]:  # its own parser (and its own --help)
        from aecom import campaign

        return int(campaign.main(argv[1:]))
    args = build_parser().parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
