"""``info``: a file summarised like ``ros2 bag info``, finished or not."""

from __future__ import annotations

import os
import struct
from collections import Counter
from collections.abc import Mapping
from datetime import datetime, timezone
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Header, Metadata

from supcov.mcap_io.metadata import merge_metadata as _merge_metadata
from supcov.mcap_io.records import _open_checked, _tail_is_footer
from supcov.mcap_io.scan import _iter_scan, _scan_layout, _ScanCounters
from supcov.mcap_io.segments import check_same_run, merge_segment_metadata, recording_segments

def _counts_fields(compression, chunk_count: int, total: int, counts: dict, encodings: dict, start_ns, end_ns,
                   duration_s: float, metadata) -> dict[str, Any]:
    """The part of ``mcap_info`` that one file and a recording in segments describe alike."""
    return {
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
    }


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
    """Summarise a recording like ``ros2 bag info``; a JSON-serialisable dict.

    Keys: path, file_size_bytes, finished, recovered (read by linear scan), library,
    profile, compression ({name: chunks}), chunk_count, message_count, channel_count,
    start/end as ``*_ns``, ``*_s`` and ``*_iso`` (UTC), duration_s, keys ({topic:
    {count, rate_hz, message_encoding}}; rate = count / duration), metadata, and for
    scanned files truncated_bytes, corrupt_chunks, orphan_messages.

    A recording in several segments (``path`` the first one or a run folder) is summed
    over its files (finished only if every one is; metadata merged as by
    :func:`supcov.mcap_io.read_metadata`) and has ``segments``: one such summary per file,
    without its metadata, in order.
    """
    segments = recording_segments(path)
    if len(segments) == 1:
        return _file_info(segments[0], shown=path)
    parts = [_file_info(seg, shown=seg) for seg in segments]
    metas = [p.pop("metadata") for p in parts]
    check_same_run(segments, metas)
    return _combine(os.fspath(path), parts, merge_segment_metadata(segments, metas))


_SCAN_EXTRA = ("truncated_bytes", "corrupt_chunks", "corrupt_records", "orphan_messages")


def _combine(shown: str, parts: list[dict[str, Any]], metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    counts: dict[str, int] = {}
    encodings: dict[str, str] = {}
    compression: Counter = Counter()
    for p in parts:
        for k, v in p["keys"].items():
            counts[k] = counts.get(k, 0) + v["count"]
            encodings.setdefault(k, v["message_encoding"])
        compression.update(p["compression"])
    starts = [p["start_time_ns"] for p in parts if p["start_time_ns"] is not None]
    ends = [p["end_time_ns"] for p in parts if p["end_time_ns"] is not None]
    start_ns, end_ns = (min(starts), max(ends)) if starts else (None, None)
    total = sum(p["message_count"] for p in parts)
    duration_s = (end_ns - start_ns) / 1e9 if total else 0.0
    finished = all(p["finished"] for p in parts)
    info: dict[str, Any] = {
        "path": shown,
        "file_size_bytes": sum(p["file_size_bytes"] for p in parts),
        "finished": finished,
        "recovered": not finished,
        "library": parts[0]["library"],
        "profile": parts[0]["profile"],
        **_counts_fields(compression, sum(p["chunk_count"] for p in parts), total, counts, encodings, start_ns, end_ns,
                         duration_s, metadata),
    }
    if not finished:
        info.update({k: sum(p.get(k, 0) for p in parts) for k in _SCAN_EXTRA})
    info["segments"] = parts
    return info


# What the mcap library raises on a summary section whose bytes are not what their records declare
# (it checks no CRC there): bad UTF-8 in a string, a length past the end, an index naming a channel
# that is not in the file.
_SUMMARY_ERRORS = (McapError, ValueError, KeyError, IndexError, EOFError, struct.error, OverflowError, MemoryError)


def _summary_info(fh) -> tuple | str | None:
    """A finished file's counts from its summary section; None without statistics; the reason as a str
    when the section does not parse."""
    try:
        fh.seek(0)
        reader = SeekingReader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return None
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
    except _SUMMARY_ERRORS as exc:
        return f"{type(exc).__name__}: {str(exc)[:160]}"
    return header, counts, encodings, compression, total, start_ns, end_ns, metadata, st.chunk_count


def _file_info(path: str | os.PathLike[str], *, shown: str | os.PathLike[str]) -> dict[str, Any]:
    fh, size = _open_checked(path)
    with fh:
        finished = _tail_is_footer(fh, size)
        got = _summary_info(fh) if finished else None
        if isinstance(got, str):
            # A footer but a summary section that does not parse (a crafted or damaged file): it is
            # counted like an unfinished file, by scanning its chunks, and says why.
            finished, got, summary_error = False, None, got
        else:
            summary_error = None
        if got is not None:
            header, counts, encodings, compression, total, start_ns, end_ns, metadata, chunk_count = got
            extra: dict[str, Any] = {}
        else:
            header = None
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
            if summary_error is not None:
                extra["corrupt_summary"] = summary_error
    duration_s = (end_ns - start_ns) / 1e9 if total else 0.0
    info: dict[str, Any] = {
        "path": os.fspath(shown),
        "file_size_bytes": size,
        "finished": finished,
        "recovered": not finished,
        "library": header.library if header else None,
        "profile": header.profile if header else None,
        **_counts_fields(compression, chunk_count, total, counts, encodings, start_ns, end_ns, duration_s, metadata),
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
        why = (f"its summary section is corrupt ({info['corrupt_summary']})" if info.get("corrupt_summary")
               else "recorder stopped abruptly")
        row("Status", f"NOT finished ({why}); recovered by linear scan: {', '.join(details)}")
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
    segments = info.get("segments") or []
    if segments:
        row("Segments", f"{len(segments)} files, read in this order as one recording:")
        for s in segments:
            state = "finished" if s["finished"] else (f"NOT finished ({s['chunk_count']} complete chunks, "
                                                      f"{s.get('truncated_bytes', 0)} B torn tail ignored)")
            span = "-" if s["start_time_ns"] is None else f"{s['start_time_iso'] or '?'} + {s['duration_s']:.3f} s"
            lines.append(f"  {s['path']}: {s['message_count']} messages, {_human_bytes(s['file_size_bytes'])}, "
                         f"{span}, {state}")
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
