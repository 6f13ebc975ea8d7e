"""firmware_c inside the emulated board: the host shared library (ctypes) or the Cortex-M4 ELF
under the `unicorn` CPU emulator, both behind `CFirmware`, which the board ticks as it ticks
`firmware_py.firmware.Firmware` (the same per-tick HAL call order; docs/firmware.md, "C port").

A target (`HostTarget`, `UnicornTarget`) holds one C firmware and its mailbox
(`firmware_c/hal_mailbox.h`, mirrored by `Mailbox`): the driver fills the inputs, calls an entry
(boot, tick, the UART's idle-line service) and reads the outputs (TX bytes, the motor calls,
a reboot request, the firmware's status). Fields the firmware may not read every tick (the IMUs:
the emulated board's IMU models draw noise per reading) are filled on demand through
`fwc_request`. Under unicorn an emulator error (an unmapped access, an undefined instruction) or
a call that runs past `max_instructions` raises `FirmwareFault`; `CFirmware` turns it into a
board fault: motors disabled and stopped, one JSON line on stderr, the firmware silent after.
"""

from __future__ import annotations

import ctypes
import importlib
import json
import os
import shutil
import struct
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from firmware_py.hal import Hal
from protocol import messages as m
from protocol.framing import DecoderStats, FrameEncoder
from sim_board.fwc_build import FirmwareCUnavailable, build

RX_CAP, TX_CAP, OUT_CAP, STATUS_LEN = 4096, 8192, 64, 20
#: set_motor_velocity and set_motors_enabled in the motor log
MOTOR_VELOCITY, MOTORS_ENABLED = 1, 2
#: fwc_request's argument (hal_mailbox.h)
REQUEST_IMU_EE, REQUEST_IMU_BASE, REQUEST_TIMER = 1, 2, 3
#: the unicorn port's entry commands (port/unicorn/startup.c)
ENTRY_BOOT, ENTRY_TICK, ENTRY_SERVICE_UART = 1, 2, 3
#: a tick is ~1 000-11 000 instructions (docs/firmware.md): a call past this is a runaway
MAX_INSTRUCTIONS = 1_000_000
FIRMWARES = ("py", "c", "c-host")
U32 = 0xFFFF_FFFF


class Mailbox(ctypes.Structure):
    """fwc_mailbox_t (firmware_c/hal_mailbox.h), field for field (the same layout on the
    Cortex-M4 and x86-64: no pointers, no padding)."""

    _fields_ = [
        ("now_us", ctypes.c_uint32), ("timer_us", ctypes.c_uint32 * 2),
        ("adc", ctypes.c_int32 * 4), ("enc", ctypes.c_int32 * 4),
        ("imu_ee", ctypes.c_int16 * 6), ("imu_base", ctypes.c_int16 * 6),
        ("fault_line", ctypes.c_int32), ("reset_cause", ctypes.c_uint32),
        ("board_uid", ctypes.c_uint32), ("tx_room", ctypes.c_uint32),
        ("rx_len", ctypes.c_uint32), ("rx", ctypes.c_uint8 * RX_CAP),
        ("rx_pos", ctypes.c_uint32), ("timer_calls", ctypes.c_uint32),
        ("tx_len", ctypes.c_uint32), ("tx", ctypes.c_uint8 * TX_CAP),
        ("out_len", ctypes.c_uint32), ("out", ctypes.c_int32 * OUT_CAP),
        ("reset_requested", ctypes.c_uint32), ("status", ctypes.c_uint32 * STATUS_LEN),
    ]


_OFF: dict[str, int] = {f[0]: getattr(Mailbox, f[0]).offset for f in Mailbox._fields_}
_REQUEST_FIELD = {REQUEST_IMU_EE: ("imu_ee", 12), REQUEST_IMU_BASE: ("imu_base", 12),
                  REQUEST_TIMER: ("timer_us", 8)}


class FirmwareFault(RuntimeError):
    """The emulated MCU faulted (an emulator error or a runaway call)."""


class Target(Protocol):
    """One C firmware and its mailbox."""

    mb: Mailbox

    def call(self, entry: int) -> None:
        """Runs one entry (ENTRY_BOOT, ENTRY_TICK, ENTRY_SERVICE_UART) on the mailbox."""
        ...

    def set_request_handler(self, handler: Callable[[int], bool] | None) -> None:
        """`handler(what)` fills mailbox fields just before the firmware reads them (True when
        it wrote any)."""
        ...


