"""``ChunkWriter``: the recorder's MCAP writer, with the message records built in bulk.

The ``mcap`` library's ``Writer`` builds every message record field by field (a ``Message`` object, nine
small writes into a ``BytesIO``, a ``MessageIndex`` entry), about two thirds of a recorder's writer thread
at 64 agents.  This writer lays out the same file — the same records, in the same order, with the same
bytes — for the subset of the ``Writer`` interface the recorder uses (start, metadata, channels without
schemas, messages, flush, finish), chunked and compressed as the ``Writer`` does it: a message record is
one ``struct`` pack of its 31-byte head plus its payload appended to the open chunk, and the message
indexes are written per chunk.  Every other record (header, metadata, channel, chunk, indexes,
statistics, summary offsets, footer) is the library's own record class, written with its
``RecordBuilder``.  ``tests/supcov/test_mcap_chunks.py`` writes the same calls through both and compares
the files byte for byte.

Crash behaviour is the ``Writer``'s: the open chunk lives in memory and reaches the stream when it
fills (``chunk_size``), on :meth:`flush` and on :meth:`finish`; metadata records go to the stream at once.
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, MessageIndex, Metadata, MetadataIndex,
                          Statistics, SummaryOffset)

from supcov.mcap_io.records import _MAGIC

# A message record's head: opcode, record length, then channel id (u16), sequence (u32), log time and
# publish time (u64 ns); the payload follows.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE_HEAD.size - 9   # body bytes before the payload
_FOOTER_HEAD = struct.Struct("<BQQQ")


def _compressor(compression: str):
    if compression == "zstd":
        import zstandard
        return "zstd", zstandard.compress
    if compression == "lz4":
        import lz4.frame
        return "lz4", lz4.frame.compress
    if compression == "none":
        return "", None
    raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")


class ChunkWriter:
    """An MCAP writer for msgpack channels without schemas; the file the ``mcap`` ``Writer`` writes for the
    same calls with ``enable_data_crcs=True`` and its other defaults (every index, statistics, summary
    offsets, repeated channels).

    :param stream: a binary file open for writing; never closed here.
    :param chunk_size: a chunk is closed once its uncompressed size exceeds this (bytes).
    :param compression: ``"zstd"``, ``"lz4"`` or ``"none"``.
    """

    def __init__(self, stream: BinaryIO, chunk_size: int = 1024 * 1024, compression: str = "zstd") -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression, self._compress = _compressor(compression)
        self._crc = 0                       # CRC-32 of the data section written so far
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._chunk_count = 0
        self._metadata_count = 0
        self._message_count = 0             # in closed chunks
        self._start = 0                     # message log times of the closed chunks, ns
        self._end = 0
        self._per_channel: dict[int, int] = {}   # channel id → messages, in the order of each's first message
        # The open chunk: its records as byte pieces, their total length, and its messages' index entries per
        # channel (log time, offset in the chunk), in the order of each channel's first message in it.
        self._pieces: list[bytes] = []
        self._size = 0
        self._index: dict[int, list[int]] = {}   # channel id → [log, offset, log, offset, ...]

    # -- records written to the stream at once ------------------------------------------------------

    def _write(self, data: bytes) -> None:
        self._crc = zlib.crc32(data, self._crc)
        self._stream.write(data)

    def _write_record(self, record) -> int:
        """Write one record of the library's to the stream; its length in bytes."""
        b = RecordBuilder()
        record.write(b)
        data = b.end()
        self._write(data)
        return len(data)

    def start(self, profile: str = "", library: str = "") -> None:
        self._write(_MAGIC)
        self._write_record(Header(profile, library))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._stream.tell()
        self._metadata_count += 1
        length = self._write_record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    # -- the open chunk -------------------------------------------------------------------------------

    def register_channel(self, topic: str, message_encoding: str) -> int:
        """A new channel (no schema); its record goes into the open chunk.  Returns its id (1, 2, ...)."""
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding, schema_id=0,
                          metadata={})
        self._channels.append(channel)
        b = RecordBuilder()
        channel.write(b)
        data = b.end()
        self._pieces.append(data)
        self._size += len(data)
        if self._size > self._chunk_size:
            self._finish_chunk()
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        """One message record into the open chunk (closed and written out once it exceeds chunk_size).

        Only the record and its index entry here: the chunk's and the file's time ranges and counts are
        taken from the index entries when the chunk is closed."""
        entries = self._index.get(channel_id)
        if entries is None:
            entries = self._index[channel_id] = []
        entries.append(log_time)
        entries.append(self._size)
        pieces = self._pieces
        pieces.append(_MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time,
                                         publish_time))
        pieces.append(data)
        self._size += _MESSAGE_HEAD.size + len(data)
        if self._size > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        """Compress the open chunk (if it holds a message) and write it with its message indexes."""
        index = self._index
        if not index:
            return
        # Time ranges and counts of the chunk and of the file (a channel's count in the order of its first
        # message in the file, as the library's statistics have it).
        logs = [flat[0::2] for flat in index.values()]
        start, end = min(map(min, logs)), max(map(max, logs))
        self._start = start if self._message_count == 0 else min(self._start, start)
        self._end = max(self._end, end)
        counts = self._per_channel
        for cid, flat in index.items():
            counts[cid] = counts.get(cid, 0) + len(flat) // 2
            self._message_count += len(flat) // 2
        self._chunk_count += 1
        raw = b"".join(self._pieces)
        body = raw if self._compress is None else self._compress(raw)
        chunk = Chunk(compression=self._compression, data=body, message_start_time=start, message_end_time=end,
                      uncompressed_crc=zlib.crc32(raw), uncompressed_size=len(raw))
        offset = self._stream.tell()
        length = self._write_record(chunk)
        index_start = self._stream.tell()
        offsets, b = {}, RecordBuilder()
        for cid, flat in index.items():
            offsets[cid] = index_start + b.count
            MessageIndex(channel_id=cid, records=list(zip(flat[0::2], flat[1::2]))).write(b)
        indexes = b.end()
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=offset, chunk_length=length,
            message_index_offsets=offsets, message_index_length=len(indexes), compression=self._compression,
            compressed_size=len(body), uncompressed_size=len(raw)))
        self._write(indexes)
        self._pieces, self._size, self._index = [], 0, {}

    def flush(self) -> None:
        """Close the open chunk (if it holds a message) and flush the stream (no fsync)."""
        self._finish_chunk()
        self._stream.flush()

    # -- the summary ----------------------------------------------------------------------------------

    def finish(self) -> None:
        """The last chunk, the data end, the summary (channels, statistics, chunk and metadata indexes, their
        offsets) and the footer; the stream stays open."""
        self._finish_chunk()
        self._write_record(DataEnd(self._crc))
        summary_start = self._stream.tell()
        b = RecordBuilder()
        offsets = []

        def group(opcode, records) -> None:
            first = b.count
            for r in records:
                r.write(b)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + first,
                                         group_length=b.count - first))

        group(Opcode.SCHEMA, ())
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._message_count, schema_count=0, channel_count=len(self._channels), attachment_count=0,
            metadata_count=self._metadata_count, chunk_count=self._chunk_count, message_start_time=self._start,
            message_end_time=self._end, channel_message_counts=dict(self._per_channel))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, ())
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + b.count
        for o in offsets:
            o.write(b)
        summary = b.end()
        crc = zlib.crc32(_FOOTER_HEAD.pack(Opcode.FOOTER, 8 + 8 + 4, summary_start if summary else 0, offset_start),
                         zlib.crc32(summary))
        self._stream.write(summary)
        footer = RecordBuilder()
        Footer(summary_start=summary_start if summary else 0, summary_offset_start=offset_start,
               summary_crc=crc).write(footer)
        self._write(footer.end())
        self._stream.write(_MAGIC)
