"""Checker interpreters that stay up: `aecom.conformance`'s `main()` run once per request in a
process of its own that imported the checker once (1.2 s of imports saved per run, which on a
2-core machine is most of a short row of the defect matrix). Each run is the CLI's: the same
argument parsing, the JSON report on stdout and the text report on stderr (both captured), the
exit code; one run at a time per process, each opening and closing its own link."""

from __future__ import annotations

import json
import queue
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tests.aecom.board_zygote import close_worker

ROOT = Path(__file__).resolve().parents[2]

_WORKER = r"""
import contextlib, io, json, sys, traceback
from aecom.conformance.cli import main
reply = sys.stdout
for line in sys.stdin:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(json.loads(line))
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 2
        except BaseException:
            traceback.print_exc()
            code = 99
    reply.write(json.dumps([code, out.getvalue(), err.getvalue()]) + "\n")
    reply.flush()
"""


class CheckerProcess:
    """One checker interpreter; `run(args)` is `aecom-conformance --json - ARGS`."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", _WORKER], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, cwd=ROOT)

    def run(self, *args: str) -> tuple[int, dict[str, Any] | None, str]:
        """The exit code, the JSON report (None if none was written) and the text report."""
        proc = self.proc
        assert proc.stdin is not None and proc.stdout is not None
        proc.stdin.write(json.dumps(["--json", "-", *args]) + "\n")
        proc.stdin.flush()
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the checker process died (exit {proc.wait()})")
        code, out, err = json.loads(line)
        return code, json.loads(out) if out.strip() else None, err

    def close(self) -> None:
        close_worker(self.proc)


class CheckerPool:
    """`n` checker processes shared by threads: `with pool.checker() as c: c.run(...)`."""

    def __init__(self, n: int) -> None:
        self._all = [CheckerProcess() for _ in range(n)]
        self._free: queue.Queue[CheckerProcess] = queue.Queue()
        for c in self._all:
            self._free.put(c)

    @contextmanager
    def checker(self) -> Iterator[CheckerProcess]:
        c = self._free.get()
        try:
            yield c
        finally:
            self._free.put(c)

    def close(self) -> None:
        for c in self._all:
            c.close()