class HostTarget:
    """The host build (libfirmware_c.so) through ctypes. Each target loads a private copy of
    the library, so two boards in one process do not share the firmware's statics."""

    def __init__(self, lib_path: Path) -> None:
        fd, copy = tempfile.mkstemp(suffix=".so", prefix="fwc-")
        os.close(fd)
        shutil.copyfile(lib_path, copy)
        try:
            lib = ctypes.CDLL(copy)
        finally:
            os.unlink(copy)  # the mapping stays
        lib.fwc_mailbox.restype = ctypes.POINTER(Mailbox)
        lib.fwc_mailbox_size.restype = ctypes.c_uint
        lib.fwc_counters.argtypes = [ctypes.POINTER(ctypes.c_uint32)]
        if lib.fwc_mailbox_size() != ctypes.sizeof(Mailbox):
            raise RuntimeError("fwc_mailbox_t and sim_board.firmware_c.Mailbox differ")
        self.lib = lib
        self.mb: Mailbox = lib.fwc_mailbox().contents
        self._entries = {ENTRY_BOOT: lib.fwc_boot, ENTRY_TICK: lib.fwc_tick,
                         ENTRY_SERVICE_UART: lib.fwc_service_uart}
        self._cb: Any = None

    def call(self, entry: int) -> None:
        self._entries[entry]()

    def set_request_handler(self, handler: Callable[[int], bool] | None) -> None:
        proto = ctypes.CFUNCTYPE(None, ctypes.c_uint32)
        if handler is None:
            self._cb = proto(0)  # a NULL function pointer
        else:
            def cb(what: int) -> None:
                handler(what)
            self._cb = proto(cb)
        self.lib.fwc_set_request_callback(self._cb)


