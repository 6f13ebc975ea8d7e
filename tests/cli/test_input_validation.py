"""Every bad input is a one-line error and exit 2, never a traceback (issue 10 item 8): the
table of tests/cli/cases.py run in-process through each CLI's `main(argv)`, a few of them as
subprocesses, and every config key's bad values through `load_config`."""

from __future__ import annotations

import contextlib
import io
import math
import subprocess
import sys
from pathlib import Path

import pytest

from host_daemon.config import RULES, ConfigError, load_config
from sim_board.cli import parse_fault
from tests.cli.cases import BASE, CASES, MAINS, MODULES, SUBPROCESS_IDS, Case


def materialize(case: Case, tmp: Path) -> list[str]:
    for name, text in case.files.items():
        (tmp / name).write_text(text)
    return [a.replace("{tmp}", str(tmp)) for a in (*BASE[case.cli], *case.argv)]


def run_in_process(main: object, argv: list[str]) -> tuple[int, str]:
    """(exit code, stderr) of `main(argv)`, SystemExit included."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)  # type: ignore[operator]
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 2 if e.code else 0
    return code, err.getvalue()


def assert_one_line_error(code: int, stderr: str, needle: str) -> None:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert "Traceback" not in stderr, stderr
    assert code == 2, f"exit {code}: {stderr}"
    assert len(lines) == 1, f"{len(lines)} lines on stderr: {stderr}"
    assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_line_and_exit_2(case: Case, tmp_path: Path) -> None:
    code, stderr = run_in_process(MAINS[case.cli], materialize(case, tmp_path))
    assert_one_line_error(code, stderr, case.needle)


def test_the_table_holds_the_issues_23_cases() -> None:
    assert sum(c.issue for c in CASES) >= 23


SUB = [c for c in CASES if c.id in SUBPROCESS_IDS]


@pytest.mark.parametrize("case", SUB, ids=[c.id for c in SUB])
def test_bad_input_as_a_subprocess_has_no_traceback(case: Case, tmp_path: Path) -> None:
    assert len(SUB) == len(SUBPROCESS_IDS)
    proc = subprocess.run([sys.executable, "-m", MODULES[case.cli],
                           *materialize(case, tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert_one_line_error(proc.returncode, proc.stderr, case.needle)
    assert proc.stdout == ""


def bad_config_values(section: str, key: str) -> list[object]:
    """Values RULES[section][key] must refuse: wrong type, nan/inf, beyond each bound."""
    rule = RULES[section][key]
    if rule.kind is str:
        return ["bogus", 5] if rule.choices else [5]
    out: list[object] = ["fast", True, math.nan, math.inf]
    if rule.kind is int:
        out.append(1.5)
    if math.isfinite(rule.hi):
        out.append(rule.hi * 2 + 1)
    if math.isfinite(rule.lo):
        out.append(rule.lo - 1 if rule.lo != 0 or not rule.lo_open else 0)
        if rule.lo == 0 and rule.lo_open:
            out.append(0)
    return out


def toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f"'{v}'"
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return repr(v)


CONFIG_CASES = [(s, k, v) for s, keys in RULES.items() for k in keys
                for v in bad_config_values(s, k)]


@pytest.mark.parametrize(("section", "key", "value"), CONFIG_CASES,
                         ids=[f"{s}.{k}={v!r}" for s, k, v in CONFIG_CASES])
def test_every_config_key_refuses_its_bad_values(section: str, key: str, value: object,
                                                 tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(f"[{section}]\n{key} = {toml_value(value)}\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    msg = str(info.value)
    assert key in msg and "\n" not in msg


def test_the_defaults_and_the_hardware_limits() -> None:
    cfg = load_config()
    params = cfg.board.set_parameters(round(cfg.loop.rate_hz))
    assert params.torque_ceiling <= 3500  # what the board design takes
    with pytest.raises(ConfigError, match=r"pretension_floor_nm = 0\.08 is above"):
        _load_text("[board]\ntorque_ceiling_nm = 0.05\npretension_floor_nm = 0.08\n"
                   "[cascaded]\nmax_torque_nm = 0.05\nbias_torque_nm = 0.05\n")
    with pytest.raises(ConfigError, match=r"max_torque_nm = 0\.33 is above \[board\]"):
        _load_text("[board]\ntorque_ceiling_nm = 0.3\n")
    ok = _load_text("[board]\ntorque_ceiling_nm = 0.35\nwatchdog_timeout_ms = 500\n")
    assert ok.board.watchdog_timeout_ms == 500


def _load_text(text: str) -> object:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.toml"
        p.write_text(text)
        return load_config(p)


def test_fault_specs_that_are_fine() -> None:
    assert parse_fault("stuck_torque:channel=0,count=200@6") == (
        6.0, "stuck_torque", {"channel": 0.0, "count": 200.0})
    assert parse_fault("corrupt:p=0@5.5") == (5.5, "corrupt", {"p": 0.0})
    assert parse_fault("reset:cause=3") == (0.0, "reset", {"cause": 3.0})
    assert parse_fault("snap") == (0.0, "snap", {})


def test_every_fault_spec_the_stack_itself_uses_parses() -> None:
    """The scenarios' and the campaign's own --fault specs pass the stricter parser."""
    from aecom.campaign import all_cases
    from aecom.scenarios import all_scenarios

    specs = [s for c in all_cases() for s in c.board_faults]
    for sc in all_scenarios().values():
        args = sc.board_args
        specs += [args[i + 1] for i, a in enumerate(args) if a == "--fault"]
    assert len(specs) > 10
    for spec in specs:
        parse_fault(spec)
