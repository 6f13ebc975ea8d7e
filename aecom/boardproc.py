"""The emulated board as a child process: the one way the launcher, the campaign, the tests and
the benchmarks start `python -m sim_board.cli` and learn where to reach it.

    with launch_board("--clock", "lockstep", "--seed", "2", truth=out / "truth.jsonl") as board:
        run_host(board.url)          # the URL the board printed first (pty, --link or socket://)
    board.stats                      # its BOARD_STATS line, parsed (None if it printed none)

The board prints the URL a host opens as its first line of stdout; `BoardProcess` waits for it
with a timeout and raises `BoardStartError` (with the board's last stderr line or its exit
status, and the command) when it does not come. The board's stderr goes to `log_path` (or a
file in the process's own 0700 folder). `private_link=True` gives the pty a symlink in that
folder, never a bare /dev/pts/N another process could be handed. A thread waits on the process:
if it dies before `stop`, the link is removed at once (a reconnect finds nothing rather than a
reused pty), `reason` says why and `on_death` runs. `stop` ends it by its PID (SIGTERM, then
SIGKILL), parses BOARD_STATS and removes the folder.

Only the process is started here: nothing of `sim_board` is imported (aecom's room).
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

#: the board's command-line module
BOARD_MODULE = "sim_board.cli"
#: how long a board may take to print its URL (a loaded machine imports numpy slowly)
START_TIMEOUT_S = 60.0
#: how long `stop` waits after SIGTERM before SIGKILL
STOP_TIMEOUT_S = 20.0
#: `aecom-board --firmware` (sim_board.firmware_c.FIRMWARES; aecom does not import sim_board,
#: tests/aecom/test_run.py checks the two agree)
FIRMWARES = ("py", "c", "c-host")
STATS_PREFIX = "BOARD_STATS "


class BoardStartError(RuntimeError):
    """The emulated board did not print its URL: why, and the command."""


def board_command(*args: str, python: str = sys.executable) -> list[str]:
    """`python -m sim_board.cli ARGS...`"""
    return [python, "-m", BOARD_MODULE, *args]


def _option(cmd: Sequence[str], flag: str) -> str | None:
    """The value of `flag` in `cmd` (the last one given), or None."""
    value = None
    for i, arg in enumerate(cmd[:-1]):
        if arg == flag:
            value = cmd[i + 1]
    return value


def parse_board_stats(text: str) -> dict[str, Any] | None:
    """The last `BOARD_STATS {json}` line of a board's stderr, or None."""
    stats: dict[str, Any] | None = None
    for line in text.splitlines():
        if line.startswith(STATS_PREFIX):
            with contextlib.suppress(json.JSONDecodeError):
                stats = json.loads(line[len(STATS_PREFIX):])
    return stats


class BoardProcess:
    """One emulated board process, started from `cmd` (see `board_command`); a context
    manager that stops it on exit."""

    def __init__(self, cmd: Sequence[str], log_path: Path | None = None, *,
                 on_death: Callable[[], None] | None = None, private_link: bool = False,
                 start_timeout_s: float = START_TIMEOUT_S, cwd: Path | None = None) -> None:
        self.cmd = list(cmd)
        self.dir = Path(tempfile.mkdtemp(prefix="aecom-board-"))  # 0700, this user's
        self.link: Path | None = None
        if private_link:
            if "--tcp" in self.cmd:
                raise ValueError("private_link is for a pty board, not --tcp")
            self.link = self.dir / "port"
            self.cmd += ["--link", str(self.link)]
        self.log_path = log_path if log_path is not None else self.dir / "board.log"
        #: the truth file the board writes (its --truth), if any
        self.truth_path: Path | None = (Path(t) if (t := _option(self.cmd, "--truth"))
                                        else None)
        self.reason: str | None = None
        self.on_death = on_death
        self.stats: dict[str, Any] | None = None
        self._stopping = False
        self._died = threading.Event()
        with self.log_path.open("w") as log:
            self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=log, cwd=cwd)
        url = self._first_line(start_timeout_s)
        if not url or (self.link is not None and url != str(self.link)):
            why = self.last_words() if url is not None else \
                f"no URL within {start_timeout_s:g} s"
            self._kill()
            self.stop()
            raise BoardStartError(f"the emulated board did not start ({why}; "
                                  f"{' '.join(self.cmd)})")
        #: what a host opens: the pty's path, the --link path or socket://HOST:PORT
        self.url: str = url
        #: the pty behind a link (else the URL itself)
        self.pty = os.readlink(self.link) if self.link is not None else url
        self._watcher = threading.Thread(target=self._watch, name="board-watch", daemon=True)
        self._watcher.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _first_line(self, timeout_s: float) -> str | None:
        """The first stdout line, stripped; "" if the board ended first, None on timeout."""
        assert self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        buf = b""
        deadline = time.monotonic() + timeout_s
        while b"\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([fd], [], [], left)
            if not ready:
                continue
            chunk = os.read(fd, 4096)
            if not chunk:  # EOF: it exited (its status is wanted for the message)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.proc.wait(timeout=10)
                return ""
            buf += chunk
        return buf.split(b"\n", 1)[0].decode(errors="replace").strip()

    def last_words(self) -> str:
        """The board's last stderr line (its counters excluded), or its exit status."""
        text = self.log_path.read_text(errors="replace") if self.log_path.exists() else ""
        lines = [ln.strip() for ln in text.splitlines()
                 if ln.strip() and not ln.startswith(STATS_PREFIX)]
        rc = self.proc.poll()
        status = ("still running" if rc is None else
                  f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exit code {rc}")
        return f"{status}: {lines[-1]}" if lines else status

    def stderr_lines(self) -> list[str]:
        """The board's stderr so far."""
        return self.log_path.read_text(errors="replace").splitlines() \
            if self.log_path.exists() else []

    def _watch(self) -> None:
        self.proc.wait()
        if self._stopping:
            return
        if self.link is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.link)
        self.reason = f"the emulated board died during the run: {self.last_words()}"
        self._died.set()
        if self.on_death is not None:
            self.on_death()

    @property
    def died(self) -> bool:
        """True if the board ended before `stop` was called."""
        return self._died.is_set()

    def _kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def stop(self) -> dict[str, Any] | None:
        """Ends the board by its PID (if still running), removes its folder; its BOARD_STATS."""
        self._stopping = not self._died.is_set()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self._kill()
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        if self.log_path.exists():
            self.stats = parse_board_stats(self.log_path.read_text(errors="replace"))
        shutil.rmtree(self.dir, ignore_errors=True)
        return self.stats

    def __enter__(self) -> BoardProcess:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()


def launch_board(*args: str, truth: Path | None = None, log_path: Path | None = None,
                 on_death: Callable[[], None] | None = None, private_link: bool = False,
                 start_timeout_s: float = START_TIMEOUT_S, cwd: Path | None = None
                 ) -> BoardProcess:
    """Starts `python -m sim_board.cli ARGS...` (with `--truth TRUTH` if given) and returns it
    once it has printed its URL; `BoardStartError` if it does not."""
    extra = ["--truth", str(truth)] if truth is not None else []
    return BoardProcess(board_command(*args, *extra), log_path, on_death=on_death,
                        private_link=private_link, start_timeout_s=start_timeout_s, cwd=cwd)
