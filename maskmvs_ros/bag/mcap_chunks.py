"""Chunk-by-chunk mcap reading that loses only the bad part of a file.

:class:`ChunkedMcap` reads the messages of an mcap file in log-time order
one chunk at a time, so that

* a chunk that cannot be decoded (CRC mismatch, bad compression, garbled
  records) is recorded as a :class:`LostChunk` and skipped, and the chunks
  before and after it are still read;
* a file without a summary (a recording that was cut off, or a replay output
  that was killed) is read linearly up to its last complete record; where
  the container cannot be read any further, :class:`~maskmvs_ros.bag.source.ReadStopped` is raised
  after every message before that point has been yielded.

With a summary (chunk indexes), chunks are visited by start time and merged
by log time, ties broken by file position, as ``mcap``'s own reader does.
Without one, chunks come in file order and each chunk's messages by log time.
"""

from __future__ import annotations

import heapq
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from maskmvs_ros.bag.source import ReadStopped
from maskmvs_ros.errors import BagError

__all__ = ["ChunkedMcap", "LostChunk", "RECORD_SIZE_LIMIT"]

RECORD_SIZE_LIMIT = 1 << 31
"""Largest mcap record read (bytes); a longer length field is taken as corruption."""

_ERRORS = (McapError, EOFError, OSError, struct.error, ValueError, KeyError, IndexError, zlib.error, MemoryError)


@dataclass(frozen=True)
class LostChunk:
    """A chunk that could not be decoded: its file offset, log-time span (ns), topics and why."""

    offset: int
    start_ns: int
    end_ns: int
    topics: tuple[str, ...]
    reason: str


@dataclass
class _Index:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    chunks: list[ChunkIndex] | None = None  # from the summary; None: read linearly


