"""The daemon side of a scenario run, in its own process: a `Daemon` on the board's port,
driven by the scenario's steps; progress as JSON lines on stdout; the series (and an MCAP
recording when available) in the output folder.

    python -m aecom.scenario_process --port URL --scenario NAME --out DIR [--seed N] [--mqtt URL]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import sys
from pathlib import Path
from typing import Any

from aecom.scenarios import RunContext, all_scenarios
from aecom.series import SeriesRecorder
from host_daemon.api import BoardLatchedError, Daemon, SessionError, configure_logging, load_config


def emit(kind: str, payload: dict[str, Any]) -> None:
    print(json.dumps({"event": kind, **payload}), flush=True)


async def run(args: argparse.Namespace) -> int:
    scenario = all_scenarios()[args.scenario]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = configure_logging("json", "info") if args.verbose else _QuietLogger()
    # a run never continues on another board, nor waits forever for a dead one
    daemon = Daemon(args.port, load_config(args.config), logger=log,
                    controller=scenario.controller, fatal_board_change=True,
                    board_lost_timeout_s=args.board_lost_timeout_s)
    series = SeriesRecorder(daemon)
    series.attach()
    recorder: Any = None
    mqtt_task: asyncio.Task[Any] | None = None
    await daemon.start()
    try:
        with contextlib.suppress(ImportError):
            if args.no_recording:
                raise ImportError
            from host_daemon.api import Recorder

            recorder = Recorder(out / "recording.mcap")
            recorder.attach(daemon)
        if args.mqtt:
            from host_daemon.api import attach_mqtt

            mqtt_task = attach_mqtt(daemon, args.mqtt, commands=False, log=log)
        daemon.event_listeners.append(
            lambda name, payload: emit("daemon", {"name": name, **payload})
            if name in ("initialized", "board_fault", "init_timeout", "session_reset",
                        "session_lost", "resumed_after_hold", "board_latched",
                        "implausible_hold", "daemon_failed") else None)

        def set_phase(phase: str) -> None:
            series.phase = phase

        plan = {k: v for k, v in scenario.plan(args.seed).items() if k != "board_args"}
        ctx = RunContext(progress=emit, params={**scenario.params, **plan}, set_phase=set_phase)
        emit("start", {"scenario": scenario.name, "title": scenario.title})
        steps = asyncio.ensure_future(scenario.steps(daemon, ctx))
        failing = asyncio.ensure_future(daemon.wait_failed())
        try:
            await asyncio.wait({steps, failing}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            failing.cancel()
            if not steps.done():
                steps.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await steps
        if daemon.failure is not None and daemon.failure.done():
            raise daemon.failure.result()
        steps.result()
        emit("done", {"board_s": round(daemon.state.time_s, 2), "cycles": daemon.stats.cycles,
                      "board_slack_onsets_after_init": daemon.stats.slack_events_after_init,
                      "link": daemon.session.counters()})
    except SessionError as e:  # another board, a foreign one, or the board gone
        emit("failed", {"error": str(e), "reason": type(e).__name__})
        return 1
    except BoardLatchedError as e:
        emit("failed", {"error": str(e), "reason": "BoardLatchedError"})
        return 1
    except (TimeoutError, RuntimeError) as e:
        emit("failed", {"error": str(e)})
        return 1
    finally:
        series.save(out / "series.json")
        if recorder is not None:
            if args.truth and Path(args.truth).exists():
                # what the board has written so far (its last lines may still be buffered)
                recorder.add_truth_file(Path(args.truth))
            recorder.close()
        if mqtt_task is not None:
            mqtt_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await mqtt_task
        await daemon.stop()
    return 0


class _QuietLogger:
    def __getattr__(self, name: str) -> Any:
        return lambda *a, **k: None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--port", required=True)
    ap.add_argument("--scenario", required=True, choices=sorted(all_scenarios()))
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=1, help="the run's seed (the scenario's plan)")
    ap.add_argument("--config", type=Path)
    ap.add_argument("--mqtt")
    ap.add_argument("--truth", help="the emulated board's truth file, merged into the recording")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--no-recording", action="store_true", help="no recording.mcap")
    ap.add_argument("--board-lost-timeout-s", type=float, default=5.0,
                    help="fail the run when the board stays gone this long (0 or inf: never)")
    args = ap.parse_args(argv)
    return asyncio.run(run(args))


if __name__ == "__main__":
    sys.exit(main())
