"""Lint rule: `firmware_py` is what would be flashed, so integers only and no OS.

    python -m tools.check_firmware_rules [PATH ...]     (default: firmware_py/)

Every module is parsed (not imported) and refused on: a float or complex literal, true
division `/` or `/=` (use `div_trunc` or a shift), a call of `float()`, an import of anything
but `protocol`, the firmware's own package and the compile-time stdlib a C port has an
equivalent for (ALLOWED_STDLIB: no asyncio, threading, os, time, math, random...). Exit 0 when
clean, 1 with one line per violation (`path:line: what`), 2 on a path that cannot be read.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

from protocol.argtypes import ArgumentParser, existing_path

#: stdlib modules with a C equivalent at compile time (annotations, constants, records)
ALLOWED_STDLIB = frozenset({"__future__", "typing", "dataclasses", "enum", "abc",
                            "collections.abc"})
#: project packages the firmware may import (its own and the wire format)
ALLOWED_PACKAGES = ("protocol", "firmware_py")


def import_allowed(module: str) -> bool:
    """Whether `import module` is allowed in the firmware."""
    if module in ALLOWED_STDLIB:
        return True
    return any(module == p or module.startswith(p + ".") for p in ALLOWED_PACKAGES)


def violations(source: str, filename: str = "<firmware>") -> list[str]:
    """One `filename:line: what` per violation of the firmware rules in `source`."""
    try:
        tree = ast.parse(source, filename=filename)
    except SyntaxError as exc:
        return [f"{filename}:{exc.lineno or 0}: does not parse: {exc.msg}"]
    found: list[tuple[int, str]] = []

    def bad(node: ast.AST, what: str) -> None:
        found.append((getattr(node, "lineno", 0), what))

    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, float | complex):
            bad(node, f"float literal {node.value!r} (integers only: use a scaled integer)")
        elif isinstance(node, ast.BinOp | ast.AugAssign) and isinstance(node.op, ast.Div):
            bad(node, f"true division in `{ast.unparse(node)}` (use div_trunc or a shift)")
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
              and node.func.id == "float"):
            bad(node, "call of float() (integers only)")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if not import_allowed(alias.name):
                    bad(node, f"import of {alias.name} (firmware: protocol and "
                              f"{', '.join(sorted(ALLOWED_STDLIB))} only)")
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            module = node.module or ""
            if not import_allowed(module):
                bad(node, f"import from {module} (firmware: protocol and "
                          f"{', '.join(sorted(ALLOWED_STDLIB))} only)")
    return [f"{filename}:{line}: {what}" for line, what in sorted(found)]


def check_paths(paths: list[Path]) -> list[str]:
    """Violations in every .py file of `paths` (files or folders)."""
    out: list[str] = []
    for path in paths:
        files = sorted(path.rglob("*.py")) if path.is_dir() else [path]
        for f in files:
            out += violations(f.read_text(encoding="utf-8"), f.as_posix())
    return out


def main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog="check_firmware_rules", description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", type=existing_path, default=[Path("firmware_py")],
                    help="files or folders to check (default: firmware_py)")
    args = ap.parse_args(argv)
    paths: list[Path] = args.paths
    try:
        problems = check_paths(paths)
    except (OSError, UnicodeDecodeError) as exc:
        print(f"check_firmware_rules: {exc}", file=sys.stderr)
        return 2
    for line in problems:
        print(line)
    if not problems:
        print("firmware rules: integers only, imports within protocol and "
              + ", ".join(sorted(ALLOWED_STDLIB)))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
