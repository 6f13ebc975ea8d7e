"""The release's version, one place for every command line's `--version` (stdlib only).

    ap.add_argument("--version", action="version", version=version_line("aecom-board"))

The package version is the installed distribution's (`pyproject.toml [project] version`, read
through importlib.metadata); a source tree that is not installed says `unknown`. The line also
names the wire protocol and the catalogue's schema hash, the two numbers a board is checked
against at the handshake, so a bug report that quotes it says both.
"""

from __future__ import annotations

from importlib import metadata

from protocol.messages import PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR, SCHEMA_HASH

DISTRIBUTION = "aecom-stack"


def package_version() -> str:
    """The installed aecom-stack version (PEP 440), or "unknown"."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown"


def version_line(prog: str) -> str:
    """`PROG VERSION (aecom-stack, protocol MAJOR.MINOR, schema 0xHASH)`."""
    return (f"{prog} {package_version()} ({DISTRIBUTION}, protocol {PROTOCOL_VERSION_MAJOR}."
            f"{PROTOCOL_VERSION_MINOR}, schema 0x{SCHEMA_HASH:08X})")
