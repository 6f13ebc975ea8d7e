"""The recorder's per-frame messages into an `mcap.writer.Writer` without its per-message
Python overhead, byte for byte what `Writer.add_message` writes.

`Writer.add_message` builds a `Message` record object, writes it field by field through a
`RecordBuilder` (a placeholder length, then a seek back to patch it) and updates the chunk's
index and the file's statistics: about 8 us a message, 7 messages per telemetry frame. `add`
here packs the record's header in one `struct` call into the same chunk buffer and updates the
same index entries and statistics in the same order (a chunk is closed after the message that
takes it past `chunk_size`, as the writer does). It reaches into the writer's private state
(mcap 1.x: `_Writer__chunk_builder`, `_Writer__statistics`); when that is not there (another
mcap version, no chunking) it falls back to `add_message`. tests/aecom/test_recording.py
checks that both give the same file.
"""

from __future__ import annotations

import struct
from typing import Any

from mcap.records import MessageIndex
from mcap.writer import Writer

#: opcode, record length, channel id, sequence, log time, publish time (mcap's Message record)
_MESSAGE = struct.Struct("<BQHIQQ")
_OPCODE_MESSAGE = 0x05
_FIXED = 2 + 4 + 8 + 8  # the Message record's fields before its data


class FastMessages:
    """`add(channel_id, t_ns, data, sequence)` = `writer.add_message(channel_id, t_ns, data,
    t_ns, sequence)`, cheaper (see the module's docstring)."""

    def __init__(self, writer: Writer, chunk_size: int) -> None:
        self._w = writer
        self._chunk_size = chunk_size
        cb = getattr(writer, "_Writer__chunk_builder", None)
        stats = getattr(writer, "_Writer__statistics", None)
        finalize = getattr(writer, "_Writer__maybe_finalize_chunk", None)
        ok = (cb is not None and stats is not None and finalize is not None
              and hasattr(cb, "record_writer") and hasattr(cb.record_writer, "_buffer")
              and hasattr(cb, "message_indices") and hasattr(stats, "channel_message_counts"))
        self.fast = bool(ok)
        self._cb: Any = cb
        self._stats: Any = stats
        self._finalize: Any = finalize

    def add(self, channel_id: int, t_ns: int, data: bytes, sequence: int) -> None:
        if not self.fast:
            self._w.add_message(channel_id=channel_id, log_time=t_ns, data=data,
                                publish_time=t_ns, sequence=sequence)
            return
        st = self._stats
        # Writer.add_message: the file's statistics
        if st.message_count == 0 or t_ns < st.message_start_time:
            st.message_start_time = t_ns
        if t_ns > st.message_end_time:
            st.message_end_time = t_ns
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        # ChunkBuilder.add_message: the chunk's times, its message index, the record
        cb = self._cb
        if cb.num_messages == 0 or t_ns < cb.message_start_time:
            cb.message_start_time = t_ns
        if t_ns > cb.message_end_time:
            cb.message_end_time = t_ns
        buf = cb.record_writer._buffer
        offset = buf.tell()
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = MessageIndex(channel_id=channel_id,
                                                                  records=[])
        index.records.append((t_ns, offset))
        cb.num_messages += 1
        buf.write(_MESSAGE.pack(_OPCODE_MESSAGE, _FIXED + len(data), channel_id, sequence,
                                t_ns, t_ns))
        buf.write(data)
        if offset + 9 + _FIXED + len(data) > self._chunk_size:
            self._finalize()
