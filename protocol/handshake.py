"""The handshake's own frame and the versioning rule both ends apply (PROTOCOL.md, section 6).

The rule (requirements BRD-VER-1, HST-VER-1): another major is refused (VERSION_MISMATCH); the
same major and the same minor with another schema hash is refused (SCHEMA_MISMATCH: two
catalogues claim one version); the same major with another minor is accepted without comparing
the hashes (a minor only adds, so each end understands what the other sends of its own minor,
and the newer end speaks only what the older one has).
"""

from __future__ import annotations

from protocol import messages as m


def own_hello() -> m.Hello:
    """HELLO with this catalogue's version and schema hash (what both ends compare)."""
    return m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                   protocol_minor=m.PROTOCOL_VERSION_MINOR, schema_hash=m.SCHEMA_HASH)


def version_error(major: int, minor: int, schema_hash: int) -> int:
    """The NACK error the peer's (major, minor, schema hash) earns here: Error.NONE (0) when
    the two ends may talk, else VERSION_MISMATCH or SCHEMA_MISMATCH. Integers only (the
    firmware calls it)."""
    if major != m.PROTOCOL_VERSION_MAJOR:
        return int(m.Error.VERSION_MISMATCH)
    if minor == m.PROTOCOL_VERSION_MINOR and schema_hash != m.SCHEMA_HASH:
        return int(m.Error.SCHEMA_MISMATCH)
    return int(m.Error.NONE)
