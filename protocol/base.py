"""The base class of the generated message codecs (`messages.py`).

A message is an immutable tuple of its raw wire values in payload order, arrays flattened, so
decoding is one `struct.unpack_from` and one `tuple.__new__`; named accessors are generated
properties. Raw values are integers in the catalogue's units times its scale (physical = raw *
scale); `physical()` converts.
"""

from __future__ import annotations

import struct
from typing import Any, ClassVar, Self

from protocol.catalogue import Direction


class FieldRangeError(ValueError):
    """A field value is outside its catalogue range (raised at encode, naming the field)."""

    def __init__(self, message: str, field: str, field_index: int, value: int, lo: int, hi: int):
        super().__init__(f"{message}.{field} = {value} is out of range [{lo}, {hi}]")
        self.message_name = message
        self.field = field
        self.field_index = field_index
        self.value = value
        self.lo = lo
        self.hi = hi


class Message(tuple[int, ...]):
    """One message: a tuple of raw integer wire values (see the module docstring)."""

    __slots__ = ()

    MSG_ID: ClassVar[int]
    NAME: ClassVar[str]
    DIRECTION: ClassVar[Direction]
    PAYLOAD_SIZE: ClassVar[int]
    STRUCT: ClassVar[struct.Struct]
    #: header + payload packer: magic, length, seq, id, values...
    FRAME_STRUCT: ClassVar[struct.Struct]
    FIELD_NAMES: ClassVar[tuple[str, ...]]
    FIELD_COUNTS: ClassVar[tuple[int, ...]]
    SCALE: ClassVar[dict[str, float]]
    UNIT: ClassVar[dict[str, str]]
    VALUE_MIN: ClassVar[tuple[int, ...]]
    VALUE_MAX: ClassVar[tuple[int, ...]]
    #: for every flattened value: (field name as printed, index of its field)
    VALUE_LABELS: ClassVar[tuple[tuple[str, int], ...]]
    #: (value index, min, max) of the values whose range is narrower than their wire type's
    #: (the type's own range is enforced by struct.pack at encode)
    NARROW_RANGES: ClassVar[tuple[tuple[int, int, int], ...]]

    @classmethod
    def from_values(cls, values: tuple[int, ...] | list[int]) -> Self:
        """Builds a message from its flattened raw values (no range check; `validate` does it)."""
        if len(values) != len(cls.VALUE_MIN):
            raise ValueError(f"{cls.NAME} takes {len(cls.VALUE_MIN)} values, got {len(values)}")
        return tuple.__new__(cls, values)

    @classmethod
    def decode_payload(cls, payload: bytes | bytearray | memoryview, offset: int = 0) -> Self:
        """Unpacks a payload (no range check: a receiver calls `validate` if it must)."""
        return tuple.__new__(cls, cls.STRUCT.unpack_from(payload, offset))

    def payload(self) -> bytes:
        """The payload bytes (no header, no CRC)."""
        return self.STRUCT.pack(*self)

    def out_of_range(self) -> FieldRangeError | None:
        """The first field outside its catalogue range, as an error object, or None."""
        for i, (v, lo, hi) in enumerate(zip(self, self.VALUE_MIN, self.VALUE_MAX, strict=True)):
            if not (lo <= v <= hi):
                label, field_index = self.VALUE_LABELS[i]
                return FieldRangeError(self.NAME, label, field_index, v, lo, hi)
        return None

    def validate(self) -> Self:
        """Raises FieldRangeError naming the first field outside its range; returns self."""
        err = self.out_of_range()
        if err is not None:
            raise err
        return self

    def to_dict(self) -> dict[str, Any]:
        """Field name to raw value (int) or list of raw values."""
        out: dict[str, Any] = {}
        i = 0
        for name, count in zip(self.FIELD_NAMES, self.FIELD_COUNTS, strict=True):
            out[name] = self[i] if count == 1 else list(self[i:i + count])
            i += count
        return out

    def physical(self) -> dict[str, Any]:
        """Field name to physical value (raw * scale) or list of them, in the catalogue's units."""
        out: dict[str, Any] = {}
        for name, value in self.to_dict().items():
            scale = self.SCALE[name]
            out[name] = [v * scale for v in value] if isinstance(value, list) else value * scale
        return out

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v}" for k, v in self.to_dict().items())
        return f"{type(self).__name__}({body})"

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and tuple.__eq__(self, other)

    def __ne__(self, other: object) -> bool:
        return not self.__eq__(other)

    def __hash__(self) -> int:
        return hash((self.MSG_ID, tuple(self)))

    def __reduce__(self) -> tuple[Any, ...]:  # pickling: rebuild from the flattened values
        return (type(self).from_values, (tuple(self),))
