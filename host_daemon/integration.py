"""Wires the MQTT bridge to the daemon: state and events out, validated commands in.

The bridge runs in a process of its own (`host_daemon.mqtt_process.BridgeProcess`; or, with
`isolation="thread"`, a thread of its own, `BridgeThread`): the daemon's control loop never
reads, parses nor rate-limits an MQTT message, and with the process not even its interpreter
does. The loop only calls `offer_state` / `offer_event`, which never block; accepted commands
arrive on the loop as typed objects (`host_daemon.commands`), one at a time, and are applied
here; an estop arrives the moment the bridge has read it (`Daemon.estop_now`).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
from typing import Any

from host_daemon.commands import (
    Command,
    CommandError,
    ConfigTarget,
    ControllerCommand,
    DualSwingTrajectory,
    GainsCommand,
    ModeCommand,
    PointToPointTrajectory,
    PositionTarget,
    SwingTrajectory,
    UavPoseCommand,
)
from host_daemon.config import MqttConfig
from host_daemon.daemon import BoardLatchedError, Daemon
from host_daemon.kinematics import inverse_kinematics
from host_daemon.mqtt import BridgeThread, MqttBridge, MqttSettings
from host_daemon.mqtt_process import BridgeProcess
from host_daemon.sample import CycleSample
from host_daemon.session import NackError
from host_daemon.trajectory import DualSwing, Hold, PointToPoint, Swing, Target


def state_payload(daemon: Daemon, sample: CycleSample) -> dict[str, Any]:
    """The published state of one frame (SI units, degrees where the key says so)."""
    st = sample.state
    return {
        "t_s": round(st.time_s, 4),
        "run_mode": sample.run_mode,
        "board_mode": st.mode,
        "controller": sample.controller,
        "initialized": sample.initialized,
        "theta_deg": round(math.degrees(st.theta_rad), 3),
        "phi_deg": round(math.degrees(st.phi_rad), 3),
        "ee_pos_b_m": [round(x, 5) for x in st.ee_pos_b_m],
        "ee_pos_w_m": [round(x, 5) for x in sample.ee_pose_w()[:3, 3]],
        "ee_roll_deg": round(math.degrees(st.ee_roll_rad), 3),
        "ee_pitch_deg": round(math.degrees(st.ee_pitch_rad), 3),
        "torque_nm": [round(x, 5) for x in st.torque_nm],
        "motor_angle_rad": [round(x, 4) for x in st.motor_angle_rad],
        "status_flags": st.status_flags,
        "fault_flags": st.fault_flags,
        "slack": st.slack,
        "slack_events": daemon.stats.slack_events,
        "loop_cycles": daemon.stats.cycles,
        "missed_cycles": daemon._timer.stats.missed if daemon._timer is not None else 0,
        "link": daemon.session.counters(),
    }


def target_of(daemon: Daemon, cmd: Command) -> Target:
    st = daemon.state
    if isinstance(cmd, ConfigTarget):
        return Hold(cmd.theta_rad, cmd.phi_rad)
    if isinstance(cmd, PositionTarget):
        try:
            theta, phi = inverse_kinematics((cmd.x, cmd.y, cmd.z), daemon.cfg.arm.length_m)
        except ValueError as e:
            raise CommandError("target", f"position unreachable: {e}") from None
        if theta > math.radians(90):
            raise CommandError("target", "position needs a bend beyond 90 degrees")
        return Hold(theta, phi)
    if isinstance(cmd, SwingTrajectory):
        return Swing(cmd.axis, math.radians(cmd.amplitude_deg), cmd.rate_rad_s, cmd.cycles)
    if isinstance(cmd, DualSwingTrajectory):
        return DualSwing(math.radians(cmd.amplitude_deg), cmd.rate_rad_s, cmd.cycles,
                         math.radians(cmd.phase_deg))
    if isinstance(cmd, PointToPointTrajectory):
        goal = (math.radians(cmd.theta_deg), math.radians(cmd.phi_deg))
        start = (st.theta_rad, st.phi_rad)
        dx = goal[0] * math.cos(goal[1]) - start[0] * math.cos(start[1])
        dy = goal[0] * math.sin(goal[1]) - start[0] * math.sin(start[1])
        # minimum jerk peaks at 1.875 times the mean rate
        move_s = max(0.2, 1.875 * math.hypot(dx, dy) / cmd.rate_rad_s)
        return PointToPoint(start, goal, move_s)
    raise CommandError("target", f"unsupported target {type(cmd).__name__}")


async def apply_command(daemon: Daemon, cmd: Command) -> None:
    """Acts on one validated command; CommandError refuses it with a reason."""
    if isinstance(cmd, ModeCommand):
        try:
            await daemon.set_run_mode(str(cmd.mode))
        except BoardLatchedError as e:
            raise CommandError("mode", str(e)) from None
        except NackError as e:
            raise CommandError("mode", str(e)) from None
        except TimeoutError:
            raise CommandError("mode", f"{cmd.mode}: the board did not answer") from None
    elif isinstance(cmd, ControllerCommand):
        await daemon.set_controller(str(cmd.controller))
    elif isinstance(cmd, GainsCommand):
        apply_gains(daemon, cmd)
    elif isinstance(cmd, UavPoseCommand):
        daemon.set_uav_pose(cmd.position_m, cmd.quat_wxyz)
    else:
        daemon.set_target(target_of(daemon, cmd))


def apply_gains(daemon: Daemon, cmd: GainsCommand) -> None:
    """The running controller's settable gains (its registry entry says which) from `cmd`;
    the others are ignored. k_tp is the board's, set at the handshake: refused."""
    if cmd.k_tp is not None:
        raise CommandError("gains", "k_tp is the board's inner gain: set it in the config "
                           "file ([board] inner_gain); it is sent at the handshake")
    daemon.set_gains(cmd.changed())
    daemon.emit("gains", {k: v for k, v in dataclasses.asdict(cmd).items() if v is not None})


