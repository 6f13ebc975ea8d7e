"""The daemon: session + estimation + the outer loop + telemetry, on one asyncio loop.

Per telemetry frame: raw IMU counts -> SI (`sample.imu_si`) -> both Mahony filters (eq. 5-8)
-> configuration (eq. 9-11) -> FK (eq. 12) -> `ArmState`. Per control cycle: target (eq. 13 /
trajectories) -> controller (a registered `controllers.Controller`: eq. 20, 21 or 23) -> one
TORQUE_SETPOINT or VELOCITY_COMMAND naming the telemetry it answers. Per frame, once its
cycle has run, one `CycleSample` to every subscriber (`subscribe`).

On the wall clock the cycle runs once per period of a timerfd at absolute deadlines: as soon as
the period's telemetry has been read (the answer is as fresh as the link allows), or, when no
telemetry came, at the period's deadline on the last sample (the board's watchdog stays fed).
The deadlines are phase-locked midway between telemetry arrivals, so the timer's wake-up
stays out of the way of the telemetry it waits for. When the board runs its clock in
lockstep, the cycle runs once per telemetry frame and there is no timer (deterministic,
faster than real time).

The run modes, the latch and what resets and reconnects mean are `policy.RunModePolicy`; the
plausibility of a frame `plausibility`; the statistics `stats`.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import gc
import math
import time
from collections.abc import Callable, Mapping
from typing import Any

from host_daemon import controllers
from host_daemon.config import DaemonConfig
from host_daemon.control import ArmState
from host_daemon.controllers import Controller
from host_daemon.estimation import ConfigEstimator, euler_roll_pitch
from host_daemon.kinematics import ee_pose_world, forward_kinematics
from host_daemon.lockstep import OrderedInbox, Waiters, WriteGate
from host_daemon.modes import (
    DRIVING,
    LATCHED_MODES,
    BoardLatchedError,
    FaultPersistsError,
    RunMode,
    fault_names,
    latched_message,
)
from host_daemon.plausibility import (
    ACCEL_LSB_PER_G,
    ACCEL_NORM_MAX_G,
    ACCEL_NORM_MIN_G,
    IMPLAUSIBLE_HOLD_S,
    PlausibilityWatch,
    implausible,
)
from host_daemon.policy import RUN_MODES, RunModePolicy
from host_daemon.sample import CycleSample, ImuSI, Subscriber, imu_si
from host_daemon.session import BoardSession, SessionError
from host_daemon.stats import STATS_WINDOW, CycleStats, Ring
from host_daemon.timing import PeriodicTimer, TimerStats
from host_daemon.trajectory import Hold, Target
from host_daemon.transport import SerialTransport
from host_daemon.util import enum_name
from protocol import messages as m
from protocol.base import Message

__all__ = ["ACCEL_LSB_PER_G", "ACCEL_NORM_MAX_G", "ACCEL_NORM_MIN_G", "IMPLAUSIBLE_HOLD_S",
           "LATCHED_MODES", "RUN_MODES", "STATS_WINDOW", "BoardLatchedError", "BoardLostError",
           "CycleSample", "CycleStats", "Daemon", "FaultPersistsError", "Ring", "RunMode",
           "fault_names", "implausible", "latched_message"]

U32 = 0xFFFF_FFFF
TORQUE_SCALE = m.Telemetry.SCALE["tendon_torque"]
POSITION_SCALE = m.Telemetry.SCALE["motor_position"]
VELOCITY_SCALE = m.Telemetry.SCALE["motor_velocity"]
TORQUE_TO_RAW, VELOCITY_TO_RAW = (m.to_raw_torque_setpoint_tendon_torque,  # generated:
                                  m.to_raw_velocity_command_motor_velocity)  # round, saturate


class BoardLostError(SessionError):
    """The board stayed gone past the daemon's board_lost_timeout_s."""


