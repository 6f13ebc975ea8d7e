"""No flag and no config key without a validator and a bad-input row: every argparse action
of every CLI parser (subparsers included) and every key of the daemon's config dataclasses and
default TOML. A flag added without `type=` from protocol.argtypes (or `choices=`), or without a
row in tests/cli/cases.py, fails here; so does a config key without a rule in
host_daemon.config.RULES."""

from __future__ import annotations

import argparse
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Any

from host_daemon.config import DEFAULT_CONFIG_PATH, RULES, SECTIONS, Rule
from protocol import argtypes
from tests.cli.cases import CASES, PARSERS, Case


def flag_problems(parsers: Mapping[str, argparse.ArgumentParser],
                  cases: Iterable[Case]) -> list[str]:
    """`PROG FLAG: why` for each value-taking action without a validator or a bad case."""
    covered = {c.covers for c in cases}
    out: list[str] = []
    for parser in parsers.values():
        for prog, action in argtypes.walk_actions(parser):
            name = f"{prog} {argtypes.action_name(action)}"
            how = argtypes.action_validator(action)
            if how is None:
                out.append(f"{name}: no validator (type= from protocol.argtypes, or choices=)")
            elif (argtypes.takes_value(action) and not how.startswith("delegated")
                  and name not in covered):
                out.append(f"{name}: no bad-input row in tests/cli/cases.py")
    return out


def config_problems(sections: Mapping[str, type[Any]], rules: Mapping[str, Mapping[str, Rule]],
                    default_toml: Mapping[str, Any], cases: Iterable[Case]) -> list[str]:
    """`[section] key: why` for each config key without a rule (or a rule without a key)."""
    out: list[str] = []
    for name, cls in sections.items():
        keys = {f.name for f in fields(cls)} | set(default_toml.get(name, {}))
        for key in sorted(keys - set(rules.get(name, {}))):
            out.append(f"[{name}] {key}: no rule in host_daemon.config.RULES")
        for key in sorted(set(rules.get(name, {})) - keys):
            out.append(f"[{name}] {key}: a rule for a key that does not exist")
    for name in sorted(set(default_toml) - set(sections)):
        out.append(f"[{name}]: a section of the default TOML without a dataclass")
    for c in cases:
        if c.covers.startswith("config "):
            section, key = c.covers.removeprefix("config [").split("] ")
            if key not in rules.get(section, {}):
                out.append(f"row {c.id}: covers unknown key [{section}] {key}")
    return out


def _default_toml() -> dict[str, Any]:
    with DEFAULT_CONFIG_PATH.open("rb") as fh:
        return tomllib.load(fh)


def test_every_flag_of_every_cli_has_a_validator_and_a_bad_case() -> None:
    parsers = {name: build() for name, build in PARSERS.items()}
    assert flag_problems(parsers, CASES) == []
    # the walk reaches the subparsers and the flags are many
    names = {f"{p} {argtypes.action_name(a)}" for ps in parsers.values()
             for p, a in argtypes.walk_actions(ps)}
    assert {"aecom run --port", "aecom replay file", "aecom-board --fault",
            "aecom-daemon --rate-hz", "aecom campaign --only", "aecom-dump --port"} <= names
    assert len(names) > 50


def test_every_row_covers_a_real_flag() -> None:
    parsers = [build() for build in PARSERS.values()]
    names = {f"{p} {argtypes.action_name(a)}" for ps in parsers
             for p, a in argtypes.walk_actions(ps)}
    stray = [c.id for c in CASES if not c.covers.startswith("config ")
             and c.covers not in names]
    assert stray == []


def test_every_config_key_has_a_rule() -> None:
    assert config_problems(SECTIONS, RULES, _default_toml(), CASES) == []
    assert sum(len(keys) for keys in RULES.values()) == sum(
        len(fields(cls)) for cls in SECTIONS.values())


def test_a_flag_added_without_validation_fails_the_check() -> None:
    ap = argtypes.ArgumentParser(prog="throwaway")
    ap.add_argument("--gain", type=argtypes.finite_float(0, 10))
    ap.add_argument("--mode", choices=("a", "b"))
    ap.add_argument("--verbose", action="store_true")
    sub = ap.add_subparsers(dest="cmd")
    s = sub.add_parser("go")
    s.add_argument("--speed", type=float)      # no validator
    s.add_argument("target")                   # a bare string
    rows = [Case("throwaway", ("--gain", "nan"), "throwaway --gain", "--gain"),
            Case("throwaway", ("--mode", "c"), "throwaway --mode", "--mode")]
    problems = flag_problems({"throwaway": ap}, rows)
    assert problems == [
        "throwaway go --speed: no validator (type= from protocol.argtypes, or choices=)",
        "throwaway go target: no validator (type= from protocol.argtypes, or choices=)"]
    assert argtypes.unvalidated(ap) == ["throwaway go --speed", "throwaway go target"]
    # validated but with no bad-input row: also a failure
    ap2 = argtypes.ArgumentParser(prog="other")
    ap2.add_argument("--gain", type=argtypes.finite_float(0, 10))
    assert flag_problems({"other": ap2}, rows) == [
        "other --gain: no bad-input row in tests/cli/cases.py"]


def test_a_config_key_without_a_rule_fails_the_check() -> None:
    @dataclass(frozen=True)
    class Extra:
        gain: float
        new_knob: float

    rules = {"extra": {"gain": Rule(float, 0, 1)}}
    problems = config_problems({"extra": Extra}, rules, {"extra": {"gain": 0.5, "other": 1}},
                               [])
    assert problems == ["[extra] new_knob: no rule in host_daemon.config.RULES",
                        "[extra] other: no rule in host_daemon.config.RULES"]
