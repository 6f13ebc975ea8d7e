"""Lint rule: no hand-written Python module over the line limit.

    python -m tools.check_module_size [--root DIR]

The limit, the folders checked, the generated files (exempt) and the named exemptions (each
with its reason) are `[tool.aecom.module_size]` in DIR/pyproject.toml. Exit 0 when every
module is within the limit, 1 when one is not or an exemption is stale (the module is now
within the limit or gone: remove the exemption), 2 on a bad configuration.
"""

from __future__ import annotations

import fnmatch
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from protocol.argtypes import ArgumentParser, existing_path


class ConfigError(ValueError):
    """The `[tool.aecom.module_size]` table is missing or malformed."""


@dataclass(frozen=True)
class SizeRule:
    """The rule's settings, as written in pyproject.toml."""

    max_lines: int
    roots: tuple[str, ...]
    generated: tuple[str, ...] = ()
    exemptions: dict[str, str] = field(default_factory=dict)


def load_rule(pyproject: Path) -> SizeRule:
    """Reads `[tool.aecom.module_size]` from a pyproject.toml."""
    try:
        with pyproject.open("rb") as fh:
            raw = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{pyproject}: {exc}") from None
    table = raw.get("tool", {}).get("aecom", {}).get("module_size")
    if not isinstance(table, dict):
        raise ConfigError(f"{pyproject}: no [tool.aecom.module_size] table")
    max_lines = table.get("max_lines")
    if not isinstance(max_lines, int) or isinstance(max_lines, bool) or max_lines < 1:
        raise ConfigError(f"{pyproject}: module_size.max_lines must be a positive integer")
    roots = table.get("roots")
    generated = table.get("generated", [])
    exemptions = table.get("exemptions", {})
    if not isinstance(roots, list) or not all(isinstance(x, str) for x in roots) or not roots:
        raise ConfigError(f"{pyproject}: module_size.roots must be a list of folders")
    if not isinstance(generated, list) or not all(isinstance(x, str) for x in generated):
        raise ConfigError(f"{pyproject}: module_size.generated must be a list of globs")
    if not isinstance(exemptions, dict) or not all(
            isinstance(v, str) and v.strip() for v in exemptions.values()):
        raise ConfigError(f"{pyproject}: module_size.exemptions maps a path to its reason")
    return SizeRule(max_lines, tuple(roots), tuple(generated), dict(exemptions))


def line_count(path: Path) -> int:
    """Physical lines, as `wc -l` counts them (a last line without a newline included)."""
    return len(path.read_text(encoding="utf-8", errors="replace").splitlines())


def modules(root: Path, rule: SizeRule) -> list[Path]:
    """The hand-written modules the rule applies to (relative to `root`), sorted."""
    out: list[Path] = []
    for folder in rule.roots:
        base = root / folder
        if not base.is_dir():
            continue
        for p in base.rglob("*.py"):
            rel = p.relative_to(root)
            if any(part.startswith(".") for part in rel.parts):
                continue
            if any(fnmatch.fnmatch(rel.as_posix(), g) for g in rule.generated):
                continue
            out.append(rel)
    return sorted(out)


def check(root: Path, rule: SizeRule) -> list[str]:
    """One message per violation: an oversized module, or a stale exemption."""
    problems: list[str] = []
    seen: set[str] = set()
    for rel in modules(root, rule):
        key = rel.as_posix()
        n = line_count(root / rel)
        if key in rule.exemptions:
            seen.add(key)
            if n <= rule.max_lines:
                problems.append(f"{key}: {n} lines, within {rule.max_lines}: remove its "
                                f"exemption from [tool.aecom.module_size.exemptions]")
        elif n > rule.max_lines:
            problems.append(f"{key}: {n} lines > {rule.max_lines}: split it (or name an "
                            f"exemption with its reason in [tool.aecom.module_size.exemptions])")
    for key in sorted(set(rule.exemptions) - seen):
        problems.append(f"{key}: exempted but not a checked module: remove its exemption")
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog="check_module_size", description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=existing_path, default=Path("."),
                    help="the repository (holds pyproject.toml); default: the current folder")
    args = ap.parse_args(argv)
    root: Path = args.root
    try:
        rule = load_rule(root / "pyproject.toml")
    except ConfigError as exc:
        print(f"check_module_size: {exc}", file=sys.stderr)
        return 2
    problems = check(root, rule)
    for p in problems:
        print(p)
    if not problems:
        print(f"module size: every hand-written module within {rule.max_lines} lines "
              f"({len(rule.exemptions)} named exemptions)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
