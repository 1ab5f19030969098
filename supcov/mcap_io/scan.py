"""The linear scan: complete records of a file found by hopping over record lengths.

The path for an unfinished file (recorder killed before ``finish()``: no summary,
no footer, maybe half a chunk at the end), shared by the reader, ``info`` and
``recover``.  A chunk that fails its CRC or decompression is skipped and counted,
never fatal.
"""

from __future__ import annotations

import heapq
import io
import logging
import math
import struct
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from supcov.mcap_io.records import _FRAME, _MAGIC, Record

log = logging.getLogger("supcov.mcap_io")

@dataclass(slots=True)
class _Frame:
    offset: int        # file offset of the record's opcode byte
    opcode: int
    length: int        # body length, bytes
    start_ns: int = 0  # for chunks: message_start_time; for bare messages: log_time


@dataclass
class _Layout:
    """Where the complete records of a file are, found by hopping over record lengths."""

    size: int
    finished: bool               # footer + closing magic at the very end
    frames: list[_Frame]         # records of interest, in file order, data section only
    valid_end: int               # offset after the last complete record
    truncated_bytes: int         # bytes after valid_end that do not form a complete record


_INTERESTING = {Opcode.HEADER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK,
                Opcode.METADATA, Opcode.ATTACHMENT}



def _scan_layout(fh: BinaryIO, size: int) -> _Layout:
    """Hop over record headers (reads 9 bytes per record, more only for chunk/message times).

    Stops at the first record that does not fit in the file: the torn tail of a killed writer.
    The library's StreamReader is not used for this on purpose: on a torn record it reads short
    and stops with ``EndOfFile`` or a bare ``struct.error`` (measured on cut files), which cannot
    be told apart from a corrupt file; knowing the complete-record boundary up front can.
    """
    frames: list[_Frame] = []
    pos = len(_MAGIC)
    finished = False
    in_data = True
    while pos + _FRAME.size <= size:
        fh.seek(pos)
        opcode, length = _FRAME.unpack(fh.read(_FRAME.size))
        end = pos + _FRAME.size + length
        # Opcode 0 is reserved: a zero-filled tail (crash with preallocated pages) is garbage.
        if opcode == 0 or end > size:
            break
        if opcode == Opcode.FOOTER:
            finished = end + len(_MAGIC) == size and fh.read(length + len(_MAGIC))[-len(_MAGIC):] == _MAGIC
            pos = size if finished else end
            break
        if opcode == Opcode.DATA_END:
            in_data = False  # what follows is the summary: repeats of data-section records
        elif in_data and opcode in _INTERESTING:
            start_ns = 0
            if opcode == Opcode.CHUNK and length >= 8:
                (start_ns,) = struct.unpack("<Q", fh.read(8))
            elif opcode == Opcode.MESSAGE and length >= 22:
                (start_ns,) = struct.unpack("<Q", fh.read(14)[6:14])  # channel u16, sequence u32, log_time
            frames.append(_Frame(pos, opcode, length, start_ns))
        pos = end
    return _Layout(size=size, finished=finished, frames=frames, valid_end=pos, truncated_bytes=size - pos)


@dataclass
class _ScanCounters:
    chunks: int = 0
    corrupt_chunks: int = 0
    corrupt_records: int = 0
    orphan_messages: int = 0          # message whose channel record was lost (in a corrupt chunk)
    compression: Counter = field(default_factory=Counter)


def _iter_scan(fh: BinaryIO, layout: _Layout, counters: _ScanCounters) -> Iterator[tuple[int, Any]]:
    """Parse the complete records of ``layout`` in file order with the library's record parsers.

    Yields ``(frame index, record)`` for Header, Schema, Channel, Metadata, Attachment and
    ``(frame index, list[Message])`` for each chunk or bare message.  A chunk that fails to
    decompress or whose CRC does not match is skipped and counted, not fatal.
    """
    for i, fr in enumerate(layout.frames):
        fh.seek(fr.offset + _FRAME.size)
        body = fh.read(fr.length)
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if fr.opcode == Opcode.CHUNK:
                chunk = Chunk.read(stream)
                counters.chunks += 1
                counters.compression[chunk.compression or "none"] += 1
                try:
                    records = breakup_chunk(chunk, validate_crc=True)
                except Exception as e:  # noqa: BLE001 - CRC, decompression, torn record inside
                    counters.corrupt_chunks += 1
                    log.warning("MCAP chunk at offset %d skipped: %s", fr.offset, e)
                    continue
                msgs = []
                for r in records:
                    if isinstance(r, Message):
                        msgs.append(r)
                    else:
                        yield i, r
                yield i, msgs
            elif fr.opcode == Opcode.MESSAGE:
                yield i, [Message.read(stream, fr.length)]
            elif fr.opcode == Opcode.CHANNEL:
                yield i, Channel.read(stream)
            elif fr.opcode == Opcode.SCHEMA:
                yield i, Schema.read(stream)
            elif fr.opcode == Opcode.METADATA:
                yield i, Metadata.read(stream)
            elif fr.opcode == Opcode.ATTACHMENT:
                yield i, Attachment.read(stream)
            elif fr.opcode == Opcode.HEADER:
                yield i, Header.read(stream)
        except (McapError, struct.error, UnicodeDecodeError, ValueError) as e:
            counters.corrupt_records += 1
            log.warning("MCAP record (opcode %d) at offset %d skipped: %s", fr.opcode, fr.offset, e)


def _scan_records(fh: BinaryIO, layout: _Layout, keys: set[str] | None,
                  counters: _ScanCounters) -> Iterator[Record]:
    """Records of a scanned file in log-time order, without loading the whole file.

    Chunks are read in file order; a message is released once no unread chunk can hold an
    earlier one (their start times are known from the layout).  Ties keep file order, the
    same total order as the seeking reader's (log time, chunk offset, position in chunk).
    """
    timed = [i for i, f in enumerate(layout.frames) if f.opcode in (Opcode.CHUNK, Opcode.MESSAGE)]
    # bound[i] = earliest start time of any chunk / bare message at frame index > i.
    bound: dict[int, float] = {}
    running = math.inf
    for i in reversed(timed):
        bound[i] = running
        running = min(running, layout.frames[i].start_ns)
    channels: dict[int, Channel] = {}
    heap: list[tuple[int, int, int, str, Message]] = []
    for i, rec in _iter_scan(fh, layout, counters):
        if isinstance(rec, Channel):
            channels.setdefault(rec.id, rec)
        elif isinstance(rec, list):
            for j, m in enumerate(rec):
                ch = channels.get(m.channel_id)
                if ch is None:
                    counters.orphan_messages += 1
                    continue
                if keys is None or ch.topic in keys:
                    heapq.heappush(heap, (m.log_time, i, j, ch.topic, m))
            b = bound[i]
            while heap and heap[0][0] <= b:
                yield _to_record(heapq.heappop(heap))
    while heap:
        yield _to_record(heapq.heappop(heap))
    if counters.orphan_messages:
        log.warning("MCAP scan: %d messages without a channel record skipped", counters.orphan_messages)


def _to_record(item: tuple[int, int, int, str, Message]) -> Record:
    m = item[4]
    return Record(item[3], m.data, m.log_time, m.publish_time, m.sequence)



def _metadata_layout(fh: BinaryIO, size: int) -> _Layout:
    layout = _scan_layout(fh, size)
    layout.frames = [f for f in layout.frames if f.opcode == Opcode.METADATA]
    return layout
