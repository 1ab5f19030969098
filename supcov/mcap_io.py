"""MCAP recording, reading, recovery and ``info`` for supcov runs.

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

All times are integer nanoseconds (``*_ns``) or float seconds (``*_s``).
"""

from __future__ import annotations

import heapq
import io
import logging
import math
import os
import platform
import queue
import struct
import threading
import time
import zlib
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from importlib import metadata as _importlib_metadata
from importlib.util import find_spec
from pathlib import Path
from typing import Any, BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from supcov import __version__ as _SUPCOV_VERSION

__all__ = [
    "MESSAGE_ENCODING",
    "FlushInfo",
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

log = logging.getLogger(__name__)

MESSAGE_ENCODING = "msgpack"
LIBRARY = f"supcov/{_SUPCOV_VERSION}; {LIBRARY_IDENTIFIER}"

_MAGIC = b"\x89MCAP0\r\n"
_FRAME = struct.Struct("<BQ")          # record opcode (u8) + body length (u64)
_FOOTER_BODY_LEN = 8 + 8 + 4           # summary_start, summary_offset_start, summary_crc
_MAX_CHANNELS = 0xFFFF                  # channel ids are u16 in MCAP
_U32 = 0xFFFFFFFF
_U64 = 0xFFFFFFFFFFFFFFFF

_COMPRESSION = {
    "zstd": (CompressionType.ZSTD, "zstandard"),
    "lz4": (CompressionType.LZ4, "lz4"),
    "none": (CompressionType.NONE, None),
}


class McapFormatError(McapError):
    """The file is not MCAP at all (empty, wrong magic, no header)."""


# --------------------------------------------------------------------------------------------
# Records and metadata
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Record:
    """One recorded message.

    ``sequence`` is the MCAP message sequence (u32): the caller's, or a
    per-key counter from 0 assigned by the recorder.
    """

    key: str
    payload: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int


def run_metadata(
    *,
    scenario_name: str,
    run_id: str,
    mode: str,
    seed: int | None = None,
    scenario_toml: str | None = None,
    extra: Mapping[str, str] | None = None,
) -> dict[str, dict[str, str]]:
    """Build the standard metadata records for a run, so the file describes itself.

    Returns ``{"supcov": {scenario, run_id, mode, seed, versions...}}`` plus
    ``{"scenario": {"toml": full text}}`` when ``scenario_toml`` is given.
    """

    def version(dist: str) -> str:
        try:
            return _importlib_metadata.version(dist)
        except _importlib_metadata.PackageNotFoundError:
            return "not installed"

    rec = {
        "scenario": scenario_name,
        "run_id": run_id,
        "mode": mode,
        "seed": "" if seed is None else str(seed),
        "supcov_version": _SUPCOV_VERSION,
        "zenoh_version": version("eclipse-zenoh"),
        "mcap_version": version("mcap"),
        "numpy_version": version("numpy"),
        "msgpack_version": version("msgpack"),
        "python_version": platform.python_version(),
        "platform": platform.platform(),
    }
    if extra:
        rec.update({str(k): str(v) for k, v in extra.items()})
    out = {"supcov": rec}
    if scenario_toml is not None:
        out["scenario"] = {"toml": scenario_toml}
    return out


def _check_metadata(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, dict[str, str]]:
    # MCAP metadata is strictly str -> str; reject anything else up front, naming the field,
    # rather than failing inside the writer thread after the file was created.
    out: dict[str, dict[str, str]] = {}
    for name, rec in metadata.items():
        if not isinstance(name, str):
            raise TypeError(f"metadata record name must be str, got {type(name).__name__}: {name!r}")
        if not isinstance(rec, Mapping):
            raise TypeError(f"metadata[{name!r}] must be a mapping of str to str, got {type(rec).__name__}")
        for k, v in rec.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise TypeError(
                    f"metadata[{name!r}][{k!r}] must be str -> str, got {type(k).__name__} -> {type(v).__name__}")
        out[name] = dict(rec)
    return out


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FlushInfo:
    """Passed to ``on_flush`` after each flush, on the writer thread."""

    messages_durable: int   # messages in the file and handed to the OS (survive a SIGKILL)
    file_bytes: int         # file size after the flush, bytes
    duration_s: float       # time spent closing the chunk, writing and fsyncing, s
    flushes: int            # flushes so far, this one included


@dataclass(frozen=True, slots=True)
class RecorderStats:
    """Counters of a :class:`McapRecorder`; nothing is lost without showing up here."""

    messages_written: int   # messages handed to the MCAP writer (after a writer error: that reached the file)
    payload_bytes: int      # payload bytes handed to the writer
    messages_durable: int   # of those, flushed to the file (survive a SIGKILL of the recorder)
    dropped: int            # not recorded: queue full, after finish(), too many keys, lost to a writer error
    queued: int             # accepted, waiting for the writer thread
    channels: int
    flushes: int
    file_bytes: int         # file size at the last flush (or at finish), bytes
    finished: bool          # finish() completed and the file has its summary and footer
    error: str | None       # first writer-thread error, if any


_STOP = object()
_NEW, _RUNNING, _STOPPING, _DONE = range(4)


class McapRecorder:
    """Record ``(key, payload)`` messages to an MCAP file from a writer thread.

    :param path: output file; refused if it exists unless ``overwrite``.
    :param metadata: metadata records written at start, ``{name: {key: value}}``
        (see :func:`run_metadata`).
    :param flush_interval_s: the open chunk is closed and written to the file this
        long (s, wall time) after its oldest message was accepted by :meth:`write`
        (or after the previous flush, if the writer is behind): the crash-loss bound.
        An idle recorder does not flush.
    :param compression: chunk compression, ``"zstd"``, ``"lz4"`` or ``"none"``.
    :param chunk_size: a chunk is also closed when its uncompressed size exceeds
        this (bytes).
    :param max_queue: messages waiting for the writer thread; beyond this
        :meth:`write` drops and counts (it never blocks the caller).
    :param fsync: ``os.fsync`` after each flush, so flushed data also survives a
        power loss (a SIGKILL only needs the flush).
    :param on_flush: called on the writer thread after each flush with a
        :class:`FlushInfo`; must be quick, exceptions are logged and ignored.

    Use ``start()``, then ``write()`` any number of times, then ``finish()`` in a
    ``finally`` (or use the recorder as a context manager).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        *,
        flush_interval_s: float = 0.5,
        compression: str = "zstd",
        chunk_size: int = 1024 * 1024,
        max_queue: int = 100_000,
        fsync: bool = True,
        overwrite: bool = False,
        on_flush: Callable[[FlushInfo], None] | None = None,
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
        module = _COMPRESSION[compression][1]
        if module is not None and find_spec(module) is None:
            raise ValueError(f"compression {compression!r} needs the Python package {module!r}")
        if not (isinstance(flush_interval_s, (int, float)) and math.isfinite(flush_interval_s)
                and flush_interval_s > 0):
            raise ValueError(f"flush_interval_s must be a finite number > 0 s, got {flush_interval_s!r}")
        if not isinstance(chunk_size, int) or chunk_size <= 0:
            raise ValueError(f"chunk_size must be an int > 0 bytes, got {chunk_size!r}")
        if not isinstance(max_queue, int) or max_queue <= 0:
            raise ValueError(f"max_queue must be an int > 0, got {max_queue!r}")
        if not hasattr(Writer, "flush"):
            # Writer.flush() (close the open chunk on demand) is what bounds the crash loss in time.
            raise ImportError("supcov.mcap_io needs mcap>=1.6 (mcap.writer.Writer.flush)")

        self.path = Path(path)
        self.metadata = _check_metadata(metadata or {})
        self.flush_interval_s = float(flush_interval_s)
        self.compression = compression
        self.chunk_size = chunk_size
        self.fsync = fsync
        self.overwrite = overwrite
        self.on_flush = on_flush

        self._queue: queue.Queue = queue.Queue(maxsize=max_queue)
        # Guards the state check + enqueue in write() against finish(): once finish() has
        # switched the state, nothing can be enqueued behind the stop marker and be forgotten.
        self._lock = threading.Lock()
        self._finish_lock = threading.Lock()
        self._state = _NEW
        self._thread: threading.Thread | None = None
        self._file: BinaryIO | None = None
        self._writer: Writer | None = None
        # Touched by the writer thread only (reads from other threads are snapshots).
        self._channels: dict[str, int] = {}
        self._next_seq: dict[str, int] = {}
        self._written = 0
        self._payload_bytes = 0
        self._durable = 0
        self._flushes = 0
        self._file_bytes = 0
        self._finished_file = False
        self._error: str | None = None
        self._dropped = 0                  # under self._lock
        self._final: RecorderStats | None = None

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> None:
        """Create the file, write header and metadata (flushed), start the writer thread.

        File errors are raised here, on the caller's thread, before anything runs.
        """
        if self._state != _NEW:
            raise RuntimeError("McapRecorder.start() can only be called once")
        if self.path.is_dir():
            raise IsADirectoryError(21, "MCAP output is a directory, not a file", str(self.path))
        try:
            # "x": never overwrite an earlier recording by accident.
            fh = open(self.path, "wb" if self.overwrite else "xb")
        except FileExistsError as e:
            raise FileExistsError(e.errno, "MCAP output already exists (pass overwrite=True to replace it)",
                                  str(self.path)) from None
        except OSError as e:
            raise type(e)(e.errno, f"cannot create MCAP output ({e.strerror})", str(self.path)) from None
        try:
            writer = Writer(fh, chunk_size=self.chunk_size, compression=_COMPRESSION[self.compression][0],
                            enable_data_crcs=True)
            writer.start(profile="", library=LIBRARY)
            for name, rec in self.metadata.items():
                writer.add_metadata(name, rec)
            # Header and metadata go to disk now: even a recorder killed in its first interval
            # leaves a file that says what it is.
            writer.flush()
            self._sync(fh)
        except BaseException:
            fh.close()
            raise
        self._file, self._writer = fh, writer
        self._file_bytes = fh.tell()
        self._state = _RUNNING
        # Daemon: a forgotten finish() must not hang interpreter exit; the file then stays
        # unfinished but recoverable.
        self._thread = threading.Thread(target=self._run, name=f"mcap-writer:{self.path.name}", daemon=True)
        self._thread.start()

    def write(self, key: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int | None = None) -> bool:
        """Enqueue one message (never blocks on I/O). Returns False if it was dropped (counted).

        :param key: Zenoh key expression; becomes the channel topic.
        :param payload: msgpack bytes (copied if a bytearray/memoryview).
        :param log_time_ns: receive time, ns (u64).
        :param publish_time_ns: send time, ns; defaults to ``log_time_ns``.
        :param sequence: publisher sequence number (u32); defaults to a per-key counter.
        """
        if not isinstance(key, str) or not key:
            raise TypeError(f"key must be a non-empty str, got {key!r}")
        if not isinstance(payload, bytes):
            if isinstance(payload, (bytearray, memoryview)):
                payload = bytes(payload)  # the caller may reuse its buffer
            else:
                raise TypeError(f"payload must be bytes, got {type(payload).__name__}")
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        if not (0 <= log_time_ns <= _U64 and 0 <= publish_time_ns <= _U64):
            raise ValueError(f"times must be u64 ns, got log={log_time_ns} publish={publish_time_ns}")
        item = (key, payload, log_time_ns, publish_time_ns, sequence, time.monotonic())
        with self._lock:
            if self._state == _NEW:
                raise RuntimeError("McapRecorder.write() before start()")
            if self._state != _RUNNING or self._error is not None:
                self._dropped += 1
                return False
            try:
                self._queue.put_nowait(item)
            except queue.Full:
                self._dropped += 1
                return False
        return True

    def finish(self, timeout_s: float | None = None) -> RecorderStats:
        """Write everything accepted so far, the summary and the footer; close the file.

        Safe on every stop path and idempotent: before ``start()`` it does nothing,
        a later call returns the same stats (plus any drops counted since).  Waits
        for the writer thread up to ``timeout_s`` (s, None = no limit); on timeout the
        file is left unfinished (recoverable with :func:`recover`) and ``error`` says so.
        """
        with self._finish_lock:
            if self._final is not None:
                return self.stats
            with self._lock:
                state, self._state = self._state, _STOPPING
            if state == _RUNNING:
                assert self._thread is not None
                # The stop marker goes behind every accepted message (FIFO), so all of them are
                # written.  put() may wait for room while the thread drains a full queue.
                while self._thread.is_alive():
                    try:
                        self._queue.put(_STOP, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                self._thread.join(timeout_s)
                if self._thread.is_alive():
                    self._set_error(f"writer thread still busy after finish(timeout_s={timeout_s}); "
                                    "file left unfinished")
                else:
                    # Only non-empty if the thread died on an error: count, don't lose silently.
                    self._count_drops(self._drain_queue())
            with self._lock:
                self._state = _DONE
            self._final = self.stats
            if self._final.error:
                log.error("MCAP recorder %s: %s (dropped %d)", self.path, self._final.error, self._final.dropped)
            return self._final

    def __enter__(self) -> McapRecorder:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    @property
    def stats(self) -> RecorderStats:
        """A snapshot of the counters (see :class:`RecorderStats`)."""
        if self._final is not None:
            # Frozen at finish(), except drops: a write() after finish() still counts.
            return replace(self._final, dropped=self._dropped)
        return RecorderStats(
            messages_written=self._written, payload_bytes=self._payload_bytes,
            messages_durable=self._durable, dropped=self._dropped, queued=self._queue.qsize(),
            channels=len(self._channels), flushes=self._flushes, file_bytes=self._file_bytes,
            finished=self._finished_file, error=self._error)

    # -- writer thread -----------------------------------------------------------------------

    def _run(self) -> None:
        q, interval = self._queue, self.flush_interval_s
        # Deadline anchor of the open chunk: the accept time of its oldest message, but never
        # before the last flush.  Anchoring on accept time alone would, once the thread falls
        # behind, make every backlogged message "overdue" and flush after each one (measured:
        # 150k one-message chunks, 2k msg/s); this way flushes stay at most one per interval.
        oldest: float | None = None
        last_flush = time.monotonic()
        stop = False
        in_flight = 0  # 1 while an item is being added: if that fails, it is lost too
        try:
            while not stop:
                # Sleep until a message arrives or the open chunk is due.
                timeout = None if oldest is None else max(0.0, oldest + interval - time.monotonic())
                try:
                    item = q.get(timeout=timeout)
                except queue.Empty:
                    item = None
                # Drain what is queued without blocking, but check the deadline per message so a
                # steady stream that never empties the queue is still flushed on time.
                while item is not None:
                    if item is _STOP:
                        stop = True
                        break
                    in_flight = 1
                    self._add(item)
                    in_flight = 0
                    if oldest is None:
                        oldest = max(item[5], last_flush)
                    if time.monotonic() - oldest >= interval:
                        break
                    try:
                        item = q.get_nowait()
                    except queue.Empty:
                        item = None
                if not stop and oldest is not None and time.monotonic() - oldest >= interval:
                    self._flush()
                    oldest, last_flush = None, time.monotonic()
            self._finish_file()
        except BaseException as e:  # noqa: BLE001 - report any failure through stats, never hang
            log.exception("MCAP writer thread failed for %s", self.path)
            self._set_error(f"{type(e).__name__}: {e}")
            self._abandon_file()
            # Whatever did not reach the file is dropped: the failing message, the open chunk
            # (handed to the writer, never flushed) and everything still queued.
            lost_in_chunk = self._written - self._durable
            self._written = self._durable
            self._count_drops(in_flight + lost_in_chunk + self._drain_queue())

    def _add(self, item: tuple) -> None:
        key, payload, log_ns, pub_ns, seq, _ = item
        writer = self._writer
        assert writer is not None
        cid = self._channels.get(key)
        if cid is None:
            if len(self._channels) >= _MAX_CHANNELS:
                self._count_drops(1)
                log.warning("MCAP recorder: more than %d keys, dropping %s", _MAX_CHANNELS, key)
                return
            # Channels are created lazily; the channel record lands in the same chunk as the first
            # message, so a recovered file never has a message without its channel.
            cid = writer.register_channel(topic=key, message_encoding=MESSAGE_ENCODING, schema_id=0)
            self._channels[key] = cid
            self._next_seq[key] = 0
        if seq is None:
            seq = self._next_seq[key]
            self._next_seq[key] = (seq + 1) & _U32
        writer.add_message(channel_id=cid, log_time=log_ns, data=payload, publish_time=pub_ns,
                           sequence=int(seq) & _U32)
        self._written += 1
        self._payload_bytes += len(payload)

    def _flush(self) -> None:
        assert self._writer is not None and self._file is not None
        t0 = time.monotonic()
        self._writer.flush()   # closes the open chunk (if it has messages) and flushes the stream
        self._sync(self._file)
        self._durable = self._written
        self._flushes += 1
        self._file_bytes = self._file.tell()
        if self.on_flush is not None:
            info = FlushInfo(self._durable, self._file_bytes, time.monotonic() - t0, self._flushes)
            try:
                self.on_flush(info)
            except Exception:  # noqa: BLE001 - a bad callback must not stop the recording
                log.exception("MCAP recorder on_flush callback failed")

    def _finish_file(self) -> None:
        writer, fh = self._writer, self._file
        assert writer is not None and fh is not None
        # The recorder's own counters, as a last metadata record: a finished file says whether
        # anything was dropped.  Drops that happen after this point are only in finish()'s stats.
        writer.add_metadata("recorder", {
            "messages_written": str(self._written), "payload_bytes": str(self._payload_bytes),
            "dropped": str(self._dropped), "channels": str(len(self._channels)),
            "flush_interval_s": repr(self.flush_interval_s), "compression": self.compression,
        })
        writer.finish()
        fh.flush()
        self._sync(fh)
        self._file_bytes = fh.tell()
        fh.close()
        self._durable = self._written
        self._finished_file = True

    def _abandon_file(self) -> None:
        fh = self._file
        if fh is not None and not fh.closed:
            try:
                fh.close()
            except OSError:
                pass

    def _sync(self, fh: BinaryIO) -> None:
        fh.flush()
        if self.fsync:
            os.fsync(fh.fileno())

    def _set_error(self, msg: str) -> None:
        if self._error is None:
            self._error = msg

    def _count_drops(self, n: int) -> None:
        if n:
            with self._lock:
                self._dropped += n

    def _drain_queue(self) -> int:
        n = 0
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return n
            if item is not _STOP:
                n += 1


# --------------------------------------------------------------------------------------------
# Reading: finished files through the summary, unfinished ones by a linear scan
# --------------------------------------------------------------------------------------------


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


def _open_checked(path: str | os.PathLike[str]) -> tuple[BinaryIO, int]:
    fh = open(path, "rb")  # FileNotFoundError etc. name the path themselves
    try:
        size = os.fstat(fh.fileno()).st_size
        head = fh.read(len(_MAGIC) + _FRAME.size)
        if size == 0:
            raise McapFormatError(f"{os.fspath(path)}: empty file, not an MCAP file")
        if head[: len(_MAGIC)] != _MAGIC:
            raise McapFormatError(f"{os.fspath(path)}: not an MCAP file (bad magic {head[:8]!r})")
        if len(head) < len(_MAGIC) + _FRAME.size or head[len(_MAGIC)] != Opcode.HEADER:
            raise McapFormatError(f"{os.fspath(path)}: MCAP magic but no header record")
    except BaseException:
        fh.close()
        raise
    return fh, size


def _tail_is_footer(fh: BinaryIO, size: int) -> bool:
    n = _FRAME.size + _FOOTER_BODY_LEN + len(_MAGIC)
    if size < len(_MAGIC) + _FRAME.size + n:
        return False
    fh.seek(size - n)
    tail = fh.read(n)
    opcode, length = _FRAME.unpack_from(tail)
    return opcode == Opcode.FOOTER and length == _FOOTER_BODY_LEN and tail[-len(_MAGIC):] == _MAGIC


def is_finished(path: str | os.PathLike[str]) -> bool:
    """True if the file was finished cleanly (summary, footer and closing magic present)."""
    fh, size = _open_checked(path)
    with fh:
        return _tail_is_footer(fh, size)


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


def read_records(path: str | os.PathLike[str], keys: Iterable[str] | None = None) -> Iterator[Record]:
    """Iterate the messages of a file in log-time order (ties in file order).

    A finished file is read through its summary (chunk CRCs checked; a corrupt chunk
    raises).  An unfinished one is recovered by a linear scan over complete records:
    every complete, intact chunk is returned, a torn tail is ignored.

    :param keys: if given, only these channel topics.
    :raises FileNotFoundError: no such file (raised at the call, not at first iteration).
    :raises McapFormatError: not an MCAP file (likewise).
    """
    _open_checked(path)[0].close()  # fail now with a clear error, not at the first next()
    return _iter_records(path, None if keys is None else set(keys), force_scan=False)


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


def _merge_metadata(out: dict[str, dict[str, str]], m: Metadata) -> None:
    # Several records with one name are merged in file order (later keys win).
    out.setdefault(m.name, {}).update(m.metadata)


def read_metadata(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """Metadata records ``{name: {key: value}}``, from the summary index or by linear scan."""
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


def _metadata_layout(fh: BinaryIO, size: int) -> _Layout:
    layout = _scan_layout(fh, size)
    layout.frames = [f for f in layout.frames if f.opcode == Opcode.METADATA]
    return layout


# --------------------------------------------------------------------------------------------
# info
# --------------------------------------------------------------------------------------------


def _time_fields(prefix: str, ns: int | None) -> dict[str, Any]:
    if ns is None:
        return {f"{prefix}_ns": None, f"{prefix}_s": None, f"{prefix}_iso": None}
    try:
        iso = (datetime.fromtimestamp(ns // 1_000_000_000, tz=timezone.utc)
               .replace(microsecond=(ns % 1_000_000_000) // 1000)
               .isoformat().replace("+00:00", "Z"))
    except (OverflowError, ValueError, OSError):
        iso = None
    return {f"{prefix}_ns": ns, f"{prefix}_s": ns / 1e9, f"{prefix}_iso": iso}


def mcap_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Summarise a file like ``ros2 bag info``; a JSON-serialisable dict.

    Keys: path, file_size_bytes, finished, recovered (read by linear scan), library,
    profile, compression ({name: chunks}), chunk_count, message_count, channel_count,
    start/end as ``*_ns``, ``*_s`` and ``*_iso`` (UTC), duration_s, keys ({topic:
    {count, rate_hz, message_encoding}}; rate = count / duration), metadata, and for
    scanned files truncated_bytes, corrupt_chunks, orphan_messages.
    """
    fh, size = _open_checked(path)
    with fh:
        finished = _tail_is_footer(fh, size)
        summary = None
        header = None
        if finished:
            fh.seek(0)
            reader = SeekingReader(fh)
            header = reader.get_header()
            summary = reader.get_summary()
        if summary is not None and summary.statistics is not None:
            st = summary.statistics
            counts = {summary.channels[cid].topic: 0 for cid in summary.channels}
            for cid, n in st.channel_message_counts.items():
                counts[summary.channels[cid].topic] = counts.get(summary.channels[cid].topic, 0) + n
            encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
            compression = Counter(ci.compression or "none" for ci in summary.chunk_indexes)
            total = st.message_count
            start_ns = st.message_start_time if total else None
            end_ns = st.message_end_time if total else None
            metadata: dict[str, dict[str, str]] = {}
            for m in reader.iter_metadata():
                _merge_metadata(metadata, m)
            extra: dict[str, Any] = {}
            chunk_count = st.chunk_count
        else:
            # Unfinished (or summary-less) file: count by decompressing every complete chunk.
            layout = _scan_layout(fh, size)
            counters = _ScanCounters()
            channels: dict[int, Channel] = {}
            counts, encodings, metadata = {}, {}, {}
            total, start_ns, end_ns = 0, None, None
            for _, rec in _iter_scan(fh, layout, counters):
                if isinstance(rec, Header):
                    header = rec
                elif isinstance(rec, Channel):
                    if rec.id not in channels:
                        channels[rec.id] = rec
                        counts.setdefault(rec.topic, 0)
                        encodings[rec.topic] = rec.message_encoding
                elif isinstance(rec, Metadata):
                    _merge_metadata(metadata, rec)
                elif isinstance(rec, list):
                    for m in rec:
                        ch = channels.get(m.channel_id)
                        if ch is None:
                            counters.orphan_messages += 1
                            continue
                        counts[ch.topic] += 1
                        total += 1
                        start_ns = m.log_time if start_ns is None else min(start_ns, m.log_time)
                        end_ns = m.log_time if end_ns is None else max(end_ns, m.log_time)
            compression = counters.compression
            chunk_count = counters.chunks
            extra = {"truncated_bytes": layout.truncated_bytes, "corrupt_chunks": counters.corrupt_chunks,
                     "corrupt_records": counters.corrupt_records, "orphan_messages": counters.orphan_messages}
    duration_s = (end_ns - start_ns) / 1e9 if total else 0.0
    info: dict[str, Any] = {
        "path": os.fspath(path),
        "file_size_bytes": size,
        "finished": finished,
        "recovered": not finished,
        "library": header.library if header else None,
        "profile": header.profile if header else None,
        "compression": dict(compression),
        "chunk_count": chunk_count,
        "message_count": total,
        "channel_count": len(counts),
        **_time_fields("start_time", start_ns),
        **_time_fields("end_time", end_ns),
        "duration_s": duration_s,
        "keys": {
            k: {"count": n, "rate_hz": (n / duration_s if duration_s > 0 else None),
                "message_encoding": encodings.get(k, "")}
            for k, n in sorted(counts.items())
        },
        "metadata": metadata,
        **extra,
    }
    return info


def _human_bytes(n: int) -> str:
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.2f} {unit}"
        size /= 1024
    return f"{n} B"


