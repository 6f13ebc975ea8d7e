"""The daemon side of a scenario run, in its own process: a `Daemon` on the board's port,
driven by the scenario's steps; progress as JSON lines on stdout; the series (and an MCAP
recording when available) in the output folder.

    python -m aecom.scenario_process --port URL --scenario NAME --out DIR [--seed N] [--mqtt URL]
        [--foxglove HOST:PORT] [--truth FILE]

With --foxglove the run is served live (`host_daemon.foxglove.LiveView`); the emulated board's
ground truth, which never passes through the daemon, is served by this process on the same
server: a tailer reads the board's truth file as it grows (`TruthTail`) and logs each line on
/aecom/truth and /aecom/truth/ee_pose.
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
from host_daemon.api import (
    BoardLatchedError,
    Daemon,
    SessionError,
    configure_logging,
    dump_toml,
    load_config,
    run_metadata,
)

#: how often the truth file is read for the live view, s
TRUTH_POLL_S = 0.05


class TruthTail:
    """Complete lines appended to a JSON-lines file since the last read (a torn last line is
    kept for the next read)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._offset = 0
        self._partial = b""

    def read(self) -> list[dict[str, Any]]:
        try:
            with self.path.open("rb") as f:
                f.seek(self._offset)
                data = f.read()
        except FileNotFoundError:
            return []
        self._offset += len(data)
        lines = (self._partial + data).split(b"\n")
        self._partial = lines.pop()
        out = []
        for line in lines:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict) and "t_s" in rec:
                out.append(rec)
        return out


async def serve_truth(live: Any, path: Path) -> None:
    """Logs the board's truth on the live view as the board writes it (until cancelled)."""
    tail = TruthTail(path)
    while True:
        for rec in tail.read():
            live.log_truth(rec)
        await asyncio.sleep(TRUTH_POLL_S)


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
    live: Any = None
    truth_task: asyncio.Task[Any] | None = None
    mqtt_task: asyncio.Task[Any] | None = None
    fc_link: Any = None
    # the FC's port is bound before the board's clock starts (it waits for the daemon's port)
    fc_conn = None
    if args.fc:
        from host_daemon.api import attach_fc, open_fc_connection

        fc_conn = open_fc_connection(args.fc)
    await daemon.start()
    try:
        if fc_conn is not None:
            fc_link = attach_fc(daemon, args.fc, conn=fc_conn, log=log)
        with contextlib.suppress(ImportError):
            if args.no_recording:
                raise ImportError
            from host_daemon.api import Recorder

            recorder = Recorder(out / "recording.mcap", metadata=run_metadata(
                config=dump_toml(daemon.cfg), scenario=scenario.name, seed=args.seed,
                port=args.port))
            recorder.attach(daemon)
        if args.foxglove:
            from host_daemon.api import LiveView, parse_address

            live = LiveView(*parse_address(args.foxglove))
            live.attach(daemon)
            emit("liveview", {"url": live.url})
            if args.truth:
                truth_task = asyncio.create_task(serve_truth(live, Path(args.truth)))
        if args.mqtt:
            from host_daemon.api import attach_mqtt

            mqtt_task = attach_mqtt(daemon, args.mqtt, commands=False, log=log)
        daemon.event_listeners.append(
            lambda name, payload: emit("daemon", {"name": name, **payload})
            # (not "initialized": the scenario's own progress line says it, timed from the
            # step that asked for it, so the run's log has it once)
            if name in ("board_fault", "init_timeout", "session_reset",
                        "session_lost", "resumed_after_hold", "board_latched",
                        "implausible_hold", "daemon_failed", "fc_lost", "fc_regained")
            else None)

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
                      # the summary counts slack in the scored phases, after the
                      # initialization; the start-up slack before tensioning is apart
                      "slack_events_after_init": daemon.stats.slack_events_after_init,
                      "slack_events_before_init": daemon.stats.slack_events
                      - daemon.stats.slack_events_after_init,
                      "board_slack_onsets_after_init": daemon.stats.slack_events_after_init,
                      "link": daemon.session.counters()})
    except SessionError as e:  # another board, a foreign one, or the board gone
        emit("failed", {"error": str(e), "reason": type(e).__name__})
        return 1
    except BoardLatchedError as e:
        emit("failed", {"error": str(e), "reason": "BoardLatchedError"})
        return 1
    except ConnectionError as e:  # the port lost under a request (TransportError)
        emit("failed", {"error": str(e), "reason": type(e).__name__})
        return 1
    except (TimeoutError, RuntimeError) as e:
        emit("failed", {"error": str(e)})
        return 1
    finally:
        if truth_task is not None:
            truth_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await truth_task
        if live is not None:
            live.close()
        series.save(out / "series.json")
        if recorder is not None:
            if args.truth and Path(args.truth).exists():
                # what the board has written so far (its last lines may still be buffered)
                recorder.add_truth_file(Path(args.truth))
            recorder.close()
        if fc_link is not None:
            fc_link.close()
        elif fc_conn is not None:
            fc_conn.close()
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
    ap.add_argument("--seed", type=int, default=1,
                    help="the run's seed (the scenario's plan; the recording says it)")
    ap.add_argument("--config", type=Path)
    ap.add_argument("--mqtt")
    ap.add_argument("--foxglove", metavar="HOST:PORT", help="serve the run live to Foxglove")
    ap.add_argument("--truth", help="the emulated board's truth file, merged into the recording")
    ap.add_argument("--fc", help="the flight controller's MAVLink URL (its pose and attitude; "
                    "aecom-daemon --fc; the launcher's scenario hook gives it)")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--no-recording", action="store_true", help="no recording.mcap")
    ap.add_argument("--board-lost-timeout-s", type=float, default=5.0,
                    help="fail the run when the board stays gone this long (0 or inf: never)")
    args = ap.parse_args(argv)
    return asyncio.run(run(args))


if __name__ == "__main__":
    sys.exit(main())
