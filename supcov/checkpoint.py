"""Durable state of a role: checkpoints and an input journal in a private state directory.

A role started with ``--state-dir DIR`` writes what it needs to come back whole into
``DIR`` (mode 0700): a *checkpoint* (the role's state, written alternately into two slot
files with a sequence number and a CRC-32, each with one ``pwrite`` on a file kept open, so
a process killed mid-write leaves the other slot's checkpoint intact and no file is created
or renamed per checkpoint) and, for the supervisor, a *journal* of every input it
accepted and every step it took since that checkpoint (appended with one ``write`` per
record, so a SIGKILL loses at most the record being written, which the reader skips).

Nothing in these files comes from the bus unchecked: the journal holds messages the
role had already decoded and judged, and a checkpoint names the run, the scenario (its
SHA-256), the seed and the strategy it belongs to; one of another run is refused.
The files are read with :mod:`pickle`, so the directory must be as private as the
process itself (it is created 0700; a file there could run code as the role).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import struct
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

_LEN = struct.Struct(">I")
_SLOT = struct.Struct(">4sQII")   # magic, sequence number, length, CRC-32 of the body
_MAGIC = b"SCK1"
MAX_RECORD = 64 * 1024 * 1024  # bytes; a longer length prefix is a torn or foreign file


class CheckpointError(Exception):
    """A checkpoint that exists but cannot be used (another run's, unreadable)."""


@dataclass(frozen=True)
class Identity:
    """What a checkpoint must match to be resumed: the same run, scenario, seed, strategy and time mode, and
    a supcov of the same wire schema (the state holds its messages: an older one's cannot be restored)."""

    run_id: str
    role: str
    name: str
    scenario_sha: str
    seed: int
    strategy: str
    mode: str
    wire_schema: int | None = None   # None in a checkpoint written before it was kept


def scenario_sha(source: str) -> str:
    return hashlib.sha256(source.encode("utf-8")).hexdigest()


class StateDir:
    """One role's files in a state directory: ``<stem>.ckpt`` and ``<stem>.journal``."""

    def __init__(self, root: str | Path, ident: Identity):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True, mode=0o700)
        self.ident = ident
        stem = ident.role + (("-" + ident.name.replace("/", "-")) if ident.name else "")
        self.stem = stem
        self.slots = (self.root / f"{stem}.ckpt.0", self.root / f"{stem}.ckpt.1")
        self._slot_fd: list[int | None] = [None, None]
        self.seq = 0             # sequence number of the newest checkpoint (in slot seq % 2)
        self.gen = 0             # the journal that goes with the newest checkpoint: <stem>.journal.<gen>
        self._fd: int | None = None
        self.writes = 0          # checkpoints written
        self.write_s = 0.0       # s of wall time spent writing them
        self.last_size = 0       # bytes of the newest checkpoint
        self.journal_bytes = 0   # bytes appended to the journal since the newest checkpoint
        self.appends = 0         # journal records appended (all journals of this process)
        self.append_bytes = 0
        self.append_s = 0.0      # s of wall time spent appending them

    # --- checkpoint -------------------------------------------------------
    def save(self, state: dict[str, Any]) -> None:
        """Write a checkpoint into the slot not holding the newest one (one ``pwrite``)."""
        t0 = time.perf_counter()
        body = pickle.dumps({"ident": self.ident, "state": state}, protocol=pickle.HIGHEST_PROTOCOL)
        seq = self.seq + 1
        slot = seq % 2
        fd = self._slot_fd[slot]
        if fd is None:
            fd = self._slot_fd[slot] = os.open(self.slots[slot], os.O_RDWR | os.O_CREAT, 0o600)
        os.pwrite(fd, _SLOT.pack(_MAGIC, seq, len(body), zlib.crc32(body)) + body, 0)
        self.seq = seq
        self.writes += 1
        self.write_s += time.perf_counter() - t0
        self.last_size = len(body)

    def _read_slot(self, path: Path) -> tuple[int, bytes] | None:
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            return None
        if len(data) < _SLOT.size:
            return None
        magic, seq, n, crc = _SLOT.unpack_from(data)
        body = data[_SLOT.size:_SLOT.size + n]
        if magic != _MAGIC or len(body) != n or zlib.crc32(body) != crc:
            return None  # torn (killed mid-write) or not ours: the other slot holds the previous one
        return seq, body

    def load(self) -> dict[str, Any] | None:
        """The newest intact checkpoint's state, None if there is none; :class:`CheckpointError` if it is
        not this run's (or no slot file is intact)."""
        found = [r for r in map(self._read_slot, self.slots) if r is not None]
        if not found:
            if any(p.exists() for p in self.slots):
                raise CheckpointError(f"{self.slots[0].parent}: no intact checkpoint in {self.stem}.ckpt.*; "
                                      "remove them to start afresh")
            return None
        seq, body = max(found)
        try:
            obj = pickle.loads(body)
            ident, state = obj["ident"], obj["state"]
        except Exception as exc:  # noqa: BLE001 - any damage
            raise CheckpointError(f"{self.stem}.ckpt: unreadable checkpoint ({exc.__class__.__name__})") from None
        self.seq = seq  # the next checkpoint goes into the other slot
        if ident != self.ident:
            diff = [f for f in ("run_id", "scenario_sha", "seed", "strategy", "mode")
                    if getattr(ident, f, None) != getattr(self.ident, f)]
            if not diff and getattr(ident, "wire_schema", None) != self.ident.wire_schema:
                raise CheckpointError(f"{self.root}/{self.stem}.ckpt: written by a supcov of wire schema "
                                      f"{getattr(ident, 'wire_schema', None) or 'before 3'}, this one is "
                                      f"{self.ident.wire_schema}; remove it or use another --state-dir")
            raise CheckpointError(f"{self.root}/{self.stem}.ckpt: a checkpoint of another run (differs in "
                                  f"{', '.join(diff) or 'role'}); remove it or use another --state-dir")
        return state

    # --- side files -------------------------------------------------------
    def blob_path(self, name: str) -> Path:
        return self.root / f"{self.stem}.{name}"

    def put_blob(self, name: str, data: bytes) -> int:
        """``data`` as ``<stem>.<name>``, whole or not at all (written beside it, then renamed over it): for
        state that changes far less often than the checkpoints, which then name it.  Returns its CRC-32,
        for the checkpoint to hold and :meth:`get_blob` to check."""
        t0 = time.perf_counter()
        path = self.blob_path(name)
        tmp = path.with_name(path.name + ".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, data)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        self.write_s += time.perf_counter() - t0
        return zlib.crc32(data)

    def get_blob(self, name: str, crc: int) -> bytes | None:
        """The bytes of :meth:`put_blob`'s ``name`` if they are there and match ``crc``, else None."""
        try:
            data = self.blob_path(name).read_bytes()
        except OSError:
            return None
        return data if zlib.crc32(data) == crc else None

    def drop_blob(self, name: str) -> None:
        try:
            os.unlink(self.blob_path(name))
        except FileNotFoundError:
            pass

    # --- journal ----------------------------------------------------------
    def journal_path(self, gen: int) -> Path:
        return self.root / f"{self.stem}.journal.{gen}"

    def save_with_journal(self, state: dict[str, Any]) -> None:
        """A checkpoint and a new, empty journal after it, safe against a kill at any point.

        The new journal file is created first, the checkpoint naming it replaces the old one
        atomically, and only then is the old journal removed: a restore always finds the
        checkpoint together with exactly the records written after it.
        """
        gen = self.gen + 1
        self.journal_close()
        self._fd = os.open(self.journal_path(gen), os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o600)
        self.save({**state, "journal_gen": gen})
        old, self.gen, self.journal_bytes = self.gen, gen, 0
        try:
            os.unlink(self.journal_path(old))
        except FileNotFoundError:
            pass

    def journal_open(self, gen: int) -> None:
        """Keep appending to journal ``gen`` (after a restore that replayed it)."""
        self.journal_close()
        self.gen = gen
        self._fd = os.open(self.journal_path(gen), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)

    def append(self, record: Any) -> None:
        """One record, one ``write``: in the page cache at once (a killed process loses nothing written)."""
        t0 = time.perf_counter()
        body = pickle.dumps(record, protocol=pickle.HIGHEST_PROTOCOL)
        os.write(self._fd, _LEN.pack(len(body)) + body)
        self.journal_bytes += len(body) + _LEN.size
        self.appends += 1
        self.append_bytes += len(body) + _LEN.size
        self.append_s += time.perf_counter() - t0

    def records(self, gen: int) -> Iterator[Any]:
        """Every complete record of journal ``gen``, in order (a torn last record ends the iteration)."""
        try:
            data = self.journal_path(gen).read_bytes()
        except FileNotFoundError:
            return
        pos = 0
        while pos + _LEN.size <= len(data):
            (n,) = _LEN.unpack_from(data, pos)
            if n > MAX_RECORD or pos + _LEN.size + n > len(data):
                return
            try:
                yield pickle.loads(data[pos + _LEN.size:pos + _LEN.size + n])
            except Exception:  # noqa: BLE001 - a torn record
                return
            pos += _LEN.size + n

    def journal_close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def close(self) -> None:
        self.journal_close()
        for i, fd in enumerate(self._slot_fd):
            if fd is not None:
                os.close(fd)
                self._slot_fd[i] = None

    def cost(self, ticks: int | None = None) -> str:
        """One line for the log: checkpoints (count, size, time per write) and journal records, per tick if given.

        ``supcov bench restart`` reads these lines.
        """
        if not self.writes:
            return "no checkpoint written"
        out = (f"{self.writes} checkpoints, last {self.last_size} bytes, {1e3 * self.write_s / self.writes:.3f} ms "
               f"per write, {1e3 * self.write_s:.1f} ms in all")
        if self.appends:
            out += (f"; journal {self.appends} records, {self.append_bytes} bytes, {1e3 * self.append_s:.1f} ms "
                    "in all")
        if ticks:
            out += f"; {1e3 * (self.write_s + self.append_s) / ticks:.4f} ms per tick over {ticks} ticks"
        return out