def format_info(info: Mapping[str, Any]) -> str:
    """Render :func:`mcap_info` output as an aligned text table, like ``ros2 bag info``."""
    lines: list[str] = []

    def row(label: str, value: object) -> None:
        lines.append(f"{label + ':':<19}{value}")

    row("File", info["path"])
    row("Size", f"{_human_bytes(info['file_size_bytes'])} ({info['file_size_bytes']} bytes)")
    if info["finished"]:
        row("Status", "finished cleanly")
    else:
        details = [f"{info['chunk_count']} complete chunks", f"{info.get('truncated_bytes', 0)} B torn tail ignored"]
        for k in ("corrupt_chunks", "corrupt_records", "orphan_messages"):
            if info.get(k):
                details.append(f"{info[k]} {k.replace('_', ' ')}")
        row("Status", f"NOT finished (recorder stopped abruptly); recovered by linear scan: {', '.join(details)}")
    row("Library", info.get("library") or "?")
    comp = info.get("compression") or {}
    row("Compression", ", ".join(f"{c} ({n} chunks)" for c, n in sorted(comp.items())) or "none (no chunks)")
    row("Duration", f"{info['duration_s']:.9f} s")
    for label, p in (("Start", "start_time"), ("End", "end_time")):
        ns = info.get(f"{p}_ns")
        row(label, "-" if ns is None else f"{info.get(f'{p}_iso') or '?'} ({ns // 1_000_000_000}."
                                          f"{ns % 1_000_000_000:09d} s)")
    row("Messages", info["message_count"])
    row("Channels", info["channel_count"])
    keys = info.get("keys") or {}
    if keys:
        width = max(len(k) for k in keys)
        count_w = max(len(str(v["count"])) for v in keys.values())
        lines.append("Topic information:")
        for k, v in keys.items():
            rate = "-" if v["rate_hz"] is None else f"{v['rate_hz']:.2f} Hz"
            lines.append(f"  Topic: {k:<{width}} | Count: {v['count']:>{count_w}} | Rate: {rate:>11} | "
                         f"Encoding: {v['message_encoding']}")
    md = info.get("metadata") or {}
    if md:
        lines.append("Metadata:")
        for name, rec in md.items():
            lines.append(f"  {name}:")
            for k, v in rec.items():
                if "\n" in v or len(v) > 72:
                    v = f"<{len(v)} chars, {v.count(chr(10)) + 1} lines>"
                lines.append(f"    {k}: {v}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# recover
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RecoverStats:
    """What :func:`recover` kept and what it had to leave out."""

    src_finished: bool
    messages: int
    channels: int
    schemas: int
    metadata: int
    attachments: int
    chunks_read: int
    corrupt_chunks: int       # failed CRC / decompression: their messages are lost
    corrupt_records: int
    orphan_messages: int      # messages whose channel record was in a corrupt chunk
    truncated_bytes: int      # torn tail ignored
    src_bytes: int
    dst_bytes: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def recover(src: str | os.PathLike[str], dst: str | os.PathLike[str], *, compression: str | None = None,
            chunk_size: int = 1024 * 1024, overwrite: bool = False) -> RecoverStats:
    """Rewrite ``src`` (unfinished or finished) as a finished file ``dst``.

    Keeps every recoverable message (file order, with its times and sequence), channel,
    schema, metadata record and attachment, and adds a ``"recovery"`` metadata record
    (source name, whether it was finished, what was left out).  ``compression`` defaults to the source's
    most used chunk compression.  ``dst`` is written to ``dst + ".partial"`` and renamed,
    so it is either absent or complete.
    """
    src, dst = Path(src), Path(dst)
    if dst.exists() and src.exists() and os.path.samefile(src, dst):
        raise ValueError(f"recover: source and destination are the same file: {src}")
    if dst.exists() and not overwrite:
        raise FileExistsError(17, "recover destination already exists (pass overwrite=True)", str(dst))
    fh, size = _open_checked(src)
    with fh:
        finished = _tail_is_footer(fh, size)
        layout = _scan_layout(fh, size)
        if compression is None:
            counters0 = Counter()
            for fr in layout.frames:
                if fr.opcode == Opcode.CHUNK:
                    fh.seek(fr.offset + _FRAME.size + 8 + 8 + 8 + 4)
                    (n,) = struct.unpack("<I", fh.read(4))
                    counters0[fh.read(n).decode("utf-8", "replace") or "none"] += 1
            compression = counters0.most_common(1)[0][0] if counters0 else "zstd"
            if compression not in _COMPRESSION:
                compression = "zstd"
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
        tmp = dst.with_name(dst.name + ".partial")
        counters = _ScanCounters()
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        n_msgs = n_meta = n_att = 0
        header_library = LIBRARY
        profile = ""
        with open(tmp, "wb") as out:
            try:
                writer = Writer(out, chunk_size=chunk_size, compression=_COMPRESSION[compression][0],
                                enable_data_crcs=True)
                started = False
                for _, rec in _iter_scan(fh, layout, counters):
                    if isinstance(rec, Header):
                        # Keep the original profile; note the rewrite in the library string.
                        profile = rec.profile
                        header_library = rec.library if "recovered by" in rec.library else \
                            f"{rec.library} (recovered by {LIBRARY})"
                        continue
                    if not started:
                        writer.start(profile=profile, library=header_library)
                        started = True
                    if isinstance(rec, Schema):
                        if rec.id not in schema_ids and rec.id != 0:
                            schema_ids[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
                    elif isinstance(rec, Channel):
                        if rec.id not in channel_ids:
                            sid = 0 if rec.schema_id == 0 else schema_ids.get(rec.schema_id)
                            if sid is None:
                                counters.corrupt_records += 1  # its schema was lost
                                continue
                            channel_ids[rec.id] = writer.register_channel(
                                topic=rec.topic, message_encoding=rec.message_encoding, schema_id=sid,
                                metadata=dict(rec.metadata))
                    elif isinstance(rec, Metadata):
                        writer.add_metadata(rec.name, dict(rec.metadata))
                        n_meta += 1
                    elif isinstance(rec, Attachment):
                        writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                        n_att += 1
                    elif isinstance(rec, list):
                        for m in rec:
                            cid = channel_ids.get(m.channel_id)
                            if cid is None:
                                counters.orphan_messages += 1
                                continue
                            writer.add_message(channel_id=cid, log_time=m.log_time, data=m.data,
                                               publish_time=m.publish_time, sequence=m.sequence)
                            n_msgs += 1
                if not started:
                    writer.start(profile=profile, library=header_library)
                # Provenance, as the last metadata record: this file is a rewrite, and of what.
                writer.add_metadata("recovery", {
                    "source": src.name, "source_finished": str(finished).lower(),
                    "messages": str(n_msgs), "truncated_bytes": str(layout.truncated_bytes),
                    "corrupt_chunks": str(counters.corrupt_chunks),
                    "orphan_messages": str(counters.orphan_messages), "library": LIBRARY,
                })
                writer.finish()
                out.flush()
                os.fsync(out.fileno())
            except BaseException:
                out.close()
                tmp.unlink(missing_ok=True)
                raise
        os.replace(tmp, dst)
    return RecoverStats(
        src_finished=finished, messages=n_msgs, channels=len(channel_ids), schemas=len(schema_ids),
        metadata=n_meta, attachments=n_att, chunks_read=counters.chunks, corrupt_chunks=counters.corrupt_chunks,
        corrupt_records=counters.corrupt_records, orphan_messages=counters.orphan_messages,
        truncated_bytes=layout.truncated_bytes, src_bytes=size, dst_bytes=dst.stat().st_size)


class FileOrderReader:
    """(topic, payload, log time ns) of the messages ``want(topic)`` accepts, in file order; ``total`` counts all.

    Finished files are read chunk by chunk through the summary's chunk index, in file order
    (the export sorts by tick itself), parsing message headers with ``struct`` and copying
    only wanted payloads: several times faster than the library's record objects, which
    dominate the run time otherwise.  Unfinished files go through the recovering linear scan
    of :func:`supcov.mcap_io.read_records`.
    """

    _RECORD = struct.Struct("<BQ")     # opcode u8, body length u64
    _MESSAGE = struct.Struct("<HIQQ")  # channel id u16, sequence u32, log time u64, publish time u64

    def __init__(self, path: Path, want: Callable[[str], bool]):
        self.path, self.want = path, want
        self.total = 0   # messages in the file, wanted or not

    def __iter__(self) -> Iterator[tuple[str, bytes, int]]:
        if not is_finished(self.path):
            for r in read_records(self.path):
                self.total += 1
                if self.want(r.key):
                    yield r.key, r.payload, r.log_time_ns
            return
        with open(self.path, "rb") as fh:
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
                yield from self._chunk(fh, ci.chunk_start_offset, topics)

    def _chunk(self, fh, offset: int, topics: dict[int, str]) -> Iterator[tuple[str, bytes, int]]:
        fh.seek(offset)
        opcode, length = self._RECORD.unpack(fh.read(self._RECORD.size))
        if opcode != Opcode.CHUNK:
            raise McapError(f"{self.path}: chunk index points at offset {offset}, which holds no chunk")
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


def _decompress(chunk: Chunk) -> bytes:
    """A chunk's records, CRC-checked (a corrupt chunk raises McapError, as reading a finished file must)."""
    where = f"chunk starting at log time {chunk.message_start_time} ns"
    try:
        if chunk.compression == "zstd":
            import zstandard

            data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = bytes(chunk.data)
        else:
            raise McapError(f"{where}: unsupported compression {chunk.compression!r}")
    except McapError:
        raise
    except Exception as exc:  # noqa: BLE001 - the codecs' own errors on corrupt data
        raise McapError(f"{where}: cannot decompress ({type(exc).__name__}: {exc})") from None
    if len(data) != chunk.uncompressed_size or (chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc):
        raise McapError(f"{where}: size or CRC mismatch (corrupt file)")
    return data
