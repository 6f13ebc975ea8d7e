"""The flying base compiled: `sim_board/csrc/flying_base.c` (Quadrotor.step, the flight
controller's eq. 14-16, the arm's BaseState and mass distribution) through ctypes, the same IEEE
double operations as the Python reference in the same order, so the same bits
(tests/aerial/test_base_c.py steps both side by side and compares every state float).

`CFlyingBase` keeps the whole state in one C struct of doubles (`CQuadrotor` and
`CGeometricController` read and write it through a memoryview: their attributes are the
Python classes', so every reader of the base works unchanged); a plant step is one C call.
Built like firmware_c (`sim_board.fwc_build`'s cache, keyed by the source, the compiler and the
flags) with `-O2 -ffp-contract=off -fno-fast-math -fno-builtin`: no FMA, no reassociation, and
every math function the libm call CPython's math module makes (math.hypot, which CPython
computes itself, is called back through the C API: the library is a ctypes.PyDLL).

`make_flying_base(..., impl)`: "py" the reference, "c" this (BaseCUnavailable without a C
compiler), "auto" this if it builds, else the reference with a one-line note on stderr.
The default impl is $AECOM_BASE_IMPL, else "auto".
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import shutil
import struct
import subprocess
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any, cast

from sim_board import flight_controller as fcm
from sim_board.base_motion import BaseState
from sim_board.flight_controller import FlightPath, GeometricController, Setpoint
from sim_board.flying_base import FlyingBase, joint_model
from sim_board.fwc_build import STRICT_CFLAGS, cache_root, run_cc
from sim_board.quadrotor import ArmMass, Quadrotor, Vec3, quat_to_rot
from sim_board.uav_params import FcGains, QuadParams, UavConfig

SOURCE = Path(__file__).with_name("csrc") / "flying_base.c"
#: IEEE doubles as Python computes them: no contraction into FMA, no fast-math, no -march, and
#: no builtins (sin, cos, sqrt are libm's calls, as in CPython's math module); -z now: the C
#: API's symbols are resolved at load (a Python that does not export them fails there, and
#: `auto` falls back, instead of dying at the first call)
CFLAGS = ("-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin", *STRICT_CFLAGS,
          "-shared", "-fPIC", "-Wl,-z,now")
IMPLS = ("auto", "py", "c")
ENV = "AECOM_BASE_IMPL"
#: the C step's error codes -> what the Python raises at the same point
_ERRORS: dict[int, tuple[type[Exception], str]] = {
    1: (ValueError, "math domain error"), 2: (ZeroDivisionError, "float division by zero")}


class BaseCUnavailable(RuntimeError):
    """The compiled base cannot be built or loaded here (no C compiler): one line."""


def build() -> Path:
    """libflying_base.so from the cache, or compiled now (BaseCUnavailable without gcc)."""
    cc = shutil.which(os.environ.get("CC", "gcc"))
    if cc is None:
        raise BaseCUnavailable("no C compiler (gcc) found")
    h = hashlib.sha256()
    version = subprocess.run([cc, "--version"], capture_output=True, text=True,
                             check=False).stdout.splitlines()[:1]
    for part in (cc, *version, *CFLAGS):
        h.update(part.encode() + b"\0")
    h.update(SOURCE.read_bytes())
    out = cache_root() / "flying_base" / h.hexdigest()[:16] / "libflying_base.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}")
    try:
        run_cc([cc, *CFLAGS, str(SOURCE), "-o", str(tmp), "-lm"])
    except (RuntimeError, OSError) as e:
        raise BaseCUnavailable(f"the flying base's C build failed: "
                               f"{str(e).splitlines()[0]}") from None
    os.replace(tmp, out)  # atomic: a concurrent build of the same key writes the same file
    return out


class _Lib:
    """The loaded library: its functions, the struct's field offsets (checked against the C's
    own list of names)."""

    def __init__(self, path: Path) -> None:
        lib = ctypes.PyDLL(str(path))  # the GIL stays held: the step calls math.hypot
        names = ctypes.string_at(ctypes.addressof(ctypes.c_char.in_dll(lib, "fb_field_names")))
        self.fields = names.decode().split()
        self.index = {n: i for i, n in enumerate(self.fields)}
        size = ctypes.c_size_t.in_dll(lib, "fb_state_size").value
        if size != 8 * len(self.fields) or self.fields != _names():
            raise BaseCUnavailable(f"{path}: the state struct is not {len(self.fields)} doubles")
        lib.fb_set_hypot.argtypes = (ctypes.py_object,)
        lib.fb_set_hypot(math.hypot)
        vp, i = ctypes.c_void_p, ctypes.c_int
        for name, args in (("fb_step", (vp, i)), ("fb_quad_step", (vp,)),
                           ("fb_fc_update", (vp,)), ("fb_arm_update", (vp, i, vp)),
                           ("fb_set_arm", (vp, *(ctypes.c_double,) * 4))):
            f = getattr(lib, name)
            f.argtypes, f.restype = args, ctypes.c_int
        lib.fb_base_state.argtypes, lib.fb_base_state.restype = (vp,), None
        self.lib = lib
        #: fb_step without argtypes: called with the struct's ctypes array and an int (the
        #: cheapest ctypes call: ~0.15 us against ~0.28 with the conversions)
        self.step = lib["fb_step"]
        self.step.restype = ctypes.c_int
        self.quad_step = lib.fb_quad_step
        self.fc_update = lib.fb_fc_update
        self.arm_update = lib.fb_arm_update
        self.set_arm = lib.fb_set_arm
        self.base_state = lib.fb_base_state


_LIB: _Lib | None = None


def load() -> _Lib:
    """The library, built and loaded once per process (BaseCUnavailable when it cannot be)."""
    global _LIB
    if _LIB is None:
        try:
            _LIB = _Lib(build())
        except OSError as e:
            raise BaseCUnavailable(f"the flying base's C library does not load: {e}") from None
    return _LIB


def fail(rc: int) -> None:
    """Raises what the Python raises where the C step returned `rc`."""
    exc, msg = _ERRORS.get(rc, (RuntimeError, f"the flying base's C step failed ({rc})"))
    raise exc(msg)


def _field(name: str, n: int = 0, kind: type = list) -> property:
    """A property over the struct: one double (n = 0) or n of them as a list / tuple."""
    i = _idx(name)
    if n == 0:
        def get1(self: Any) -> float:
            return float(self._mv[i])

        def set1(self: Any, v: float) -> None:
            self._mv[i] = float(v)
        return property(get1, set1)
    fmt = struct.Struct(f"{n}d")

    def get(self: Any) -> Any:
        return kind(self._mv[i:i + n].tolist())

    def set_(self: Any, v: Any) -> None:
        fmt.pack_into(self._buf, 8 * i, *v)
    return property(get, set_)


_NAMES: list[str] = []


def _names() -> list[str]:
    """The struct's fields in order, from the source's FB_FIELDS list (parsed once; the loaded
    library's own list must be the same)."""
    if not _NAMES:
        text = SOURCE.read_text()
        body = text[text.index("#define FB_FIELDS(X)"):text.index("#define FB_DECL")]
        _NAMES.extend(x[2:-1] for x in body.split() if x.startswith("X(") and x.endswith(")"))
    return _NAMES


def _idx(name: str) -> int:
    """The field's index in the struct."""
    return _names().index(name)


class CQuadrotor(Quadrotor):
    """Quadrotor whose state is the C struct (a new buffer per body): `step` is the C's."""

    rotor_w = _field("rw0", 4)
    rotor_cmd = _field("rc0", 4)
    thrust_n = _field("t0", 4)
    q = _field("qw", 4, tuple)
    w_b = _field("wx", 3)
    dw_b = _field("dwx", 3)
    v_c = _field("vx", 3)
    a_c = _field("ax", 3)
    p_c = _field("px", 3)
    time_s = _field("time_s")
    ext_force_ned = _field("fex", 3, tuple)
    mass_kg = _field("mass")
    c_b = _field("cx", 3, tuple)
    _j6 = _field("j00", 6, tuple)
    _i6 = _field("i00", 6, tuple)

    def __init__(self, p: QuadParams, arm: ArmMass | None = None,
                 position_ned_m: Vec3 = (0.0, 0.0, 0.0)) -> None:
        self._lib = load()
        self._buf = (ctypes.c_double * len(self._lib.fields))()
        self._mv = memoryview(self._buf).cast("B").cast("d")
        self._addr = ctypes.addressof(self._buf)
        self._arm: ArmMass | None = None
        super().__init__(p, arm, position_ned_m)
        ix = self._lib.index
        for name, v in (("kf", self._kf), ("km_kf", self._km_kf), ("arm_a", self._a),
                        ("wmax", self._wmax), ("wmin", self._wmin), ("g", self.g),
                        ("h", self._h), ("alpha", self._alpha), ("fc_yaw", math.nan)):
            self._mv[ix[name]] = v

    @property
    def arm(self) -> ArmMass:
        """The arm's mass distribution (built from the struct after a C update)."""
        if self._arm is None:
            v = self._mv[_idx("am_mt"):_idx("am_tz") + 1].tolist()
            self._arm = ArmMass(v[0], (v[1], v[2], v[3]), ((v[4], v[5], v[6]),
                                (v[5], v[7], v[8]), (v[6], v[8], v[9])), (v[10], v[11], v[12]))
        return self._arm

    @arm.setter
    def arm(self, arm: ArmMass) -> None:
        self._arm = arm

    @property
    def j_c(self) -> list[list[float]]:  # type: ignore[override]
        a00, a01, a02, a11, a12, a22 = self._j6
        return [[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]]

    @property
    def j_c_inv(self) -> list[list[float]]:  # type: ignore[override]
        b00, b01, b02, b11, b12, b22 = self._i6
        return [[b00, b01, b02], [b01, b11, b12], [b02, b12, b22]]

    @property
    def rot(self) -> list[list[float]]:
        """R_NED^FRD (rows) of the attitude (built on every read: q lives in the struct)."""
        return quat_to_rot(self.q)

    def set_arm(self, arm: ArmMass) -> None:
        """Quadrotor.set_arm, in the C (the same operations)."""
        self._arm = arm
        ja, i = arm.inertia_kg_m2, _idx("am_mt")
        struct.pack_into("13d", self._buf, 8 * i, arm.mass_kg, *arm.moment_kg_m, ja[0][0],
                         ja[0][1], ja[0][2], ja[1][1], ja[1][2], ja[2][2], *arm.tip_m)
        ju = self.p.inertia_kg_m2
        rc = self._lib.set_arm(self._addr, self.p.mass_kg, ju[0], ju[1], ju[2])
        if rc:
            fail(rc)

    def set_h(self, h: float) -> None:
        """The rotor lag's factor for steps of h (math.exp: the Python's)."""
        self._h = h
        self._alpha = 1.0 - math.exp(-h / self._tau_m)
        self._mv[_idx("h")] = h
        self._mv[_idx("alpha")] = self._alpha

    def step(self, h: float) -> None:
        """Quadrotor.step, in the C."""
        if h != self._h:
            self.set_h(h)
        rc = self._lib.quad_step(self._addr)
        if rc:
            fail(rc)


class CGeometricController(GeometricController):
    """GeometricController on a CQuadrotor: its state in the body's struct; `update` the C's."""

    int_x = _field("ix0", 3)
    int_r = _field("ir0", 3)
    thrust_n = _field("fthrust")
    moment_nm = _field("fm0", 3, tuple)
    e_r = _field("er0", 3, tuple)
    e_x = _field("ex0", 3, tuple)
    _yaw = _field("fc_yaw")
    _cy = _field("fc_cy")
    _sy = _field("fc_sy")

    def __init__(self, gains: FcGains, quad: Quadrotor) -> None:
        if not isinstance(quad, CQuadrotor):
            raise TypeError("CGeometricController flies a CQuadrotor")
        self._buf, self._mv, self._addr = quad._buf, quad._mv, quad._addr
        self._lib = quad._lib
        self._arm: ArmMass | None = None
        #: the set-point and period in the struct (CFlyingBase writes a new one only)
        self.last_sp: Setpoint | None = None
        self.last_dt_s = math.nan
        super().__init__(gains, quad)
        vals = [*self._kp, *self._kv, *self._ki, *self._kr, *self._kw, *self._kir, self._ff,
                fcm.INTEGRATE_WITHIN_M, self._thrust_lo, self._thrust_hi, *self._i_lim,
                *self._ir_lim, self._tan_tilt]
        struct.pack_into(f"{len(vals)}d", self._buf, 8 * _idx("kp0"), *vals)

    @property
    def j_fc(self) -> list[list[float]]:
        """The inertia the FC is tuned for (rows)."""
        v = cast(list[float], self._mv[_idx("fj00"):_idx("fj22") + 1].tolist())
        return [v[0:3], v[3:6], v[6:9]]

    @j_fc.setter
    def j_fc(self, rows: list[list[float]]) -> None:
        struct.pack_into("9d", self._buf, 8 * _idx("fj00"), *(x for r in rows for x in r))

    @property
    def arm(self) -> ArmMass:
        """What the FC knows of the arm (the feed-forward reads its moment)."""
        if self._arm is None:
            quad = self.quad
            assert isinstance(quad, CQuadrotor)
            self._arm = quad.arm  # a C update: the body's (FlyingBase gives both the same)
        return self._arm

    @arm.setter
    def arm(self, arm: ArmMass) -> None:
        self._arm = arm
        struct.pack_into("3d", self._buf, 8 * _idx("fsx"), *arm.moment_kg_m)

    def write_setpoint(self, sp: Setpoint, dt_s: float) -> None:
        """The set-point and the controller period into the struct."""
        self.last_sp, self.last_dt_s = sp, dt_s
        struct.pack_into("10d", self._buf, 8 * _idx("spp0"), *sp.pos_ned_m, *sp.vel_ned_m_s,
                         *sp.acc_ned_m_s2, sp.yaw_rad)
        self._mv[_idx("fc_dt")] = dt_s

    def update(self, sp: Setpoint, dt_s: float) -> None:
        """GeometricController.update, in the C."""
        self.write_setpoint(sp, dt_s)
        rc = self._lib.fc_update(self._addr)
        if rc:
            fail(rc)


class CFlyingBase(FlyingBase):
    """FlyingBase with the compiled body and controller: one C call per plant step."""

    impl = "c"
    quad_class = CQuadrotor
    fc_class = CGeometricController

    def __init__(self, plant: Any, cfg: UavConfig | None = None, *,
                 path: FlightPath | None = None) -> None:
        super().__init__(plant, cfg, path=path)
        q = self.quad
        assert isinstance(q, CQuadrotor)
        self._cq = q
        fc = self.fc
        assert isinstance(fc, CGeometricController)
        self._cfc = fc
        self._call = q._lib.step
        self._addr = q._addr
        self._sbuf = q._buf
        self._bs = struct.Struct("16d").unpack_from
        self._bs_off = 8 * _idx("bq0")
        self._arm_buf: Any = None

    def _update_arm(self, plant: Any) -> None:
        """FlyingBase._update_arm with arm_mass_of_model and set_arm in one C call."""
        model = joint_model(plant)
        if model is None:
            super()._update_arm(plant)
            return
        q = self._moved_q(plant, model)
        if q is None:
            return
        payload = float(model.payload_kg)
        n = model.n
        uav = self.cfg.uav
        ju = uav.inertia_kg_m2
        vals = [model.seg_len, model.params.d_base_m, model.params.payload_com_offset_m,
                payload, uav.mass_kg, ju[0], ju[1], ju[2], *q, *model.body_com_offset.tolist(),
                *model.body_mass.tolist()]
        if self._arm_buf is None or len(self._arm_buf) != len(vals):
            self._arm_buf = (ctypes.c_double * len(vals))()
        struct.pack_into(f"{len(vals)}d", self._arm_buf, 0, *vals)
        quad, fc = self._cq, self._cfc
        quad._arm = fc._arm = None  # built from the struct when read
        rc = quad._lib.arm_update(self._addr, n, ctypes.addressof(self._arm_buf))
        if rc:
            fail(rc)

    def step(self, dt_s: float, plant: Any) -> BaseState | None:
        """FlyingBase.step: the arm read and the set-point in Python, the rest one C call."""
        q = self._cq
        if dt_s != self._dt:
            self._rates(dt_s)
        if dt_s != q._h:
            q.set_h(dt_s)
        n = self._n
        if n % self._arm_every == 0 and n:
            self._update_arm(plant)
        flags = 0
        if n % self._fc_every == 0:
            sp = self.setpoint()
            fc = self._cfc
            if sp is not fc.last_sp or fc.last_dt_s != self._fc_dt:
                fc.write_setpoint(sp, self._fc_dt)
            flags = 1
        self._n = n + 1
        feed = n % self._feed_every == 0
        rc = self._call(self._sbuf, flags | 2 if feed else flags)
        if rc:
            fail(rc)
        self.time_s += dt_s
        if feed:
            v = self._bs(q._buf, self._bs_off)
            b = _new(BaseState)
            _sq(b, v[0:4])
            _sw(b, v[4:7])
            _sd(b, v[7:10])
            _sa(b, v[10:13])
            _sp(b, v[13:16])
            self.state = b
            return b
        return None


_new = object.__new__
#: BaseState's slot setters in field order (as Quadrotor.base_state builds one)
_sq, _sw, _sd, _sa, _sp = (getattr(BaseState, f.name).__set__ for f in fields(BaseState))


def resolve_impl(impl: str | None) -> str:
    """The impl to use: the argument, else $AECOM_BASE_IMPL, else auto (ValueError on a bad
    value)."""
    value = impl if impl is not None else os.environ.get(ENV, "auto")
    if value not in IMPLS:
        src = "--base-impl" if impl is not None else ENV
        raise ValueError(f"{src} must be one of {', '.join(IMPLS)}, got {value!r}")
    return value


_NOTED = False


def make_flying_base(plant: Any, cfg: UavConfig | None = None, *,
                     path: FlightPath | None = None, impl: str | None = None) -> FlyingBase:
    """The flying base in the chosen implementation (see the module docstring)."""
    global _NOTED
    which = resolve_impl(impl)
    if which == "py":
        return FlyingBase(plant, cfg, path=path)
    try:
        return CFlyingBase(plant, cfg, path=path)
    except BaseCUnavailable as e:
        if which == "c":
            raise
        if not _NOTED:
            _NOTED = True
            print(f"aecom-board: the flying base runs in Python ({e})", file=sys.stderr)
        return FlyingBase(plant, cfg, path=path)
