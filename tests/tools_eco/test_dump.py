"""`aecom-dump`: the wire sniffer, on the demo's byte capture and live as a tap between a
running emulated board and a daemon (the daemon on the tap's pty)."""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from aecom import dump
from aecom.boardproc import launch_board
from protocol import messages as m
from protocol.framing import FrameEncoder

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "demo_board_tx.bin"


def run_dump(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = dump.main(list(argv))
        except SystemExit as e:
            code = int(e.code or 0)
    return code, out.getvalue(), err.getvalue()


def json_lines(text: str) -> list[dict[str, Any]]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def telemetry(**kw: Any) -> m.Telemetry:
    base: dict[str, Any] = dict(
        board_time_us=4000, tendon_torque=[600, 612, 0, -3], motor_position=[1500, 0, 0, 0],
        motor_velocity=[-250, 0, 0, 0], ee_accel=[0, 0, 8192], ee_gyro=[0, 0, 0],
        base_accel=[0, 0, 8192], base_gyro=[0, 0, 0], mode=m.Mode.TORQUE,
        status_flags=m.StatusFlag.SESSION_OPEN | m.StatusFlag.SLACK_T3, fault_flags=0,
        last_command_seq=7, last_command_age_us=250, round_trip_us=800,
        tick_duration_us=38, missed_ticks=0)
    base.update(kw)
    return m.Telemetry(**base)


def test_fields_are_in_physical_units_with_names() -> None:
    f = dump.physical_fields(telemetry())
    assert f["tendon_torque"] == pytest.approx([0.06, 0.0612, 0.0, -0.0003])
    assert f["motor_position"][0] == pytest.approx(1.5)        # rad
    assert f["motor_velocity"][0] == pytest.approx(-0.25)      # rad/s
    assert f["ee_accel"][2] == pytest.approx(9.8067, abs=1e-3)  # 8192 LSB = 1 g
    assert f["mode"] == "TORQUE"
    assert f["status_flags"] == "SLACK_T3|SESSION_OPEN"
    assert f["fault_flags"] == "0"
    assert f["board_time_us"] == 4000 and isinstance(f["board_time_us"], int)
    nack = dump.physical_fields(m.Nack(command_id=m.SetMode.MSG_ID, command_seq=3,
                                       error=m.Error.FAULT_PERSISTS, detail=1))
    assert nack["command_id"] == "SET_MODE" and nack["error"] == "FAULT_PERSISTS"
    line = dump.format_frame(1.5, m.Direction.BOARD_TO_HOST, 17, telemetry())
    assert "B>H #17  TELEMETRY" in line
    assert "tendon_torque=[0.06, 0.0612, 0, -0.0003] N*m" in line
    assert "mode=TORQUE" in line


def test_the_demo_capture_decodes_frame_by_frame() -> None:
    code, out, _ = run_dump(str(FIXTURE))
    assert code == 0
    lines = out.splitlines()
    frames = [ln for ln in lines if not ln.startswith("--")]
    assert "BOARD_INFO" in frames[0] and "board_id=0xAEC00001" in frames[0]
    assert "reset_cause=POWER_ON" in frames[0] and "tick_rate_hz=1000 Hz" in frames[0]
    assert "ACK command_id=HELLO" in out
    n_tele = sum(" TELEMETRY " in ln for ln in frames)
    assert n_tele > 5000
    # the byte offsets are the frames' own: consecutive telemetry frames 72 bytes apart
    offsets = [int(ln.split()[0].lstrip("@")) for ln in frames if " TELEMETRY " in ln]
    assert offsets[1] - offsets[0] == m.Telemetry.PAYLOAD_SIZE + m.FRAME_OVERHEAD
    assert offsets[-1] + 72 <= FIXTURE.stat().st_size
    totals = lines[-1]
    assert totals.startswith(f"-- {FIXTURE} decoder totals:")
    assert f"frames_ok {len(frames)}" in totals and "bad_crc 0" in totals


def test_json_lines_carry_physical_and_raw_values(tmp_path: Path) -> None:
    code, out, _ = run_dump("--json", "--only", "TELEMETRY", str(FIXTURE))
    assert code == 0
    objs = json_lines(out)
    frames = [o for o in objs if o["event"] == "frame"]
    assert frames and {o["name"] for o in frames} == {"TELEMETRY"}
    first = frames[0]
    assert first["dir"] == "board_to_host" and first["id"] == m.Telemetry.MSG_ID
    assert first["fields"]["tendon_torque"] == pytest.approx(
        [r * 1e-4 for r in first["raw"]["tendon_torque"]])
    # physical accelerations: the IMUs read about 1 g
    assert 9.0 < first["fields"]["ee_accel"][2] < 10.6
    totals = [o for o in objs if o["event"] == "totals"]
    assert len(totals) == 1 and totals[0]["counters"]["frames_ok"] > len(frames)  # --only


def test_damage_in_a_capture_is_counted_as_it_happens(tmp_path: Path) -> None:
    enc = FrameEncoder()
    good = [enc.encode(telemetry(board_time_us=4000 * k)) for k in range(3)]
    bad = bytearray(enc.encode(telemetry(board_time_us=12000)))
    bad[10] ^= 0x40  # a flipped bit: bad CRC
    capture = tmp_path / "c.bin"
    capture.write_bytes(b"\x00\x13noise" + good[0] + good[1] + bytes(bad) + good[2]
                        + enc.encode(telemetry(board_time_us=20000)))
    code, out, _ = run_dump("--json", str(capture))
    assert code == 0
    objs = json_lines(out)
    frames = [o for o in objs if o["event"] == "frame"]
    assert [o["fields"]["board_time_us"] for o in frames] == [0, 4000, 8000, 20000]
    assert frames[0]["offset"] == 7  # after the 7 bytes of noise
    decoder = [o for o in objs if o["event"] == "decoder"]
    assert decoder and decoder[-1]["counters"]["bad_crc"] == 1
    assert decoder[-1]["counters"]["frames_lost"] == 1  # the damaged frame's sequence number
    totals = objs[-1]
    assert totals["event"] == "totals" and totals["counters"]["frames_ok"] == 4


def test_neither_or_both_sources_is_a_usage_error(tmp_path: Path) -> None:
    code, _, err = run_dump()
    assert code == 2 and "either --port" in err
    code, _, err = run_dump("--port", "/dev/null", str(FIXTURE))
    assert code == 2 and "either --port" in err


def _read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    assert ready, "aecom-dump printed no first line"
    return proc.stdout.readline()


def test_live_tap_between_a_running_board_and_a_daemon(tmp_path: Path) -> None:
    """The daemon runs on the tap's pty: it initializes the arm through the tap, and the tap
    decodes both directions without a rejected byte; every setpoint names a telemetry frame
    the tap saw go the other way."""
    link = tmp_path / "tap"
    stats = tmp_path / "stats.json"
    with launch_board("--clock", "lockstep", "--seed", "4", private_link=True) as board:
        tap = subprocess.Popen([sys.executable, "-m", "aecom.dump", "--port", board.url,
                                "--link", str(link), "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            first = json.loads(_read_line(tap, 60))
            assert first["event"] == "tap" and first["port"] == str(link)
            assert os.readlink(link) == first["pty"]
            daemon = subprocess.run(
                [sys.executable, "-m", "host_daemon.cli", "--port", str(link), "--init",
                 "--duration-s", "4", "--log-format", "json", "--stats-json", str(stats)],
                capture_output=True, text=True, timeout=120)
            assert daemon.returncode == 0, daemon.stderr[-2000:]
            assert '"event": "initialized"' in daemon.stderr, daemon.stderr
        finally:
            tap.send_signal(signal.SIGINT)
            out, err = tap.communicate(timeout=30)
    assert tap.returncode == 0, err
    objs = json_lines(out)
    frames = [o for o in objs if o["event"] == "frame"]
    b2h = [o for o in frames if o["dir"] == "board_to_host"]
    h2b = [o for o in frames if o["dir"] == "host_to_board"]
    names_h2b = {o["name"] for o in h2b}
    assert {"HELLO", "SET_PARAMETERS", "SET_MODE", "TORQUE_SETPOINT"} <= names_h2b
    assert {"BOARD_INFO", "ACK", "TELEMETRY"} <= {o["name"] for o in b2h}
    assert h2b[0]["name"] == "HELLO"
    acks = [o for o in b2h if o["name"] == "ACK"]
    assert any(a["fields"]["command_id"] == "HELLO" for a in acks)
    tele_seqs = {o["seq"] for o in b2h if o["name"] == "TELEMETRY"}
    setpoints = [o for o in h2b if o["name"] == "TORQUE_SETPOINT"]
    assert len(setpoints) > 100
    assert all(sp["raw"]["telemetry_seq"] in tele_seqs for sp in setpoints)
    totals = {o["dir"]: o["counters"] for o in objs if o["event"] == "totals"}
    assert set(totals) == {"board>host", "host>board"}
    for counters in totals.values():
        assert counters["bad_crc"] == counters["garbage_bytes"] == 0
        assert counters["frames_lost"] == 0
    assert totals["host>board"]["frames_ok"] == len(h2b)
    # the daemon read through the tap every frame the tap saw after it opened the port
    link_counters = json.loads(stats.read_text())["link"]
    assert 0 < link_counters["frames_ok"] <= totals["board>host"]["frames_ok"]
    assert link_counters["bad_crc"] == 0
    assert not link.exists()  # the tap removed its link


def test_tap_on_a_missing_port_is_one_line_exit_2(tmp_path: Path) -> None:
    code, _, err = run_dump("--port", "socket://127.0.0.1:1", "--link", str(tmp_path / "p"))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--port" in err
    assert not (tmp_path / "p").exists()
    _ = time  # (the live test's timing is the subprocess's timeout, never asserted)


def test_docs_spy_recipe_the_daemon_logs_and_aecom_dump_decodes(tmp_path: Path) -> None:
    """docs/sniffer.md: `aecom-daemon --port 'spy://PORT?file=wire.txt'`, then
    `aecom-dump --spy wire.txt`: both directions, every byte the daemon read."""
    wire, stats = tmp_path / "wire.txt", tmp_path / "stats.json"
    with launch_board("--clock", "lockstep", "--seed", "6", private_link=True) as board:
        run = subprocess.run([sys.executable, "-m", "host_daemon.cli", "--port",
                              f"spy://{board.url}?file={wire}", "--init", "--duration-s", "3",
                              "--stats-json", str(stats)],
                             capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    code, out, err = run_dump("--json", "--spy", str(wire))
    assert code == 0, err
    objs = json_lines(out)
    totals = {o["dir"]: o["counters"] for o in objs if o["event"] == "totals"}
    link = json.loads(stats.read_text())["link"]
    assert totals["board>host"]["bytes_in"] == link["bytes_in"]
    assert totals["board>host"]["frames_ok"] == link["frames_ok"]
    assert totals["host>board"]["frames_ok"] > 100 and totals["host>board"]["bad_crc"] == 0
    frames = [o for o in objs if o["event"] == "frame"]
    assert frames[0]["name"] == "HELLO" and frames[0]["dir"] == "host_to_board"
    times = [o["t_s"] for o in frames]  # the spy's own clock, in file order
    assert all(b >= a for a, b in itertools.pairwise(times)) and times[-1] > 1.0
    code, _, err = run_dump("--spy", str(FIXTURE))
    assert code == 2 and "no RX/TX lines" in err


@pytest.mark.skipif(shutil.which("socat") is None, reason="socat is not installed")
def test_docs_socat_recipe_captures_both_directions(tmp_path: Path) -> None:
    """docs/sniffer.md: socat between the board's port and a pty for the daemon, -r/-R
    writing each direction's bytes; aecom-dump decodes both files."""
    h2b, b2h, tap = tmp_path / "h2b.bin", tmp_path / "b2h.bin", tmp_path / "tap"
    with launch_board("--clock", "lockstep", "--seed", "7", private_link=True) as board:
        socat = subprocess.Popen(["socat", "-r", str(h2b), "-R", str(b2h),
                                  f"PTY,link={tap},raw,echo=0", f"{board.url},raw,echo=0"],
                                 stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 20
            while not tap.exists():
                assert time.monotonic() < deadline, "socat made no pty"
                time.sleep(0.05)
            run = subprocess.run([sys.executable, "-m", "host_daemon.cli", "--port", str(tap),
                                  "--init", "--duration-s", "3"],
                                 capture_output=True, text=True, timeout=120)
        finally:
            socat.terminate()
            socat.wait(timeout=10)
    assert run.returncode == 0, run.stderr[-2000:]
    code, out, err = run_dump("--json", str(b2h), str(h2b))
    assert code == 0, err
    objs = json_lines(out)
    names = {(o["dir"], o["name"]) for o in objs if o["event"] == "frame"}
    assert {("board_to_host", "BOARD_INFO"), ("board_to_host", "TELEMETRY"),
            ("host_to_board", "HELLO"), ("host_to_board", "TORQUE_SETPOINT")} <= names
    for t in (o for o in objs if o["event"] == "totals"):
        assert t["counters"]["bad_crc"] == t["counters"]["garbage_bytes"] == 0
