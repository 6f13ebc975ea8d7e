"""Hypothesis strategies for protocol messages (shared by the protocol tests)."""

from __future__ import annotations

from hypothesis import strategies as st

from protocol.base import Message
from protocol.messages import MESSAGES_BY_ID


def message_of(cls: type[Message]) -> st.SearchStrategy[Message]:
    """Any valid message of `cls`: every value anywhere in its catalogue range."""
    return st.tuples(
        *(st.integers(lo, hi) for lo, hi in zip(cls.VALUE_MIN, cls.VALUE_MAX, strict=True))
    ).map(cls.from_values)


any_message: st.SearchStrategy[Message] = st.one_of(
    [message_of(cls) for cls in MESSAGES_BY_ID.values()]
)