def attach_mqtt(daemon: Daemon, url: str | MqttSettings, *, commands: bool, log: Any,
                isolation: str = "process", **settings: Any) -> asyncio.Task[None]:
    """Starts the bridge for `daemon` (a URL, or settings already checked) in a process of
    its own (`isolation="process"`, the default: host_daemon/mqtt_process.py) or a thread of
    its own (`"thread"`); returns a task on the daemon's loop that waits for it (cancel it to
    stop: the bridge publishes "offline" and ends). An estop command reaches
    `Daemon.estop_now` on the daemon's loop the moment the bridge has read it; the bridge's
    handle is `daemon.mqtt_bridge` (its thread, with "thread", `daemon.mqtt_bridge.thread`)."""
    if isolation not in ("process", "thread"):
        raise ValueError(f"isolation must be 'process' or 'thread', not {isolation!r}")
    info = daemon.session.board_info
    board_id = f"{info.board_id:08x}" if info is not None else "board0"
    # the topics and the rate of the config's [mqtt] (the CLI's flags are in it already);
    # a base_topic set on the settings or as a keyword wins
    mq = getattr(daemon.cfg, "mqtt", None)
    kw: dict[str, Any] = {}
    if mq is not None:
        kw = {"base_topic": mq.resolved_base_topic(info.board_id if info is not None else None),
              "state_rate_hz": mq.state_rate_hz}
    if isinstance(url, MqttSettings):
        if url.base_topic is not None:
            kw.pop("base_topic", None)
        s = dataclasses.replace(url, board_id=board_id, commands_enabled=commands,
                                **{**kw, **settings})
    else:
        s = MqttSettings.from_url(url, board_id=board_id, commands_enabled=commands,
                                  **{**kw, **settings})
    log.info("mqtt_topics", base_topic=s.base, state_rate_hz=s.state_rate_hz)
    loop = asyncio.get_running_loop()

    async def handler(cmd: Command) -> None:  # runs on the daemon's loop
        await apply_command(daemon, cmd)

    def on_estop() -> None:
        daemon.estop_now("mqtt")

    bridge: MqttBridge | BridgeProcess
    if isolation == "process":
        bridge = BridgeProcess(s, log, on_estop=on_estop,
                               on_command=handler if commands else None)
    else:
        bridge = MqttBridge(s, log, on_estop=on_estop, control_loop=loop)
    period = 1.0 / s.state_rate_hz
    last = [-math.inf]

    def on_sample(sample: CycleSample) -> None:
        if sample.board_time_s - last[0] >= period:  # the bridge keeps only the newest anyway
            last[0] = sample.board_time_s
            bridge.offer_state(state_payload(daemon, sample))

    daemon.subscribe(on_sample)
    daemon.event_listeners.append(lambda name, payload: bridge.offer_event(name, payload))
    daemon.mqtt_bridge = bridge
    if isinstance(bridge, BridgeProcess):
        return loop.create_task(bridge.serve(), name="mqtt")
    thread = BridgeThread(bridge, on_command=handler if commands else None)
    return loop.create_task(thread.serve(), name="mqtt")


