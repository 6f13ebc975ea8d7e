"""The compiled flying base (sim_board.base_c) against the Python reference: stepped side by side
from seeded random states and commands, every state float compared bit for bit (== on the
floats, and their bytes, so a -0.0 for a 0.0 fails too) after every step; the fallback without a
compiler; the impl switch. Skips without gcc unless AECOM_REQUIRE_C=1 (as in CI: then it fails)."""

from __future__ import annotations

import math
import os
import random
import shutil
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sim_board import base_c
from sim_board.base_c import BaseCUnavailable, CFlyingBase, make_flying_base, resolve_impl
from sim_board.flight_controller import FlightPath, Setpoint
from sim_board.flying_base import FlyingBase
from sim_board.geometry import ArmModel
from sim_board.plant_params import load_plant_params

REQUIRE_C = os.environ.get("AECOM_REQUIRE_C") == "1"
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module", autouse=True)
def _compiled() -> None:
    if shutil.which("gcc") is None:
        reason = "gcc not found: the compiled base is not built (AECOM_REQUIRE_C=1 fails here)"
        if REQUIRE_C:
            pytest.fail(reason)
        pytest.skip(reason)
    base_c.load()


class ArmStub:
    """What FlyingBase reads of a plant: the arm model and the joint angles (its `_z`)."""

    def __init__(self, payload_kg: float = 0.26) -> None:
        self.model = ArmModel(load_plant_params(payload_kg=payload_kg))
        self._z = np.zeros(self.model.ndof)


def snapshot(fb: FlyingBase) -> list[tuple[str, list[float]]]:
    """Every float the base keeps between steps, named."""
    q, fc = fb.quad, fb.fc
    a, fa = q.arm, fc.arm
    return [("q", list(q.q)), ("w_b", q.w_b), ("dw_b", q.dw_b), ("v_c", q.v_c),
            ("a_c", q.a_c), ("p_c", q.p_c), ("rotor_w", q.rotor_w), ("rotor_cmd", q.rotor_cmd),
            ("thrust_n", q.thrust_n), ("time_s", [q.time_s, fb.time_s]),
            ("mass", [q.mass_kg, *q.c_b]), ("j_c", [x for r in q.j_c for x in r]),
            ("j_c_inv", [x for r in q.j_c_inv for x in r]), ("push", list(q.ext_force_ned)),
            ("arm", [a.mass_kg, *a.moment_kg_m, *(x for r in a.inertia_kg_m2 for x in r),
                     *a.tip_m, *fa.moment_kg_m]),
            ("position_v", [*q.position_v_ned(), *q.velocity_v_ned(), *q.specific_force_frd()]),
            ("int", [*fc.int_x, *fc.int_r]), ("fc_out", [fc.thrust_n, *fc.moment_nm]),
            ("fc_err", [*fc.e_r, *fc.e_x]), ("j_fc", [x for r in fc.j_fc for x in r])]


def _state_floats(s: Any) -> list[float]:
    return [] if s is None else [*s.quat_wv_wxyz, *s.omega_v_rad_s, *s.omega_dot_v_rad_s2,
                                 *s.accel_w_m_s2, *s.pos_w_m]


def assert_same(a: list[tuple[str, list[float]]], b: list[tuple[str, list[float]]],
                where: str) -> None:
    for (name, x), (_, y) in zip(a, b, strict=True):
        same_bits = struct.pack(f"{len(x)}d", *x) == struct.pack(f"{len(y)}d", *y)
        nan = any(v != v for v in x)
        assert same_bits and (nan or x == y), f"{where}: {name} py {x} c {y}"


def _random_setpoint(rng: random.Random, far: bool) -> Setpoint:
    r = 5.0 if far else 0.5
    return Setpoint((rng.uniform(-r, r), rng.uniform(-r, r), -1.0 + rng.uniform(-r, r)),
                    (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)),
                    (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-2, 2)),
                    rng.uniform(-math.pi, math.pi))


def _perturb(rng: random.Random, kick: float) -> list[tuple[str, Any]]:
    """Random attributes to set on both bases (the same values)."""
    w = [rng.gauss(0, 1) for _ in range(4)]
    n = math.sqrt(sum(x * x for x in w))
    tilt = [1.0, kick * w[1] / n, kick * w[2] / n, kick * w[3] / n]
    k = 1.0 / math.sqrt(sum(x * x for x in tilt))
    return [("q", tuple(x * k for x in tilt)),
            ("w_b", [rng.uniform(-3, 3) * kick for _ in range(3)]),
            ("v_c", [rng.uniform(-2, 2) * kick for _ in range(3)]),
            ("rotor_cmd", [rng.uniform(-500, 2500) for _ in range(4)])]


