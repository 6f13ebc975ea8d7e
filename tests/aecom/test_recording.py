"""aecom.recording / replay / figures: MCAP recordings read back by an independent reader
(rosbags), crash safety under SIGKILL, and the figures."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import structlog
from mcap_ros2._dynamic import serialize_dynamic
from rosbags.highlevel import AnyReader, AnyReaderError

from aecom.figures import make_figures, slack_onsets
from aecom.replay import load_recording, main, topic_counts
from host_daemon.config import load_config
from host_daemon.control import ArmState
from host_daemon.daemon import Daemon
from host_daemon.kinematics import forward_kinematics, rotation_b_e
from host_daemon.recording import (
    TOPICS,
    Recorder,
    Snapshot,
    iter_messages,
    quat_from_rot,
    recover,
)
from host_daemon.ros2msgs import _DICT_BUILDERS, _FAST_ENCODERS, _Frame
from protocol import messages as m
from tests.host_daemon.conftest import BoardProcess, start_board

G = 9.81
RATE = 250.0
PER_FRAME = ("/aecom/imu/ee", "/aecom/imu/base", "/aecom/ee_pose", "/aecom/ee_pose_world",
             "/tf", "/aecom/tendons", "/aecom/controller")


def synthetic_snapshot(i: int, rate: float = RATE) -> Snapshot:
    """Frame i of a made-up swing: theta = 0.5 sin(t), phi = 1, a slack blip every 100."""
    t = i / rate
    th = 0.5 * math.sin(t)
    st = ArmState(time_s=t, theta_rad=th, phi_rad=1.0,
                  torque_nm=(0.05 + 0.01 * math.sin(t), 0.06, 0.07, 0.08),
                  motor_angle_rad=(0.1 * t, 0.0, -0.1 * t, 0.0),
                  motor_velocity_rad_s=(0.1, 0.0, -0.1, 0.0), mode=3,
                  status_flags=0b0101 if i % 100 == 50 else 0, fault_flags=0,
                  ee_pos_b_m=forward_kinematics(th, 1.0, 0.4), ee_roll_rad=0.01,
                  ee_pitch_rad=th, telemetry_seq=i & 0xFF, samples=i + 1)
    return Snapshot(state=st, ee_gyro_rad_s=(0.0, 0.5 * math.cos(t), 0.0),
                    ee_accel_m_s2=(0.0, 0.0, G), base_gyro_rad_s=(0.0, 0.0, 0.0),
                    base_accel_m_s2=(0.01, -0.02, G), q_ee_wxyz=(1.0, 0.0, 0.0, 0.0),
                    q_base_wxyz=(1.0, 0.0, 0.0, 0.0), theta_d=0.5, phi_d=1.0,
                    controller="cascaded", run_mode="run", initialized=True,
                    uav_position_m=(1.0, 2.0, 3.0), uav_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
                    board_time_us=i * 4000)


def truth_line(i: int) -> dict[str, Any]:
    t = i / 50.0
    th = 0.5 * math.sin(t)
    return {"t_s": t, "theta_rad": th + 0.01, "phi_rad": 1.0,
            "ee_pos_b_m": list(forward_kinematics(th + 0.01, 1.0, 0.4)),
            "ee_quat_b_wxyz": [1.0, 0.0, 0.0, 0.0], "ee_pos_w_m": [0.0, 0.0, -0.45],
            "ee_quat_w_wxyz": [0.0, 1.0, 0.0, 0.0], "joint_angles_rad": [0.0] * 10,
            "tension_n": [5.0, 6.0, 7.0, 8.0], "slack": [False, i == 20, False, False],
            "payload_kg": 0.26, "mode": 3, "resets": 0}


def write_synthetic(path: Path, frames: int = 1000, **kw: Any) -> Recorder:
    truth = path.parent / "synthetic_truth.jsonl"
    with truth.open("w") as f:
        for i in range(round(frames / RATE * 50)):
            f.write(json.dumps(truth_line(i)) + "\n")
        f.write('{"t_s": 99, "theta_ra')  # a torn last line, as a killed board leaves it
    rec = Recorder(path, **kw)
    rec.record_event("started", {"controller": "cascaded"}, t_s=0.0)
    for i in range(frames):
        rec.record(synthetic_snapshot(i))
        if i == frames // 2:
            rec.record_event("initialized", {"after_s": 1.5})
    rec.add_truth_file(truth)
    rec.close()
    return rec


def rosbags_messages(path: Path) -> tuple[dict[str, tuple[str, int]], dict[str, list[Any]]]:
    """Per topic (msgtype, count) and the decoded messages, read with rosbags."""
    conns: dict[str, tuple[str, int]] = {}
    msgs: dict[str, list[Any]] = {}
    with AnyReader([path]) as reader:
        for c in reader.connections:
            conns[c.topic] = (c.msgtype, c.msgcount)
        for c, ts, raw in reader.messages():
            msg = reader.deserialize(raw, c.msgtype)
            msgs.setdefault(c.topic, []).append((ts, msg))
    return conns, msgs


def stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


# ------------------------------------------------------------------------------------------------
# synthetic recordings
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("layout", ["bag", "file.mcap"])
def test_synthetic_run_reads_back_with_rosbags(tmp_path: Path, layout: str) -> None:
    path = tmp_path / layout
    rec = write_synthetic(path, frames=1000)
    if layout == "bag":
        assert (path / "metadata.yaml").exists() and (path / "bag_0.mcap").exists()
    conns, msgs = rosbags_messages(path)
    assert set(conns) == set(TOPICS)
    for topic, (schema, _) in TOPICS.items():
        assert conns[topic][0] == schema
    for topic in PER_FRAME:
        assert conns[topic][1] == 1000 == len(msgs[topic]), topic
    assert conns["/aecom/events"][1] == 2
    assert conns["/aecom/truth"][1] == len(msgs["/aecom/truth"]) == 200  # torn line skipped
    assert rec.counts["/aecom/truth/ee_pose"] == 200

    ts, imu = msgs["/aecom/imu/ee"][10]
    assert ts == stamp_ns(imu) == round(10 / RATE * 1e9)
    assert imu.header.frame_id == "imu_ee"
    assert imu.linear_acceleration.z == pytest.approx(G)
    assert imu.angular_velocity.y == pytest.approx(0.5 * math.cos(10 / RATE))
    _, base = msgs["/aecom/imu/base"][10]
    assert (base.header.frame_id, base.linear_acceleration.y) == ("imu_base", -0.02)

    _, tend = msgs["/aecom/tendons"][50]
    assert list(tend.slack) == [True, False, True, False] and tend.status_flags == 0b0101
    assert tend.torque_nm[3] == 0.08 and tend.mode_name == "TORQUE"
    assert tend.board_time_us == 200_000

    _, ctl = msgs["/aecom/controller"][400]
    assert ctl.theta == pytest.approx(0.5 * math.sin(400 / RATE))
    assert (ctl.controller, ctl.run_mode, bool(ctl.initialized)) == ("cascaded", "run", True)
    ex = math.sin(0.5) * math.cos(1.0) - math.sin(ctl.theta) * math.cos(1.0)
    assert ctl.e_x == pytest.approx(ex)

    # poses: B, and W = T_W^V T_V^B T_B^E with the UAV at (1, 2, 3), level
    _, pose = msgs["/aecom/ee_pose"][400]
    p = forward_kinematics(ctl.theta, 1.0, 0.4)
    assert pose.header.frame_id == "B"
    assert [pose.pose.position.x, pose.pose.position.y, pose.pose.position.z] == \
        pytest.approx(list(p))
    q = quat_from_rot(rotation_b_e(ctl.theta, 1.0))
    assert [pose.pose.orientation.w, pose.pose.orientation.x] == pytest.approx([q[0], q[1]])
    _, world = msgs["/aecom/ee_pose_world"][400]
    assert world.header.frame_id == "W"
    assert [world.pose.position.x, world.pose.position.y, world.pose.position.z] == \
        pytest.approx([1.0 + p[0], 2.0 - p[1], 3.0 - 0.05 - p[2]])

    _, tf = msgs["/tf"][0]
    edges = [(x.header.frame_id, x.child_frame_id) for x in tf.transforms]
    assert edges[:3] == [("W", "V"), ("V", "B"), ("B", "E")]
    assert tf.transforms[1].transform.rotation.x == 1.0  # R_V^B = Rx(pi)
    assert tf.transforms[1].transform.translation.z == -0.05

    events = [json.loads(m.data) for _, m in msgs["/aecom/events"]]
    assert [e["event"] for e in events] == ["started", "initialized"]
    assert events[1]["payload"] == {"after_s": 1.5}
    assert events[1]["t_s"] == pytest.approx(500 / RATE)

    ts, truth = msgs["/aecom/truth"][20]
    assert ts == round(20 / 50 * 1e9) and list(truth.slack) == [False, True, False, False]
    assert list(truth.tension_n) == [5.0, 6.0, 7.0, 8.0] and truth.payload_kg == 0.26

    # our own loader agrees with rosbags
    arr = load_recording(path)
    assert bool(arr["meta.complete"]) and str(arr["meta.error"]) == ""
    assert topic_counts(arr) == {t: c for t, (_, c) in conns.items()}
    assert arr["controller.theta"][400] == ctl.theta
    assert arr["tendons.slack"].shape == (1000, 4)
    assert arr["truth.ee_pos_b_m"].shape == (200, 3)
    assert np.all(np.diff(arr["imu_ee.t"]) > 0)


def test_fast_cdr_encoders_match_mcap_ros2_byte_for_byte() -> None:
    encoders = {name: serialize_dynamic(schema, text)[schema]
                for name, (schema, text) in TOPICS.items()}
    dict_of = dict(_DICT_BUILDERS)
    for i in (0, 50, 377):
        snap = synthetic_snapshot(i)
        snap.theta_d = math.nan if i == 0 else snap.theta_d  # NaN targets encode too
        snap.controller, snap.run_mode = "config_pi", "init"
        frame = _Frame(t=round(i / RATE * 1e9), snap=snap, q_b_e=(0.9, 0.1, -0.2, 0.3),
                       p_w_e=(0.1, 0.2, -0.4), q_w_e=(0.0, 1.0, 0.0, 0.0), e_x=0.01,
                       e_y=-0.02, base_offset_m=0.05)
        for topic, fast in _FAST_ENCODERS:
            assert fast(frame) == encoders[topic](dict_of[topic](frame)), (topic, i)


def test_fast_and_generic_recordings_are_identical(tmp_path: Path) -> None:
    write_synthetic(tmp_path / "fast.mcap", frames=300)
    write_synthetic(tmp_path / "slow.mcap", frames=300, fast_cdr=False)

    def msgs(p: Path) -> list[tuple[str, int, bytes]]:
        return [(c.topic, m.log_time, m.data) for _, c, m in iter_messages(p)]
    assert msgs(tmp_path / "fast.mcap") == msgs(tmp_path / "slow.mcap")


def test_truncated_files_read_up_to_the_last_complete_chunk(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    write_synthetic(path, frames=800, chunk_size=16 * 1024)
    data = path.read_bytes()
    full = load_recording(path)
    n_full = int(full["meta.messages"])
    assert bool(full["meta.complete"]) and int(full["meta.chunks"]) >= 5
    last = -1
    for cut in np.linspace(0, len(data) - 1, 15).astype(int):
        part = tmp_path / f"cut_{cut}.mcap"
        part.write_bytes(data[:cut])
        arr = load_recording(part)  # never raises
        n = int(arr["meta.messages"])
        assert not bool(arr["meta.complete"])
        assert last <= n <= n_full
        last = n
        if "controller.t" in arr:  # what was read is exactly a prefix of the full recording
            k = len(arr["controller.t"])
            assert np.array_equal(arr["controller.theta"], full["controller.theta"][:k])
    assert last > 0.8 * n_full


# ------------------------------------------------------------------------------------------------
# SIGKILL
# ------------------------------------------------------------------------------------------------

CHILD = r"""
import sys, time
from host_daemon.recording import Recorder
from tests.aecom.test_recording import synthetic_snapshot
rec = Recorder(sys.argv[1], chunk_size=64 * 1024)
print("ready", flush=True)
i = 0
while True:
    rec.record(synthetic_snapshot(i))
    if i % 1000 == 0:
        rec.record_event("tick", {"i": i})
    i += 1