class ChunkedMcap:
    """An open mcap file; see the module docstring.

    Attributes:
        schemas, channels: by id, from the summary or a linear scan.
        counts: messages per channel id (summary statistics or the scan).
        lost: chunks skipped so far (the scan's, then the read's).
        stop: where a linear scan found the end of the readable data
            (``(offset, reason)``), or None.
    """

    def __init__(self, stream: IO[bytes], name: str) -> None:
        self._stream = stream
        self.name = name
        self.lost: list[LostChunk] = []
        self.stop: tuple[int, str] | None = None
        index = self._from_summary()
        if index is None:
            index = self._scan()
        self.schemas, self.channels, self.counts, self._chunks = (
            index.schemas,
            index.channels,
            index.counts,
            index.chunks,
        )

    # -- opening --------------------------------------------------------------------

    def _from_summary(self) -> _Index | None:
        try:
            summary = SeekingReader(self._stream, record_size_limit=RECORD_SIZE_LIMIT).get_summary()
        except _ERRORS:
            return None  # no footer (cut off) or a damaged summary: scan the data section
        if summary is None or not summary.chunk_indexes:
            return None
        stats = summary.statistics
        counts = dict(stats.channel_message_counts) if stats is not None else {}
        return _Index(dict(summary.schemas), dict(summary.channels), counts, list(summary.chunk_indexes))

    def _records(self) -> Iterator[tuple[int, object]]:
        """(offset, record) of the data section, chunks whole; sets ``self.stop`` where it ends early."""
        self._stream.seek(0)
        reader = StreamReader(self._stream, emit_chunks=True, record_size_limit=RECORD_SIZE_LIMIT)
        offset = 0
        try:
            for record in reader.records:
                yield offset, record
                offset = self._stream.tell()
                if isinstance(record, (DataEnd, Footer)):
                    return
        except _ERRORS as err:
            self.stop = (offset, f"{type(err).__name__}: {err}")

    def _open_chunk(self, offset: int, chunk: Chunk) -> list | None:
        """The records of a chunk, or None (recorded in ``lost``) when its CRC or compression fails."""
        try:
            return breakup_chunk(chunk, validate_crc=True)
        except _ERRORS as err:
            self.lost.append(
                LostChunk(offset, chunk.message_start_time, chunk.message_end_time, (), f"{type(err).__name__}: {err}")
            )
            return None

    def _scan(self) -> _Index:
        index = _Index()
        for offset, record in self._records():
            records: list[Any] | None = [record]
            if isinstance(record, Chunk):
                records = self._open_chunk(offset, record)
                if records is None:
                    continue
            for r in records or ():
                if isinstance(r, Schema):
                    index.schemas[r.id] = r
                elif isinstance(r, Channel):
                    index.channels[r.id] = r
                elif isinstance(r, Message):
                    index.counts[r.channel_id] = index.counts.get(r.channel_id, 0) + 1
        if not index.channels and self.stop is not None:
            raise BagError(f"mcap file {self.name!r} is corrupt or truncated: {self.stop[1]} at byte {self.stop[0]}")
        return index

    # -- reading --------------------------------------------------------------------

    def _chunk_records(self, chunk_index: ChunkIndex) -> list[Any] | str:
        """The records of one indexed chunk, or why it cannot be read."""
        try:
            self._stream.seek(chunk_index.chunk_start_offset + 1 + 8)
            chunk = Chunk.read(ReadDataStream(self._stream))
            return breakup_chunk(chunk, validate_crc=True)
        except _ERRORS as err:
            return f"{type(err).__name__}: {err}"

    def _lose(self, offset: int, start: int, end: int, channel_ids: object, reason: str) -> None:
        topics = sorted({self.channels[c].topic for c in channel_ids if c in self.channels})  # type: ignore[attr-defined]
        self.lost.append(LostChunk(offset, start, end, tuple(topics), reason))

    def messages(self, channel_ids: set[int]) -> Iterator[tuple[Channel, Message]]:
        """Messages of ``channel_ids`` in log-time order; bad chunks go to ``lost``.

        Raises:
            ReadStopped: after the last readable message of a file cut off
                (or broken) in its data section.
        """
        if self._chunks is not None:
            yield from self._indexed(channel_ids)
            return
        self.lost.clear()  # the read finds the scan's losses again
        last: int | None = None
        for offset, record in self._records():
            if isinstance(record, Chunk):
                inner = self._open_chunk(offset, record)
                if inner is None:
                    continue
                batch = sorted(
                    (r for r in inner if isinstance(r, Message) and r.channel_id in channel_ids),
                    key=lambda m: m.log_time,
                )
            else:
                batch = [record] if isinstance(record, Message) and record.channel_id in channel_ids else []
            for message in batch:
                channel = self.channels.get(message.channel_id)
                if channel is not None:
                    last = message.log_time
                    yield channel, message
        if self.stop is not None:
            offset, reason = self.stop
            raise ReadStopped(
                f"mcap file {self.name!r} is corrupt or truncated: {reason} at byte {offset}; "
                f"everything before it was read",
                last,
            )

    def _indexed(self, channel_ids: set[int]) -> Iterator[tuple[Channel, Message]]:
        chunks = sorted(
            (c for c in self._chunks or () if channel_ids & set(c.message_index_offsets)),
            key=lambda c: (c.message_start_time, c.chunk_start_offset),
        )
        queue: list[tuple[int, int, int, Message]] = []
        i = 0
        while i < len(chunks) or queue:
            while i < len(chunks) and (not queue or chunks[i].message_start_time <= queue[0][0]):
                c = chunks[i]
                i += 1
                records = self._chunk_records(c)
                if isinstance(records, str):
                    self._lose(
                        c.chunk_start_offset, c.message_start_time, c.message_end_time, c.message_index_offsets, records
                    )
                    continue
                for k, r in enumerate(records):
                    if isinstance(r, Message) and r.channel_id in channel_ids:
                        heapq.heappush(queue, (r.log_time, c.chunk_start_offset, k, r))
            if queue:
                message = heapq.heappop(queue)[3]
                channel = self.channels.get(message.channel_id)
                if channel is not None:
                    yield channel, message
