"""`--version` on every entry of pyproject's [project.scripts]: exit 0, the version printed."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from protocol.release import package_version, version_line

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS: dict[str, str] = tomllib.loads((ROOT / "pyproject.toml").read_text())[
    "project"]["scripts"]


def test_the_scripts_table_is_what_the_tools_are() -> None:
    assert {"aecom", "aecom-board", "aecom-daemon", "aecom-conformance", "aecom-dump"} <= set(
        SCRIPTS)


def test_the_installed_version_is_pyprojects() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert package_version() == project["version"]
    assert project["license"] == "MIT"  # an SPDX string, not the deprecated table


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_every_script_prints_its_version(name: str) -> None:
    module, _, func = SCRIPTS[name].partition(":")
    code = (f"import sys; sys.argv[0] = {name!r}; from {module} import {func}; "
            f"sys.exit({func}())")
    run = subprocess.run([sys.executable, "-c", code, "--version"], capture_output=True,
                         text=True, timeout=120, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == version_line(name)
    assert package_version() in run.stdout and "protocol 1." in run.stdout
