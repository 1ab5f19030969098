"""MCAP recording, reading, recovery and ``info`` for supcov runs: one concern per module.

This module knows nothing about Zenoh or msgpack: it moves opaque records
``(key, payload bytes, log_time_ns, publish_time_ns)``.  Every channel has the
message encoding ``"msgpack"``, no schema (``schema_id`` 0 is valid MCAP), and
one channel per key expression (topic = key expression).

Writing (:class:`McapRecorder`) happens on a dedicated thread fed by a queue,
because the MCAP writer does blocking file I/O and compression and
:meth:`McapRecorder.write` is called from an asyncio loop.  The open chunk is
closed and written out (``Writer.flush``, then ``os.fsync``) ``flush_interval_s``
after the oldest message in it was accepted, so a SIGKILLed recorder loses at
most the messages of about the last interval.

Reading (:func:`read_records`, :func:`read_metadata`, :func:`mcap_info`) uses
the summary section of a finished file, and falls back to a linear scan of
complete records for an unfinished one (recorder killed before ``finish()``:
no summary, no footer, maybe half a chunk at the end).  :func:`recover`
rewrites any readable file as a finished one.

Modules, laid out like the mcap library's own: :mod:`.records` (format constants,
:class:`Record`, file checks, chunk decompression), :mod:`.metadata` (the run's
metadata records), :mod:`.writer` (:class:`McapRecorder`), :mod:`.scan` (the linear
scan of unfinished files), :mod:`.reader`, :mod:`.info`, :mod:`.recover`.  Everything
public is importable from ``supcov.mcap_io`` itself.

All times are integer nanoseconds (``*_ns``) or float seconds (``*_s``).
"""

from __future__ import annotations

from supcov.mcap_io.info import format_info, mcap_info
from supcov.mcap_io.metadata import run_metadata
from supcov.mcap_io.reader import FileOrderReader, _read_records_by_scan, read_metadata, read_records
from supcov.mcap_io.records import LIBRARY, MESSAGE_ENCODING, McapError, McapFormatError, Record, is_finished
from supcov.mcap_io.recover import RecoverStats, recover
from supcov.mcap_io.writer import FlushInfo, McapRecorder, RecorderStats

__all__ = [
    "LIBRARY",
    "MESSAGE_ENCODING",
    "FileOrderReader",
    "FlushInfo",
    "McapError",
    "McapFormatError",
    "McapRecorder",
    "RecorderStats",
    "Record",
    "RecoverStats",
    "format_info",
    "is_finished",
    "mcap_info",
    "read_metadata",
    "read_records",
    "recover",
    "run_metadata",
]

_ = _read_records_by_scan  # kept importable from here for the tests of the recovery path
