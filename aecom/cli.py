"""`aecom`: the main job. Runs the paper's experiments end to end, board and daemon as
separate processes talking over a pty, and writes results, figures and recordings.

    aecom run                      # the default scenario (demo) into ./out
    aecom run init --seeds 20      # Fig. 9, repeated over 20 seeds
    aecom run paper --out results  # every experiment of ARCHITECTURE.md's table
    aecom run demo --port /dev/ttyACM0   # a real board: no emulated board, no ground truth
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
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from aecom import boardproc, export
from aecom.scenarios import GROUPS, Scenario, all_scenarios
from aecom.series import load_series, load_truth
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
    return boardproc.board_command("--clock", "realtime" if args.realtime else "lockstep",
                                   "--seed", str(seed), "--truth", str(out / "truth.jsonl"),
                                   *scenario.board_args, *extra)


def _failed(scenario: Scenario, seed: int, out: Path, reason: str) -> dict[str, Any]:
    result = {"scenario": scenario.name, "title": scenario.title, "paper": scenario.paper,
              "seed": seed, "status": "failed", "reason": reason}
    (out / "result.json").write_text(json.dumps(result, indent=1))
    return result


def run_one(args: argparse.Namespace, scenario: Scenario, seed: int, out: Path
            ) -> dict[str, Any]:
    """One run: board + scenario process, then the evaluation. Returns the result (also in
    out/result.json); a board that dies during the run fails it at once with the reason."""
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("truth.jsonl", "series.json", "result.json", "recording.mcap"):
        (out / stale).unlink(missing_ok=True)
    board: BoardProcess | None = None
    proc: subprocess.Popen[str] | None = None

    def kill_daemon_side() -> None:
        if proc is not None and proc.poll() is None:
            proc.kill()

    board_extra, process_extra = scenario.launch(out) if scenario.launch else ([], [])
    if args.port:
        url = args.port
    else:
        board = BoardProcess(_board_cmd(args, scenario, seed, out, tuple(board_extra)),
                             out / "board.log", on_death=kill_daemon_side)
        url = board.url
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "aecom.scenario_process", "--port", url, "--scenario",
           scenario.name, "--out", str(out), *process_extra]
    if args.mqtt:
        cmd += ["--mqtt", args.mqtt]
    if args.foxglove:  # the live view (docs/liveview.md): the daemon's channels and the truth
        cmd += ["--foxglove", args.foxglove]
    if board is not None:
        cmd += ["--truth", str(out / "truth.jsonl"), "--seed", str(seed)]
    if args.config:
        cmd += ["--config", str(args.config)]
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
                print(f"    {line.rstrip()}")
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
            print(f"    [{time.monotonic() - t0:6.1f} s] {kind} {detail}", flush=True)
        proc.wait()
    finally:
        if proc is not None and proc.poll() is None:
            proc.terminate()
            proc.wait()
        if board is not None:
            board.stop()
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
    metrics = scenario.evaluate(series, truth) if len(series.get("t_s", [])) else {}
    result = {"scenario": scenario.name, "title": scenario.title, "paper": scenario.paper,
              "seed": seed, "status": status, "wall_s": round(time.monotonic() - t0, 1),
              "board_s": round(float(series["t_s"][-1] - series["t_s"][0]), 2)
              if len(series["t_s"]) else 0.0,
              "ground_truth": truth is not None, "metrics": metrics}
    if reason is not None:
        result["reason"] = reason
    (out / "result.json").write_text(json.dumps(result, indent=1))
    if len(series["t_s"]):
        from aecom.figures import run_figure

        run_figure(series, truth, f"{scenario.name}: {scenario.title}", out / "run.png")
        if scenario.figures is not None:
            scenario.figures(series, truth, out)
    return result


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "n/a" if math.isnan(v) else f"{v:g}"
    return str(v)


def summary_table(results: list[dict[str, Any]]) -> str:
    scenarios = all_scenarios()
    lines = ["| scenario | paper | metric | ours | paper reports |",
             "| --- | --- | --- | ---: | --- |"]
    by_name: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        by_name.setdefault(r["scenario"], []).append(r)
    for name, runs in by_name.items():
        sc = scenarios[name]
        if runs[0]["status"] != "ok" and not runs[0].get("metrics"):
            lines.append(f"| {name} | {sc.paper} | run | failed | |")
            continue
        for key, label, paper in sc.summary:
            values = [r["metrics"].get(key) for r in runs if key in r.get("metrics", {})]
            if not values:
                continue
            if len(values) == 1:
                ours = _fmt(values[0])
            else:
                nums = [v for v in values if isinstance(v, int | float) and not math.isnan(v)]
                missing = len(values) - len(nums)
                ours = (f"mean {sum(nums) / len(nums):.3g}, max {max(nums):.3g} over "
                        f"{len(values)} runs" + (f" ({missing} without a value)" if missing
                                                 else "")) if nums else "n/a"
            lines.append(f"| {name} | {sc.paper} | {label} | {ours} | {paper} |")
    return "\n".join(lines)


def cmd_run(args: argparse.Namespace) -> int:
    scenarios = expand(args.scenario or ["demo"])
    out_root = Path(args.out)
    results: list[dict[str, Any]] = []
    for sc in scenarios:
        seeds = list(range(args.seed, args.seed + args.seeds))
        for seed in seeds:
            where = out_root / sc.name / (f"seed{seed}" if len(seeds) > 1 else "")
            print(f"== {sc.name} (seed {seed}): {sc.title} [{sc.paper}]", flush=True)
            results.append(run_one(args, sc, seed, where))
    table = summary_table(results)
    extra = []
    loads = [r["metrics"] for r in results if r["scenario"].startswith("load_")]
    if len(loads) > 1:
        from aecom.figures import load_sweep_figure

        extra.append(f"load sweep figure: {load_sweep_figure(loads, out_root / 'load_sweep.png')}")
    inits = [r["metrics"].get("converged_after_release_s", math.nan) for r in results
             if r["scenario"] == "init"]
    if len(inits) > 1:
        from aecom.figures import init_repeatability_figure

        extra.append("initialization figure: "
                     f"{init_repeatability_figure(inits, out_root / 'init_seeds.png')}")
    (out_root / PAPER_ROWS_FILE).write_text(table + "\n")
    (out_root / "results.json").write_text(json.dumps(results, indent=1))
    print()
    print(table)
    for line in extra:
        print(line)
    print(f"\nresults, figures and recordings in {out_root}/ "
          f"(summary: {out_root / PAPER_ROWS_FILE})")
    return 0 if all(r["status"] == "ok" for r in results) else 1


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
    r.add_argument("--seeds", type=int_range(1, 10_000), default=1,
                   help="runs per scenario (default 1)")
    r.add_argument("--port", type=existing_port,
                   help="a real board's port: no emulated board is started")
    r.add_argument("--mqtt", type=mqtt_url, help="also publish to this broker")
    r.add_argument("--config", type=config_path, help="daemon config TOML")
    r.add_argument("--realtime", action="store_true",
                   help="run the emulated board in real time instead of lockstep")
    r.add_argument("--foxglove", nargs="?", const=LiveView.DEFAULT_ADDRESS, metavar="HOST:PORT",
                   type=liveview_address, help="serve the run live to Foxglove on "
                   f"ws://HOST:PORT (default {LiveView.DEFAULT_ADDRESS}; docs/liveview.md)")
    r.set_defaults(func=cmd_run)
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