#: what a frame's sample needs from the moment its telemetry was handled: (seq, telemetry,
#: rx time, state, IMU in SI, q_ee, q_base, run mode, controller, initialized, UAV pose)
_Frame = tuple[int, m.Telemetry, float, ArmState, ImuSI, Any, Any, RunMode, str, bool, Any, Any]
#: what the cycle did for a frame: (its state, the target, the error used, the frame sent)
_Answer = tuple[ArmState, "tuple[float, float] | None", "tuple[float, float] | None", Message]


class Daemon(RunModePolicy):
    """One arm behind one port."""

    def __init__(self, url: str, cfg: DaemonConfig, *, logger: Any, baud: int = 921600,
                 clock: str = "auto", rate_hz: float | None = None,
                 controller: str | None = None, board_lost_timeout_s: float = math.inf,
                 fatal_board_change: bool = False) -> None:
        """`board_lost_timeout_s`: the daemon fails (`failure`, BoardLostError) when the
        board stays gone this long (inf or 0: wait forever); `fatal_board_change`: another
        board_id behind the port fails it (BoardChangedError) instead of a new session."""
        if clock not in ("auto", "wall", "telemetry"):
            raise ValueError("clock must be auto, wall or telemetry")
        self.cfg = cfg
        self.log = logger
        self.rate_hz = float(rate_hz or cfg.loop.rate_hz)
        if not 1 <= self.rate_hz <= 1000:
            raise ValueError("the loop rate must be within 1..1000 Hz")
        self.clock = clock
        self._stopping = False
        #: lockstep: commands go out in front of the next answer; frames are handled one at a
        #: time once every continuation has run (`host_daemon.lockstep`)
        self._gate = WriteGate(lambda: self._telemetry_driven and self.session.ready
                               and not self._stopping and self._link_healthy())
        self._damage_seen = 0
        self._healthy_from = 0
        self._inbox = OrderedInbox()
        self.session = BoardSession(url, baud, logger=logger,
                                    parameters=cfg.board.set_parameters(round(self.rate_hz)),
                                    fatal_board_change=fatal_board_change,
                                    transport_factory=self._gate.factory(SerialTransport))
        self.board_lost_timeout_s = (math.inf if not board_lost_timeout_s
                                     else float(board_lost_timeout_s))
        #: set (with the exception) when the daemon cannot go on: a foreign board, a board
        #: gone past board_lost_timeout_s, another board when that is fatal
        self.failure: asyncio.Future[BaseException] | None = None
        self._lost_timer: asyncio.TimerHandle | None = None
        #: bumped by every estop: a mode change queued before it is not applied after it
        self._estops = 0
        self._plausibility = PlausibilityWatch()
        self._init_held_implausible = False  # (policy._hold_implausible)
        self._board_changed = False
        self.session.on_telemetry = self._on_telemetry
        self.session.on_message = self._on_message
        self.session.on_state = self._on_session_state
        self.session.on_telemetry_read = self._on_telemetry_read
        self.estimator = ConfigEstimator(cfg.filter.k_p, cfg.filter.k_i)
        self.state = ArmState()
        self.controller_name = controller or cfg.loop.controller
        self.controller: Controller = self._make_controller(self.controller_name)
        self.controller_kind = self.controller_name
        self.target: Target = Hold()
        self.target_t0 = 0.0
        self._run_mode = RunMode.IDLE
        self.stats = CycleStats()
        self.initialized = False
        self._init_since: float | None = None
        self._init_t0 = 0.0
        self._last_board_us: int | None = None
        self._board_time_s = 0.0
        self._timer: PeriodicTimer | None = None
        self._telemetry_driven = False
        #: a cycle has run since the last deadline (the wall-clock loop runs one a period)
        self._cycled_this_period = False
        #: the next telemetry is the first after a reconnect (is it the same boot?)
        self._check_after_reconnect = False
        self._resets_seen = 0
        self._rx_time = 0.0
        self._tasks: list[asyncio.Task[Any]] = []
        #: the SET_MODE that takes the board out of a watchdog HOLD (one at a time)
        self._resuming: asyncio.Task[None] | None = None
        self._resume_sent_s = -math.inf
        self._arrival_phases: list[float] = []
        #: subscribers to one CycleSample per telemetry frame (recorder, series, MQTT)
        self._subscribers: list[Subscriber] = []
        #: wall clock: the frames read since the last cycle, published after it
        self._pending: list[_Frame] = []
        self._answer: _Answer | None = None
        self._waiters = Waiters()
        #: called with every new ArmState, before its cycle (tests; new code subscribes)
        self.state_listeners: list[Callable[[ArmState], None]] = []
        #: called with every event `emit` logs
        self.event_listeners: list[Callable[[str, dict[str, Any]], None]] = []
        self._mode_lock = asyncio.Lock()
        self.uav_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.uav_quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        #: the MQTT bridge when one is attached (host_daemon.integration.attach_mqtt)
        self.mqtt_bridge: Any = None

    # --- set-up and tear-down -------------------------------------------------------------------

    def _link_healthy(self) -> bool:
        """Lockstep commands wait for the next answer only on a clean link (no frame damaged
        or lost in the last 250) and outside a watchdog HOLD (a resume goes out at once). In
        a HOLD the daemon commanded they wait too: a plausibility HOLD's resume went out at
        once, and the board took it at whichever answer's tick its bytes reached."""
        st = self.session.decoder.stats
        damage = st.garbage_bytes + st.sequence_gaps
        if damage != self._damage_seen:
            self._damage_seen = damage
            self._healthy_from = self.state.samples + 250
        watchdog_hold = self.state.mode == m.Mode.HOLD and self.run_mode in DRIVING
        return self.state.samples >= self._healthy_from and not watchdog_hold

    @property
    def telemetry_driven(self) -> bool:
        """The cycle runs once per telemetry frame (a lockstep board), not on a timer."""
        return self._telemetry_driven

    def timer_stats(self) -> TimerStats | None:
        """The wall-clock loop's timer counters (cycles, missed; live), None without a timer."""
        return self._timer.stats if self._timer is not None else None

    async def start(self) -> m.BoardInfo:
        """Connects (raises on a missing/busy port, a silent board or a version mismatch),
        then keeps the session and the loop running in background tasks."""
        self.failure = asyncio.get_running_loop().create_future()
        info = await self.session.connect()
        self._telemetry_driven = self.clock == "telemetry" or (
            self.clock == "auto" and bool(info.capabilities & m.CapabilitiesFlag.LOCKSTEP))
        if self._telemetry_driven and self.state.samples:
            self.cycle()  # answer the telemetry that arrived during the handshake
        # the loop allocates little but often: keep the cyclic collector from walking the
        # start-up objects (frozen) and from running every few hundred allocations
        gc.freeze()
        gc.set_threshold(50_000, 20, 100)
        if not self._telemetry_driven:
            self._timer = PeriodicTimer(1.0 / self.rate_hz, self._on_deadline)
        session_task = asyncio.create_task(self.session.maintain(), name="session")
        session_task.add_done_callback(self._on_session_ended)
        self._tasks.append(session_task)
        self.emit("started", {"clock": "telemetry" if self._telemetry_driven else "wall",
                              "rate_hz": self.rate_hz, "controller": self.controller_name})
        if self._timer is not None:
            self._timer.start()  # last: the start-up's own work does not make its first miss
        return info

    def _on_session_ended(self, task: asyncio.Task[None]) -> None:
        if task.cancelled():
            return
        exc = task.exception()
        if exc is not None:
            self._fail(exc)

    def _fail(self, exc: BaseException) -> None:
        """The daemon cannot go on: `failure` gets `exc` (the CLI exits, a scenario fails)."""
        if self.failure is not None and not self.failure.done():
            self.emit("daemon_failed", {"error": str(exc), "kind": type(exc).__name__})
            self.failure.set_result(exc)

    async def wait_failed(self) -> BaseException:
        """Returns the exception that ended the daemon (waits until there is one)."""
        assert self.failure is not None, "start() first"
        return await asyncio.shield(self.failure)

    def _board_lost(self) -> None:
        self._lost_timer = None
        if not self.session.ready:
            self._fail(BoardLostError(
                f"board at {self.session.url} gone for more than "
                f"{self.board_lost_timeout_s:g} s (--board-lost-timeout-s)"))

    async def stop(self) -> None:
        self._stopping = True
        self._gate.flush()
        self._inbox.clear()
        if self._lost_timer is not None:
            self._lost_timer.cancel()
        if self._timer is not None:
            self._timer.stop()
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        await self.session.aclose()

    def emit(self, name: str, payload: dict[str, Any], *, log: bool = True) -> None:
        """One structured event per state change (log + listeners), never per cycle;
        `log=False` when the line is already in the log under another hand."""
        if log:
            self.log.info(name, **payload)
        for listener in self.event_listeners:
            listener(name, payload)

    # --- subscribers: one CycleSample per telemetry frame ---------------------------------------

    def subscribe(self, callback: Subscriber) -> Callable[[], None]:
        """`callback(sample)` for every telemetry frame from now on, once its cycle has run;
        returns the function that unsubscribes it. A callback that raises is unsubscribed
        (and logged): a subscriber never takes the loop down."""
        self._subscribers.append(callback)
        return lambda: self.unsubscribe(callback)

    def unsubscribe(self, callback: Subscriber) -> None:
        with contextlib.suppress(ValueError):
            self._subscribers.remove(callback)

    def _frame(self, seq: int, t: m.Telemetry, rx_time: float, st: ArmState,
               imu: ImuSI) -> _Frame:
        est = self.estimator
        return (seq, t, rx_time, st, imu, est.ee.q, est.base.q, self._run_mode,
                self.controller_name, self.initialized, self.uav_position_m, self.uav_quat_wxyz)

    def _publish(self, f: _Frame, answer: _Answer | None) -> None:
        seq, t, rx_time, st, imu, q_ee, q_base, mode, controller, initialized, pos, quat = f
        if answer is not None and answer[0] is st:
            target, error, command = answer[1], answer[2], answer[3]
        else:
            target, error, command = self.target_at(mode, st.time_s), None, None
        arm = self.cfg.arm
        sample = CycleSample(t, seq, rx_time, st.time_s, st, imu, q_ee, q_base, mode.value,
                             controller, initialized, target, error, command, pos, quat,
                             arm.base_offset_m, arm.length_m)
        for callback in list(self._subscribers):
            try:
                callback(sample)
            except Exception as exc:
                self.unsubscribe(callback)
                self.log.error("subscriber_failed", subscriber=repr(callback), error=repr(exc))

    def target_at(self, mode: RunMode, time_s: float) -> tuple[float, float] | None:
        """The target (theta_d, phi_d) the loop steers toward in `mode` at board time
        `time_s`: level in INIT, the trajectory in RUN, none otherwise. (The cycle, and every
        sample, take it from here.)"""
        if mode == RunMode.INIT:
            return (0.0, 0.0)
        if mode == RunMode.RUN:
            theta_d, phi_d = self.target.at(time_s - self.target_t0)
            return (theta_d, phi_d)
        return None

    # --- estimation (per telemetry frame) -------------------------------------------------------

    def _lock_phase(self, rx_time: float) -> None:
        """Phase-locks the wall-clock deadlines to the board's telemetry: each deadline falls
        midway between two arrivals (the median arrival phase plus half a period), so the
        period's telemetry is read before its deadline and the timer's wake-up does not
        compete with it. Telemetry that is not periodic at the loop rate (another rate, or
        too jittery to tell) leaves the phase alone."""
        timer = self._timer
        if timer is None:
            return
        phases = self._arrival_phases
        phases.append(timer.phase_of(rx_time))
        if len(phases) >= max(20, round(self.rate_hz)):  # about once a second
            period = timer.period_s
            ref = phases[0]
            rel = sorted((p - ref + period / 2) % period - period / 2 for p in phases)
            median = ref + rel[len(rel) // 2]
            rel = sorted((p - median + period / 2) % period - period / 2 for p in phases)
            spread = rel[(3 * len(rel)) // 4] - rel[len(rel) // 4]
            phases.clear()
            if spread > period / 4:
                return
            error = (median + period / 2 + period / 2) % period - period / 2
            if abs(error) > period / 10:
                timer.shift_phase(error)

    def _on_telemetry_read(self) -> None:
        """Wall clock: the first telemetry read in a period runs that period's cycle; the
        frames read are then published (the one the cycle answered with its answer)."""
        if self._timer is not None and not self._cycled_this_period:
            self._cycled_this_period = True
            self.stats.arrival_cycles += 1
            self._answer = None
            self.cycle()
            self.stats.answer_us.append((time.monotonic() - self._rx_time) * 1e6)
        if self._pending:
            frames, self._pending = self._pending, []
            for f in frames:
                self._publish(f, self._answer)

    def _on_deadline(self) -> None:
        """Wall clock: a period ended; if no telemetry ran its cycle, run it now on the last
        sample (a lost or late frame must not starve the board's watchdog)."""
        if not self._cycled_this_period:
            self.stats.deadline_cycles += 1
            self.cycle()
        self._cycled_this_period = False

    def _on_telemetry(self, seq: int, t: m.Telemetry, rx_time: float) -> None:
        if self._telemetry_driven:  # lockstep: in order, once the loop is idle
            self._inbox.put(self._handle_telemetry, seq, t, rx_time)
        else:
            self._handle_telemetry(seq, t, rx_time)

    def _handle_telemetry(self, seq: int, t: m.Telemetry, rx_time: float) -> None:
        if self._stopping:
            return
        t0 = time.perf_counter()
        self._rx_time = rx_time
        self._lock_phase(rx_time)
        last = self._last_board_us
        self._last_board_us = t.board_time_us
        if self._check_after_reconnect:
            self._check_reconnected_board(t, last)
        if last is None:
            # state.time_s is the board's clock (unwrapped), so it lines up with the board's
            # own records (e.g. an emulated board's ground truth)
            self._board_time_s = t.board_time_us * 1e-6
            dt = 1.0 / self.rate_hz
        else:
            dt = ((t.board_time_us - last) & U32) * 1e-6
            if not 0.0 < dt < 0.5:  # a reset or a gap: keep the clock continuous
                dt = 1.0 / self.rate_hz
            self._board_time_s += dt
        imu = imu_si(t)
        est = self.estimator
        theta, phi = est.update(imu[0], imu[1], imu[2], imu[3], dt)
        roll, pitch = euler_roll_pitch(est.ee.q)
        tq = t.tendon_torque
        mp = t.motor_position
        mv = t.motor_velocity
        # a new state per frame: a sample that holds one keeps what it saw
        st = self.state = ArmState(
            self._board_time_s, theta, phi,
            (tq[0] * TORQUE_SCALE, tq[1] * TORQUE_SCALE, tq[2] * TORQUE_SCALE,
             tq[3] * TORQUE_SCALE),
            (mp[0] * POSITION_SCALE, mp[1] * POSITION_SCALE, mp[2] * POSITION_SCALE,
             mp[3] * POSITION_SCALE),
            (mv[0] * VELOCITY_SCALE, mv[1] * VELOCITY_SCALE, mv[2] * VELOCITY_SCALE,
             mv[3] * VELOCITY_SCALE),
            t.mode, t.status_flags, t.fault_flags,
            forward_kinematics(theta, phi, self.cfg.arm.length_m), roll, pitch, seq,
            self.state.samples + 1)
        self.stats.observe(t, self.initialized)
        why = implausible(t)
        log_it, hold = self._plausibility.observe(why, st.time_s, self.stats)
        if log_it:
            self.log.warning("implausible_telemetry", reason=why,
                             frames=self.stats.implausible_frames)
        if hold and self.run_mode in DRIVING and st.mode not in LATCHED_MODES:
            since = self._plausibility.since_s or st.time_s
            self.stats.implausible_holds += 1
            self.emit("implausible_hold", {"reason": why, "for_s": round(st.time_s - since, 3),
                                           "frames": self.stats.implausible_frames})
            self._spawn(self._hold_implausible(self.run_mode == RunMode.INIT))
        elif self._init_held_implausible:
            self._resume_init_if_plausible(t.mode, self._plausibility.plausible_since_s)
        if t.mode in LATCHED_MODES and self.run_mode in (RunMode.RUN, RunMode.INIT,
                                                         RunMode.HOLD):
            # the board latched (a fault, an estop from elsewhere, a lockout): the daemon
            # stops driving it and waits for the operator (clear_fault, then a new start)
            previous, self.run_mode = self.run_mode, RunMode.IDLE
            self.emit("board_latched", {"mode": enum_name(m.Mode, t.mode),
                                        "fault_flags": fault_names(t.fault_flags),
                                        "run_mode_was": previous.value})
        self.stats.estimate_us.append((time.perf_counter() - t0) * 1e6)
        for listener in self.state_listeners:
            listener(st)
        if t.mode == m.Mode.HOLD and self.run_mode in DRIVING:
            self._resume_if_held()
        if self._telemetry_driven:
            frame = self._frame(seq, t, rx_time, st, imu) if self._subscribers else None
            self._answer = None
            self.cycle()
            if frame is not None:
                self._publish(frame, self._answer)
        elif self._subscribers:
            if self._timer is None:  # not running (yet): no cycle answers it
                self._publish(self._frame(seq, t, rx_time, st, imu), None)
            else:
                self._pending.append(self._frame(seq, t, rx_time, st, imu))
        if self._waiters:
            self._waiters.resolve(self.state.time_s)

    def _on_message(self, msg: Any) -> None:
        if self._telemetry_driven:
            self._inbox.put(self._handle_message, msg)
        else:
            self._handle_message(msg)

    def _handle_message(self, msg: Any) -> None:
        if isinstance(msg, m.FaultEvent):
            self.emit("board_fault", {"code": enum_name(m.FaultCode, msg.fault_code),
                                      "mode_before": enum_name(m.Mode, msg.mode_before),
                                      "mode_after": enum_name(m.Mode, msg.mode_after),
                                      "detail": msg.detail})
            if msg.fault_code == m.FaultCode.WATCHDOG:
                self.stats.watchdog_holds += 1
                if self.run_mode in DRIVING and msg.mode_after == m.Mode.HOLD:
                    self._resume_if_held(m.Mode.HOLD)

    def _on_session_state(self, what: str) -> None:
        # the session has logged the change itself (session_ready with the board's version,
        # id and reset cause; port_lost; board_reset_detected): listeners only, so the log
        # has no bare duplicate `session_ready` line
        self.emit("session_" + what, {}, log=False)
        if what == "lost" and self._lost_timer is None and \
                math.isfinite(self.board_lost_timeout_s):
            self._lost_timer = asyncio.get_running_loop().call_later(
                self.board_lost_timeout_s, self._board_lost)
        if what == "ready" and self._lost_timer is not None:
            self._lost_timer.cancel()
            self._lost_timer = None
        if what == "board_changed":
            # another board: a new session and a new initialization (never resumed)
            self._board_changed = True
            return
        if what == "ready" and self._telemetry_driven and self.state.samples:
            self.cycle()  # a lockstep board waits for an answer to its last telemetry
        again = self.session.stats.handshakes > 1
        changed, self._board_changed = self._board_changed, False
        if what == "ready" and changed:
            self.initialized = False
            self._last_board_us = None
            self.estimator = ConfigEstimator(self.cfg.filter.k_p, self.cfg.filter.k_i)
        if what == "ready" and again and self.run_mode in DRIVING:
            resets = self.session.stats.resets_detected
            if changed:
                self._start_over("board_changed")
            elif resets == self._resets_seen and self.initialized:
                # the port came back (a shaken cable, a USB re-enumeration): if the board
                # did not restart meanwhile it still has its parameters and holds the arm
                # (its watchdog); the first telemetry tells, and then the HOLD resumes
                # where the loop was, without a new initialization
                self._check_after_reconnect = True
            else:
                self._start_over("board_reset")
        if what == "ready":
            self._resets_seen = self.session.stats.resets_detected

    # --- the cycle ------------------------------------------------------------------------------

    def cycle(self) -> None:
        """One outer-loop cycle: target -> controller -> one frame to the board."""
        if not self.session.ready:
            return
        t0 = time.perf_counter()
        st = self.state
        seq = st.telemetry_seq
        self.stats.cycles += 1
        mode = self._run_mode
        dt = 1.0 / self.rate_hz
        if mode == RunMode.INIT:
            self._init_step(st)
        target = self.target_at(mode, st.time_s)
        error = None
        c = self.controller
        if target is not None and st.mode == c.board_mode and st.samples:
            u = c.update(st, target[0], target[1], dt)
            error = c.error
            if c.board_mode == m.Mode.TORQUE:
                msg: Message = m.TorqueSetpoint(
                    telemetry_seq=seq, tendon_torque=[TORQUE_TO_RAW(x) for x in u])
            else:
                msg = m.VelocityCommand(telemetry_seq=seq,
                                        motor_velocity=[VELOCITY_TO_RAW(x) for x in u])
        else:
            msg = m.Heartbeat(telemetry_seq=seq)
        gate = self._gate
        gate.answering = True  # what a step queued goes out in front of it
        try:
            self.session.send(msg)
        finally:
            gate.answering = False
        self._answer = (st, target, error, msg)
        self.stats.sent += 1
        self.stats.compute_us.append((time.perf_counter() - t0) * 1e6)

    # --- commands (CLI, MQTT, scenarios) --------------------------------------------------------

    def set_uav_pose(self, position_m: tuple[float, float, float],
                     quat_wxyz: tuple[float, float, float, float]) -> None:
        """The UAV's pose in W (eq. 1-2; from VICON, the flight controller or MQTT)."""
        self.uav_position_m, self.uav_quat_wxyz = position_m, quat_wxyz

    def set_base_attitude(self, quat_wxyz: tuple[float, float, float, float]) -> None:
        """The base attitude R_W^V from the flight controller (`--fc`) into the estimator."""
        self.estimator.set_base_attitude(quat_wxyz)

    def ee_pose_world(self) -> Any:
        """T_E^W = T_W^V T_V^B T_B^E (eq. 1-2) for the current configuration, 4x4."""
        st = self.state
        return ee_pose_world(self.uav_position_m, self.uav_quat_wxyz, self.cfg.arm.base_offset_m,
                             st.theta_rad, st.phi_rad, self.cfg.arm.length_m)

    def set_target(self, target: Target) -> None:
        self.target = target
        self.target_t0 = self.state.time_s
        self.emit("target", {"target": type(target).__name__,
                             "duration_s": None if math.isinf(target.duration_s)
                             else round(target.duration_s, 3)})

    def set_gains(self, gains: Mapping[str, float]) -> dict[str, float]:
        """Sets the running controller's settable gains (`ControllerSpec.gains`; others are
        ignored) in its config section, shared by `cfg` and the controller. Returns them."""
        spec = controllers.get(self.controller_kind)
        values = {spec.gains[g]: float(v) for g, v in gains.items() if g in spec.gains}
        if values:
            section = dataclasses.replace(self.controller.cfg, **values)
            self.cfg = self.cfg.with_section(spec.name, section)
            self.controller.cfg = section
        return values

    async def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Waits until predicate(); False after timeout_s. Telemetry-driven (lockstep): checked
        after every frame, timeout_s in board time (or timeout_s of wall time without
        telemetry); otherwise polled every 5 ms of wall time."""
        if predicate():
            return True
        if not self._telemetry_driven:
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                await asyncio.sleep(0.005)
                if predicate():
                    return True
            return predicate()
        return await self._waiters.wait(predicate, self.state.time_s + timeout_s, timeout_s,
                                        lambda: self.state.samples)
