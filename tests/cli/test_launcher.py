"""`aecom run` and its board process (issue 10 item 5): the daemon side reaches the board only
through a symlink in a private folder, and a board that dies mid-run fails the run at once,
with the reason, instead of a reconnect to whatever pty takes its place."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
from pathlib import Path

import pytest


def children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(x) for x in text]
    return out


def cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []


def find_child(pid: int, module: str) -> tuple[int, list[str]]:
    for c in children(pid):
        argv = cmdline(c)
        if module in argv:
            return c, argv
    raise AssertionError(f"no {module} child of {pid}")


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc")
def test_a_board_killed_mid_run_fails_the_run_with_the_reason(tmp_path: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "aecom.cli", "run", "demo", "--out",
                             str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout is not None
        seen: list[str] = []
        for line in proc.stdout:
            seen.append(line)
            if "] start " in line:  # the scenario runs: board and daemon side are up
                break
        else:
            raise AssertionError("the run never started: " + "".join(seen))
        board_pid, board_argv = find_child(proc.pid, "sim_board.cli")
        _, daemon_argv = find_child(proc.pid, "aecom.scenario_process")
        # never a bare /dev/pts/N: the link in a private folder, and the daemon side opens it
        link = Path(board_argv[board_argv.index("--link") + 1])
        assert stat.S_IMODE(link.parent.stat().st_mode) == 0o700
        assert link.parent.stat().st_uid == os.getuid()
        assert daemon_argv[daemon_argv.index("--port") + 1] == str(link)
        assert os.readlink(link).startswith("/dev/pts/")
        os.kill(board_pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stdout = "".join(seen) + out
    assert proc.returncode != 0
    assert "died during the run" in err and "SIGKILL" in err, err
    assert "Traceback" not in err
    result = json.loads((tmp_path / "demo" / "result.json").read_text())
    assert result["status"] == "failed"
    assert "died during the run" in result["reason"]
    assert "] done " not in stdout  # the scenario was stopped, not run to its end
    assert '"status": "ok"' not in json.dumps(result)
    assert not link.exists() and not link.parent.exists()
    results = json.loads((tmp_path / "results.json").read_text())
    assert [r["status"] for r in results] == ["failed"]


def test_a_board_that_does_not_start_is_one_clear_error(tmp_path: Path) -> None:
    from aecom.cli import BoardProcess

    cmd = [sys.executable, "-m", "sim_board.cli", "--fault", "corrupt:q=1"]
    with pytest.raises(SystemExit) as info:
        BoardProcess(cmd, tmp_path / "board.log")
    msg = str(info.value)
    assert "did not start" in msg and "exit code 2" in msg and "unknown argument 'q'" in msg


def test_the_board_link_lives_in_a_private_folder_and_goes_with_the_board(
        tmp_path: Path) -> None:
    from aecom.cli import BoardProcess

    deaths: list[str] = []
    board = BoardProcess([sys.executable, "-m", "sim_board.cli", "--clock", "lockstep"],
                         tmp_path / "board.log", on_death=lambda: deaths.append("x"))
    try:
        assert board.url == str(board.link) and board.pty.startswith("/dev/pts/")
        assert stat.S_IMODE(board.dir.stat().st_mode) == 0o700
        board.proc.send_signal(signal.SIGKILL)
        board._watcher.join(timeout=30)
        assert deaths == ["x"] and board.died
        assert board.reason is not None and "killed by SIGKILL" in board.reason
        assert not os.path.lexists(board.link)  # no dangling link to a reusable /dev/pts/N
    finally:
        board.stop()
    assert not board.dir.exists()
    # a board stopped on purpose is not a death
    quiet: list[str] = []
    board = BoardProcess([sys.executable, "-m", "sim_board.cli", "--clock", "lockstep"],
                         tmp_path / "board2.log", on_death=lambda: quiet.append("x"))
    board.stop()
    board._watcher.join(timeout=30)
    assert quiet == [] and board.reason is None and not board.dir.exists()