"""


def test_sigkill_leaves_a_readable_recording(tmp_path: Path) -> None:
    bag = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(bag)], stdout=subprocess.PIPE,
                            text=True, cwd=Path(__file__).resolve().parents[2])
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        mcap = bag / "killed_0.mcap"
        end = time.monotonic() + 30
        while time.monotonic() < end and (not mcap.exists() or mcap.stat().st_size < 600_000):
            assert proc.poll() is None, "the recorder died on its own"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL

    arr = load_recording(bag)
    assert not bool(arr["meta.complete"])
    counts = topic_counts(arr)
    n = counts["/aecom/controller"]
    assert n > 1000 and int(arr["meta.chunks"]) >= 5
    # whole frames but for the one the last complete chunk cut
    assert all(abs(counts[t] - n) <= 1 for t in PER_FRAME)
    assert counts["/aecom/events"] >= 2
    t = arr["controller.time_s"]
    assert np.array_equal(t, np.arange(len(t)) / RATE)
    assert np.allclose(arr["controller.theta"], 0.5 * np.sin(t))
    assert np.allclose(arr["imu_ee.accel"][:, 2], G)

    # rosbags needs the summary and footer: it refuses the torn file...
    assert (bag / "metadata.yaml").exists()  # the provisional one, written at the start
    for torn in (bag, bag / "killed_0.mcap"):
        with pytest.raises(AnyReaderError, match="magic"), AnyReader([torn]) as r:
            list(r.messages())
    # ...and reads all of it once recover() has rewritten the complete chunks
    fixed = tmp_path / "recovered"
    res = recover(bag, fixed)
    assert res.messages == int(arr["meta.messages"])
    conns, msgs = rosbags_messages(fixed)
    assert conns["/aecom/controller"][1] == n == len(msgs["/aecom/controller"])
    assert msgs["/aecom/controller"][-1][1].theta == arr["controller.theta"][-1]


# ------------------------------------------------------------------------------------------------
# replay
# ------------------------------------------------------------------------------------------------

def test_replay_cli_writes_the_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    path = tmp_path / "run.mcap"
    write_synthetic(path, frames=800)
    out = tmp_path / "figs"
    assert main([str(path), "--out", str(out)]) == 0
    assert "complete" in capsys.readouterr().out
    import matplotlib.image as mpimg

    for name in ("configuration.png", "torques.png", "ee_position.png"):
        p = out / name
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.stat().st_size > 15_000, name
        img = mpimg.imread(p)
        assert img.shape[0] > 300 and img.shape[1] > 600
        assert float(img[..., :3].std()) > 0.05, f"{name} looks blank"
    assert main([str(tmp_path / "nothing.mcap")]) == 2


def test_figures_mark_slack_onsets() -> None:
    slack = np.zeros((10, 4), dtype=bool)
    slack[3:6, 0] = True
    slack[8:, 2] = True
    onsets = slack_onsets(slack)
    assert [list(x) for x in onsets] == [[3], [], [8], []]


def test_aecom_tooling_never_imports_the_board() -> None:
    code = ("import sys, host_daemon.recording, aecom.replay, aecom.figures; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'firmware_py', 'sim_board'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parents[2])
    assert out.stdout.strip() == "[]"


# ------------------------------------------------------------------------------------------------
# a real run: the emulated board in its own process, the daemon on its pty
# ------------------------------------------------------------------------------------------------

@pytest.fixture
def boards() -> Iterator[list[BoardProcess]]:
    started: list[BoardProcess] = []
    yield started
    for b in started:
        b.stop()


async def test_real_run_on_the_emulated_board(tmp_path: Path, boards: list[BoardProcess]
                                              ) -> None:
    board = start_board(tmp_path, "--clock", "lockstep", "--seed", "3")
    boards.append(board)
    cfg = load_config()
    daemon = Daemon(board.url, cfg, logger=structlog.get_logger("test"))
    bag = tmp_path / "run"
    rec = Recorder(bag)
    rec.attach(daemon)
    await daemon.start()
    try:
        await daemon.set_run_mode("init")
        assert await daemon.wait_for(lambda: daemon.state.time_s > 3.0, 60)
    finally:
        await daemon.stop()
        board.stop()
    frames = daemon.state.samples
    n_truth = rec.add_truth_file(board.truth)
    rec.close()
    assert n_truth > 100
    assert daemon.state_listeners == [] and daemon.event_listeners == []  # detached

    conns, msgs = rosbags_messages(bag)
    for topic in PER_FRAME:
        assert conns[topic][0] == TOPICS[topic][0]
        assert conns[topic][1] == frames, topic  # every telemetry frame, nothing dropped
    assert frames >= 0.9 * 3.0 * cfg.loop.rate_hz
    events = [json.loads(m.data)["event"] for _, m in msgs["/aecom/events"]]
    assert "started" in events and "run_mode" in events

    # the arm starts straight, at rest: both accelerometers read +g on their z axes
    first = [m for ts, m in msgs["/aecom/imu/ee"] if ts < msgs["/aecom/imu/ee"][0][0] + 2e8]
    assert np.mean([m.linear_acceleration.z for m in first]) == pytest.approx(G, abs=0.3)
    base_z = [m.linear_acceleration.z for _, m in msgs["/aecom/imu/base"]]
    assert np.mean(base_z) == pytest.approx(G, abs=0.3)
    # the filters' attitude of the EE IMU (z up, S_E = E Rx(pi)) is near identity
    q = msgs["/aecom/imu/ee"][-1][1].orientation
    assert abs(q.w) > 0.99
    # log time = header stamp = the board clock; monotonic
    times = [ts for ts, _ in msgs["/aecom/tendons"]]
    assert all(ts == stamp_ns(m) for ts, m in msgs["/aecom/tendons"])
    assert all(b > a for a, b in itertools.pairwise(times))
    assert [m.board_time_us for _, m in msgs["/aecom/tendons"][:3]] == \
        [round(ts / 1e3) for ts in times[:3]]
    assert "TORQUE" in {m.mode_name for _, m in msgs["/aecom/tendons"]}
    ctl = [m for _, m in msgs["/aecom/controller"] if m.run_mode == "init"]
    assert ctl and all(m.theta_d == 0.0 and m.controller == "cascaded" for m in ctl)

    # the recording's clock is the truth file's: the estimate lines up with the truth
    arr = load_recording(bag)
    est = np.interp(arr["truth.t"], arr["controller.t"], arr["controller.theta"])
    keep = arr["truth.t"] >= arr["controller.t"][0]
    assert np.degrees(np.abs(est - arr["truth.theta"])[keep]).max() < 3.0
    # EE in W: straight arm hanging under a UAV at the origin, z = -(d_base + l)
    z0 = -(cfg.arm.base_offset_m + cfg.arm.length_m)
    assert arr["ee_pose_world.position"][0] == pytest.approx([0.0, 0.0, z0], abs=0.01)
    assert arr["truth.ee_pos_w_m"][0] == pytest.approx([0.0, 0.0, z0], abs=0.01)
    assert make_figures(arr, tmp_path / "figs")[2].stat().st_size > 15_000


# ------------------------------------------------------------------------------------------------
# attach(): the telemetry tap, the clock, and a recorder that fails without hurting the loop
# ------------------------------------------------------------------------------------------------

def telemetry(k: int, base_us: int) -> m.Telemetry:
    return m.Telemetry(board_time_us=(base_us + 4000 * k) & 0xFFFF_FFFF,
                       tendon_torque=[500, 600, 700, 800], motor_position=[k, 0, -k, 0],
                       motor_velocity=[10, 0, -10, 0], ee_accel=[3, -5, 8192 + k],
                       ee_gyro=[0, 100, -7], base_accel=[1, 2, 8190], base_gyro=[4, 0, 0],
                       mode=int(m.Mode.TORQUE), status_flags=0b0010 if k == 7 else 0,
                       fault_flags=0, last_command_seq=0, last_command_age_us=0,
                       round_trip_us=0, tick_duration_us=0, missed_ticks=0)


def test_attach_records_raw_imu_in_si_on_the_board_clock(tmp_path: Path) -> None:
    daemon = Daemon("/dev/aecom-no-such-port", load_config(), logger=structlog.get_logger("t"))
    handler = daemon.session.on_telemetry
    rec = Recorder(tmp_path / "tap.mcap")
    rec.attach(daemon)
    base_us = 7_000_000  # the board had run 7 s before the daemon's first frame
    frames = [telemetry(k, base_us) for k in range(60)]
    for k, tel in enumerate(frames):
        assert daemon.session.on_telemetry is not None
        daemon.session.on_telemetry(k, tel, 0.0)
    daemon.emit("custom", {"x": 1})
    rec.close()
    assert daemon.session.on_telemetry == handler and daemon.state_listeners == []
    assert daemon.state.samples == 60  # the daemon's own handler ran for every frame

    arr = load_recording(tmp_path / "tap.mcap")
    assert len(arr["imu_ee.t"]) == 60
    for k in (0, 31, 59):
        phys = frames[k].physical()
        assert arr["imu_ee.accel"][k] == pytest.approx(phys["ee_accel"])
        assert arr["imu_ee.gyro"][k] == pytest.approx(phys["ee_gyro"])
        assert arr["imu_base.accel"][k] == pytest.approx(phys["base_accel"])
        assert arr["imu_base.gyro"][k] == pytest.approx(phys["base_gyro"])
        assert arr["tendons.torque_nm"][k] == pytest.approx(phys["tendon_torque"])
    # log times: the board's clock (board_time_us) whatever the daemon's clock started at
    assert arr["tendons.board_time_us"][5] == base_us + 20_000
    assert arr["tendons.t"] == pytest.approx((base_us + 4000 * np.arange(60)) * 1e-6, abs=1e-9)
    assert arr["controller.time_s"][-1] == daemon.state.time_s  # the daemon's clock, as it was
    assert list(arr["tendons.slack"][7]) == [False, True, False, False]
    assert list(arr["events.name"]) == ["custom"]
    assert arr["events.t"][0] == pytest.approx(arr["tendons.t"][-1])
    assert arr["ee_pose_world.position"][0] == pytest.approx([0.0, 0.0, -0.45], abs=1e-3)


def test_a_failing_recorder_never_breaks_the_daemon(tmp_path: Path) -> None:
    daemon = Daemon("/dev/aecom-no-such-port", load_config(), logger=structlog.get_logger("t"))
    rec = Recorder(tmp_path / "fail.mcap", chunk_size=1024)
    rec.attach(daemon)
    for k in range(5):
        assert daemon.session.on_telemetry is not None
        daemon.session.on_telemetry(k, telemetry(k, 0), 0.0)
    rec._file._f.close()  # the disk goes away under the recorder
    for k in range(5, 200):
        daemon.session.on_telemetry(k, telemetry(k, 0), 0.0)  # must not raise
    daemon.emit("after", {})
    assert daemon.state.samples == 200
    assert isinstance(rec.error, ValueError)
    rec.close()  # does not raise either: the failure was reported when it happened
    assert load_recording(tmp_path / "fail.mcap")["meta.messages"] >= 0
