"""``recover``: rewrite any readable file (unfinished or finished) as a finished one."""

from __future__ import annotations

import os
import struct
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, BinaryIO

from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Header, Metadata, Schema
from mcap.writer import Writer

from supcov.mcap_io.records import _COMPRESSION, _FRAME, LIBRARY, _open_checked, _tail_is_footer
from supcov.mcap_io.scan import _iter_scan, _scan_layout, _ScanCounters
from supcov.mcap_io.segments import recording_segments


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

    A recording in several segments (``src`` the first one or a run folder) becomes one
    file: the segments' messages one segment after the other, one channel per topic, the
    merged metadata (:func:`supcov.mcap_io.read_metadata`) instead of each file's, and
    ``segments`` in the ``recovery`` record.  ``src_finished`` is then true only if every
    segment was finished; the counters are sums over the segments.
    """
    dst = Path(dst)
    segments = recording_segments(src)
    for seg in segments:
        if dst.exists() and seg.exists() and os.path.samefile(seg, dst):
            raise ValueError(f"recover: source and destination are the same file: {seg}")
    if dst.exists() and not overwrite:
        raise FileExistsError(17, "recover destination already exists (pass overwrite=True)", str(dst))
    handles = [_open_checked(seg) for seg in segments]
    try:
        return _recover(segments, handles, dst, compression, chunk_size)
    finally:
        for fh, _ in handles:
            fh.close()


def _most_used_compression(fh: BinaryIO, layout, counts: Counter) -> None:
    for fr in layout.frames:
        if fr.opcode == Opcode.CHUNK:
            fh.seek(fr.offset + _FRAME.size + 8 + 8 + 8 + 4)
            (n,) = struct.unpack("<I", fh.read(4))
            counts[fh.read(n).decode("utf-8", "replace") or "none"] += 1


def _recover(segments: list[Path], handles: list[tuple[BinaryIO, int]], dst: Path, compression: str | None,
             chunk_size: int) -> RecoverStats:
    multi = len(segments) > 1
    finished = [_tail_is_footer(fh, size) for fh, size in handles]
    layouts = [_scan_layout(fh, size) for fh, size in handles]
    if compression is None:
        counts0: Counter = Counter()
        for (fh, _), layout in zip(handles, layouts):
            _most_used_compression(fh, layout, counts0)
        compression = counts0.most_common(1)[0][0] if counts0 else "zstd"
        if compression not in _COMPRESSION:
            compression = "zstd"
    if compression not in _COMPRESSION:
        raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
    merged_meta = None
    if multi:
        from supcov.mcap_io.reader import read_metadata  # the reader sits beside this module

        merged_meta = read_metadata(segments[0])  # also refuses segments of another run
    tmp = dst.with_name(dst.name + ".partial")
    counters = _ScanCounters()
    n_msgs = n_meta = n_att = 0
    header_library = LIBRARY
    profile = ""
    channels_by_topic: dict[tuple, int] = {}   # across segments: one channel per topic (multi only)
    n_schemas = 0
    with open(tmp, "wb") as out:
        try:
            writer = Writer(out, chunk_size=chunk_size, compression=_COMPRESSION[compression][0],
                            enable_data_crcs=True)
            started = False
            for s, ((fh, _), layout) in enumerate(zip(handles, layouts)):
                schema_ids: dict[int, int] = {}
                channel_ids: dict[int, int] = {}
                for _, rec in _iter_scan(fh, layout, counters):
                    if isinstance(rec, Header):
                        if s == 0:
                            # Keep the original profile; note the rewrite in the library string.
                            profile = rec.profile
                            header_library = rec.library if "recovered by" in rec.library else \
                                f"{rec.library} (recovered by {LIBRARY})"
                        continue
                    if not started:
                        writer.start(profile=profile, library=header_library)
                        started = True
                        for name, md in (merged_meta or {}).items():
                            writer.add_metadata(name, md)
                            n_meta += 1
                    if isinstance(rec, Schema):
                        if rec.id not in schema_ids and rec.id != 0:
                            schema_ids[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
                            n_schemas += 1
                    elif isinstance(rec, Channel):
                        if rec.id not in channel_ids:
                            sid = 0 if rec.schema_id == 0 else schema_ids.get(rec.schema_id)
                            if sid is None:
                                counters.corrupt_records += 1  # its schema was lost
                                continue
                            ident = (rec.topic, rec.message_encoding, sid, tuple(sorted(rec.metadata.items())))
                            cid = channels_by_topic.get(ident) if multi else None
                            if cid is None:
                                cid = writer.register_channel(
                                    topic=rec.topic, message_encoding=rec.message_encoding, schema_id=sid,
                                    metadata=dict(rec.metadata))
                                channels_by_topic[ident] = cid
                            channel_ids[rec.id] = cid
                    elif isinstance(rec, Metadata):
                        if not multi:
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
            recovery = {
                "source": segments[0].name, "source_finished": str(all(finished)).lower(),
                "messages": str(n_msgs), "truncated_bytes": str(sum(la.truncated_bytes for la in layouts)),
                "corrupt_chunks": str(counters.corrupt_chunks),
                "orphan_messages": str(counters.orphan_messages), "library": LIBRARY,
            }
            if multi:
                recovery["segments"] = ", ".join(seg.name for seg in segments)
            writer.add_metadata("recovery", recovery)
            writer.finish()
            out.flush()
            os.fsync(out.fileno())
        except BaseException:
            out.close()
            tmp.unlink(missing_ok=True)
            raise
    os.replace(tmp, dst)
    return RecoverStats(
        src_finished=all(finished), messages=n_msgs, channels=len(set(channels_by_topic.values())),
        schemas=n_schemas, metadata=n_meta, attachments=n_att, chunks_read=counters.chunks,
        corrupt_chunks=counters.corrupt_chunks, corrupt_records=counters.corrupt_records,
        orphan_messages=counters.orphan_messages, truncated_bytes=sum(la.truncated_bytes for la in layouts),
        src_bytes=sum(size for _, size in handles), dst_bytes=dst.stat().st_size)
