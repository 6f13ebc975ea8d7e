"""The plant seam (issue 11 item 4): the board runs any `sim_board.plant_api.Plant`, in process
and through `aecom-board --plant`, and swapping the plant touches at most 2 hand-written
source files (the new plant, and the registry line if it gets a name)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

from aecom.boardproc import launch_board
from protocol import messages as m
from protocol.truth import TRUTH_KEYS, read_truth
from sim_board.defects import make_board
from sim_board.runner import truth_record
from tests import safe_ast
from tests.sim.sample_plant import SpringPlant
from tests.sim.test_board_faults import torque_session

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = "tests.sim.sample_plant:SpringPlant"


def test_the_firmware_runs_its_torque_loop_on_a_sample_plant() -> None:
    board = make_board([], seed=1, plant_factory=SpringPlant)
    assert isinstance(board.plant, SpringPlant)
    _, tele = torque_session(board, 2000, [1500, 300, 300, 300])
    last = tele[-1]
    assert last.mode == m.Mode.TORQUE and not last.fault_flags
    torque_nm = last.physical()["tendon_torque"]
    # the inner loop wound each spring to its setpoint, read through the plant's ADC
    assert torque_nm[0] == pytest.approx(0.15, abs=0.01)
    assert all(t == pytest.approx(0.03, abs=0.01) for t in torque_nm[1:])
    rec = truth_record(board)
    assert set(rec) == set(TRUTH_KEYS)
    assert rec["theta_rad"] > 0.1 and abs(rec["phi_rad"]) < 0.01  # T1 > T3: bent toward +x
    assert rec["joint_angles_rad"] == pytest.approx([rec["theta_rad"], rec["phi_rad"]])
    json.dumps(rec)  # one line of the truth file
    board.inject("snap", channel=0)  # the board's faults reach the plant through the protocol
    assert board.truth().tension_n[0] == 0.0


def test_the_board_cli_runs_the_plant_it_is_given(tmp_path: Path) -> None:
    truth = tmp_path / "truth.jsonl"
    with launch_board("--plant", SAMPLE, "--clock", "fast", "--duration", "0.5",
                      "--payload-kg", "0.1", truth=truth, cwd=ROOT) as board:
        assert board.proc.wait(timeout=120) == 0
    assert board.stats is not None and board.stats["t_s"] >= 0.5
    rows = read_truth(truth)
    assert rows and {r["payload_kg"] for r in rows} == {0.1}
    assert {len(r["joint_angles_rad"]) for r in rows} == {2}  # the sample's, not the arm's 10


#: what names the shipped plant: its module, its class, its truth type, its registry entry
_ARM_NAMES = {"ArmPlant", "GroundTruth"}


def _names_the_arm_plant(path: Path) -> bool:
    tree = safe_ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "sim_board.plant":
            return True
        if isinstance(node, ast.Import) and any(a.name == "sim_board.plant" for a in node.names):
            return True
        if isinstance(node, ast.Name | ast.Attribute) and \
                (node.id if isinstance(node, ast.Name) else node.attr) in _ARM_NAMES:
            return True
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and node.value.startswith("sim_board.plant:"):
            return True
    return False


def test_swapping_the_plant_touches_at_most_two_files() -> None:
    """The board with the sample plant, built as the CLI builds it: the hand-written modules
    it loads are the board's code; of those, only the plant registry names the shipped arm, and
    the arm's own module is not even loaded. So a new plant is its own file plus, to give it a
    name, that registry: 2 files."""
    code = (
        "import sys\n"
        "from sim_board import cli\n"
        f"args = cli.build_parser().parse_args(['--plant', {SAMPLE!r}])\n"
        "board = cli.make_board([], None, seed=0, plant_factory=args.plant)\n"
        "board.step(50)\n"
        "print('\\n'.join(sorted(getattr(mod, '__file__', None) or '' for mod in "
        "list(sys.modules.values()))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, check=True).stdout
    loaded = {Path(p).resolve() for p in out.splitlines() if p}
    rooms = ("protocol", "firmware_py", "sim_board", "host_daemon", "aecom")
    board_code = sorted(p for p in loaded if p.is_relative_to(ROOT)
                        and p.relative_to(ROOT).parts[0] in rooms and p.suffix == ".py"
                        and p.name != "messages.py")  # generated from the catalogue
    assert ROOT / "sim_board" / "board.py" in board_code and \
        ROOT / "sim_board" / "cli.py" in board_code
    assert ROOT / "sim_board" / "plant.py" not in board_code
    touched = [str(p.relative_to(ROOT)) for p in board_code if _names_the_arm_plant(p)]
    assert touched == ["sim_board/plant_api.py"]
    new_plant = Path(sys.modules[SpringPlant.__module__].__file__ or "")
    assert len({new_plant, *touched}) <= 2
