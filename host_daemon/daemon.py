"""The daemon: session + estimation + the outer loop + telemetry, on one asyncio loop.

Per telemetry frame: raw IMU counts -> both Mahony filters (eq. 5-8) -> configuration
(eq. 9-11) -> FK (eq. 12) -> `ArmState`. Per control cycle: target (eq. 13 / trajectories)
-> controller (eq. 20, 21 or 23) -> one TORQUE_SETPOINT or VELOCITY_COMMAND naming the
telemetry it answers.

On the wall clock the cycle runs once per period of a timerfd at absolute deadlines: as soon as
the period's telemetry has been read (the answer is as fresh as the link allows), or, when no
telemetry came, at the period's deadline on the last sample (the board's watchdog stays fed).
The deadlines are phase-locked midway between telemetry arrivals, so the timer's wake-up
stays out of the way of the telemetry it waits for. When the board runs its clock in
lockstep, the cycle runs once per telemetry frame and there is no timer (deterministic,
faster than real time).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import itertools
import math
import time
from collections import deque
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, SupportsIndex, overload

from host_daemon.config import DaemonConfig
from host_daemon.control import (
    ArmState,
    CascadedController,
    ConfigPiController,
    Controller,
    OpenLoopController,
)
from host_daemon.estimation import ConfigEstimator, euler_roll_pitch
from host_daemon.kinematics import ee_pose_world, forward_kinematics
from host_daemon.session import BoardSession, NackError, SessionError, enum_name
from host_daemon.timing import PeriodicTimer
from host_daemon.trajectory import Hold, Target
from protocol import messages as m

U32 = 0xFFFF_FFFF
TORQUE_SCALE = m.Telemetry.SCALE["tendon_torque"]
POSITION_SCALE = m.Telemetry.SCALE["motor_position"]
VELOCITY_SCALE = m.Telemetry.SCALE["motor_velocity"]
RUN_MODES = ("idle", "init", "run", "hold", "estop", "clear_fault")
#: board modes that only an explicit clear (FAULT, ESTOP) or a power cycle (LOCKOUT) leave
LATCHED_MODES = (m.Mode.FAULT, m.Mode.ESTOP, m.Mode.LOCKOUT)
#: samples kept per statistic (the percentiles of `summary` are over the newest ones):
#: one minute at 1 kHz
STATS_WINDOW = 60_000
#: plausibility of a telemetry frame (see `implausible`): an accelerometer whose norm is
#: outside these bounds cannot be on this arm, even on a flying base (free fall is 0 g; a
#: multirotor's hardest manoeuvres stay well under 3 g)
ACCEL_NORM_MIN_G = 0.2
ACCEL_NORM_MAX_G = 3.5
#: board time implausible frames must last, without one plausible frame between, before the
#: daemon puts the arm in HOLD (as the board does for a stuck sensor)
IMPLAUSIBLE_HOLD_S = 0.1
ACCEL_LSB_PER_G = 8192  # MPU-6050 at +-4 g (PROTOCOL.md section 3)
_MODE_MAX = max(int(x) for x in m.Mode)
_STATUS_BITS = sum(int(f) for f in m.StatusFlag)
_FAULT_BITS = sum(int(f) for f in m.FaultFlag)


def fault_names(flags: int) -> str:
    """The names of the fault flags set in `flags` (m.FaultFlag), or "none"."""
    names = [f.name or str(int(f)) for f in m.FaultFlag if flags & f]
    unknown = flags & ~_FAULT_BITS
    if unknown:
        names.append(f"UNKNOWN(0x{unknown:04X})")
    return "+".join(names) if names else "none"


def implausible(t: m.Telemetry) -> str | None:
    """Why this telemetry frame cannot be physical, or None: an IMU axis at its rail
    (+-32767 / -32768), an accelerometer norm outside ACCEL_NORM_MIN_G..ACCEL_NORM_MAX_G,
    a mode beyond the catalogue's, or status/fault bits the catalogue does not define."""
    for name, accel, gyro in (("ee", t.ee_accel, t.ee_gyro), ("base", t.base_accel,
                                                               t.base_gyro)):
        for v in itertools.chain(accel, gyro):
            if v >= 32767 or v <= -32768:
                return f"{name}_imu_saturated"
        norm_g = math.sqrt(accel[0] ** 2 + accel[1] ** 2 + accel[2] ** 2) / ACCEL_LSB_PER_G
        if not ACCEL_NORM_MIN_G <= norm_g <= ACCEL_NORM_MAX_G:
            return f"{name}_accel_norm"
    if t.mode > _MODE_MAX:
        return "mode"
    if t.status_flags & ~_STATUS_BITS or t.fault_flags & ~_FAULT_BITS:
        return "flags"
    return None


