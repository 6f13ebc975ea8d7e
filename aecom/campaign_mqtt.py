"""Campaign rows for a bad broker and hostile MQTT clients: the broker killed and restarted
under a running daemon, hostile commands behind authentication. A mosquitto on a free loopback
port (started and stopped by its PID) serves every MQTT row of the campaign (campaign_fuzz.py,
campaign_safety.py). Never imports `firmware_py` or `sim_board`: the board is a process.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import Any, Protocol

import aiomqtt

from aecom.boardproc import launch_board
from aecom.campaign_model import NullLog as _NullLog
from host_daemon.api import Daemon, Hold, attach_mqtt, load_config


class BrokerLike(Protocol):
    port: int

    @property
    def url(self) -> str: ...
    def start(self) -> None: ...
    def kill(self) -> None: ...


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def find_mosquitto() -> str | None:
    return shutil.which("mosquitto") or next(
        (p for p in ("/usr/sbin/mosquitto", "/usr/bin/mosquitto") if os.access(p, os.X_OK)),
        None)


class Mosquitto:
    """A mosquitto on a free loopback port, started and killed by its PID."""

    def __init__(self, tmp: Path, users: dict[str, str] | None = None,
                 extra: tuple[str, ...] = ()) -> None:
        self.tmp = tmp
        self.users = users or {}
        #: more lines of mosquitto.conf (e.g. "set_tcp_nodelay true")
        self.extra = extra
        self.port = _free_port()
        self.proc: subprocess.Popen[bytes] | None = None
        exe = find_mosquitto()
        if exe is None:
            raise FileNotFoundError("mosquitto is not installed")
        self.exe = exe

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    def start(self) -> None:
        lines = [f"listener {self.port} 127.0.0.1", "persistence false", *self.extra]
        if os.geteuid() == 0:
            lines.append("user root")
        if self.users:
            pw = shutil.which("mosquitto_passwd") or "/usr/bin/mosquitto_passwd"
            pwfile = self.tmp / "passwd"
            for i, (u, p) in enumerate(self.users.items()):
                subprocess.run([pw, "-b", *(["-c"] if i == 0 else []), str(pwfile), u, p],
                               check=True, capture_output=True)
            lines += ["allow_anonymous false", f"password_file {pwfile}"]
        else:
            lines.append("allow_anonymous true")
        conf = self.tmp / "mosquitto.conf"
        conf.write_text("\n".join(lines) + "\n")
        self.proc = subprocess.Popen([self.exe, "-c", str(conf)], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return
            except OSError:
                time.sleep(0.02)
        raise RuntimeError("mosquitto did not start")

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=3)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self.kill()


def _p50(xs: list[float]) -> float:
    return float(sorted(xs)[len(xs) // 2]) if xs else math.nan


class _StateWatcher:
    """Subscribes to `<base>/state`, reconnecting whenever the broker goes away; keeps the
    arrival time of every state message."""

    def __init__(self, port: int, topic: str, **kw: Any) -> None:
        self.port, self.topic, self.kw = port, topic, kw
        self.times: list[float] = []
        self.task: asyncio.Task[None] | None = None

    async def _run(self) -> None:
        while True:
            try:
                async with aiomqtt.Client("127.0.0.1", self.port, timeout=2, **self.kw) as c:
                    await c.subscribe(self.topic, qos=0)
                    async for _ in c.messages:
                        self.times.append(time.monotonic())
            except aiomqtt.MqttError:
                await asyncio.sleep(0.1)

    def __enter__(self) -> _StateWatcher:
        self.task = asyncio.create_task(self._run())
        return self

    def __exit__(self, *exc: object) -> None:
        if self.task is not None:
            self.task.cancel()


async def _wait(pred: Any, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        await asyncio.sleep(0.02)
    return bool(pred())


async def broker_outage_run(tmp: Path, broker: BrokerLike, *, up_s: float = 5.0,
                            down_s: float = 5.0, after_s: float = 5.0) -> dict[str, Any]:
    """The daemon runs the cascaded loop on a real-time emulated board (pty, wall-clock timer)
    with MQTT attached; the broker is SIGKILLed for `down_s` and restarted. Compares the loop's
    missed cycles and the board-measured round trip with the broker up and down, and measures
    how long after the restart a state reaches a subscriber again."""
    board = await asyncio.to_thread(launch_board, "--clock", "realtime", "--seed", "5")
    url = board.url
    daemon = Daemon(url, load_config(), logger=_NullLog(), clock="wall")
    mqtt_task: asyncio.Task[None] | None = None
    try:
        info = await daemon.start()
        await daemon.set_run_mode("run")
        daemon.set_target(Hold(math.radians(20), 0.0))
        mqtt_task = attach_mqtt(daemon, broker.url, commands=False, log=_NullLog())
        bridge = daemon.mqtt_bridge
        topic = f"aecom/{info.board_id:08x}/state"
        with _StateWatcher(broker.port, topic) as watcher:
            await _wait(lambda: bridge.connected and len(watcher.times) > 2, 10.0)
            timer_stats = daemon.timer_stats()
            assert timer_stats is not None
            track: list[float] = []

            async def phase(seconds: float) -> dict[str, Any]:
                missed0, cycles0 = timer_stats.missed, timer_stats.cycles
                rtt0 = daemon.stats.round_trip_us.total  # appended so far (a ring: not len)
                end = time.monotonic() + seconds
                err: list[float] = []
                while time.monotonic() < end:
                    await asyncio.sleep(0.02)
                    err.append(math.degrees(daemon.state.theta_rad) - 20.0)
                track[:] = err
                rtts = daemon.stats.round_trip_us.since(rtt0)
                return {"missed": timer_stats.missed - missed0,
                        "cycles": timer_stats.cycles - cycles0, "rtt_p50_us": _p50(rtts),
                        "err": err}

            up = await phase(up_s)
            dropped0 = bridge.stats.dropped
            broker.kill()
            t_kill = time.monotonic()
            down = await phase(down_s)
            dropped_outage = bridge.stats.dropped - dropped0
            n_before = len(watcher.times)
            broker.start()
            t_restart = time.monotonic()
            resumed = await _wait(lambda: len(watcher.times) > n_before and bridge.connected,
                                  max(after_s, 15.0))
            recovery = (min(t for t in watcher.times[n_before:]) - t_restart) if resumed \
                else None
            after = await phase(after_s)
            err = down["err"]
            return {
                "up_s": up_s, "down_s": round(t_restart - t_kill, 3),
                "missed_up": up["missed"], "missed_down": down["missed"],
                "missed_after": after["missed"], "cycles_up": up["cycles"],
                "cycles_down": down["cycles"], "rtt_p50_up_us": up["rtt_p50_us"],
                "rtt_p50_down_us": down["rtt_p50_us"],
                "dropped_during_outage": dropped_outage, "dropped_total": bridge.stats.dropped,
                "published": bridge.stats.published, "reconnects": bridge.stats.reconnects,
                "telemetry_resumed": resumed,
                "recovery_s": None if recovery is None else round(recovery, 3),
                "watchdog_holds": daemon.stats.watchdog_holds,
                "daemon_alive": daemon.session.ready and not board.died,
                "tracking_rms_down_deg": round(math.sqrt(sum(e * e for e in err) / len(err)), 3)
                if err else None,
                "tracking_max_down_deg": round(max(abs(e) for e in err), 3) if err else None,
            }
    finally:
        if mqtt_task is not None:
            mqtt_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await mqtt_task
        await daemon.stop()
        await asyncio.to_thread(board.stop)


async def _refused(port: int, **kw: Any) -> bool:
    try:
        async with aiomqtt.Client("127.0.0.1", port, timeout=3, **kw):
            return False
    except aiomqtt.MqttError:
        return True


async def hostile_commands_run(tmp: Path, broker: BrokerLike, daemon_password: str,
                               *, operator: tuple[str, str] | None = None) -> dict[str, Any]:
    """A daemon with commands on, behind a broker with authentication: anonymous and
    wrong-password clients are refused; an authenticated client's malformed, oversized,
    out-of-range, non-finite, duplicate-key, unknown-kind and retained commands are all
    refused and change nothing; one valid command is accepted."""
    board = await asyncio.to_thread(launch_board, "--clock", "realtime", "--seed", "6")
    url = board.url
    daemon = Daemon(url, load_config(), logger=_NullLog(), clock="wall")
    mqtt_task: asyncio.Task[None] | None = None
    user, pw = operator or ("daemon", daemon_password)
    try:
        info = await daemon.start()
        base = f"aecom/{info.board_id:08x}"
        authed = f"mqtt://daemon:{daemon_password}@127.0.0.1:{broker.port}"
        anonymous = await _refused(broker.port)
        bad_pw = await _refused(broker.port, username=user, password=pw + "-wrong")
        before = daemon.target
        hostile: list[tuple[str, bytes]] = [
            ("target", b"{not json"),
            ("target", b"\xff\xfe\x00"),
            ("target", b'{"config": {"theta_deg": 30, "phi_deg": 0}, "x": "' + b"a" * 5000
             + b'"}'),
            ("target", json.dumps({"config": {"theta_deg": 120, "phi_deg": 0}}).encode()),
            ("target", json.dumps({"config": {"theta_deg": -5, "phi_deg": 500}}).encode()),
            ("target", b'{"config": {"theta_deg": NaN, "phi_deg": 0}}'),
            ("target", b'{"config": {"theta_deg": 1e400, "phi_deg": 0}}'),
            ("mode", b'{"mode": "run", "mode": "estop"}'),
            ("mode", json.dumps({"mode": "selfdestruct"}).encode()),
            ("gains", json.dumps({"k_cp": -1}).encode()),
            ("gains", json.dumps({}).encode()),
            ("uav_pose", json.dumps({"position_m": {"x": 1, "y": 2, "z": 3},
                                     "quat_wxyz": [0, 0, 0, 0]}).encode()),
            ("launch_missiles", b"{}"),
            ("target", b"[" * 10000 + b"]" * 10000),
        ]
        valid = ("target", json.dumps({"config": {"theta_deg": 10, "phi_deg": 0}}).encode())
        results: list[dict[str, Any]] = []
        async with aiomqtt.Client("127.0.0.1", broker.port, username=user, password=pw,
                                  timeout=5) as c:
            await c.subscribe(f"{base}/command/+/result", qos=1)

            async def collect() -> None:
                async for msg in c.messages:
                    payload = msg.payload if isinstance(msg.payload, bytes) else b"{}"
                    r = json.loads(payload)
                    r["topic"] = str(msg.topic)
                    results.append(r)

            collector = asyncio.create_task(collect())
            # a retained command waiting on the broker before the daemon subscribes: it
            # arrives flagged retained and must never be acted on (nor on any reconnect)
            await c.publish(f"{base}/command/mode", json.dumps({"mode": "estop"}).encode(),
                            qos=1, retain=True)
            mqtt_task = attach_mqtt(daemon, authed, commands=True, log=_NullLog())
            bridge = daemon.mqtt_bridge
            if not await _wait(lambda: bridge.connected, 10.0):
                return {"error": "the daemon could not connect with its credentials"}
            await _wait(lambda: len(results) >= 1, 5.0)
            # clear the retained command (an empty retained payload deletes it; the bridge
            # refuses the empty live delivery too, which is not counted below)
            await c.publish(f"{base}/command/mode", b"", qos=1, retain=True)
            await _wait(lambda: len(results) >= 2, 5.0)
            n0 = len(results)
            for kind, payload in hostile:
                await c.publish(f"{base}/command/{kind}", payload, qos=1)
            got_all = await _wait(lambda: len(results) >= n0 + len(hostile), 10.0)
            unchanged = daemon.target is before and daemon.run_mode != "estop"
            n_hostile = len(results)
            await c.publish(f"{base}/command/{valid[0]}", valid[1], qos=1)
            await _wait(lambda: len(results) > n_hostile, 10.0)
            collector.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await collector
        hostile_results = results[:1] + results[n0:n_hostile]
        n_sent = len(hostile) + 1
        return {
            "anonymous_refused": anonymous, "bad_password_refused": bad_pw,
            "hostile_sent": n_sent, "all_answered": got_all,
            "hostile_refused": sum(not r.get("ok") for r in hostile_results),
            "hostile_accepted": sum(bool(r.get("ok")) for r in hostile_results),
            "valid_accepted": sum(bool(r.get("ok")) for r in results[n_hostile:]),
            "target_unchanged": unchanged,
            "accepted_hostile": [r for r in hostile_results if r.get("ok")],
            "commands_rejected": bridge.stats.commands_rejected,
            "commands_accepted": bridge.stats.commands_accepted,
        }
    finally:
        if mqtt_task is not None:
            mqtt_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await mqtt_task
        await daemon.stop()
        await asyncio.to_thread(board.stop)
