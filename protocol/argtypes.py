"""Validating argparse types shared by every command line of the stack (stdlib only).

Every value-taking flag of `aecom-daemon`, `aecom-board`, `aecom` and `aecom-conformance` has
`type=` one of these (or `choices=`): a bad value is then argparse's one-line error and exit 2,
never a traceback. Each factory marks the function it returns with `VALIDATOR_ATTR` (a short
description of what it accepts); `action_validator` reads the mark, and
`tests/cli/test_coverage.py` fails on any flag of any parser that has none. To add a flag:

    ap.add_argument("--gain", type=argtypes.finite_float(0, 10, unit="1/s"))

and a bad-input row for it in `tests/cli/cases.py`. A validator of your own: decorate a
`str -> value` function that raises `argparse.ArgumentTypeError` with `@validator("what")`.
A flag validated by another parser (argparse.REMAINDER handed on): `delegated(action, why)`.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, NoReturn, TypeVar

#: attribute set on a validating type function: what it accepts, in words
VALIDATOR_ATTR = "__aecom_validator__"
#: attribute set on an argparse action whose value another parser validates
DELEGATED_ATTR = "aecom_delegated"

#: pyserial URL schemes a host may open (`serial.serial_for_url`)
PORT_SCHEMES: tuple[str, ...] = ("socket", "rfc2217", "loop", "spy", "alt", "hwgrep")

T = TypeVar("T")


def validator(describe: str) -> Callable[[Callable[[str], T]], Callable[[str], T]]:
    """Marks `fn` (str -> value, raising ArgumentTypeError) as a validating type."""

    def mark(fn: Callable[[str], T]) -> Callable[[str], T]:
        setattr(fn, VALIDATOR_ATTR, describe)
        return fn

    return mark


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else f"{v:g}"


def _span(lo: float, hi: float, lo_open: bool, hi_open: bool, unit: str) -> str:
    u = f" {unit}" if unit else ""
    if math.isinf(hi):
        return f"{'>' if lo_open else '>='} {_num(lo)}{u}"
    if lo_open or hi_open:
        return (f"{'(' if lo_open else '['}{_num(lo)}, {_num(hi)}{')' if hi_open else ']'}{u}")
    return f"{_num(lo)}..{_num(hi)}{u}"


def finite_float(lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
                 hi_open: bool = False, unit: str = "") -> Callable[[str], float]:
    """A finite number within [lo, hi] (open ends where asked); nan and inf are refused."""
    span = _span(lo, hi, lo_open, hi_open, unit)

    @validator(f"finite number {span}")
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number ({span})")
        if v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be {span}")
        return v

    return parse


def int_range(lo: int, hi: int, *, unit: str = "") -> Callable[[str], int]:
    """An integer within lo..hi (decimal, or 0x hexadecimal)."""
    span = _span(lo, hi, False, False, unit)

    @validator(f"integer {span}")
    def parse(text: str) -> int:
        try:
            v = int(text, 0)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be {span}")
        return v

    return parse


def one_of(known: Iterable[str], what: str = "name") -> Callable[[str], str]:
    """One of `known` (for positionals and lists where `choices=` reads badly)."""
    names = list(known)

    @validator(f"{what}: one of {', '.join(names)}")
    def parse(text: str) -> str:
        if text not in names:
            raise argparse.ArgumentTypeError(f"unknown {what} {text!r} (known: "
                                             f"{', '.join(names)})")
        return text

    return parse


def comma_list(known: Iterable[str], what: str = "name") -> Callable[[str], str]:
    """A non-empty comma-separated list of names from `known`; returns the text as given."""
    names = list(known)

    @validator(f"comma-separated {what}s from {', '.join(names)}")
    def parse(text: str) -> str:
        items = [n.strip() for n in text.split(",") if n.strip()]
        unknown = [n for n in items if n not in names]
        if unknown or not items:
            raise argparse.ArgumentTypeError(
                f"unknown {what}(s) {', '.join(unknown) or '(none given)'}; "
                f"known: {', '.join(names)}")
        return text

    return parse


def _parent_must_exist(text: str) -> Path:
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    p = Path(text)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: directory {parent} does not exist")
    return p


@validator("a file to write; its directory must exist")
def new_file(text: str) -> Path:
    """A file to be written: its parent directory must exist, and it is not a directory."""
    p = _parent_must_exist(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory, not a file")
    return p


@validator("a file to write, or - for stdout")
def new_file_or_dash(text: str) -> str:
    """`-` (stdout) or a file to be written (see `new_file`)."""
    return text if text == "-" else str(new_file(text))


@validator("an output folder; its parent directory must exist")
def new_dir(text: str) -> Path:
    """A folder to create (or reuse): it, or its parent, must be a directory."""
    p = _parent_must_exist(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a directory")
    return p


@validator("an existing file")
def existing_file(text: str) -> Path:
    """A readable file that exists."""
    p = Path(text)
    if not p.is_file():
        raise argparse.ArgumentTypeError(f"{text}: no such file" if not p.exists()
                                         else f"{text} is not a file")
    return p


@validator("an existing file or folder")
def existing_path(text: str) -> Path:
    """A file or folder that exists."""
    p = Path(text)
    if not p.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file or directory")
    return p


_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")


def _check_port_syntax(text: str) -> str | None:
    """The pyserial scheme of `text`, or None for a device path; raises on nonsense."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty port")
    m = _SCHEME.match(text)
    if m is None:
        if "://" in text:
            raise argparse.ArgumentTypeError(f"{text!r}: not a device path or SCHEME://...")
        return None
    scheme = m.group(1).lower()
    if scheme not in PORT_SCHEMES:
        raise argparse.ArgumentTypeError(f"{text!r}: unknown port scheme {scheme}:// "
                                         f"(known: {', '.join(PORT_SCHEMES)}, or a path)")
    if scheme in ("socket", "rfc2217"):
        tcp_address(text[m.end():].split("?", 1)[0].split("/", 1)[0])
    return scheme


