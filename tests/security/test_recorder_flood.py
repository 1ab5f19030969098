"""A flood of large payloads cannot make the recorder hold unbounded memory: beyond its byte bound it drops and counts."""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import pytest

from supcov.mcap_io import McapRecorder, read_records

MIB = 1024 * 1024
REPO = Path(__file__).resolve().parents[2]


def hold_writer(rec: McapRecorder) -> tuple[threading.Event, threading.Event]:
    """Hold ``rec``'s writer thread inside its first message, as a slow disk or a long compression would.

    Returns (entered, release): ``entered`` is set once the writer holds a message; it goes on when the test
    sets ``release``.  Call before ``rec.start()``.
    """
    entered, release = threading.Event(), threading.Event()
    add = rec._add

    def held_add(item):
        entered.set()
        assert release.wait(30), "the test never released the writer"
        add(item)

    rec._add = held_add
    return entered, release


@pytest.mark.timeout(60)
def test_queued_payload_bytes_are_bounded_and_the_excess_is_dropped_and_counted(tmp_path):
    """Before: only the message count (100,000) bounded the writer's queue, so a stranger's flood of payloads
    of up to 64 MiB each (the wire's limit; the recorder records every key of the run, garbage included)
    could pile up 100,000 × 64 MiB in the recorder while its writer thread compressed the first one."""
    path = tmp_path / "flood.mcap"
    rec = McapRecorder(path, {"supcov": {"run_id": "flood"}}, fsync=False, max_queue_bytes=MIB)
    # Hold the writer thread inside its first message, as a slow disk or a long compression would: what is
    # queued meanwhile, that message included, is what the bound is about.
    entered, release = hold_writer(rec)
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
    entered, release = hold_writer(rec)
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


# --- strangers' keys ---------------------------------------------------------------------------------------
# A plain-bus recorder records every key of the run, a stranger's too (supcov/<run>/** is one wildcard), and
# Zenoh delivers keys of up to about 64 KB (measured with eclipse-zenoh 1.10: 60,000 characters arrived; a
# put beyond the 64 KB batch panicked the publisher's own session).

def _recorder_node(tmp_path):
    """The recorder role on tests/data/tiny.toml with a fake Zenoh node: _on_sample is Zenoh's callback."""
    sys.path.insert(0, str(REPO / "tests"))
    from fake_zenoh import FakeNode

    from recorder.node import RecorderNode
    from supcov.node import NodeConfig, Runtime

    class Node(FakeNode):
        def subscribe(self, key, cb, **kw):
            pass

    rt = Runtime(NodeConfig(scenario=str(REPO / "tests" / "data" / "tiny.toml"), run_id="r", mode="lockstep"),
                 "recorder")
    return RecorderNode(rt, Node(), tmp_path / "run.mcap", 0.5, "zstd")


@pytest.mark.timeout(120)
def test_strangers_keys_take_neither_the_runs_channels_nor_unbounded_memory(tmp_path, monkeypatch):
    """Before: every new key got a channel until MCAP's 65,535, first come first served, so a stranger's flood
    of distinct keys (65,000 puts a second of short keys from one Python client) took them all and every key
    of the run not yet seen was dropped; and keys of 8,000 characters put for 6 s on a live run of tiny (26,792
    puts) took the recorder from 75 to 316 MB and the file to 122 MiB (the summary holds every topic), so
    65,535 of 64 KB would hold 4 GB.  Now the run's own keys always get a channel; the others at most 1,024
    channels and 1 MiB of topics, the rest dropped and counted.  (The MCAP limit is lowered here to 3,000 keys,
    so that the test fills it in a second.)"""
    import supcov.mcap_io.writer as writer_mod
    from supcov.keys import Keys, published_keys

    monkeypatch.setattr(writer_mod, "_MAX_CHANNELS", 3000)
    node = _recorder_node(tmp_path)
    own = published_keys(Keys(run="r"), [("t0", 3)])
    try:
        for n in range(3000):   # first come: a stranger's keys before most of the run's (late ones, e.g. stats)
            node._on_sample(f"supcov/r/junk/{n}", b"")
        for n in range(40):     # long ones: 40 × 60 kB
            node._on_sample(f"supcov/r/long/{n}/" + "a" * 60_000, b"")
        for key in own:
            node._on_sample(key, b"\x80")
    finally:
        stats = node.mcap.finish()
    topics = [r.key for r in read_records(tmp_path / "run.mcap")]
    assert set(own) <= set(topics), sorted(set(own) - set(topics))[:5]
    foreign = [t for t in topics if t not in own]
    assert len(foreign) <= 1024 and sum(map(len, foreign)) <= MIB, (len(foreign), sum(map(len, foreign)))
    assert stats.dropped == 3040 - len(foreign) and stats.error is None


@pytest.mark.timeout(60)
def test_queued_key_bytes_count_against_the_queue_bound(tmp_path):
    """Before: only payload bytes counted, so empty payloads on 60 kB keys queued 100,000 × 60 kB = 6 GB behind
    a slow writer.  Now a queued message's key counts as its payload does."""
    path = tmp_path / "keys.mcap"
    rec = McapRecorder(path, {"supcov": {"run_id": "keys"}}, fsync=False, max_queue_bytes=MIB)
    entered, release = hold_writer(rec)
    rec.start()
    try:
        key = "supcov/keys/" + "k" * (300 * 1024)
        assert rec.write(key, b"", 1)
        assert entered.wait(30), "the writer thread never took the first message"
        accepted = [rec.write(key, b"", 2 + n) for n in range(9)]
    finally:
        release.set()
        stats = rec.finish()
    assert accepted == [True, True] + [False] * 7
    assert stats.dropped == 7 and stats.error is None


@pytest.mark.parametrize("scenario", ["tiny.toml", "tiny-two-teams.toml"])
def test_the_runs_own_keys_are_the_keys_its_acl_lets_its_processes_publish(scenario):
    """published_keys (the plain-bus recorder's reserved channels) and the secure run's ACL plan name the same
    keys: a key the plan grants but published_keys lacked would compete with strangers' keys for a channel."""
    from supcov.keys import Keys, published_keys
    from supcov.scenario import load_scenario
    from supcov.security.acl import plan, recorded_keys, team_sizes

    sc, keys = load_scenario(str(REPO / "tests" / "data" / scenario)), Keys(run="r")
    ours = published_keys(keys, team_sizes(sc))
    assert sorted(ours) == sorted(recorded_keys(plan(team_sizes(sc), keys))) and len(set(ours)) == len(ours)
