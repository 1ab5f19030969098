"""Reading: finished files through the summary, unfinished ones by the linear scan.

:func:`read_records` yields messages in log-time order, :func:`read_metadata` the
metadata records, :class:`FileOrderReader` wanted messages in file order, fast.
"""

from __future__ import annotations

import io
import os
import struct
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Chunk, Metadata

from supcov.mcap_io.metadata import merge_metadata as _merge_metadata
from supcov.mcap_io.records import Record, _decompress, _open_checked, _tail_is_footer, is_finished
from supcov.mcap_io.scan import _iter_scan, _metadata_layout, _scan_layout, _scan_records, _ScanCounters
from supcov.mcap_io.segments import check_same_run, merge_by_log_time, merge_segment_metadata, recording_segments

def read_records(path: str | os.PathLike[str], keys: Iterable[str] | None = None) -> Iterator[Record]:
    """Iterate the messages of a recording in log-time order (ties in file order, then segment order).

    A finished file is read through its summary (chunk CRCs checked; a corrupt chunk
    raises).  An unfinished one is recovered by a linear scan over complete records:
    every complete, intact chunk is returned, a torn tail is ignored.

    A recording in several segments (:mod:`supcov.mcap_io.segments`: ``path`` is the
    first segment or a run folder) is read as one: the segments' streams merged by log time.

    :param keys: if given, only these channel topics.
    :raises FileNotFoundError: no such file (raised at the call, not at first iteration).
    :raises McapFormatError: not an MCAP file, or segments of different runs (likewise).
    """
    segments = recording_segments(path)
    for seg in segments:
        _open_checked(seg)[0].close()  # fail now with a clear error, not at the first next()
    wanted = None if keys is None else set(keys)
    if len(segments) == 1:
        return _iter_records(segments[0], wanted, force_scan=False)
    check_same_run(segments, [_file_metadata(seg) for seg in segments])
    return merge_by_log_time((_iter_records(seg, wanted, force_scan=False) for seg in segments),
                             key=lambda r: r.log_time_ns)


def _iter_records(path: str | os.PathLike[str], keys: set[str] | None, force_scan: bool) -> Iterator[Record]:
    fh, size = _open_checked(path)
    with fh:
        if not force_scan and _tail_is_footer(fh, size):
            fh.seek(0)
            reader = SeekingReader(fh, validate_crcs=True)
            for _schema, channel, m in reader.iter_messages(topics=keys, log_time_order=True):
                yield Record(channel.topic, m.data, m.log_time, m.publish_time, m.sequence)
        else:
            yield from _scan_records(fh, _scan_layout(fh, size), keys, _ScanCounters())


def _read_records_by_scan(path: str | os.PathLike[str]) -> Iterator[Record]:
    """The recovery path of :func:`read_records`, forced (for tests and debugging)."""
    return _iter_records(path, None, force_scan=True)



def read_metadata(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """Metadata records ``{name: {key: value}}``, from the summary index or by linear scan.

    Of a recording in several segments: merged by
    :func:`supcov.mcap_io.segments.merge_segment_metadata` (recorder counters summed, a
    ``segments`` record added), after checking that every segment is of the same run.
    """
    segments = recording_segments(path)
    if len(segments) == 1:
        return _file_metadata(segments[0])
    metas = [_file_metadata(seg) for seg in segments]
    check_same_run(segments, metas)
    return merge_segment_metadata(segments, metas)


def _file_metadata(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {}
    fh, size = _open_checked(path)
    with fh:
        if _tail_is_footer(fh, size):
            fh.seek(0)
            for m in SeekingReader(fh).iter_metadata():
                _merge_metadata(out, m)
        else:
            for _, rec in _iter_scan(fh, _metadata_layout(fh, size), _ScanCounters()):
                if isinstance(rec, Metadata):
                    _merge_metadata(out, rec)
    return out



class FileOrderReader:
    """(topic, payload, log time ns) of the messages ``want(topic)`` accepts, in file order; ``total`` counts all.

    A recording in several segments is read segment after segment, each in file order.

    Finished files are read chunk by chunk through the summary's chunk index, in file order
    (the export sorts by tick itself), parsing message headers with ``struct`` and copying
    only wanted payloads: several times faster than the library's record objects, which
    dominate the run time otherwise.  Unfinished files go through the recovering linear scan
    of :func:`supcov.mcap_io.read_records`.
    """

    _RECORD = struct.Struct("<BQ")     # opcode u8, body length u64
    _MESSAGE = struct.Struct("<HIQQ")  # channel id u16, sequence u32, log time u64, publish time u64

    def __init__(self, path: Path, want: Callable[[str], bool], *, segments: bool = True):
        self.path, self.want = path, want
        self.segments = segments   # False: this one file, even if later segments lie beside it
        self.total = 0   # messages in the file, wanted or not

    def __iter__(self) -> Iterator[tuple[str, bytes, int]]:
        segments = recording_segments(self.path) if self.segments else [Path(self.path)]
        if len(segments) > 1:
            check_same_run(segments, [_file_metadata(seg) for seg in segments])
        for seg in segments:
            yield from self._file(Path(seg))

    def _file(self, path: Path) -> Iterator[tuple[str, bytes, int]]:
        if not is_finished(path):
            for r in _iter_records(path, None, force_scan=False):
                self.total += 1
                if self.want(r.key):
                    yield r.key, r.payload, r.log_time_ns
            return
        with open(path, "rb") as fh:
            reader = SeekingReader(fh, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None or not summary.chunk_indexes:
                # Not a chunked file (ours always are): the library's reader handles it all.
                for _schema, channel, m in reader.iter_messages(log_time_order=False):
                    self.total += 1
                    if self.want(channel.topic):
                        yield channel.topic, m.data, m.log_time
                return
            topics = {cid: ch.topic for cid, ch in summary.channels.items() if self.want(ch.topic)}
            for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                yield from self._chunk(fh, path, ci.chunk_start_offset, topics)

    def _chunk(self, fh, path: Path, offset: int, topics: dict[int, str]) -> Iterator[tuple[str, bytes, int]]:
        fh.seek(offset)
        opcode, length = self._RECORD.unpack(fh.read(self._RECORD.size))
        if opcode != Opcode.CHUNK:
            raise McapError(f"{path}: chunk index points at offset {offset}, which holds no chunk")
        chunk = Chunk.read(ReadDataStream(io.BytesIO(fh.read(length))))
        data = _decompress(chunk)
        pos, end, total = 0, len(data), 0
        unpack_rec, unpack_msg = self._RECORD.unpack_from, self._MESSAGE.unpack_from
        while pos < end:
            op, n = unpack_rec(data, pos)
            body = pos + 9
            if op == Opcode.MESSAGE:
                total += 1
                cid, _seq, log_ns, _pub = unpack_msg(data, body)
                topic = topics.get(cid)
                if topic is not None:
                    yield topic, data[body + 22:body + n], log_ns
            pos = body + n
        self.total += total
