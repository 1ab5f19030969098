"""Segments: one recording in several files, written across recorder restarts, read as one.

Naming.  The first segment is the file the recorder was given (``run.mcap``); a
recorder restarted with ``--continue`` writes the next free
``<stem>.seg<N><suffix>`` beside it (``run.seg1.mcap``, ``run.seg2.mcap``, ...,
N from 1, in the order they were written).  Nothing is ever overwritten: a
segment file is created exclusively, and an earlier segment, finished or not
(a killed recorder's), stays as it is.  Each later segment carries a ``segment``
metadata record (``index``, ``first``, ``previous``).

Reading.  :func:`recording_segments` turns what a user gives (the first segment,
or a run folder holding ``run.mcap``) into the ordered list of segment files;
the readers of this package read them in that order as one recording.  Every
segment must belong to the same run (``supcov/run_id`` metadata): a stray file
of another run beside it is an error that names it, never silently mixed in.

Gaps.  Between two segments the recorder was down: :func:`segment_gaps` reports
each boundary (wall time from the earlier segment's last message to the later
one's first) and, per key, the messages missing by their publishers' sequence
numbers, through a ``seq_of(payload) -> int | None`` the caller supplies (this
package does not decode payloads).  Messages of an unflushed chunk lost with a
killed recorder show up there too: they are missing from the files.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from supcov.mcap_io.records import McapFormatError

FIRST_SEGMENT = "run.mcap"   # the recording in a run folder written by `supcov run`
NOT_A_RUN_FOLDER = f"is a directory, not a run folder (no {FIRST_SEGMENT} in it)"
_INFIX = ".seg"


def input_problem(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` is not a recording to read, in one line naming it (missing, or a folder without
    run.mcap), or None; checked by the commands that read one before they start."""
    p = Path(path)
    if p.is_dir() and not (p / FIRST_SEGMENT).is_file():
        return f"{path}: {NOT_A_RUN_FOLDER}"
    if not p.exists():
        return f"no such file: {path}"
    return None


class SegmentError(McapFormatError):
    """The segments of a recording do not fit together (another run's file, a missing first segment)."""


def segment_path(first: str | os.PathLike[str], index: int) -> Path:
    """Segment ``index`` of the recording whose first segment is ``first`` (index 0 is ``first`` itself)."""
    first = Path(first)
    if index < 0:
        raise ValueError(f"segment index must be ≥ 0, got {index}")
    return first if index == 0 else first.with_name(f"{first.stem}{_INFIX}{index}{first.suffix}")


def later_segments(first: Path) -> list[tuple[int, Path]]:
    """(index, path) of the later segments that exist beside ``first``, by index."""
    pattern = _segment_pattern(first)
    out = []
    try:
        names = os.listdir(first.parent if str(first.parent) else ".")
    except FileNotFoundError:
        return []
    for name in names:
        m = pattern.match(name)
        if m:
            out.append((int(m.group(1)), first.with_name(name)))
    return sorted(out)


def is_segment_name(first: str | os.PathLike[str], path: str | os.PathLike[str]) -> bool:
    """True if ``path`` is named (and placed) as a later segment of the recording starting at ``first``."""
    first, path = Path(first), Path(path)
    if os.path.abspath(first.parent) != os.path.abspath(path.parent):
        return False
    return _segment_pattern(first).match(path.name) is not None


def _segment_pattern(first: Path) -> re.Pattern[str]:
    return re.compile(re.escape(first.stem + _INFIX) + r"([1-9][0-9]*)" + re.escape(first.suffix) + r"\Z")


def first_segment(path: str | os.PathLike[str]) -> Path:
    """The first segment of what a user named: a run folder means its ``run.mcap``."""
    path = Path(path)
    if path.is_dir():
        first = path / FIRST_SEGMENT
        if not first.exists():
            raise IsADirectoryError(21, NOT_A_RUN_FOLDER, str(path))
        return first
    return path


def recording_segments(path: str | os.PathLike[str]) -> list[Path]:
    """The files of a recording in order: the first segment, then ``<stem>.segN<suffix>`` by N.

    :param path: the first segment, or a run folder (its ``run.mcap``).  A later segment
        given directly is read alone.
    :raises FileNotFoundError: no such file.
    :raises IsADirectoryError: a folder without ``run.mcap``.
    """
    first = first_segment(path)
    if not first.exists():
        raise FileNotFoundError(2, "no such file", str(first))
    return [first] + [p for _, p in later_segments(first)]


def next_segment(first: str | os.PathLike[str]) -> tuple[int, Path]:
    """(index, path) of the segment a continuing recorder writes: ``first`` if it does not exist yet,
    else the one after the highest existing index (a hole in the numbering is never filled)."""
    first = Path(first)
    if not first.exists():
        return 0, first
    later = later_segments(first)
    index = later[-1][0] + 1 if later else 1
    return index, segment_path(first, index)


def check_same_run(segments: Sequence[Path], metas: Sequence[Mapping[str, Mapping[str, str]]]) -> None:
    """Every segment must carry the first one's run id: refuse, naming the file, otherwise."""
    run0 = metas[0].get("supcov", {}).get("run_id") if metas else None
    for p, meta in zip(segments[1:], metas[1:]):
        run = meta.get("supcov", {}).get("run_id")
        if run != run0:
            raise SegmentError(f"{p}: segment of run {run!r}, but {segments[0].name} is of run {run0!r}: "
                               f"not one recording (move the stray file away)")


# Counters of the recorder's final "recorder" record that add up over segments.
_SUMMED = ("messages_written", "payload_bytes", "dropped")


