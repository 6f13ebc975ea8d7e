"""The live view (`host_daemon.foxglove`): a real WebSocket client subscribes, receives and
decodes; the arm's SceneUpdate is the forward kinematics of the published configuration; the
channels are the recorder's."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import structlog
from mcap_ros2._dynamic import generate_dynamic

from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.foxglove import LIVE_ONLY, N_SEGMENTS, LiveView, arm_scene
from host_daemon.kinematics import forward_kinematics, rotation_b_e
from host_daemon.recording import Recorder, ScanResult, iter_messages
from host_daemon.ros2msgs import TOPICS, quat_from_rot
from protocol import messages as m
from tests.liveview.client import FoxgloveClient

#: the EE IMU's accelerometer tilted by 30 deg about x (8192 counts = 1 g)
TILT = math.radians(30)
EE_ACCEL = [0, round(8192 * math.sin(TILT)), round(8192 * math.cos(TILT))]


def telemetry(k: int) -> m.Telemetry:
    return m.Telemetry(board_time_us=(5_000_000 + 4000 * k) & 0xFFFF_FFFF,
                       tendon_torque=[500, 600, 700, 800], motor_position=[k, 0, -k, 0],
                       motor_velocity=[10, 0, -10, 0], ee_accel=EE_ACCEL, ee_gyro=[0, 0, 0],
                       base_accel=[0, 0, 8192], base_gyro=[0, 0, 0], mode=int(m.Mode.TORQUE),
                       status_flags=0, fault_flags=0, last_command_seq=0,
                       last_command_age_us=0, round_trip_us=0, tick_duration_us=0,
                       missed_ticks=0)


@pytest.fixture
def daemon() -> Daemon:
    """A daemon fed by hand (`feed`): no board, no port."""
    return Daemon("/dev/aecom-no-such-port", load_config(), logger=structlog.get_logger("t"))


def feed(daemon: Daemon, frames: range) -> None:
    for k in frames:
        assert daemon.session.on_telemetry is not None
        daemon.session.on_telemetry(k, telemetry(k), 0.0)


@pytest.fixture
def live(daemon: Daemon) -> Iterator[LiveView]:
    view = LiveView("127.0.0.1", 0)
    view.attach(daemon)
    yield view
    view.close()


def decoder(client: FoxgloveClient, topic: str) -> Any:
    ch = client.channels[topic]
    assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg")
    return generate_dynamic(ch["schemaName"], ch["schema"])[ch["schemaName"]]


def test_a_client_decodes_the_arm_as_the_forward_kinematics_of_the_published_angles(
        daemon: Daemon, live: LiveView) -> None:
    with FoxgloveClient(live.url) as client:
        client.wait(lambda: "/aecom/arm" in client.channels and "/tf" in client.channels,
                    what="the advertisements")
        client.subscribe(["/aecom/controller", "/aecom/arm", "/aecom/ee_pose", "/tf",
                          "/tf_static"])
        client.drain()  # the subscription is in before the first frame
        for k in range(0, 400, 4):  # 250 Hz frames, a few at a time as a board sends them
            feed(daemon, range(k, k + 4))
            client.drain(0.005)
        client.drain()
        client.wait(lambda: len(client.on("/tf_static")) >= 1, 5.0, "/tf_static")
    ctl_dec, pose_dec = decoder(client, "/aecom/controller"), decoder(client, "/aecom/ee_pose")
    controller = {r.log_time_ns: ctl_dec(r.data) for r in client.on("/aecom/controller")}
    ee_pose = {r.log_time_ns: pose_dec(r.data) for r in client.on("/aecom/ee_pose")}
    length = daemon.cfg.arm.length_m
    checked = 0
    for r in client.on("/aecom/arm"):
        ctl = controller.get(r.log_time_ns)
        if ctl is None:
            continue
        scene = json.loads(r.data)
        ents = {e["id"]: e for e in scene["entities"]}
        assert ents["arm/disks"]["frame_id"] == "B"
        disks = ents["arm/disks"]["cylinders"]
        assert len(disks) == N_SEGMENTS + 1 and len(ents["arm/backbone"]["cylinders"]) == 5
        for i, disk in enumerate(disks):
            s = i / N_SEGMENTS
            want_p = forward_kinematics(ctl.theta * s, ctl.phi, length * s)
            want_q = quat_from_rot(rotation_b_e(ctl.theta * s, ctl.phi))
            pos, q = disk["pose"]["position"], disk["pose"]["orientation"]
            assert [pos["x"], pos["y"], pos["z"]] == pytest.approx(list(want_p), abs=1e-12)
            assert [q["w"], q["x"], q["y"], q["z"]] == pytest.approx(list(want_q), abs=1e-12)
        # the tip disk is the estimated EE pose the daemon published on /aecom/ee_pose
        tip = ee_pose[r.log_time_ns].pose.position
        pos = disks[-1]["pose"]["position"]
        assert [pos["x"], pos["y"], pos["z"]] == pytest.approx([tip.x, tip.y, tip.z], abs=1e-9)
        if ctl.theta > 0.2:  # bent (the tilted IMU): a real test of the arc, not a line
            checked += 1
    assert checked >= 3
    tf_static = decoder(client, "/tf_static")(client.on("/tf_static")[0].data)
    assert [(t.header.frame_id, t.child_frame_id) for t in tf_static.transforms] == [
        ("V", "B"), ("E", "imu_ee"), ("V", "imu_base")]
    tf = decoder(client, "/tf")(client.on("/tf")[-1].data)
    assert [(t.header.frame_id, t.child_frame_id) for t in tf.transforms] == [
        ("W", "V"), ("B", "E")]


def test_the_live_channels_are_the_recorder_s(tmp_path: Path, daemon: Daemon,
                                              live: LiveView) -> None:
    rec = Recorder(tmp_path / "r.mcap")
    rec.attach(daemon)
    feed(daemon, range(10))
    truth = {"t_s": 5.0, "theta_rad": 0.1, "phi_rad": 0.0}
    rec.record_truth(truth)
    live.log_truth(truth)  # the launcher's side: the truth channels appear with the first line
    rec.close()
    res = ScanResult()
    for _ in iter_messages(tmp_path / "r.mcap", res):
        pass
    recorded = {ch.topic: (res.schemas[ch.schema_id].name, res.schemas[ch.schema_id].encoding,
                           ch.message_encoding, res.schemas[ch.schema_id].data.decode())
                for ch in res.channels.values()}
    with FoxgloveClient(live.url) as client:
        client.wait(lambda: len(client.channels) >= len(recorded) + len(LIVE_ONLY),
                    what="every channel")
    served = {t: (c["schemaName"], c["schemaEncoding"], c["encoding"], c["schema"])
              for t, c in client.channels.items()}
    assert set(recorded) == set(TOPICS)
    assert {t: v for t, v in served.items() if t not in LIVE_ONLY} == recorded
    assert {t: (v[0], v[2]) for t, v in served.items() if t in LIVE_ONLY} == LIVE_ONLY


def test_the_target_is_drawn_beside_the_estimate_and_removed_without_one() -> None:
    with_target = arm_scene(7, "B", 0.3, 1.0, 0.4, 0.025, target=(0.6, -1.0))
    ids = [e["id"] for e in with_target["entities"]]
    assert ids == ["arm/disks", "arm/backbone", "target/disks", "target/backbone"]
    tip = with_target["entities"][2]["cylinders"][-1]["pose"]["position"]
    assert [tip["x"], tip["y"], tip["z"]] == pytest.approx(list(forward_kinematics(0.6, -1.0,
                                                                                    0.4)))
    assert with_target["entities"][2]["cylinders"][0]["color"]["a"] < 1.0  # a ghost
    without = arm_scene(7, "B", 0.3, 1.0, 0.4, 0.025, target=(math.nan, math.nan))
    assert [e["id"] for e in without["entities"]] == ["arm/disks", "arm/backbone"]
    assert {d["id"] for d in without["deletions"]} == {"target/disks", "target/backbone"}


def test_the_default_address_is_one() -> None:
    from aecom import cli as aecom_cli
    from host_daemon import cli as daemon_cli
    from host_daemon.foxglove import DEFAULT_ADDRESS

    assert daemon_cli.LIVEVIEW_DEFAULT == DEFAULT_ADDRESS == LiveView.DEFAULT_ADDRESS
    assert daemon_cli.build_parser().parse_args(["--foxglove"]).foxglove == DEFAULT_ADDRESS
    assert aecom_cli.build_parser().parse_args(["run", "--foxglove"]).foxglove == \
        DEFAULT_ADDRESS
