"""`aecom-daemon --foxglove --record` against the emulated board in its own process: a
WebSocket client sees the arm move live, and Ctrl-C (SIGINT) leaves a complete recording."""

from __future__ import annotations

import json
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from host_daemon.foxglove import LIVE_ONLY
from host_daemon.ros2msgs import TOPICS
from tests.host_daemon.conftest import BoardProcess, start_board
from tests.liveview.client import FoxgloveClient
from tests.liveview.daemonproc import DaemonProcess


@pytest.fixture
def board(tmp_path: Path) -> Iterator[BoardProcess]:
    b = start_board(tmp_path, "--clock", "lockstep", "--seed", "5")
    yield b
    b.stop()


def test_live_view_and_recording_of_a_daemon_stopped_by_ctrl_c(tmp_path: Path,
                                                               board: BoardProcess) -> None:
    bag = tmp_path / "field"
    daemon = DaemonProcess("--port", board.url, "--init", "--record", str(bag),
                           "--foxglove", "127.0.0.1:0")
    try:
        url = daemon.wait_event("liveview_listening")["url"]
        with FoxgloveClient(url) as client:
            client.wait(lambda: {"/aecom/arm", "/aecom/controller", "/tf_static"}
                        <= set(client.channels), what="the advertisements")
            # the daemon serves its own channels; the truth is aecom run's, not the daemon's
            assert set(client.channels) == ({t for t in TOPICS if "truth" not in t}
                                            | set(LIVE_ONLY))
            client.subscribe(["/aecom/arm", "/aecom/controller", "/tf_static"])
            client.wait(lambda: len(client.on("/aecom/arm")) >= 5
                        and len(client.on("/tf_static")) >= 1, 60, "live messages")
        scene = json.loads(client.on("/aecom/arm")[-1].data)
        ids = {e["id"] for e in scene["entities"]}
        assert {"arm/disks", "arm/backbone"} <= ids
        assert "target/disks" in ids  # --init steers toward level: the target's ghost
        daemon.proc.send_signal(signal.SIGINT)
        assert daemon.proc.wait(30) == 0
    finally:
        daemon.stop()
    assert any(e.get("event") == "recording_closed" for e in daemon.events)
    mcap = bag / "field_0.mcap"
    with mcap.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        n = sum(1 for _ in reader.iter_messages())
    assert n == summary.statistics.message_count > 100
    with AnyReader([bag]) as r:
        assert sum(1 for _ in r.messages()) == n
