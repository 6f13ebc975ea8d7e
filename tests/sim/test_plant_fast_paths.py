"""The scalar fast paths of the plant step and the flying base give the answers of the numpy /
list expressions they replaced, bit for bit (NaN included), so the speed-ups change no result."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from sim_board.flying_base import FlyingBase
from sim_board.plant import ArmPlant
from sim_board.plant_params import load_plant_params


def _cases(n2: int, thr: float) -> list[list[float]]:
    rng = random.Random(7)
    out: list[list[float]] = []
    for _ in range(300):
        d = [rng.choice([0.0, -0.0, thr, -thr, math.nextafter(thr, 1.0),
                         math.nextafter(-thr, -1.0), rng.uniform(-2 * thr, 2 * thr)])
             for _ in range(n2)]
        if rng.random() < 0.2:
            d[rng.randrange(n2)] = math.nan
        out.append(d)
    return out


def test_relinearisation_check_is_numpys_max() -> None:
    plant = ArmPlant(seed=0)
    n2, thr = plant._n2, plant._lin_threshold
    q0 = plant._q0.copy()
    hits = 0
    for d in _cases(n2, thr):
        z = plant._z.copy()
        z[:n2] = q0 + np.array(d)
        old = float(np.abs(z[:n2] - q0).max()) > thr
        assert plant._moved(z) == old, d
        hits += old
    assert 0 < hits < 300  # both answers occur


def test_arm_still_check_is_the_old_max() -> None:
    rng = random.Random(3)
    answers = set()
    cases = _cases(10, 1e-3)
    for d in cases + [[0.4 * x for x in d] for d in cases]:  # the second half mostly still
        q_read = [rng.uniform(-0.3, 0.3) for _ in range(10)]
        q = [a + b for a, b in zip(q_read, d, strict=True)]
        old = max([abs(a - b) for a, b in zip(q, q_read, strict=True)]) < 1e-3
        assert FlyingBase._still(q, q_read) == old, d
        answers.add(old)
    assert answers == {True, False}


@pytest.mark.parametrize("cmd", [[0.5, -0.5, 1, -2], (3e3, -3e3, 0.0, -0.0),
                                 np.array([0.1, 7e3, -7e3, 2.0]), np.array([1, 2, 3, -4])])
def test_motor_commands_are_clamped_as_before(cmd: object) -> None:
    plant = ArmPlant(load_plant_params(), seed=0)
    plant.step(0.001, cmd)  # type: ignore[arg-type]
    w0 = plant._w0
    raw = cmd.tolist() if isinstance(cmd, np.ndarray) else [float(c) for c in cmd]  # type: ignore[attr-defined]
    old = [w0 if c > w0 else (-w0 if c < -w0 else c) for c in raw]
    assert [(type(c), repr(c)) for c in plant._cmd] == [(type(c), repr(c)) for c in old]


def test_a_command_of_the_wrong_length_is_refused() -> None:
    plant = ArmPlant(seed=0)
    with pytest.raises(ValueError, match="4 entries"):
        plant.step(0.001, [0.0, 0.0, 0.0])