class BoardLatchedError(RuntimeError):
    """A command the board's latch forbids (FAULT, ESTOP or LOCKOUT); the message says what
    to do (clear_fault first, or power-cycle the board)."""


class FaultPersistsError(BoardLatchedError):
    """clear_fault refused by the board (NACK FAULT_PERSISTS): the flags' causes persist."""


class BoardLostError(SessionError):
    """The board stayed gone past the daemon's board_lost_timeout_s."""


def latched_message(mode: int, fault_flags: int, what: str) -> str:
    """The one-line refusal of `what` on a board latched in `mode`."""
    name = enum_name(m.Mode, mode)
    if mode == m.Mode.LOCKOUT:
        return (f"{what} refused: the board is in LOCKOUT (latched faults: "
                f"{fault_names(fault_flags)}): no command leaves it, power-cycle the board")
    return (f"{what} refused: the board is in {name} (latched faults: "
            f"{fault_names(fault_flags)}): send clear_fault first")


class Ring(deque[Any]):
    """A bounded ring of samples (collections.deque with maxlen) that also slices."""

    def __init__(self, maxlen: int = STATS_WINDOW, items: Iterable[Any] = ()) -> None:
        super().__init__(items, maxlen)

    @overload
    def __getitem__(self, i: SupportsIndex) -> Any: ...
    @overload
    def __getitem__(self, i: slice) -> list[Any]: ...

    def __getitem__(self, i: SupportsIndex | slice) -> Any:
        if isinstance(i, slice):
            return list(self)[i]
        return super().__getitem__(i)


def _ring() -> Ring:
    return Ring()


def _raw16(x: float, scale: float) -> int:
    v = round(x / scale)
    return -32768 if v < -32768 else (32767 if v > 32767 else v)


@dataclass
class CycleStats:
    cycles: int = 0
    sent: int = 0
    #: wall clock: cycles run as their period's telemetry was read, and cycles run at a
    #: deadline because no telemetry came in its period (on the last sample)
    arrival_cycles: int = 0
    deadline_cycles: int = 0
    #: host compute per cycle (estimation is per telemetry and counted separately), us
    compute_us: Ring = field(default_factory=_ring)
    estimate_us: Ring = field(default_factory=_ring)
    #: the board's own measurement of telemetry-out to command-in, per telemetry frame, us
    round_trip_us: Ring = field(default_factory=_ring)
    #: wall clock: from the read that brought a period's telemetry to the write of its answer
    #: (the host's share of the round trip), us
    answer_us: Ring = field(default_factory=_ring)
    #: rising edges of a tendon's slack flag; from the board's start (its tendons start
    #: slack, and their flags flicker while INIT takes them up) and after initialization
    slack_events: int = 0
    slack_events_after_init: int = 0
    watchdog_holds: int = 0
    #: telemetry frames that cannot be physical (`implausible`), by reason, and the HOLDs
    #: they caused (sustained for IMPLAUSIBLE_HOLD_S)
    implausible_frames: int = 0
    implausible_by_reason: dict[str, int] = field(default_factory=dict)
    implausible_holds: int = 0

    def keep_last(self) -> None:
        """(The rings are bounded by construction; kept for callers.)"""

    def rings(self) -> dict[str, Ring]:
        return {"compute_us": self.compute_us, "estimate_us": self.estimate_us,
                "round_trip_us": self.round_trip_us, "answer_us": self.answer_us}

    def summary(self) -> dict[str, Any]:
        def pct(xs: Ring, q: float) -> float | None:
            if not xs:
                return None
            ys = sorted(xs)
            return float(ys[min(len(ys) - 1, int(q * len(ys)))])

        return {
            "cycles": self.cycles, "sent": self.sent, "arrival_cycles": self.arrival_cycles,
            "deadline_cycles": self.deadline_cycles, "slack_events": self.slack_events,
            "slack_events_after_init": self.slack_events_after_init,
            "watchdog_holds": self.watchdog_holds,
            "implausible_frames": self.implausible_frames,
            "implausible_by_reason": dict(self.implausible_by_reason),
            "implausible_holds": self.implausible_holds,
            "stats_window": STATS_WINDOW,
            "compute_us": {"p50": pct(self.compute_us, 0.5), "p99": pct(self.compute_us, 0.99)},
            "estimate_us": {"p50": pct(self.estimate_us, 0.5),
                            "p99": pct(self.estimate_us, 0.99)},
            "answer_us": {"p50": pct(self.answer_us, 0.5), "p99": pct(self.answer_us, 0.99)},
            "round_trip_us": {"n": len(self.round_trip_us),
                              "p50": pct(self.round_trip_us, 0.5),
                              "p99": pct(self.round_trip_us, 0.99),
                              "p999": pct(self.round_trip_us, 0.999)},
        }


