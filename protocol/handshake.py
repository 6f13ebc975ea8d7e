"""The handshake's own frame: the HELLO that this build of the catalogue sends."""

from __future__ import annotations

from protocol import messages as m


def own_hello() -> m.Hello:
    """HELLO with this catalogue's version and schema hash (what both ends compare)."""
    return m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                   protocol_minor=m.PROTOCOL_VERSION_MINOR, schema_hash=m.SCHEMA_HASH)
