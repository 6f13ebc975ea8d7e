"""`aecom-conformance`: the command line, the run of the checks and the report."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from dataclasses import asdict

from aecom.conformance.context import Context
from aecom.conformance.link import Link, LinkError, PortError
from aecom.conformance.registry import ALL_CHECKS, CHECKS
from aecom.conformance.report import (
    CheckResult,
    board_summary,
    json_default,
    print_report,
)
from aecom.conformance.spec import FIRST_FRAME_TIMEOUT_S, Mode
from protocol import argtypes
from protocol import messages as m
from protocol.names import finite
from protocol.release import version_line

DESCRIPTION = ("aecom-conformance: checks an AeCoM tendon board against the protocol spec over "
               "a serial port.")
#: exit status when no check failed but one was skipped (and --allow-skip was not given)
EXIT_SKIPPED = 3
#: attempts at the first HELLO (a fresh link may lose the first frames: qemu drops the guest's
#: TX until a reader is attached, a USB CDC port may enumerate late)
FIRST_PROBE_ATTEMPTS = 3


def run_check(ctx: Context, name: str) -> CheckResult:
    """Runs one check; a link failure or a bug in the check is its FAIL, not a crash."""
    check = ALL_CHECKS[name]
    start = time.monotonic()
    try:
        result = check.run(ctx)
    except LinkError:
        raise
    except Exception as e:
        result = CheckResult(name, "FAIL", f"{type(e).__name__}: {e}", "the check to complete")
    result.duration_s = time.monotonic() - start
    result.requirements = list(check.requirements)
    # leave the board in IDLE for the next check
    ctx.link.keepalive_s = None
    if ctx.session_open:
        ctx.set_mode(int(Mode.IDLE))
    return result


def preflight(ctx: Context) -> None:
    """A valid frame must arrive (telemetry flows without a host), then HELLO for the board's
    identity (retried: see FIRST_PROBE_ATTEMPTS). Raises PortError when nothing on the port
    speaks the protocol."""
    link = ctx.link
    deadline = time.monotonic() + ctx.t(FIRST_FRAME_TIMEOUT_S)
    while not link.frames and time.monotonic() < deadline:
        link.poll(deadline - time.monotonic())
    if not link.frames:
        raise PortError(
            f"no valid frame from {link.url} within {ctx.t(FIRST_FRAME_TIMEOUT_S):.1f} s "
            f"({link.dec.stats.bytes_in} bytes received): is an AeCoM board on this port, "
            "at this baud rate, and powered? (an emulated board must run in real time, "
            "not --clock lockstep or fast)")
    lockstep = [rx for rx in link.frames if isinstance(rx.msg, m.Telemetry)
                and rx.msg.status_flags & m.StatusFlag.LOCKSTEP]
    if lockstep:
        raise PortError(f"the board on {link.url} runs in lockstep (status LOCKSTEP): its clock "
                        "waits for the host, so nothing can be timed; run it in real time "
                        "(aecom-board --clock realtime)")
    for _ in range(FIRST_PROBE_ATTEMPTS):
        if ctx.hello().rx is not None:
            break
    if ctx.board_info is None:
        rx, _ = link.wait(lambda x: isinstance(x.msg, m.BoardInfo), ctx.reply_timeout)
        if rx is not None and isinstance(rx.msg, m.BoardInfo):
            ctx.board_info = rx.msg


def build_parser() -> argparse.ArgumentParser:
    ap = argtypes.ArgumentParser(
        prog="aecom-conformance", description=DESCRIPTION,
        epilog="checks, in order: " + ", ".join(CHECKS) + "; only when named in --only (they "
        "need a board fault and leave the board latched): "
        + ", ".join(n for n, c in ALL_CHECKS.items() if not c.default)
        + ". Details: docs/conformance.md")
    ap.add_argument("--version", action="version", version=version_line("aecom-conformance"))
    ap.add_argument("--port", required=True, metavar="URL", type=argtypes.port_url,
                    help="serial port or pyserial URL: /dev/ttyACM0, /dev/pts/N, socket://H:P")
    ap.add_argument("--baud", type=argtypes.int_range(1, 10_000_000), default=921600,
                    help="baud rate (default 921600; ignored by USB CDC ports, "
                    "used to size the telemetry rates tried)")
    ap.add_argument("--json", metavar="FILE|-", type=argtypes.new_file_or_dash,
                    help="write the JSON report here (- = stdout; "
                    "the text report then goes to stderr)")
    ap.add_argument("--only", metavar="CHECK,...",
                    type=argtypes.comma_list(ALL_CHECKS, "check"),
                    help="run only these checks")
    ap.add_argument("--timeout-scale", type=argtypes.finite_float(0, 100, lo_open=True),
                    default=1.0, metavar="X",
                    help="multiply every host-side timeout and wall-time tolerance (slow links, "
                    "loaded hosts); default 1")
    ap.add_argument("--allow-skip", action="store_true", help="exit 0 even when a check was "
                    f"skipped (default: exit {EXIT_SKIPPED})")
    ap.add_argument("-v", "--verbose", action="store_true", help="print every item")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.baud <= 0:
        ap.error("--baud must be > 0")
    if not args.timeout_scale > 0:
        ap.error("--timeout-scale must be > 0")
    names = list(CHECKS)
    if args.only:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in names if n not in ALL_CHECKS]
        if unknown or not names:
            ap.error(f"--only: unknown check(s) {', '.join(unknown) or '(none given)'}; "
                     f"known: {', '.join(ALL_CHECKS)}")
        names = [n for n in ALL_CHECKS if n in names]  # the documented order
    text_out = sys.stderr if args.json == "-" else sys.stdout
    started = time.time()
    t0 = time.monotonic()
    try:
        link = Link(args.port, args.baud, scale=args.timeout_scale)
    except PortError as e:
        print(f"aecom-conformance: {e}", file=sys.stderr)
        return 2
    ctx = Context(link, args.timeout_scale)
    results: list[CheckResult] = []
    link_error: str | None = None
    try:
        preflight(ctx)
        print(f"aecom-conformance: {args.port} at {args.baud} baud; "
              f"{board_summary(ctx.board_info)}", file=text_out, flush=True)
        for name in names:
            res = run_check(ctx, name)
            results.append(res)
            print_report([res], text_out, args.verbose, width=max(map(len, ALL_CHECKS)))
            text_out.flush()
    except PortError as e:
        print(f"aecom-conformance: {e}", file=sys.stderr)
        link.close()
        return 2
    except LinkError as e:
        link_error = str(e)
        print(f"aecom-conformance: link lost: {e}", file=sys.stderr)
    except KeyboardInterrupt:
        link_error = "interrupted"
        print("aecom-conformance: interrupted; leaving the board in IDLE", file=sys.stderr)
        with contextlib.suppress(Exception):
            link.keepalive_s = None
            ctx.set_mode(int(Mode.IDLE))
    finally:
        link.close()
    counts = {s: sum(r.status == s for r in results) for s in ("PASS", "FAIL", "SKIP")}
    failed = counts["FAIL"] > 0 or link_error is not None
    code = 1 if failed else (EXIT_SKIPPED if counts["SKIP"] and not args.allow_skip else 0)
    print(f"{len(results)} checks: {counts['PASS']} PASS, {counts['FAIL']} FAIL, "
          f"{counts['SKIP']} SKIP in {time.monotonic() - t0:.1f} s"
          + (" (a skipped check is not a pass: exit 3; --allow-skip to accept)"
             if code == EXIT_SKIPPED else "")
          + (f"; link lost: {link_error}" if link_error else ""), file=text_out)
    if args.json:
        report = {
            "tool": "aecom-conformance",
            "port": args.port, "baud": args.baud, "timeout_scale": args.timeout_scale,
            "started_unix_s": started, "duration_s": time.monotonic() - t0,
            "protocol": {"major": m.PROTOCOL_VERSION_MAJOR, "minor": m.PROTOCOL_VERSION_MINOR,
                         "schema_hash": m.SCHEMA_HASH},
            "board_info": ctx.board_info.to_dict() if ctx.board_info else None,
            "checks": [asdict(r) for r in results],
            "summary": {"pass": counts["PASS"], "fail": counts["FAIL"],
                        "skip": counts["SKIP"], "link_error": link_error,
                        "allow_skip": args.allow_skip},
            "exit_code": code,
        }
        text = json.dumps(finite(report), indent=2, default=json_default) + "\n"
        if args.json == "-":
            sys.stdout.write(text)
        else:
            try:
                with open(args.json, "w") as f:
                    f.write(text)
            except OSError as e:
                print(f"aecom-conformance: cannot write {args.json}: {e}", file=sys.stderr)
                return 2
    return code
