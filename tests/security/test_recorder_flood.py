"""A flood of large payloads cannot make the recorder hold unbounded memory: beyond its byte bound it drops and counts."""

from __future__ import annotations

import threading

import pytest

from supcov.mcap_io import McapRecorder, read_records

MIB = 1024 * 1024


@pytest.mark.timeout(60)
def test_queued_payload_bytes_are_bounded_and_the_excess_is_dropped_and_counted(tmp_path):
    """Before: only the message count (100,000) bounded the writer's queue, so a stranger's flood of payloads
    of up to 64 MiB each (the wire's limit; the recorder records every key of the run, garbage included)
    could pile up 100,000 × 64 MiB in the recorder while its writer thread compressed the first one."""
    path = tmp_path / "flood.mcap"
    rec = McapRecorder(path, {"supcov": {"run_id": "flood"}}, fsync=False, max_queue_bytes=MIB)
    # Hold the writer thread inside its first message, as a slow disk or a long compression would: what is
    # queued meanwhile, that message included, is what the bound is about.
    entered, release = threading.Event(), threading.Event()
    add = rec._add

    def slow_add(item):
        entered.set()
        assert release.wait(30), "the test never released the writer"
        add(item)

    rec._add = slow_add
    rec.start()
    try:
        payload = bytes(300 * 1024)
        assert rec.write("supcov/flood/x", payload, 1)
        assert entered.wait(30), "the writer thread never took the first message"
        accepted = [rec.write("supcov/flood/x", payload, 2 + n) for n in range(9)]
    finally:
        release.set()
        stats = rec.finish()
    # 1 MiB holds three payloads of 300 KiB (the one being written counts): two more, then drops.
    assert accepted == [True, True] + [False] * 7
    assert stats.dropped == 7 and stats.error is None
    assert len(list(read_records(path))) == 3


@pytest.mark.timeout(60)
def test_a_recording_stops_before_the_disk_is_full_and_counts_what_it_drops(tmp_path):
    """Before: every payload the recorder accepted was written, so a flood on an insecure bus filled the disk
    of every process on the machine.  Now the recorder keeps ``min_free_bytes`` free: with more asked than
    the disk has, it stops at its next check — here after the first flush — and the file still finishes."""
    import shutil

    total = shutil.disk_usage(tmp_path).total
    flushed = threading.Event()
    path = tmp_path / "disk.mcap"
    rec = McapRecorder(path, {"supcov": {"run_id": "disk"}}, fsync=False, flush_interval_s=0.05,
                       on_flush=lambda info: flushed.set())
    # The writer thread is held inside the first message until the disk has turned "low": otherwise its
    # first flush (and disk check) comes 0.05 s after that message whether or not this thread has run
    # meanwhile, and a test thread descheduled that long saw the later writes accepted.
    entered, release = threading.Event(), threading.Event()
    add = rec._add

    def held_add(item):
        entered.set()
        assert release.wait(30), "the test never released the writer"
        add(item)

    rec._add = held_add
    rec.start()
    try:
        assert rec.write("supcov/disk/x", b"first", 1)
        assert entered.wait(30), "the writer thread never took the first message"
        rec.min_free_bytes = total + 1   # the disk is now "low", as it would be after a flood
        release.set()
        assert flushed.wait(30), "no flush"
        later = [rec.write("supcov/disk/x", b"x" * 100, 2 + n) for n in range(5)]
    finally:
        release.set()
        stats = rec.finish()
    assert later == [False] * 5
    assert stats.dropped == 5 and stats.finished and stats.error is None
    assert [r.payload for r in read_records(path)] == [b"first"]

    # Low at the start already: nothing is taken, and the file is still a valid, finished recording.
    path2 = tmp_path / "full.mcap"
    with McapRecorder(path2, {"supcov": {"run_id": "disk"}}, fsync=False, min_free_bytes=total + 1) as rec2:
        assert not rec2.write("supcov/disk/x", b"x", 1)
    assert rec2.stats.dropped == 1 and rec2.stats.finished
    assert list(read_records(path2)) == []