@validator("a serial device path or a pyserial URL (socket://HOST:PORT, rfc2217://...)")
def port_url(text: str) -> str:
    """A port a host can open; device paths are checked when opened (the board may be
    starting)."""
    _check_port_syntax(text)
    return text


@validator("an existing serial device or a pyserial URL")
def existing_port(text: str) -> str:
    """As `port_url`, and a device path must exist now."""
    if _check_port_syntax(text) is None and not os.path.exists(text):
        raise argparse.ArgumentTypeError(f"{text}: no such port")
    return text


@validator("[HOST:]PORT with PORT 0..65535")
def tcp_address(text: str) -> str:
    """`[HOST:]PORT` (PORT 0 = any free port)."""
    host, _, port = text.rpartition(":")
    try:
        n = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: port {port!r} is not a number") from None
    if not 0 <= n <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: port {n} is outside 0..65535")
    if host.startswith("[") != host.endswith("]"):
        raise argparse.ArgumentTypeError(f"{text!r}: unbalanced brackets in the host")
    return text


#: Dask scheduler address schemes `--dask` accepts (distributed's comm protocols)
DASK_SCHEMES: tuple[str, ...] = ("tcp", "tls", "ws", "wss")


@validator("local, local:N (a LocalCluster of N workers) or a Dask scheduler address "
           "[tcp://]HOST:PORT")