@dataclass
class Elf:
    """What the unicorn driver needs of an ELF32 (little-endian ARM): its loadable segments
    (at their load addresses: startup copies .data) and its symbols."""

    segments: list[tuple[int, bytes]]
    symbols: dict[str, tuple[int, int]]  # name -> (value, size)

    @classmethod
    def load(cls, path: Path) -> Elf:
        data = path.read_bytes()
        if data[:4] != b"\x7fELF" or data[4] != 1 or data[5] != 1:
            raise ValueError(f"{path}: not a little-endian ELF32 file")
        (phoff, shoff) = struct.unpack_from("<II", data, 28)
        phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", data, 42)
        segments = []
        for i in range(phnum):
            p_type, p_offset, _vaddr, p_paddr, p_filesz = struct.unpack_from(
                "<IIIII", data, phoff + i * phentsize)
            if p_type == 1 and p_filesz:  # PT_LOAD
                segments.append((p_paddr, data[p_offset:p_offset + p_filesz]))
        sections = [struct.unpack_from("<IIIIIIIIII", data, shoff + i * shentsize)
                    for i in range(shnum)]
        symbols: dict[str, tuple[int, int]] = {}
        for sh in sections:
            if sh[1] != 2:  # SHT_SYMTAB
                continue
            strtab = sections[sh[6]]
            for k in range(sh[5] // 16):
                name_off, value, size = struct.unpack_from("<III", data, sh[4] + 16 * k)
                start = strtab[4] + name_off
                name = data[start:data.index(b"\0", start)].decode()
                if name:
                    symbols[name] = (value, size)
        return cls(segments, symbols)


class UnicornTarget:
    """The Cortex-M4 ELF (firmware_c/port/unicorn) under unicorn: the STM32F405's flash and SRAM
    mapped flat, nothing else; each call starts at `fwc_entry` and runs until the PC is back at
    `fwc_idle`, at most `max_instructions`."""

    FLASH = (0x0800_0000, 1 << 20)
    SRAM = (0x2000_0000, 128 << 10)

    def __init__(self, elf_path: Path, max_instructions: int = MAX_INSTRUCTIONS,
                 count_instructions: bool = False) -> None:
        try:
            unicorn: Any = importlib.import_module("unicorn")
            arm_const: Any = importlib.import_module("unicorn.arm_const")
        except ImportError:
            raise FirmwareCUnavailable("unicorn not installed (pip install unicorn): the "
                                       "Cortex-M4 ELF cannot run") from None
        self._unicorn = unicorn
        self._a = arm_const
        elf = Elf.load(elf_path)
        sym = elf.symbols
        self.entry = sym["fwc_entry"][0] & ~1
        self.idle = sym["fwc_idle"][0] & ~1
        self.request = sym["fwc_request"][0] & ~1
        self.reset_handler = sym["Reset_Handler"][0] & ~1
        self.base, mb_size = sym["mb"]
        if mb_size != ctypes.sizeof(Mailbox):
            raise RuntimeError("the ELF's fwc_mailbox_t and sim_board.firmware_c.Mailbox differ")
        self.max_instructions = max_instructions
        uc: Any = unicorn.Uc(unicorn.UC_ARCH_ARM, unicorn.UC_MODE_THUMB | unicorn.UC_MODE_MCLASS)
        uc.ctl_set_cpu_model(arm_const.UC_CPU_ARM_CORTEX_M4)
        for addr, size in (self.FLASH, self.SRAM):
            uc.mem_map(addr, size)
        for addr, blob in elf.segments:
            uc.mem_write(addr, blob)
        self.uc = uc
        self.initial_sp = struct.unpack("<I", uc.mem_read(self.FLASH[0], 4))[0]
        self.mb = Mailbox()
        self._handler: Callable[[int], bool] | None = None
        # hooked once, before anything is translated (a hook added later may miss a block
        # already in the translation cache); it costs only at fwc_request's address
        uc.hook_add(unicorn.UC_HOOK_CODE, self._on_request, begin=self.request, end=self.request)
        #: with count_instructions: every instruction executed so far (a hook per instruction,
        #: slow: the benchmark's)
        self.instructions = 0
        if count_instructions:
            uc.hook_add(unicorn.UC_HOOK_CODE, self._count)
        self.power_on()

    def power_on(self) -> None:
        """Startup again: .data copied, .bss and the mailbox zeroed (the translation cache,
        filled by earlier calls, stays)."""
        self.uc.mem_write(self.base, bytes(ctypes.sizeof(Mailbox)))
        self._run(self.reset_handler, 0)

    def _run(self, pc: int, r0: int) -> None:
        uc, a = self.uc, self._a
        uc.reg_write(a.UC_ARM_REG_SP, self.initial_sp)
        uc.reg_write(a.UC_ARM_REG_LR, self.idle | 1)
        uc.reg_write(a.UC_ARM_REG_R0, r0)
        try:
            uc.emu_start(pc | 1, self.idle, count=self.max_instructions)
        except self._unicorn.UcError as e:
            where = uc.reg_read(a.UC_ARM_REG_PC)
            raise FirmwareFault(f"emulator error: {e} (pc 0x{where:08x})") from None
        where = uc.reg_read(a.UC_ARM_REG_PC)
        if where != self.idle:
            raise FirmwareFault(f"runaway: more than {self.max_instructions} instructions "
                                f"in one call (pc 0x{where:08x})")

    def call(self, entry: int) -> None:
        mb, uc, base = self.mb, self.uc, self.base
        n = min(mb.rx_len, RX_CAP)
        uc.mem_write(base, ctypes.string_at(ctypes.addressof(mb), _OFF["rx"] + n))
        self._run(self.entry, entry)
        addr = ctypes.addressof(mb)
        head = bytes(uc.mem_read(base + _OFF["tx_len"], 4))
        ctypes.memmove(addr + _OFF["tx_len"], head, 4)
        tx_len = min(mb.tx_len, TX_CAP)
        if tx_len:
            ctypes.memmove(addr + _OFF["tx"], bytes(uc.mem_read(base + _OFF["tx"], tx_len)),
                           tx_len)
        tail = bytes(uc.mem_read(base + _OFF["out_len"], ctypes.sizeof(Mailbox) - _OFF["out_len"]))
        ctypes.memmove(addr + _OFF["out_len"], tail, len(tail))

    def set_request_handler(self, handler: Callable[[int], bool] | None) -> None:
        self._handler = handler

    def _count(self, uc: Any, address: int, size: int, user: Any) -> None:
        self.instructions += 1

    def _on_request(self, uc: Any, address: int, size: int, user: Any) -> None:
        what = uc.reg_read(self._a.UC_ARM_REG_R0)
        if self._handler is None or what not in _REQUEST_FIELD:
            return
        if not self._handler(what):
            return
        name, n = _REQUEST_FIELD[what]
        off = _OFF[name]
        uc.mem_write(self.base + off, ctypes.string_at(ctypes.addressof(self.mb) + off, n))

def warm_up(target: UnicornTarget, ticks: int = 400) -> None:
    """Runs the paths of a session once (boot, HELLO, parameters, TORQUE with setpoints, a
    PING, VELOCITY, garbage, telemetry, a fault and its clear), so their translation (0.8-1.9 ms
    on first use) is not paid inside the board's ticks; then powers on again."""
    enc = FrameEncoder(0)
    script = {3: enc.encode(m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                                    protocol_minor=m.PROTOCOL_VERSION_MINOR,
                                    schema_hash=m.SCHEMA_HASH)),
              8: enc.encode(m.SetParameters(**m.PARAMETER_DEFAULTS)),
              12: enc.encode(m.SetMode(mode=m.Mode.TORQUE)),
              60: enc.encode(m.Ping(token=7)) + b"\x00\xa5\x09garbage",
              150: enc.encode(m.SetMode(mode=m.Mode.VELOCITY)),
              250: enc.encode(m.SetMode(mode=m.Mode.IDLE)),
              320: enc.encode(m.SetMode(mode=m.Mode.IDLE))}
    mb = target.mb
    mb.tx_room = TX_CAP
    target.call(ENTRY_BOOT)
    for t in range(ticks):
        mb.now_us = mb.timer_us[0] = mb.timer_us[1] = (t + 1) * 1000
        mb.adc[:] = [2000 + (t * 7 + k) % 13 for k in range(4)]
        mb.enc[:] = [t * k for k in range(4)]
        mb.imu_ee[:] = [t % 5, 1, 2, 3, 4, 5]
        mb.imu_base[:] = [1, t % 3, 2, 3, 4, 5]
        mb.fault_line = 1 if 280 <= t < 300 else 0
        rx = script.get(t, b"")
        if 12 < t < 150 and t % 4 == 0:
            rx += enc.encode(m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[300] * 4))
        if 150 < t < 250 and t % 4 == 0:
            rx += enc.encode(m.VelocityCommand(telemetry_seq=0, motor_velocity=[500] * 4))
        mb.rx_len = len(rx)
        ctypes.memmove(ctypes.addressof(mb) + _OFF["rx"], rx, len(rx))
        mb.tx_room = TX_CAP
        target.call(ENTRY_TICK)
    target.power_on()