def run_episode(seed: int, steps: int) -> int:
    """One random episode on both bases; returns the steps compared."""
    rng = random.Random(seed)
    dt = rng.choice((0.001, 0.001, 0.002, 0.0005))
    path = None
    if rng.random() < 0.3:
        knots = [(0.0, 0.0, 0.0, 1.0, 1.5)]
        for i in range(1, 4):
            knots.append((i * 0.1, rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.5, 2),
                          rng.uniform(-3, 3)))
        path = FlightPath(knots, rng.choice(("linear", "cubic")))
    plant = ArmStub(rng.choice((0.0, 0.1, 0.26, 0.5)))
    py, c = FlyingBase(plant, path=path), CFlyingBase(plant, path=path)
    swing = rng.choice((0.0, 0.3, 1.0))
    freq = rng.uniform(0.5, 4.0)
    phase = [rng.uniform(0, 2 * math.pi) for _ in range(plant.model.ndof)]
    for name, value in _perturb(rng, rng.choice((0.0, 0.05, 0.4))):
        setattr(py.quad, name, value)
        setattr(c.quad, name, value)
    assert_same(snapshot(py), snapshot(c), f"seed {seed} start")
    for k in range(steps):
        t = k * dt
        plant._z[:] = [swing * math.sin(2 * math.pi * freq * t + ph) for ph in phase]
        u = rng.random()
        actions: list[Callable[[FlyingBase], None]] = []
        if u < 0.02:
            sp = _random_setpoint(rng, far=rng.random() < 0.5)
            actions.append(lambda fb, sp=sp: fb.set_offboard(sp))
        elif u < 0.03:
            f = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-2, 2)) \
                if rng.random() < 0.7 else (0.0, 0.0, 0.0)
            actions.append(lambda fb, f=f: fb.set_push(f))
        elif u < 0.035:
            plant.model.payload_kg = rng.choice((0.0, 0.26, 0.5))
        for act in actions:
            act(py)
            act(c)
        out: list[Any] = []
        for fb in (py, c):
            try:
                out.append(_state_floats(fb.step(dt, plant)))
            except (ValueError, ZeroDivisionError) as e:
                out.append(type(e))
        assert out[0] == out[1] or struct.pack(f"{len(out[0])}d", *out[0]) == \
            struct.pack(f"{len(out[1])}d", *out[1]), f"seed {seed} step {k}: BaseState differs"
        assert_same(snapshot(py), snapshot(c), f"seed {seed} step {k}")
        if isinstance(out[0], type):
            return k + 1
    return steps


def test_side_by_side_random_episodes_same_bits() -> None:
    """>= 10^4 steps over 40 seeded episodes: hover, set-point steps near and far (thrust and
    tilt saturation), pushes, payload changes, the arm at rest and swinging (its mass
    distribution re-read), 0.5-2 ms steps, linear and cubic paths, kicked starts."""
    total = sum(run_episode(seed, 300) for seed in range(40))
    assert total >= 10_000


def test_raw_steps_from_random_states_same_bits() -> None:
    """Quadrotor.step and the FC's update called directly on random (also wild) states."""
    rng = random.Random(7)
    plant = ArmStub()
    py, c = FlyingBase(plant), CFlyingBase(plant)
    for k in range(2000):
        for name, value in _perturb(rng, rng.choice((0.0, 0.2, 1.0))):
            setattr(py.quad, name, value)
            setattr(c.quad, name, value)
        sp = _random_setpoint(rng, far=k % 2 == 0)
        h = rng.choice((0.001, 0.004, 0.01))
        for fb in (py, c):
            fb.fc.update(sp, h)
            fb.quad.step(h)
        assert_same(snapshot(py), snapshot(c), f"raw step {k}")
        b1, b2 = py.quad.base_state(), c.quad.base_state()
        assert b1 == b2


def test_errors_raised_where_the_python_raises() -> None:
    """A rate whose square overflows: the rotation angle is infinite, math.sin raises (and the
    C returns the same ValueError at the same point)."""
    plant = ArmStub()
    for fb in (FlyingBase(plant), CFlyingBase(plant)):
        fb.quad.w_b = [1e200, 0.0, 0.0]
        with pytest.raises(ValueError, match="math domain error"):
            fb.quad.step(0.001)


def test_impl_switch_and_env(monkeypatch: pytest.MonkeyPatch) -> None:
    plant = ArmStub()
    assert type(make_flying_base(plant, impl="py")) is FlyingBase
    assert type(make_flying_base(plant, impl="c")) is CFlyingBase
    assert type(make_flying_base(plant, impl="auto")) is CFlyingBase
    monkeypatch.setenv("AECOM_BASE_IMPL", "py")
    assert resolve_impl(None) == "py"
    assert resolve_impl("c") == "c"
    monkeypatch.setenv("AECOM_BASE_IMPL", "fortran")
    with pytest.raises(ValueError, match="AECOM_BASE_IMPL must be one of"):
        resolve_impl(None)


def test_no_compiler_falls_back_with_a_note(monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(base_c, "_LIB", None)
    monkeypatch.setattr(base_c, "_NOTED", False)
    monkeypatch.setenv("CC", "no-such-cc")
    plant = ArmStub()
    with pytest.raises(BaseCUnavailable, match="no C compiler"):
        make_flying_base(plant, impl="c")
    assert type(make_flying_base(plant, impl="auto")) is FlyingBase
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["aecom-board: the flying base runs in Python (no C compiler (gcc) found)"]


def test_board_cli_without_compiler_is_one_line() -> None:
    """aecom-board --base-impl c without a compiler: exit 2, one line, no traceback."""
    env = {**os.environ, "CC": "no-such-cc", "AECOM_FIRMWARE_C_CACHE": "/nonexistent/x"}
    proc = subprocess.run([sys.executable, "-m", "sim_board.cli", "--clock", "fast",
                           "--duration", "0.01", "--base", "flying", "--base-impl", "c"],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert "no C compiler" in lines[-1] and "Traceback" not in proc.stderr


def test_build_is_cached() -> None:
    assert base_c.build() == base_c.build()