def dask_cluster(text: str) -> str:
    """`local` (a LocalCluster, as many workers as --jobs), `local:N` (N = 1..1024 workers)
    or a scheduler's address, `tcp://HOST:PORT` (tls, ws, wss too) or `HOST:PORT`."""
    if text == "local":
        return text
    if text.startswith("local:"):
        n = text[6:]
        if not n.isdigit() or not 1 <= int(n) <= 1024:
            raise argparse.ArgumentTypeError(f"{text!r}: local:N needs N workers in 1..1024")
        return text
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    if scheme not in DASK_SCHEMES:
        raise argparse.ArgumentTypeError(f"{text!r}: unknown scheme {scheme!r} (known: "
                                         f"{', '.join(DASK_SCHEMES)}; or local, local:N)")
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: not local, local:N or a scheduler "
                                         "address HOST:PORT with PORT 1..65535")
    return f"{scheme}://{rest}"


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser with a one-line error: `PROG: error: MESSAGE (PROG --help)`, exit 2
    (subparsers made by `add_subparsers` are of this class too)."""

    def error(self, message: str) -> NoReturn:
        one_line = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {one_line} (see {self.prog} --help)\n")


def delegated(action: argparse.Action, why: str) -> argparse.Action:
    """Marks `action` as validated elsewhere (e.g. REMAINDER handed to another parser)."""
    setattr(action, DELEGATED_ATTR, why)
    return action


#: actions that take no value from the user (nothing to validate)
_NO_VALUE = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._HelpAction,
             argparse._VersionAction, argparse._StoreConstAction, argparse._CountAction,
             argparse._SubParsersAction)


def action_validator(action: argparse.Action) -> str | None:
    """What validates `action`'s value, in words, or None if nothing does."""
    if isinstance(action, _NO_VALUE) or action.nargs == 0:
        return "takes no value"
    if getattr(action, DELEGATED_ATTR, None):
        return f"delegated: {getattr(action, DELEGATED_ATTR)}"
    if action.choices is not None:
        return f"choices {list(action.choices)}"
    described = getattr(action.type, VALIDATOR_ATTR, None)
    return str(described) if described else None


def takes_value(action: argparse.Action) -> bool:
    """Whether a user can give `action` a (possibly bad) value."""
    return not (isinstance(action, _NO_VALUE) or action.nargs == 0)


def walk_actions(parser: argparse.ArgumentParser) -> Iterator[tuple[str, argparse.Action]]:
    """(prog, action) of every action of `parser` and of its subparsers, recursively."""
    for action in parser._actions:
        yield parser.prog, action
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                yield from walk_actions(sub)


def action_name(action: argparse.Action) -> str:
    """The flag's longest option string, or the positional's dest."""
    if action.option_strings:
        return max(action.option_strings, key=len)
    return str(action.dest)


def unvalidated(parser: argparse.ArgumentParser) -> list[str]:
    """`prog flag` of every action of `parser` (subparsers included) without a validator."""
    return [f"{prog} {action_name(a)}" for prog, a in walk_actions(parser)
            if action_validator(a) is None]


def describe(parser: argparse.ArgumentParser) -> dict[str, Any]:
    """`prog flag` -> what validates it, for every action (docs and reports)."""
    return {f"{prog} {action_name(a)}": action_validator(a) for prog, a in walk_actions(parser)}


#: pymavlink's network connection-string schemes (`mavutil.mavlink_connection`)
MAVLINK_NET_SCHEMES = ("udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin")


def check_mavlink_url(text: str, hostless: tuple[str, ...] = ("udp", "tcpin")) -> str | None:
    """Why `text` is not a pymavlink connection string, or None; `hostless`: the schemes that
    may leave the host empty (they listen: the daemon's `--fc` also takes `udpin::PORT`, the
    board's `--fc-url` does not). One checker for the daemon's `--fc` and the emulated
    board's `--fc-url`."""
    scheme, sep, rest = text.partition(":")
    if sep and scheme in MAVLINK_NET_SCHEMES:
        host, sep2, port = rest.rpartition(":")
        if not sep2 or not port.isdigit() or not 0 < int(port) < 65536:
            return f"{text!r}: {scheme}: needs HOST:PORT with a port 1..65535"
        if scheme not in hostless and not host:
            return f"{text!r}: {scheme}: needs a host"
        return None
    if text.startswith("/"):
        baud = text.partition(",")[2]
        if baud and not (baud.isdigit() and int(baud) > 0):
            return f"{text!r}: the baud after ',' must be a positive integer"
        return None
    schemes = ", ".join(s + ":HOST:PORT" for s in MAVLINK_NET_SCHEMES)
    return f"{text!r} is not a MAVLink URL: one of {schemes} or a serial device /dev/...[,BAUD]"