def merge_segment_metadata(segments: Sequence[Path],
                           metas: Sequence[Mapping[str, Mapping[str, str]]]) -> dict[str, dict[str, str]]:
    """One recording's metadata from its segments'.

    Records merge in segment order (later keys win), except: the ``recorder`` record's
    counters (messages written, payload bytes, dropped) are summed over the segments
    that have one (a killed segment has none: its drops are unknown, said by
    ``segments_unfinished``); the per-file ``segment`` records are replaced by one
    ``segments`` record (count, files, unfinished ones).
    """
    out: dict[str, dict[str, str]] = {}
    sums = {k: 0 for k in _SUMMED}
    with_recorder = 0
    for meta in metas:
        for name, rec in meta.items():
            if name == "segment":
                continue
            out.setdefault(name, {}).update(rec)
        rec = meta.get("recorder")
        if rec:
            with_recorder += 1
            for k in _SUMMED:
                try:
                    sums[k] += int(rec.get(k, "0") or 0)
                except ValueError:
                    pass
    if len(segments) > 1:
        if "recorder" in out:
            out["recorder"].update({k: str(v) for k, v in sums.items()})
            out["recorder"]["segments_reporting"] = str(with_recorder)
        out["segments"] = {"count": str(len(segments)), "files": ", ".join(p.name for p in segments)}
    return out


@dataclass
class KeyLoss:
    """Messages of one key missing at one boundary, by its publisher's sequence numbers."""

    key: str
    lost: int                 # messages missing (sequence numbers never recorded)
    last_seq: int | None      # last sequence recorded before the boundary (None: none before)
    first_seq: int            # first sequence recorded after it


@dataclass
class Gap:
    """The recorder was down between two segments."""

    before: str               # file name of the earlier segment
    after: str                # file name of the later segment
    end_ns: int | None        # log time of the earlier segment's last message (None: it has none)
    start_ns: int | None      # log time of the later segment's first message
    keys: list[KeyLoss] = field(default_factory=list)   # keys that lost messages, most first
    unknown_keys: int = 0     # keys recorded after the gap whose payloads carry no sequence number

    @property
    def duration_s(self) -> float | None:
        if self.end_ns is None or self.start_ns is None:
            return None
        return (self.start_ns - self.end_ns) / 1e9

    @property
    def lost(self) -> int:
        return sum(k.lost for k in self.keys)

    def as_dict(self) -> dict:
        return {"before": self.before, "after": self.after, "end_ns": self.end_ns, "start_ns": self.start_ns,
                "duration_s": self.duration_s, "lost": self.lost, "unknown_keys": self.unknown_keys,
                "keys": {k.key: {"lost": k.lost, "last_seq": k.last_seq, "first_seq": k.first_seq}
                         for k in self.keys}}


@dataclass
class _Edges:
    """Per key: (log ns, payload) of the earliest and the latest message of one segment."""

    first: dict[str, tuple[int, bytes]] = field(default_factory=dict)
    last: dict[str, tuple[int, bytes]] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None

    def add(self, key: str, payload: bytes, log_ns: int) -> None:
        f = self.first.get(key)
        if f is None or log_ns < f[0]:
            self.first[key] = (log_ns, payload)
        lt = self.last.get(key)
        if lt is None or log_ns >= lt[0]:
            self.last[key] = (log_ns, payload)
        self.start_ns = log_ns if self.start_ns is None else min(self.start_ns, log_ns)
        self.end_ns = log_ns if self.end_ns is None else max(self.end_ns, log_ns)


def segment_gaps(segments: Sequence[Path], messages_of: Callable[[Path], Iterable[tuple[str, bytes, int]]],
                 seq_of: Callable[[bytes], int | None]) -> list[Gap]:
    """One :class:`Gap` per boundary between consecutive segments.

    :param messages_of: ``(key, payload, log ns)`` of one segment file, any order.
    :param seq_of: the publisher's sequence number of a payload, or None if it has none.

    A key's loss at a boundary is ``first_seq_after − last_seq_before − 1`` where the last
    sequence is the newest recorded in any earlier segment (a key silent in one segment
    is compared across it); a key first recorded after the boundary with sequence n > 0
    lost n.  A sequence that went down (a publisher restarted) counts nothing.
    """
    gaps: list[Gap] = []
    last_seen: dict[str, int] = {}     # key -> newest sequence recorded so far
    prev: _Edges | None = None
    prev_name = ""
    for p in segments:
        edges = _Edges()
        for key, payload, log_ns in messages_of(p):
            edges.add(key, payload, log_ns)
        if prev is not None:
            gap = Gap(before=prev_name, after=p.name, end_ns=prev.end_ns, start_ns=edges.start_ns)
            for key, (_, payload) in edges.first.items():
                first = seq_of(payload)
                if first is None:
                    gap.unknown_keys += 1
                    continue
                last = last_seen.get(key)
                lost = first if last is None else first - last - 1
                if lost > 0:
                    gap.keys.append(KeyLoss(key, lost, last, first))
            gap.keys.sort(key=lambda k: (-k.lost, k.key))
            gaps.append(gap)
        for key, (_, payload) in edges.last.items():
            s = seq_of(payload)
            if s is not None:
                last_seen[key] = s
        prev, prev_name = edges, p.name
    return gaps


def merge_by_log_time(iterators: Iterable[Iterator], key: Callable) -> Iterator:
    """Merge per-segment streams already in log-time order; ties keep segment order."""
    import heapq

    return heapq.merge(*iterators, key=key)
