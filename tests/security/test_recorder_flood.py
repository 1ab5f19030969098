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