# ------------------------------------------------------------------------------------------------
# docs/mqtt.md's quick start, generated from the bridge's own topic names (a test runs it)
# ------------------------------------------------------------------------------------------------

#: the base topic the docs' examples fix with --mqtt-base-topic
DOC_BASE_TOPIC = "aecom/board0"
#: the example commands' payloads (a test validates them with the daemon's schemas)
DOC_COMMANDS: dict[str, dict[str, Any]] = {
    "mode": {"mode": "init"},
    "target": {"trajectory": {"kind": "swing", "axis": "pitch", "amplitude_deg": 30,
                              "rate_rad_s": 0.52, "cycles": 1}},
}
DOC_BEGIN = "<!-- BEGIN GENERATED EXAMPLES -->"
DOC_END = "<!-- END GENERATED EXAMPLES -->"


def doc_examples() -> dict[str, str]:
    """name -> shell command of the docs' quick start, in the order a user runs them."""
    import json
    import shlex

    s = MqttSettings(board_id="board0", base_topic=DOC_BASE_TOPIC)
    sub = "mosquitto_sub -h localhost -t"
    out = {
        "daemon": "aecom-daemon --port /dev/ttyACM0 --mqtt mqtt://localhost --mqtt-commands "
                  f"--mqtt-base-topic {DOC_BASE_TOPIC}",
        "availability": f"{sub} {s.availability_topic} -C 1",
        "state": f"{sub} {s.state_topic} -C 1",
        "results": f"{sub} {shlex.quote(s.result_topic('+'))} -v",
    }
    for kind, payload in DOC_COMMANDS.items():
        out[kind] = (f"mosquitto_pub -h localhost -q 1 -t {s.command_topic(kind)} "
                     f"-m {shlex.quote(json.dumps(payload))}")
    # the default base of any board: the availability topic with its id level a wildcard
    default = MqttSettings(board_id="board0",
                           base_topic=MqttConfig().resolved_base_topic(0xB0A4D000))
    pattern = default.availability_topic.replace("b0a4d000", "+")
    out["discover"] = f"{sub} {shlex.quote(pattern)} -v -C 1"
    return out


def doc_examples_markdown() -> str:
    """The generated section of docs/mqtt.md (`python -m host_daemon.integration` prints it)."""
    ex = doc_examples()

    def block(*names: str) -> str:
        body = "\n".join(f"# example:{n}\n{ex[n]}" for n in names)
        return f"```sh\n{body}\n```"

    return "\n\n".join([
        DOC_BEGIN,
        "Start the daemon with commands enabled and a fixed base topic "
        f"(`--mqtt-base-topic {DOC_BASE_TOPIC}`; without it the base is "
        "`aecom/<board id>`, see below):",
        block("daemon"),
        "Watch it from a second terminal: the retained availability, one state, and the "
        "replies to commands (`-v` prints each reply's topic):",
        block("availability", "state", "results"),
        "Command it (the results terminal prints `{\"ok\": true}` for each):",
        block("mode", "target"),
        "Without `--mqtt-base-topic` the base topic is `[mqtt] base_topic` of the config, "
        "by default `aecom/{board_id}`: the board's 32-bit id in 8 hex digits (an emulated "
        "board's depends on its `--seed`). The daemon logs it at start (`mqtt_topics`), "
        "and every daemon on the broker answers this with its own:",
        block("discover"),
        DOC_END,
    ])


if __name__ == "__main__":
    print(doc_examples_markdown())