def make_target(kind: str, defines: tuple[str, ...]) -> Target:
    """A target for `aecom-board --firmware c` (the ELF under unicorn, pre-warmed) or `c-host`
    (the host library); FirmwareCUnavailable when a tool is missing."""
    if kind == "c-host":
        return HostTarget(build("host", defines))
    if kind == "c":
        target = UnicornTarget(build("unicorn", defines))
        warm_up(target)
        return target
    raise ValueError(f"firmware must be one of {FIRMWARES}, got {kind!r}")


class _Decoder:
    """The `decoder` a board reads of a firmware: its statistics."""

    def __init__(self) -> None:
        self.stats = DecoderStats()


class CFirmware:
    """firmware_c behind firmware_py's `Firmware` interface, on `hal` (the board's `SimHal`):
    one instance per boot, as `Firmware`, on a target that outlives the boot. The status
    attributes are the firmware's after the last call (an old instance keeps its last ones)."""

    def __init__(self, hal: Hal, target: Target, *, wall_clock: bool = False) -> None:
        self.hal = hal
        self.target = target
        self.decoder = _Decoder()
        self.mode = int(m.Mode.BOOT)
        self.fault_flags = self.clears_refused = self.fault_episodes = 0
        self.pongs_sent = self.pongs_dropped = 0
        self.session_open = self.reply_pending = False
        self.last_telemetry_seq: int | None = None
        #: why the emulated MCU stopped (FirmwareFault), None while it runs
        self.fault_reason: str | None = None
        self._wall_clock = wall_clock
        target.set_request_handler(self._on_request)
        mb = target.mb
        mb.board_uid = hal.board_uid() & U32
        mb.reset_cause = hal.reset_cause()
        mb.enc[:] = [_i32(x) for x in hal.read_encoders()]
        mb.now_us = hal.now_us() & U32
        mb.rx_len = 0
        self._call(ENTRY_BOOT)

    # what the board calls ---------------------------------------------------------------------
    def tick(self) -> None:
        """One control period: the HAL read in firmware_py's order, the tick, its outputs."""
        if self.fault_reason is not None:
            return
        hal, mb = self.hal, self.target.mb
        mb.timer_us[0] = mb.timer_us[1] = hal.tick_timer_us() & U32
        mb.now_us = hal.now_us() & U32
        self._load_rx(hal.uart_read())
        mb.adc[:] = hal.read_torque_adc()
        mb.enc[:] = [_i32(x) for x in hal.read_encoders()]
        mb.fault_line = 1 if hal.fault_line() else 0
        self._call(ENTRY_TICK)

    def service_uart(self, now: int | None = None) -> None:
        """The UART's idle-line interrupt: the frames received so far, stamped now."""
        if self.fault_reason is not None:
            return
        data = self.hal.uart_read()
        if not data:
            return
        mb = self.target.mb
        mb.now_us = (self.hal.now_us() if now is None else now) & U32
        self._load_rx(data)
        self._call(ENTRY_SERVICE_UART)

    # internals --------------------------------------------------------------------------------
    def _load_rx(self, data: bytes) -> None:
        mb = self.target.mb
        if len(data) > RX_CAP:  # more than a tick's ring holds: the rest is lost, as overrun
            data = data[:RX_CAP]
        mb.rx_len = len(data)
        if data:
            ctypes.memmove(ctypes.addressof(mb) + _OFF["rx"], data, len(data))

    def _on_request(self, what: int) -> bool:
        mb, hal = self.target.mb, self.hal
        if what == REQUEST_IMU_EE:
            mb.imu_ee[:] = hal.read_imu_ee()
        elif what == REQUEST_IMU_BASE:
            mb.imu_base[:] = hal.read_imu_base()
        elif what == REQUEST_TIMER and self._wall_clock:  # the tick's end, on the wall clock
            mb.timer_us[1] = hal.tick_timer_us() & U32
        else:
            return False
        return True

    def _call(self, entry: int) -> None:
        hal, mb = self.hal, self.target.mb
        tx_room = getattr(hal, "tx_room", None)
        mb.tx_room = tx_room() if callable(tx_room) else TX_CAP
        try:
            self.target.call(entry)
        except FirmwareFault as e:
            self._halt(str(e))
            return
        log = mb.out[:mb.out_len]
        k = 0
        while k < len(log):
            if log[k] == MOTOR_VELOCITY:
                hal.set_motor_velocity(list(log[k + 1:k + 5]))
                k += 5
            else:
                hal.set_motors_enabled(bool(log[k + 1]))
                k += 2
        if mb.tx_len and not hal.uart_write(ctypes.string_at(ctypes.addressof(mb) + _OFF["tx"],
                                                             mb.tx_len)):
            raise RuntimeError("the board's TX queue refused bytes within its tx_room")
        if mb.reset_requested:
            hal.request_reset()
        s = mb.status
        self.mode, self.fault_flags, self.clears_refused, self.fault_episodes = s[0:4]
        self.pongs_sent, self.pongs_dropped = s[4], s[5]
        self.session_open, self.reply_pending = bool(s[6]), bool(s[7])
        self.last_telemetry_seq = None if s[8] == U32 else s[8]
        st = self.decoder.stats
        (st.bytes_in, st.frames_ok, st.garbage_bytes, st.bad_crc, st.bad_length, st.unknown_id,
         st.oversize, st.sequence_gaps, st.frames_lost) = s[9:18]

    def _halt(self, reason: str) -> None:
        """A board fault: the MCU stopped (a real board's HardFault handler cuts the motor
        drivers); reported once on stderr; the firmware sends nothing from now on."""
        self.fault_reason = reason
        self.hal.set_motors_enabled(False)
        self.hal.set_motor_velocity([0, 0, 0, 0])
        self.reply_pending = False
        print(json.dumps({"event": "firmware_fault", "reason": reason}), file=sys.stderr,
              flush=True)


def _i32(x: int) -> int:
    """An encoder count as the HAL's int32 (it wraps; the plant's counts do not)."""
    return ((x + 2**31) & U32) - 2**31
