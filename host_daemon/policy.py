"""The daemon's run-mode and latch policy (a mixin of `host_daemon.daemon.Daemon`): the
operator's modes (`RunMode`), estop first, never clearing a latch implicitly, the automatic
initialization (Sec. V-A), and what a watchdog HOLD, a reset, a reconnect or another board
mean for the loop."""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Awaitable
from typing import Any

from host_daemon import controllers
from host_daemon.config import DaemonConfig
from host_daemon.control import ArmState
from host_daemon.controllers import Controller
from host_daemon.lockstep import WriteGate
from host_daemon.modes import (
    DRIVING,
    LATCHED_MODES,
    BoardLatchedError,
    FaultPersistsError,
    RunMode,
    fault_names,
    latched_message,
)
from host_daemon.plausibility import IMPLAUSIBLE_RESUME_INIT_S
from host_daemon.session import BoardSession, NackError
from host_daemon.stats import CycleStats
from host_daemon.util import enum_name
from protocol import messages as m
from protocol.base import Message

U32 = 0xFFFF_FFFF
RUN_MODES = tuple(str(x) for x in RunMode)
#: initialization always runs this controller toward a level EE (Sec. V-A)
INIT_CONTROLLER = "cascaded"


class RunModePolicy:
    """Run modes, latches and the loop's reaction to the board's resets (see module doc)."""

    cfg: DaemonConfig
    session: BoardSession
    state: ArmState
    stats: CycleStats
    controller: Controller
    controller_name: str
    initialized: bool
    target_t0: float
    _run_mode: RunMode
    _estops: int
    _mode_lock: asyncio.Lock
    _tasks: list[asyncio.Task[Any]]
    _init_since: float | None
    _init_t0: float
    _resuming: asyncio.Task[None] | None
    _init_held_implausible: bool
    _resume_sent_s: float
    _check_after_reconnect: bool
    _gate: WriteGate
    _telemetry_driven: bool

    def emit(self, name: str, payload: dict[str, Any]) -> None:
        raise NotImplementedError

    @property
    def run_mode(self) -> RunMode:
        """idle | init | run | hold | estop (a `RunMode`; strings are accepted on set)."""
        return self._run_mode

    @run_mode.setter
    def run_mode(self, mode: str) -> None:
        self._run_mode = RunMode(mode)

    def _make_controller(self, name: str) -> Controller:
        return controllers.make(name, self.cfg)

    def _spawn(self, coro: Awaitable[Any]) -> None:
        task = asyncio.ensure_future(coro)
        self._tasks.append(task)
        task.add_done_callback(self._forget_task)

    def background(self, coro: Awaitable[Any]) -> None:
        """Runs `coro` as one of the daemon's background tasks (`stop` cancels it)."""
        self._spawn(coro)

    def spawned_tasks(self) -> list[asyncio.Task[Any]]:
        """The daemon's background tasks now (the session's and those it spawned)."""
        return list(self._tasks)

    def _forget_task(self, task: asyncio.Future[Any]) -> None:
        with contextlib.suppress(ValueError):
            self._tasks.remove(task)  # type: ignore[arg-type]

    # ------------------------------------------------------------------------------------------
    # the operator's modes
    # ------------------------------------------------------------------------------------------

    def estop_now(self, source: str = "api") -> asyncio.Future[Any]:
        """SET_MODE ESTOP written to the board now, synchronously, ahead of anything queued
        (from any mode, never through IDLE); returns the future of its ACK. Any mode change
        still waiting (for the mode lock) when this runs is not applied after it."""
        self._estops += 1
        with self._gate.bypass():  # never held for a lockstep answer
            fut = self.session.send_request(m.SetMode(mode=m.Mode.ESTOP))
        previous, self.run_mode = self.run_mode, RunMode.ESTOP
        self.emit("run_mode", {"from": previous.value, "to": "estop", "source": source})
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
        """idle | init | run | hold | estop | clear_fault (`RunMode`).

        Never clears a latch implicitly: on a board in FAULT, ESTOP or LOCKOUT, idle, init,
        run and hold raise BoardLatchedError (clear_fault first; LOCKOUT: power-cycle).
        clear_fault is SET_MODE IDLE out of FAULT/ESTOP (FaultPersistsError when the board
        answers NACK FAULT_PERSISTS); estop goes straight to ESTOP from anywhere."""
        if mode not in RUN_MODES:
            raise ValueError(f"mode must be one of {RUN_MODES}")
        mode = RunMode(mode)
        self._init_held_implausible = False  # any mode change ends an implausible INIT hold
        if mode == RunMode.ESTOP:
            fut = self.estop_now()
            reply = await asyncio.wait_for(fut, 0.5)
            if isinstance(reply, m.Nack):
                raise NackError(reply, "SET_MODE ESTOP")
            return
        estops = self._estops
        async with self._mode_lock:
            if self._estops != estops:
                raise BoardLatchedError(f"{mode} refused: an estop arrived meanwhile")
            if mode == RunMode.CLEAR_FAULT:
                await self._clear_fault()
                return
            st = self.state
            if st.mode in LATCHED_MODES:
                raise BoardLatchedError(latched_message(st.mode, st.fault_flags, mode))
            if self.run_mode == RunMode.ESTOP:  # commanded; the board's telemetry may lag
                raise BoardLatchedError(latched_message(m.Mode.ESTOP, st.fault_flags, mode))
            board_mode = {RunMode.IDLE: m.Mode.IDLE, RunMode.HOLD: m.Mode.HOLD}.get(mode)
            if mode == RunMode.INIT:
                if self.controller_kind != INIT_CONTROLLER:
                    self.controller = self._make_controller(INIT_CONTROLLER)
                    self.controller_kind = INIT_CONTROLLER
                board_mode = m.Mode.TORQUE
                self._init_t0 = self.state.time_s
                self._init_since = None
            changed = False
            if mode == RunMode.RUN:
                if self.controller_kind != self.controller_name:
                    self.controller = self._make_controller(self.controller_name)
                    self.controller_kind = self.controller_name
                    changed = True
                board_mode = m.Mode(self.controller.board_mode)
                self.target_t0 = self.state.time_s
            assert board_mode is not None
            if changed or mode == RunMode.INIT or self.state.mode != board_mode:
                # a new controller (or a new start) begins from the state there is; the same
                # controller carrying on (init -> run) keeps its integral: no bump
                self.controller.reset(self.state)
            if self.state.mode != board_mode or mode == RunMode.INIT:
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
            self.emit("run_mode", {"from": previous.value, "to": mode.value})

    #: the registry name of the controller object running now (INIT runs the cascaded one
    #: whatever controller_name says)
    controller_kind: str

    async def _clear_fault(self) -> None:
        """The operator's explicit clear: SET_MODE IDLE out of FAULT or ESTOP."""
        st = self.state
        if st.mode == m.Mode.LOCKOUT:
            raise BoardLatchedError(latched_message(st.mode, st.fault_flags, "clear_fault"))
        if st.mode not in LATCHED_MODES and self.run_mode != RunMode.ESTOP:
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
        now = self.state  # (a frame may have come while the request was out)
        now.mode, now.fault_flags = m.Mode.IDLE, 0
        previous, self.run_mode = self.run_mode, RunMode.IDLE
        self.emit("clear_fault", {"needed": True, "from_mode": from_mode,
                                  "cleared": fault_names(cleared)})
        self.emit("run_mode", {"from": previous.value, "to": "idle"})

    async def set_controller(self, name: str) -> None:
        """Selects a registered controller (ValueError naming the known ones)."""
        controller = self._make_controller(name)
        self.controller_name = self.controller_kind = name
        self.controller = controller
        self.emit("controller", {"controller": name})
        if self.run_mode == RunMode.RUN:
            await self.set_run_mode("run")

    # ------------------------------------------------------------------------------------------
    # the automatic initialization (Sec. V-A), run from the cycle
    # ------------------------------------------------------------------------------------------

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
                self.run_mode = RunMode.RUN  # the init controller carries on to the target...
                self.target_t0 = st.time_s
                if self.controller_name != INIT_CONTROLLER:  # ...or hands over to another
                    self._spawn(self.set_run_mode("run"))
                self.emit("initialized", {"after_s": round(st.time_s - self._init_t0, 3),
                                          "torque_nm": [round(x, 4) for x in st.torque_nm],
                                          "tilt_deg": round(tilt, 2)})
        else:
            self._init_since = None
        if self.run_mode == RunMode.INIT and st.time_s - self._init_t0 > ic.timeout_s:
            self.emit("init_timeout", {"spread_nm": round(spread, 4), "tilt_deg": round(tilt, 2)})
            self._init_t0 = st.time_s

    # ------------------------------------------------------------------------------------------
    # HOLDs, resets, reconnects
    # ------------------------------------------------------------------------------------------

    def _start_over(self, why: str, board_mode: int | None = None) -> None:
        """A reset board is IDLE with its defaults: start over from INIT. Never on a latched
        board (`board_mode`, default the last telemetry's): the operator clears it."""
        mode = self.state.mode if board_mode is None else board_mode
        if mode in LATCHED_MODES:
            self.run_mode = RunMode.IDLE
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

    async def _hold_quietly(self) -> None:
        with contextlib.suppress(BoardLatchedError, NackError, TimeoutError, ConnectionError):
            await self.set_run_mode("hold")

    async def _hold_implausible(self, was_init: bool) -> None:
        """The plausibility HOLD. A RUN stays held for the operator (`run`); an initialization
        carries on by itself once the frames are plausible again (Sec. V-A: it is meant to
        converge under a person's push, which can shake the EE IMU past its range)."""
        with contextlib.suppress(BoardLatchedError, NackError, TimeoutError, ConnectionError):
            await self.set_run_mode("hold")
            self._init_held_implausible = was_init

    def _resume_init_if_plausible(self, board_mode: int, plausible_since_s: float | None) -> None:
        """After `_hold_implausible` of an INIT: a new init once the frames have been plausible
        for IMPLAUSIBLE_RESUME_INIT_S of board time (any mode change since cancels it)."""
        now = self.state.time_s
        if self.run_mode != RunMode.HOLD or board_mode != m.Mode.HOLD or \
                plausible_since_s is None or now - plausible_since_s < IMPLAUSIBLE_RESUME_INIT_S:
            return
        self._init_held_implausible = False
        self.emit("implausible_hold_over", {"resumes": "init",
                                            "plausible_for_s": round(now - plausible_since_s, 3)})
        self._spawn(self._init_quietly("plausible again"))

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

    def _resume_if_held(self, board_mode: int | None = None) -> None:
        """Resumes from a watchdog HOLD while running. The board says HOLD once with
        FAULT_EVENT WATCHDOG, but a stall or a lossy link eats that frame as easily as the
        commands whose absence caused it, so telemetry showing HOLD resumes too: not again
        within 50 ms of board time (the telemetry already on its way still shows HOLD), and
        on a wall clock one SET_MODE in flight at a time.

        Telemetry-driven (lockstep) the SET_MODE is written at once, so the write gate puts it
        in front of the answer to the telemetry being handled (the board handles it at that
        tick), and no wall-clock ACK timeout holds back the next one: a lockstep board's time
        runs at whatever pace both processes get, so a wait in wall time would last a
        different board time on a loaded host (a lost SET_MODE made a HOLD last up to 0.5 s
        of wall time, whatever that was in board time)."""
        mode = self.state.mode if board_mode is None else board_mode
        if mode != m.Mode.HOLD or self.run_mode not in DRIVING:
            return  # only out of a watchdog HOLD, never out of a latch
        lockstep = self._telemetry_driven
        if not lockstep and self._resuming is not None and not self._resuming.done():
            return
        if 0.0 <= self.state.time_s - self._resume_sent_s < 0.05:
            return  # (a board clock that went back, a reset, does not wait)
        if lockstep and self.state.mode in LATCHED_MODES:
            return
        self._resume_sent_s = self.state.time_s
        if lockstep:
            ack = self.session.send_request(m.SetMode(mode=self.controller.board_mode))
            task = asyncio.ensure_future(self._resume_answered(ack))
        else:
            task = asyncio.ensure_future(self._resume_after_hold(mode))
        self._resuming = task
        self._tasks.append(task)
        task.add_done_callback(self._forget_task)

    async def _resume_answered(self, ack: asyncio.Future[Message]) -> None:
        """The lockstep resume's ACK: only for the event (nothing waits on it)."""
        with contextlib.suppress(TimeoutError, ConnectionError):
            reply = await asyncio.wait_for(ack, 0.5)
            if isinstance(reply, m.Ack):
                self.emit("resumed_after_hold",
                          {"mode": m.Mode(self.controller.board_mode).name})

    async def _resume_after_hold(self, seen_mode: int) -> None:
        await asyncio.sleep(0)
        mode = self.state.mode
        if mode in LATCHED_MODES or seen_mode != m.Mode.HOLD:
            return
        if self.run_mode in DRIVING:
            with contextlib.suppress(NackError, TimeoutError, ConnectionError):
                await self.session.request(m.SetMode(mode=self.controller.board_mode))
                self.emit("resumed_after_hold", {"mode": m.Mode(self.controller.board_mode).name})
