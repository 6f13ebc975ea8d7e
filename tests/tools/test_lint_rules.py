"""The lint rules of tools/ (module size, firmware integer-only) and the import contracts."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tools import check_firmware_rules as fwr
from tools import check_module_size as cms

ROOT = Path(__file__).resolve().parents[2]


def _project(tmp_path: Path, table: str, modules: dict[str, int]) -> Path:
    """A fake repository: a pyproject.toml with `table` and modules of the given line counts."""
    (tmp_path / "pyproject.toml").write_text(table)
    for rel, n in modules.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("".join(f"x_{i} = {i}\n" for i in range(n)))
    return tmp_path


RULE = """
[tool.aecom.module_size]
max_lines = 600
roots = ["pkg"]
generated = ["pkg/generated.py"]
"""


# --- module size ------------------------------------------------------------------------------


def test_module_size_fails_on_an_oversized_module(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    root = _project(tmp_path, RULE, {"pkg/small.py": 600, "pkg/big.py": 601})
    assert cms.main(["--root", str(root)]) == 1
    out = capsys.readouterr().out
    assert "pkg/big.py: 601 lines > 600" in out
    assert "small.py" not in out


def test_module_size_passes_within_the_limit_and_exempts_generated_files(tmp_path: Path) -> None:
    root = _project(tmp_path, RULE, {"pkg/small.py": 600, "pkg/generated.py": 5000,
                                     "pkg/sub/also.py": 10})
    assert cms.main(["--root", str(root)]) == 0


def test_a_named_exemption_allows_an_oversized_module(tmp_path: Path) -> None:
    table = RULE + '\n[tool.aecom.module_size.exemptions]\n"pkg/big.py" = "split pending"\n'
    root = _project(tmp_path, table, {"pkg/big.py": 900})
    assert cms.main(["--root", str(root)]) == 0


@pytest.mark.parametrize("modules", [{"pkg/big.py": 100}, {}], ids=["shrunk", "gone"])
def test_a_stale_exemption_fails(tmp_path: Path, modules: dict[str, int],
                                 capsys: pytest.CaptureFixture[str]) -> None:
    table = RULE + '\n[tool.aecom.module_size.exemptions]\n"pkg/big.py" = "split pending"\n'
    root = _project(tmp_path, table, modules)
    assert cms.main(["--root", str(root)]) == 1
    assert "remove its exemption" in capsys.readouterr().out


@pytest.mark.parametrize("table", [
    "", "[tool.aecom.module_size]\nroots = ['pkg']\n",
    "[tool.aecom.module_size]\nmax_lines = 0\nroots = ['pkg']\n",
    "[tool.aecom.module_size]\nmax_lines = 600\nroots = ['pkg']\n"
    "[tool.aecom.module_size.exemptions]\n'pkg/a.py' = ''\n",
    "not toml ==",
])
def test_module_size_bad_configuration_is_one_line_and_exit_2(
        tmp_path: Path, table: str, capsys: pytest.CaptureFixture[str]) -> None:
    root = _project(tmp_path, table, {})
    assert cms.main(["--root", str(root)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("check_module_size: ") and err.count("\n") == 1


def test_the_repository_passes_the_module_size_rule_with_reasons() -> None:
    rule = cms.load_rule(ROOT / "pyproject.toml")
    assert rule.max_lines == 600
    assert all(reason.strip() for reason in rule.exemptions.values())
    assert cms.check(ROOT, rule) == []


# --- firmware integer-only rules ---------------------------------------------------------------


@pytest.mark.parametrize(("source", "what"), [
    ("x = 1.5\n", "float literal"),
    ("x = 2j\n", "float literal"),
    ("def f(a: int) -> int:\n    return a / 2\n", "true division"),
    ("a = 4\na /= 2\n", "true division"),
    ("y = float(3)\n", "float()"),
    ("import time\n", "import of time"),
    ("import os.path\n", "import of os.path"),
    ("from asyncio import sleep\n", "import from asyncio"),
    ("from math import floor\n", "import from math"),
    ("import numpy as np\n", "import of numpy"),
    ("from sim_board import board\n", "import from sim_board"),
])
def test_firmware_rules_refuse(source: str, what: str) -> None:
    (problem,) = fwr.violations(source, "fake.py")
    assert problem.startswith("fake.py:") and what in problem


def test_firmware_rules_allow_integer_code_and_the_allowed_imports() -> None:
    source = (
        "from __future__ import annotations\n"
        "from collections.abc import Callable\n"
        "from dataclasses import dataclass\n"
        "from typing import Final\n"
        "from protocol import messages as m\n"
        "from firmware_py.fixedpoint import div_trunc\n"
        "from . import hal\n"
        "X: Final = 7 // 2 + (1 << 4) - 3 % 2\n"
        "def f(a: int) -> int:\n"
        "    a //= 2\n"
        "    return div_trunc(a, 3)\n")
    assert fwr.violations(source) == []


def test_firmware_rules_cli_reports_a_fake_module_and_bad_paths(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "fw"
    bad.mkdir()
    (bad / "ok.py").write_text("x = 1\n")
    (bad / "loop.py").write_text("import threading\nGAIN = 0.5\n")
    assert fwr.main([str(bad)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 2 and all("loop.py:" in line for line in out)
    with pytest.raises(SystemExit) as exc:
        fwr.main([str(tmp_path / "missing")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("check_firmware_rules: error:") and "no such file" in err
    assert err.count("\n") == 1


def test_the_whole_firmware_passes_the_rules() -> None:
    assert fwr.check_paths([ROOT / "firmware_py"]) == []


# --- the import contracts (import-linter) -----------------------------------------------------

ROOMS = ("protocol", "firmware_py", "sim_board", "host_daemon", "aecom")


def _lint_imports(tmp_path: Path, files: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """Runs the repository's import contracts on a fake tree of the five rooms plus `files`."""
    for room in ROOMS:
        (tmp_path / room).mkdir()
        (tmp_path / room / "__init__.py").write_text("")
    (tmp_path / "host_daemon" / "api.py").write_text("")
    for rel, text in files.items():
        (tmp_path / rel).write_text(text)
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    exe = Path(sys.executable).with_name("lint-imports")
    env = {**os.environ, "COLUMNS": "400"}  # one contract per line in the report
    return subprocess.run([str(exe), "--no-cache"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120, check=False, env=env)


def test_import_contracts_hold_on_a_clean_tree(tmp_path: Path) -> None:
    res = _lint_imports(tmp_path, {"aecom/tool.py": "import host_daemon.api\nimport numpy\n",
                                   "firmware_py/fw.py": "import protocol\nimport typing\n",
                                   "sim_board/b.py": "import firmware_py.fw\n"})
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.parametrize(("rel", "text", "contract"), [
    ("host_daemon/bad.py", "import sim_board\n", "host_daemon (serial port only)"),
    ("host_daemon/bad.py", "from firmware_py import x\n", "host_daemon (serial port only)"),
    ("firmware_py/bad.py", "import numpy\n", "firmware_py (what is flashed)"),
    ("firmware_py/bad.py", "import asyncio\n", "firmware_py (what is flashed)"),
    ("protocol/bad.py", "import serial\n", "protocol (the wire format)"),
    ("sim_board/bad.py", "import host_daemon.api\n", "sim_board (the emulated board)"),
    ("aecom/bad.py", "import sim_board\n", "aecom (the tools) never"),
    ("aecom/bad.py", "import host_daemon.session\n", "only through host_daemon.api"),
])
def test_import_contracts_catch_a_forbidden_import(tmp_path: Path, rel: str, text: str,
                                                   contract: str) -> None:
    res = _lint_imports(tmp_path, {"host_daemon/session.py": "", rel: text})
    assert res.returncode != 0
    broken = [line for line in res.stdout.splitlines() if "BROKEN" in line]
    assert broken and contract in " ".join(broken), res.stdout


def test_every_room_has_a_contract_and_host_daemon_api_exports_what_it_says() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    assert set(cfg["root_packages"]) == set(ROOMS)
    assert {s for c in cfg["contracts"] for s in c["source_modules"]} == set(ROOMS)
    import host_daemon.api as api

    assert sorted(api.__all__) == api.__all__
    assert all(hasattr(api, name) for name in api.__all__)