class Daemon:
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
        self.session = BoardSession(url, baud, logger=logger,
                                    parameters=cfg.board.set_parameters(round(self.rate_hz)),
                                    fatal_board_change=fatal_board_change)
        self.board_lost_timeout_s = (math.inf if not board_lost_timeout_s
                                     else float(board_lost_timeout_s))
        #: set (with the exception) when the daemon cannot go on: a foreign board, a board
        #: gone past board_lost_timeout_s, another board when that is fatal
        self.failure: asyncio.Future[BaseException] | None = None
        self._lost_timer: asyncio.TimerHandle | None = None
        #: bumped by every estop: a mode change queued before it is not applied after it
        self._estops = 0
        self._implausible_since_s: float | None = None
        self._board_changed = False
        self.session.on_telemetry = self._on_telemetry
        self.session.on_message = self._on_message
        self.session.on_state = self._on_session_state
        self.session.on_telemetry_read = self._on_telemetry_read
        self.estimator = ConfigEstimator(cfg.filter.k_p, cfg.filter.k_i)
        self.state = ArmState()
        self.controller_name = controller or cfg.loop.controller
        self.controller: Controller = self._make_controller(self.controller_name)
        self.target: Target = Hold()
        self.target_t0 = 0.0
        self.run_mode = "idle"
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
        self._last_slack = 0
        #: the SET_MODE that takes the board out of a watchdog HOLD (one at a time)
        self._resuming: asyncio.Task[None] | None = None
        self._resume_sent_s = -math.inf
        self._arrival_phases: list[float] = []
        #: listeners: called with every new ArmState (recorders, MQTT, tests)
        self.state_listeners: list[Callable[[ArmState], None]] = []
        self.event_listeners: list[Callable[[str, dict[str, Any]], None]] = []
        self._mode_lock = asyncio.Lock()
        self.uav_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.uav_quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        #: the MQTT bridge when one is attached (host_daemon.integration.attach_mqtt)
        self.mqtt_bridge: Any = None

    # ------------------------------------------------------------------------------------------
    # set-up
    # ------------------------------------------------------------------------------------------

    def _make_controller(self, name: str) -> Controller:
        c = self.cfg
        if name == "cascaded":
            return CascadedController(c.cascaded, c.board.pretension_floor_nm, c.loop.error_form)
        if name == "open_loop":
            return OpenLoopController(c.open_loop, c.arm.pulley_radius_m, c.arm.disk_radius_m,
                                      c.board.velocity_limit_rad_s, c.loop.error_form)
        if name == "config_pi":
            return ConfigPiController(c.config_pi, c.board.velocity_limit_rad_s,
                                      c.loop.error_form)
        raise ValueError(f"unknown controller {name!r} (cascaded, open_loop, config_pi)")

    async def start(self) -> m.BoardInfo:
        """Connects (raises on a missing/busy port, a silent board or a version mismatch),
        then keeps the session and the loop running in background tasks."""
        self.failure = asyncio.get_running_loop().create_future()
        info = await self.session.connect()
        self._telemetry_driven = self.clock == "telemetry" or (
            self.clock == "auto" and bool(info.capabilities & m.CapabilitiesFlag.LOCKSTEP))
        if self._telemetry_driven and self.state.samples:
            self.cycle()  # answer the telemetry that arrived during the handshake
        if not self._telemetry_driven:
            # the loop allocates little but often: keep the cyclic collector from walking the
            # start-up objects (frozen) and from running every few hundred allocations
            gc.freeze()
            gc.set_threshold(50_000, 20, 100)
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

    def emit(self, name: str, payload: dict[str, Any]) -> None:
        """One structured event per state change (log + listeners), never per cycle."""
        self.log.info(name, **payload)
        for listener in self.event_listeners:
            listener(name, payload)

    # ------------------------------------------------------------------------------------------
    # estimation (per telemetry frame)
    # ------------------------------------------------------------------------------------------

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
        """Wall clock: the first telemetry read in a period runs that period's cycle."""
        if self._timer is not None and not self._cycled_this_period:
            self._cycled_this_period = True
            self.stats.arrival_cycles += 1
            self.cycle()
            self.stats.answer_us.append((time.monotonic() - self._rx_time) * 1e6)

    def _on_deadline(self) -> None:
        """Wall clock: a period ended; if no telemetry ran its cycle, run it now on the last
        sample (a lost or late frame must not starve the board's watchdog)."""
        if not self._cycled_this_period:
            self.stats.deadline_cycles += 1
            self.cycle()
        self._cycled_this_period = False

    def _on_telemetry(self, seq: int, t: m.Telemetry, rx_time: float) -> None:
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
        theta, phi = self.estimator.update_raw(t.ee_gyro, t.ee_accel, t.base_gyro, t.base_accel,
                                               dt)
        roll, pitch = euler_roll_pitch(self.estimator.ee.q)
        tq = t.tendon_torque
        mp = t.motor_position
        mv = t.motor_velocity
        st = self.state
        st.time_s = self._board_time_s
        st.theta_rad, st.phi_rad = theta, phi
        st.torque_nm = (tq[0] * TORQUE_SCALE, tq[1] * TORQUE_SCALE, tq[2] * TORQUE_SCALE,
                        tq[3] * TORQUE_SCALE)
        st.motor_angle_rad = (mp[0] * POSITION_SCALE, mp[1] * POSITION_SCALE,
                              mp[2] * POSITION_SCALE, mp[3] * POSITION_SCALE)
        st.motor_velocity_rad_s = (mv[0] * VELOCITY_SCALE, mv[1] * VELOCITY_SCALE,
                                   mv[2] * VELOCITY_SCALE, mv[3] * VELOCITY_SCALE)
        st.mode, st.status_flags, st.fault_flags = t.mode, t.status_flags, t.fault_flags
        st.ee_pos_b_m = forward_kinematics(theta, phi, self.cfg.arm.length_m)
        st.ee_roll_rad, st.ee_pitch_rad = roll, pitch
        st.telemetry_seq = seq
        st.samples += 1
        if t.round_trip_us:
            self.stats.round_trip_us.append(t.round_trip_us)
        slack = t.status_flags & 0b1111
        if slack & ~self._last_slack:
            self.stats.slack_events += 1
            if self.initialized:
                self.stats.slack_events_after_init += 1
        self._last_slack = slack
        why = implausible(t)
        if why is not None:
            self._on_implausible(why)
        else:
            self._implausible_since_s = None
        if t.mode in LATCHED_MODES and self.run_mode in ("run", "init", "hold"):
            # the board latched (a fault, an estop from elsewhere, a lockout): the daemon
            # stops driving it and waits for the operator (clear_fault, then a new start)
            previous, self.run_mode = self.run_mode, "idle"
            self.emit("board_latched", {"mode": enum_name(m.Mode, t.mode),
                                        "fault_flags": fault_names(t.fault_flags),
                                        "run_mode_was": previous})
        self.stats.estimate_us.append((time.perf_counter() - t0) * 1e6)
        for listener in self.state_listeners:
            listener(st)
        if t.mode == m.Mode.HOLD and self.run_mode in ("run", "init"):
            self._resume_if_held()
        if self._telemetry_driven:
            self.cycle()

    def _on_implausible(self, why: str) -> None:
        """Counts a frame that cannot be physical; IMPLAUSIBLE_HOLD_S of them in a row (board
        time) put a running arm in HOLD, once per episode."""
        st = self.stats
        st.implausible_frames += 1
        st.implausible_by_reason[why] = st.implausible_by_reason.get(why, 0) + 1
        now = self.state.time_s
        if self._implausible_since_s is None:
            self._implausible_since_s = now
            if st.implausible_frames == 1 or st.implausible_frames % 1000 == 0:
                self.log.warning("implausible_telemetry", reason=why,
                                 frames=st.implausible_frames)
            return
        if now - self._implausible_since_s < IMPLAUSIBLE_HOLD_S:
            return
        if self.run_mode in ("run", "init") and self.state.mode not in LATCHED_MODES:
            st.implausible_holds += 1
            self.emit("implausible_hold", {"reason": why,
                                           "for_s": round(now - self._implausible_since_s, 3),
                                           "frames": st.implausible_frames})
            self._spawn(self._hold_quietly())

    async def _hold_quietly(self) -> None:
        with contextlib.suppress(BoardLatchedError, NackError, TimeoutError, ConnectionError):
            await self.set_run_mode("hold")

    def _on_message(self, msg: Any) -> None:
        if isinstance(msg, m.FaultEvent):
            self.emit("board_fault", {"code": enum_name(m.FaultCode, msg.fault_code),
                                      "mode_before": enum_name(m.Mode, msg.mode_before),
                                      "mode_after": enum_name(m.Mode, msg.mode_after),
                                      "detail": msg.detail})
            if msg.fault_code == m.FaultCode.WATCHDOG:
                self.stats.watchdog_holds += 1
                if self.run_mode in ("run", "init") and msg.mode_after == m.Mode.HOLD:
                    self._resume_if_held(m.Mode.HOLD)

    def _on_session_state(self, what: str) -> None:
        self.emit("session_" + what, {})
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
        if what == "ready" and again and self.run_mode in ("run", "init"):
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

    def _start_over(self, why: str, board_mode: int | None = None) -> None:
        """A reset board is IDLE with its defaults: start over from INIT. Never on a latched
        board (`board_mode`, default the last telemetry's): the operator clears it."""
        mode = self.state.mode if board_mode is None else board_mode
        if mode in LATCHED_MODES:
            self.run_mode = "idle"
            self.emit("reinitializing_refused", {"why": why, "mode": enum_name(m.Mode, mode)})
            return
        self.emit("reinitializing", {"why": why})
        self.initialized = False
        self._spawn(self._init_quietly(why))

    async def _init_quietly(self, why: str) -> None:
        try:
            await self.set_run_mode("init")
        except BoardLatchedError as e:
            self.emit("reinitializing_refused", {"why": why, "error": str(e)})
        except (NackError, TimeoutError, ConnectionError) as e:
            self.emit("reinitializing_failed", {"why": why, "error": str(e)})

    def _check_reconnected_board(self, t: m.Telemetry, last_board_us: int | None) -> None:
        """The first telemetry after a reconnect: the same boot (its clock went on, and it
        holds or still runs the controller's mode) resumes; anything else starts over."""
        self._check_after_reconnect = False
        went_on = last_board_us is not None and \
            0 < ((t.board_time_us - last_board_us) & U32) < 0x8000_0000
        if went_on and t.mode in (m.Mode.HOLD, self.controller.board_mode):
            self.emit("resuming_after_reconnect", {"mode": enum_name(m.Mode, t.mode)})
        else:
            self._start_over("board_restarted_while_away", t.mode)

    def _spawn(self, coro: Awaitable[Any]) -> None:
        task = asyncio.ensure_future(coro)
        self._tasks.append(task)
        task.add_done_callback(self._forget_task)

    def _forget_task(self, task: asyncio.Future[Any]) -> None:
        with contextlib.suppress(ValueError):
            self._tasks.remove(task)  # type: ignore[arg-type]

    def _resume_if_held(self, board_mode: int | None = None) -> None:
        """Resumes from a watchdog HOLD while running. The board says HOLD once with
        FAULT_EVENT WATCHDOG, but a stall or a lossy link eats that frame as easily as the
        commands whose absence caused it, so telemetry showing HOLD resumes too: one SET_MODE
        in flight at a time, and not again within 50 ms of board time (the telemetry already
        on its way still shows HOLD)."""
        mode = self.state.mode if board_mode is None else board_mode
        if mode != m.Mode.HOLD or self.run_mode not in ("run", "init"):
            return  # only out of a watchdog HOLD, never out of a latch
        if self._resuming is not None and not self._resuming.done():
            return
        if 0.0 <= self.state.time_s - self._resume_sent_s < 0.05:
            return  # (a board clock that went back, a reset, does not wait)
        self._resume_sent_s = self.state.time_s
        task = asyncio.ensure_future(self._resume_after_hold(mode))
        self._resuming = task
        self._tasks.append(task)
        task.add_done_callback(self._forget_task)

    async def _resume_after_hold(self, seen_mode: int) -> None:
        await asyncio.sleep(0)
        mode = self.state.mode
        if mode in LATCHED_MODES or seen_mode != m.Mode.HOLD:
            return
        if self.run_mode in ("run", "init"):
            with contextlib.suppress(NackError, TimeoutError, ConnectionError):
                await self.session.request(m.SetMode(mode=self.controller.board_mode))
                self.emit("resumed_after_hold", {"mode": m.Mode(self.controller.board_mode).name})

    # ------------------------------------------------------------------------------------------
    # the cycle
    # ------------------------------------------------------------------------------------------

    def cycle(self) -> None:
        """One outer-loop cycle: target -> controller -> one frame to the board."""
        if not self.session.ready:
            return
        t0 = time.perf_counter()
        st = self.state
        seq = st.telemetry_seq
        self.stats.cycles += 1
        mode = self.run_mode
        dt = 1.0 / self.rate_hz
        if mode == "init":
            self._init_step(st)
        if mode in ("run", "init") and st.mode == self.controller.board_mode and st.samples:
            if mode == "init":
                theta_d, phi_d = 0.0, 0.0
            else:
                theta_d, phi_d = self.target.at(st.time_s - self.target_t0)
            u = self.controller.update(st, theta_d, phi_d, dt)
            if self.controller.board_mode == m.Mode.TORQUE:
                msg: m.TorqueSetpoint | m.VelocityCommand | m.Heartbeat = m.TorqueSetpoint(
                    telemetry_seq=seq, tendon_torque=[_raw16(x, TORQUE_SCALE) for x in u])
            else:
                msg = m.VelocityCommand(telemetry_seq=seq,
                                        motor_velocity=[_raw16(x, VELOCITY_SCALE) for x in u])
        else:
            msg = m.Heartbeat(telemetry_seq=seq)
        self.session.send(msg)
        self.stats.sent += 1
        self.stats.compute_us.append((time.perf_counter() - t0) * 1e6)

    def _init_step(self, st: ArmState) -> None:
        """Sec. V-A: converged when the torques agree and the EE is level, for settle_s."""
        ic = self.cfg.init
        mean = sum(st.torque_nm) / 4
        spread = max(abs(x - mean) for x in st.torque_nm)
        tilt = math.degrees(math.hypot(st.ee_roll_rad, st.ee_pitch_rad))
        taut = st.mode == m.Mode.TORQUE and mean >= self.cfg.board.pretension_floor_nm
        if taut and spread <= ic.torque_tolerance_nm and tilt <= ic.level_tolerance_deg:
            if self._init_since is None:
                self._init_since = st.time_s
            elif st.time_s - self._init_since >= ic.settle_s:
                self.initialized = True
                self.run_mode = "run"  # the cascaded loop carries on toward the target...
                self.target_t0 = st.time_s
                if self.controller_name != "cascaded":  # ...or hands over to a baseline
                    self._spawn(self.set_run_mode("run"))
                self.emit("initialized", {"after_s": round(st.time_s - self._init_t0, 3),
                                          "torque_nm": [round(x, 4) for x in st.torque_nm],
                                          "tilt_deg": round(tilt, 2)})
        else:
            self._init_since = None
        if self.run_mode == "init" and st.time_s - self._init_t0 > ic.timeout_s:
            self.emit("init_timeout", {"spread_nm": round(spread, 4), "tilt_deg": round(tilt, 2)})
            self._init_t0 = st.time_s

    # ------------------------------------------------------------------------------------------
    # commands (CLI, MQTT, scenarios)
    # ------------------------------------------------------------------------------------------

    def estop_now(self, source: str = "api") -> asyncio.Future[Any]:
        """SET_MODE ESTOP written to the board now, synchronously, ahead of anything queued
        (from any mode, never through IDLE); returns the future of its ACK. Any mode change
        still waiting (for the mode lock) when this runs is not applied after it."""
        self._estops += 1
        fut = self.session.send_request(m.SetMode(mode=m.Mode.ESTOP))
        previous, self.run_mode = self.run_mode, "estop"
        self.emit("run_mode", {"from": previous, "to": "estop", "source": source})
        fut.add_done_callback(self._estop_answered)
        return fut

    def _estop_answered(self, fut: asyncio.Future[Any]) -> None:
        if fut.cancelled():
            return
        exc = fut.exception()
        reply = None if exc is not None else fut.result()
        if exc is not None:
            self.emit("estop_not_acknowledged", {"error": str(exc)})
        elif isinstance(reply, m.Nack):
            self.emit("estop_not_acknowledged", {"error": enum_name(m.Error, reply.error)})

    def latched(self) -> bool:
        """The board's last telemetry shows FAULT, ESTOP or LOCKOUT."""
        return self.state.mode in LATCHED_MODES

    async def set_run_mode(self, mode: str) -> None:
        """idle | init | run | hold | estop | clear_fault.

        Never clears a latch implicitly: on a board in FAULT, ESTOP or LOCKOUT, idle, init,
        run and hold raise BoardLatchedError (clear_fault first; LOCKOUT: power-cycle).
        clear_fault is SET_MODE IDLE out of FAULT/ESTOP (FaultPersistsError when the board
        answers NACK FAULT_PERSISTS); estop goes straight to ESTOP from anywhere."""
        if mode not in RUN_MODES:
            raise ValueError(f"mode must be one of {RUN_MODES}")
        if mode == "estop":
            fut = self.estop_now()
            reply = await asyncio.wait_for(fut, 0.5)
            if isinstance(reply, m.Nack):
                raise NackError(reply, "SET_MODE ESTOP")
            return
        estops = self._estops
        async with self._mode_lock:
            if self._estops != estops:
                raise BoardLatchedError(f"{mode} refused: an estop arrived meanwhile")
            if mode == "clear_fault":
                await self._clear_fault()
                return
            st = self.state
            if st.mode in LATCHED_MODES:
                raise BoardLatchedError(latched_message(st.mode, st.fault_flags, mode))
            if self.run_mode == "estop":  # commanded; the board's telemetry may lag behind
                raise BoardLatchedError(latched_message(m.Mode.ESTOP, st.fault_flags, mode))
            board_mode = {"idle": m.Mode.IDLE, "hold": m.Mode.HOLD}.get(mode)
            if mode == "init":
                # initialization always runs the cascaded loop toward a level EE
                if not isinstance(self.controller, CascadedController):
                    self.controller = self._make_controller("cascaded")
                board_mode = m.Mode.TORQUE
                self._init_t0 = self.state.time_s
                self._init_since = None
            changed = False
            if mode == "run":
                wanted = self._make_controller(self.controller_name)
                if type(wanted) is not type(self.controller):
                    self.controller = wanted
                    changed = True
                board_mode = m.Mode(self.controller.board_mode)
                self.target_t0 = self.state.time_s
            assert board_mode is not None
            if changed or mode == "init" or self.state.mode != board_mode:
                # a new controller (or a new start) begins from the state there is; the same
                # controller carrying on (init -> run) keeps its integral: no bump
                self.controller.reset(self.state)
            if self.state.mode != board_mode or mode == "init":
                try:
                    await self.session.request(m.SetMode(mode=board_mode))
                except NackError as e:
                    # the board latched after our last telemetry: say so in the same words
                    if e.nack.error == m.Error.INVALID_TRANSITION and \
                            e.nack.detail in LATCHED_MODES:
                        raise BoardLatchedError(latched_message(
                            e.nack.detail, self.state.fault_flags, mode)) from None
                    raise
            if self._estops != estops:  # an estop went out while this waited for its ACK
                raise BoardLatchedError(f"{mode} superseded: an estop arrived meanwhile")
            previous, self.run_mode = self.run_mode, mode
            self.emit("run_mode", {"from": previous, "to": mode})

    async def _clear_fault(self) -> None:
        """The operator's explicit clear: SET_MODE IDLE out of FAULT or ESTOP."""
        st = self.state
        if st.mode == m.Mode.LOCKOUT:
            raise BoardLatchedError(latched_message(st.mode, st.fault_flags, "clear_fault"))
        if st.mode not in LATCHED_MODES and self.run_mode != "estop":
            self.emit("clear_fault", {"needed": False, "mode": enum_name(m.Mode, st.mode)})
            return
        try:
            await self.session.request(m.SetMode(mode=m.Mode.IDLE))
        except NackError as e:
            if e.nack.error == m.Error.FAULT_PERSISTS:
                self.emit("clear_fault_refused", {"persisting": fault_names(e.nack.detail)})
                raise FaultPersistsError(
                    f"clear_fault refused by the board: the cause of "
                    f"{fault_names(e.nack.detail)} persists") from None
            if e.nack.error == m.Error.INVALID_TRANSITION and e.nack.detail == m.Mode.LOCKOUT:
                raise BoardLatchedError(latched_message(
                    m.Mode.LOCKOUT, st.fault_flags, "clear_fault")) from None
            raise
        cleared, from_mode = st.fault_flags, enum_name(m.Mode, st.mode)
        # the ACK means the board is IDLE now (its next telemetry will say so)
        st.mode, st.fault_flags = m.Mode.IDLE, 0
        previous, self.run_mode = self.run_mode, "idle"
        self.emit("clear_fault", {"needed": True, "from_mode": from_mode,
                                  "cleared": fault_names(cleared)})
        self.emit("run_mode", {"from": previous, "to": "idle"})

    def set_uav_pose(self, position_m: tuple[float, float, float],
                     quat_wxyz: tuple[float, float, float, float]) -> None:
        """The UAV's pose in W (eq. 1-2; from VICON, the flight controller or MQTT)."""
        self.uav_position_m = position_m
        self.uav_quat_wxyz = quat_wxyz

    def ee_pose_world(self) -> Any:
        """T_E^W = T_V^W T_B^V T_E^B (eq. 1-2) for the current configuration, 4x4."""
        st = self.state
        return ee_pose_world(self.uav_position_m, self.uav_quat_wxyz, self.cfg.arm.base_offset_m,
                             st.theta_rad, st.phi_rad, self.cfg.arm.length_m)

    def set_target(self, target: Target) -> None:
        self.target = target
        self.target_t0 = self.state.time_s
        self.emit("target", {"target": type(target).__name__,
                             "duration_s": None if math.isinf(target.duration_s)
                             else round(target.duration_s, 3)})

    async def set_controller(self, name: str) -> None:
        self.controller_name = name
        self.controller = self._make_controller(name)
        self.emit("controller", {"controller": name})
        if self.run_mode == "run":
            await self.set_run_mode("run")

    async def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Waits (in board time when telemetry-driven, else wall time) until predicate()."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if predicate():
                return True
            await asyncio.sleep(0.005)
        return predicate()
