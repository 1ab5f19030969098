"""Writing: :class:`McapRecorder`, a queue and a writer thread around the MCAP writer.

Writing happens on a dedicated thread fed by a queue, because the MCAP writer does
blocking file I/O and compression and :meth:`McapRecorder.write` is called from an
asyncio loop (or a Zenoh callback).  The thread takes what is queued in batches: it wakes
every ``BATCH_WAIT_S`` (or sooner, when ``BATCH`` messages wait, the open chunk is due or
:meth:`McapRecorder.finish` is called), not once per message: a thread wake-up per message
was most of a recorder's CPU.  The open chunk is closed and written out
(``ChunkWriter.flush``, then ``os.fsync``) ``flush_interval_s`` after the oldest message
in it was accepted, so a SIGKILLed recorder loses at most the messages of about the
last interval.  The file is written by :class:`supcov.mcap_io.chunks.ChunkWriter` (the ``mcap``
library's ``Writer`` layout, byte for byte, with the message records built in bulk).
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace
from importlib.util import find_spec
from pathlib import Path
from typing import BinaryIO

from supcov.mcap_io.chunks import ChunkWriter
from supcov.mcap_io.metadata import check_metadata as _check_metadata
from supcov.mcap_io.records import _COMPRESSION, _MAX_CHANNELS, _U32, _U64, LIBRARY, MESSAGE_ENCODING

log = logging.getLogger("supcov.mcap_io")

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
    dropped: int            # not recorded: queue full, disk low, after finish(), too many keys, lost to a writer error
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
    :param max_queue_bytes: payload and key bytes waiting for the writer thread (the one
        being written included); beyond this :meth:`write` drops and counts too.  The message
        bound alone let a flood of large payloads (up to the wire's 64 MiB each) hold
        100,000 × 64 MiB in memory; keys count too, as Zenoh delivers keys of up to about 64 KB.
    :param own_keys: the run's own keys (every key its processes publish), or None.  Given,
        any other key (a plain-bus recorder records a stranger's keys too) gets a channel only
        while fewer than ``max_foreign_channels`` such keys, of at most ``max_foreign_topic_bytes``
        characters in all, have one; its messages are dropped and counted otherwise.  So
        strangers' keys can neither take the channels (MCAP allows 65,535) the run's own keys
        need nor make the recorder hold, and write into the file's summary, 65,535 topics of
        64 KB.  None: every key alike, up to the MCAP limit.
    :param min_free_bytes: free space (bytes) the recording leaves on its file system:
        once less is free (checked when the file is created and after every flush, on the
        writer thread), :meth:`write` drops and counts every further message, and an error is
        logged.  The recorder records every key of the run, garbage included, so without it a
        flood on an insecure bus is written until the disk is full, for every process of the
        machine.  Above ``max_queue_bytes`` so what is queued when the check trips still fits.
        0: no bound.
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
        max_queue_bytes: int = 256 * 1024 * 1024,
        min_free_bytes: int = 512 * 1024 * 1024,
        fsync: bool = True,
        overwrite: bool = False,
        on_flush: Callable[[FlushInfo], None] | None = None,
        own_keys: Iterable[str] | None = None,
        max_foreign_channels: int = 1024,
        max_foreign_topic_bytes: int = 1024 * 1024,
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
        if not isinstance(max_queue_bytes, int) or max_queue_bytes <= 0:
            raise ValueError(f"max_queue_bytes must be an int > 0, got {max_queue_bytes!r}")
        if not isinstance(min_free_bytes, int) or min_free_bytes < 0:
            raise ValueError(f"min_free_bytes must be an int >= 0, got {min_free_bytes!r}")
        for name, v in (("max_foreign_channels", max_foreign_channels),
                        ("max_foreign_topic_bytes", max_foreign_topic_bytes)):
            if not isinstance(v, int) or v < 0:
                raise ValueError(f"{name} must be an int >= 0, got {v!r}")

        self.path = Path(path)
        self.metadata = _check_metadata(metadata or {})
        self.flush_interval_s = float(flush_interval_s)
        self.compression = compression
        self.chunk_size = chunk_size
        self.fsync = fsync
        self.overwrite = overwrite
        self.on_flush = on_flush

        # Accepted, not yet taken by the writer thread: appended under self._lock, taken by the thread alone.
        self._queue: deque = deque()
        self.max_queue = max_queue
        self._wake = threading.Event()   # set: the writer thread should take what is queued now
        self.max_queue_bytes = max_queue_bytes
        self.min_free_bytes = min_free_bytes
        # Set (once, for good) by the writer thread when the disk gets low; write() reads it (a
        # stale read only lets a message or two more into the bounded queue).
        self._disk_low = False
        self._since_check = 0   # payload bytes added since the last disk check (writer thread)
        # Payload bytes queued = accepted − written.  Each counter has one writer (write() under
        # self._lock, the writer thread), so neither needs a lock of the other side; a stale read of
        # _bytes_done only makes write() more cautious.
        self._bytes_accepted = 0
        self._bytes_done = 0
        # Guards the state check + enqueue in write() against finish(): once finish() has
        # switched the state, nothing can be enqueued behind the stop marker and be forgotten.
        self._lock = threading.Lock()
        self._finish_lock = threading.Lock()
        self._state = _NEW
        self._thread: threading.Thread | None = None
        self._file: BinaryIO | None = None
        self._writer: ChunkWriter | None = None
        # Touched by the writer thread only (reads from other threads are snapshots).
        self._channels: dict[str, int] = {}
        self._next_seq: dict[str, int] = {}
        self._own = None if own_keys is None else frozenset(own_keys)
        self.max_foreign_channels = max_foreign_channels
        self.max_foreign_topic_bytes = max_foreign_topic_bytes
        self._foreign_channels = 0
        self._foreign_topic_bytes = 0   # characters of the foreign channels' topics
        self._refused_channels: set[str] = set()   # reasons already logged (once each: a log line per message
                                                   # of a flood of new keys, each up to 64 KB, would fill the disk)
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
            writer = ChunkWriter(fh, chunk_size=self.chunk_size, compression=self.compression)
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
        self._check_disk()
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
            if self._state != _RUNNING or self._error is not None or self._disk_low:
                self._dropped += 1
                return False
            size = len(payload) + len(key)
            if self._bytes_accepted - self._bytes_done + size > self.max_queue_bytes:
                self._dropped += 1
                return False
            if len(self._queue) >= self.max_queue:
                self._dropped += 1
                return False
            self._queue.append(item)
            self._bytes_accepted += size
            if len(self._queue) == self.BATCH:
                self._wake.set()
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
                # written (write() accepts nothing more once the state has changed).
                with self._lock:
                    self._queue.append(_STOP)
                self._wake.set()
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
            messages_durable=self._durable, dropped=self._dropped, queued=len(self._queue),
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
        idle = min(self.BATCH_WAIT_S, interval)
        try:
            while not stop:
                # Sleep for a batch (woken sooner by a long backlog or finish()), at most until the open chunk
                # is due.  A message waits here up to ``idle``; the chunk's deadline is anchored on accept times.
                timeout = idle if oldest is None else min(idle, max(0.0, oldest + interval - time.monotonic()))
                if not q:
                    self._wake.wait(timeout)
                self._wake.clear()
                # Take what is queued, but check the deadline per message so a steady stream that never
                # empties the queue is still flushed on time.
                while q:
                    item = q.popleft()
                    if item is _STOP:
                        stop = True
                        break
                    in_flight = 1
                    self._add(item)
                    in_flight = 0
                    self._bytes_done += len(item[1]) + len(item[0])
                    if oldest is None:
                        oldest = max(item[5], last_flush)
                    if time.monotonic() - oldest >= interval:
                        break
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
            foreign = self._own is not None and key not in self._own
            if len(self._channels) >= _MAX_CHANNELS:
                self._refuse_channel(key, f"more than {_MAX_CHANNELS} keys")
                return
            if foreign and (self._foreign_channels >= self.max_foreign_channels
                            or self._foreign_topic_bytes + len(key) > self.max_foreign_topic_bytes):
                self._refuse_channel(key, f"more than {self.max_foreign_channels} keys (or "
                                          f"{self.max_foreign_topic_bytes} characters of them) that are not the run's")
                return
            if foreign:
                self._foreign_channels += 1
                self._foreign_topic_bytes += len(key)
            # Channels are created lazily; the channel record lands in the same chunk as the first
            # message, so a recovered file never has a message without its channel.
            cid = writer.register_channel(key, MESSAGE_ENCODING)
            self._channels[key] = cid
            self._next_seq[key] = 0
        if seq is None:
            seq = self._next_seq[key]
            self._next_seq[key] = (seq + 1) & _U32
        writer.add_message(cid, log_ns, payload, pub_ns, int(seq) & _U32)
        self._written += 1
        self._payload_bytes += len(payload)
        # Chunks reach the file as they fill, not only at flushes: check the disk every so often in
        # between too, so what lands after the check trips is at most this plus the queue's bound.
        self._since_check += len(payload)
        if self._since_check >= self.DISK_CHECK_BYTES:
            self._check_disk()

    def _refuse_channel(self, key: str, why: str) -> None:
        """A message on a new key that gets no channel: dropped and counted; each reason logged once."""
        self._count_drops(1)
        if why not in self._refused_channels:
            self._refused_channels.add(why)
            log.warning("MCAP recorder: %s; dropping the messages of further new ones (first: %.80s)", why, key)

    def _flush(self) -> None:
        assert self._writer is not None and self._file is not None
        t0 = time.monotonic()
        self._writer.flush()   # closes the open chunk (if it has messages) and flushes the stream
        self._sync(self._file)
        self._durable = self._written
        self._flushes += 1
        self._file_bytes = self._file.tell()
        self._check_disk()
        if self.on_flush is not None:
            info = FlushInfo(self._durable, self._file_bytes, time.monotonic() - t0, self._flushes)
            try:
                self.on_flush(info)
            except Exception:  # noqa: BLE001 - a bad callback must not stop the recording
                log.exception("MCAP recorder on_flush callback failed")

    DISK_CHECK_BYTES = 64 * 1024 * 1024
    # The writer thread's batches: it wakes this often (s) while messages come, or once this many wait.
    BATCH_WAIT_S = 0.05
    BATCH = 512

    def _check_disk(self) -> None:
        self._since_check = 0
        if self.min_free_bytes <= 0 or self._disk_low:
            return
        try:
            free = shutil.disk_usage(self.path.parent).free
        except OSError:
            return  # cannot tell: keep recording (a full disk still ends in a writer error, counted)
        if free < self.min_free_bytes:
            self._disk_low = True
            log.error("MCAP recorder %s: only %d MiB free on its disk (it keeps %d MiB free): recording stopped, "
                      "every further message is dropped and counted", self.path, free >> 20, self.min_free_bytes >> 20)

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
                item = self._queue.popleft()
            except IndexError:
                return n
            if item is not _STOP:
                n += 1
