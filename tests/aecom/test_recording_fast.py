"""host_daemon.mcap_fast: the recorder's cheap message path writes the same file, byte for
byte, as mcap's own `Writer.add_message` (chunks closed mid-frame included)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from host_daemon.recording import Recorder
from tests.aecom.test_recording import synthetic_snapshot, truth_line


def _write(path: Path, fast: bool, frames: int = 400, chunk_size: int = 8 * 1024) -> bytes:
    truth = path.with_suffix(".jsonl")
    truth.write_text("".join(json.dumps(truth_line(i)) + "\n" for i in range(60)))
    rec = Recorder(path, wall_clock=False, metadata={"seed": "1"}, chunk_size=chunk_size)
    assert rec._messages.fast  # mcap's private state is where FastMessages expects it
    rec._messages.fast = fast
    rec.record_event("started", {"controller": "cascaded"}, t_s=0.0)
    for i in range(frames):
        rec.record(synthetic_snapshot(i))
        if i == frames // 2:
            rec.record_event("initialized", {"after_s": 1.5})
            rec.flush()  # a partial chunk closed by the interval
    rec.add_truth_file(truth)
    rec.close()
    return path.read_bytes()


@pytest.mark.parametrize("chunk_size", [1024, 8 * 1024, 128 * 1024])
def test_fast_messages_write_the_same_bytes_as_mcap_add_message(tmp_path: Path,
                                                                 chunk_size: int) -> None:
    fast = _write(tmp_path / "fast.mcap", True, chunk_size=chunk_size)
    slow = _write(tmp_path / "slow.mcap", False, chunk_size=chunk_size)
    assert len(fast) > 10_000
    assert fast == slow


def test_fast_messages_fall_back_without_mcap_private_state(tmp_path: Path) -> None:
    from mcap.writer import Writer

    from host_daemon.mcap_fast import FastMessages

    class Other:  # another mcap: no name-mangled chunk builder
        def __init__(self) -> None:
            self.calls: list[tuple[int, int, bytes, int, int]] = []

        def add_message(self, channel_id: int, log_time: int, data: bytes,
                        publish_time: int, sequence: int) -> None:
            self.calls.append((channel_id, log_time, data, publish_time, sequence))

    other = Other()
    fm = FastMessages(other, 1024)  # type: ignore[arg-type]
    assert not fm.fast
    fm.add(3, 7, b"x", 2)
    assert other.calls == [(3, 7, b"x", 7, 2)]
    with (tmp_path / "a.mcap").open("wb") as f:
        assert FastMessages(Writer(f), 1024).fast


def test_frame_of_keeps_ee_pose_world_bit_for_bit() -> None:
    import math

    from host_daemon.kinematics import ee_pose_world
    from host_daemon.ros2msgs import frame_of, quat_from_rot

    for i in range(0, 2000, 37):
        snap = synthetic_snapshot(i)
        if i % 2:  # a flying base: the UAV moves every frame
            snap.uav_position_m = (0.1 * i, -0.02 * i, 1.0 + math.sin(i))
            a = 0.01 * i
            snap.uav_quat_wxyz = (math.cos(a), 0.0, math.sin(a) * 0.6, math.sin(a) * 0.8)
        st = snap.state
        t = ee_pose_world(snap.uav_position_m, snap.uav_quat_wxyz, 0.05, st.theta_rad,
                          st.phi_rad, 0.4)
        f = frame_of(snap, 1000, 0.4, 0.05)
        assert f.p_w_e == (float(t[0, 3]), float(t[1, 3]), float(t[2, 3]))
        assert f.q_w_e == quat_from_rot(t[:3, :3])
