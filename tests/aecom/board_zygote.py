"""Emulated boards forked from an interpreter that imported the board once.

`python -m sim_board.cli ARGS` spends ~0.75 s importing (numpy, the plant, the firmware) before
its first tick; the defect matrix starts ~50 boards. The zygote is a process of its own that
imports `sim_board.cli` once and, single-threaded, forks one child per board: each child runs
`sim_board.cli.main(ARGS)`, the same code as the command (its own process, its own real-time
loop, pty and signal handlers; SIGTERM stops it as it stops the command). The zygote reports
the child's pid and the URL it printed, and stops and reaps it on request."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]

_ZYGOTE = r"""
import json, os, signal, sys, tempfile, time
import sim_board.cli, sim_board.defects, sim_board.board, sim_board.runner

reply = sys.stdout


def start(argv):
    fd, out = tempfile.mkstemp(prefix="aecom-zygote-")
    pid = os.fork()
    if pid == 0:  # the board
        try:
            null = os.open(os.devnull, os.O_RDWR)
            os.dup2(null, 0)
            os.dup2(fd, 1)
            os.dup2(null, 2)
            sys.stdin = open(0, closefd=False)
            sys.stdout = open(1, "w", closefd=False)
            sys.stderr = open(2, "w", closefd=False)
            code = sim_board.cli.main(argv)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 2
        except BaseException:
            code = 99
        os._exit(code)
    os.close(fd)
    deadline = time.monotonic() + 30
    url = None
    while time.monotonic() < deadline:
        with open(out) as f:
            text = f.read()
        if "\n" in text:
            url = text.split("\n", 1)[0].strip()
            break
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.005)
    os.unlink(out)
    return {"pid": pid, "url": url}


def stop(pid):
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return {"exit": os.waitstatus_to_exitcode(status)}
        time.sleep(0.005)
    os.kill(pid, signal.SIGKILL)
    _, status = os.waitpid(pid, 0)
    return {"exit": os.waitstatus_to_exitcode(status)}


for line in sys.stdin:
    req = json.loads(line)
    reply.write(json.dumps(start(req["start"]) if "start" in req else stop(req["stop"])) + "\n")
    reply.flush()
"""



def close_worker(proc: subprocess.Popen[str]) -> None:
    """Ends a worker that reads requests on its stdin: EOF, then up to 10 s, then a kill."""
    if proc.stdin is not None:
        proc.stdin.close()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()

class BoardZygote:
    """The zygote process; `board(*args)` yields a board's URL (thread-safe)."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", _ZYGOTE], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, cwd=ROOT)
        self._lock = threading.Lock()

    def _ask(self, req: dict[str, Any]) -> dict[str, Any]:
        proc = self.proc
        assert proc.stdin is not None and proc.stdout is not None
        with self._lock:
            proc.stdin.write(json.dumps(req) + "\n")
            proc.stdin.flush()
            line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the board zygote died (exit {proc.wait()})")
        out: dict[str, Any] = json.loads(line)
        return out

    @contextmanager
    def board(self, *args: str) -> Iterator[str]:
        """A board running `sim_board.cli.main(ARGS)`; yields the URL it printed first."""
        got = self._ask({"start": list(args)})
        try:
            url = got["url"]
            assert url is not None and url.startswith(("/dev/", "socket://")), (args, url)
            yield url
        finally:
            self._ask({"stop": got["pid"]})

    def close(self) -> None:
        close_worker(self.proc)
