"""supcov.mcap_io: recorder, reader (finished and killed files), info, recover, and an
independent check of the files with the official TypeScript reader (@mcap/core, Node).

The Node tests need ``sh tests/js/install.sh`` and skip, saying so, without it.
"""

from __future__ import annotations

import json
import os
import queue
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import SeekingReader

from supcov import mcap_io
from supcov.mcap_io import (
    McapFormatError,
    McapRecorder,
    Record,
    format_info,
    is_finished,
    mcap_info,
    read_metadata,
    read_records,
    recover,
    run_metadata,
)

pytestmark = pytest.mark.xdist_group("mcap_io")  # one worker: the killed recorder runs once (tests/conftest.py)

REPO = Path(__file__).resolve().parents[2]
JS_DIR = REPO / "tests" / "js"
NODE = shutil.which("node")
WAIT_S = 15.0  # upper bound for any wait on an observable event (noisy 2-core CI)

KEYS = [f"supcov/t0/agent/{i}/pose" for i in range(4)] + ["supcov/t0/supervisor/guidance"]


def write_file(path: Path, n: int = 600, *, compression: str = "zstd", chunk_size: int = 2048,
               seed: int = 1, metadata: dict | None = None) -> list[Record]:
    """Write n messages over KEYS with jittered, partly out-of-order and tied log times.

    Returns the records in write order (= file order); a reader must yield them sorted by log
    time, ties in write order: ``by_log_time(written)``.
    """
    rng = random.Random(seed)
    t0 = 1_700_000_000_000_000_000
    written = []
    with McapRecorder(path, metadata or {}, compression=compression, chunk_size=chunk_size,
                      flush_interval_s=60.0, fsync=False) as rec:
        seqs = {k: 0 for k in KEYS}
        for i in range(n):
            key = KEYS[rng.randrange(len(KEYS))]
            log_ns = t0 + i * 1_000_000 + rng.choice([0, 0, -3_000_000, 2_000_000])  # ties and reordering
            pub_ns = log_ns - rng.randrange(1000)
            payload = rng.randbytes(rng.randrange(0, 64)) + i.to_bytes(4, "little")
            assert rec.write(key, payload, log_ns, pub_ns)
            written.append(Record(key, payload, log_ns, pub_ns, seqs[key]))
            seqs[key] += 1
    return written


def by_log_time(records: list[Record]) -> list[Record]:
    return sorted(records, key=lambda r: r.log_time_ns)  # stable: ties stay in write order


# ---------------------------------------------------------------------------------------------
# Round trips
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_in_log_time_order(tmp_path, compression):
    path = tmp_path / f"rt-{compression}.mcap"
    expected = by_log_time(write_file(path, compression=compression))
    assert is_finished(path)
    got = list(read_records(path))
    assert got == expected
    # The recovery (linear scan) path yields exactly the same stream as the summary path.
    assert list(mcap_io._read_records_by_scan(path)) == expected
    # Key filter.
    only = {KEYS[0], KEYS[4]}
    assert list(read_records(path, keys=only)) == [r for r in expected if r.key in only]
    # One channel per key, msgpack encoding, no schema; several chunks of the asked compression.
    with open(path, "rb") as f:
        summary = SeekingReader(f).get_summary()
    assert sorted(c.topic for c in summary.channels.values()) == sorted({r.key for r in expected})
    assert {c.message_encoding for c in summary.channels.values()} == {"msgpack"}
    assert {c.schema_id for c in summary.channels.values()} == {0}
    assert len(summary.chunk_indexes) > 5
    assert {ci.compression for ci in summary.chunk_indexes} == {"" if compression == "none" else compression}


def test_explicit_sequence_and_bytes_like_payloads(tmp_path):
    path = tmp_path / "seq.mcap"
    with McapRecorder(path) as rec:
        rec.write("a", bytearray(b"x"), 10, sequence=7)
        rec.write("a", memoryview(b"yz"), 20, sequence=2**32 + 5)  # u32 in MCAP: wraps
        rec.write("a", b"w", 30)                                     # recorder's counter for "a"
    assert list(read_records(path)) == [Record("a", b"x", 10, 10, 7), Record("a", b"yz", 20, 20, 5),
                                        Record("a", b"w", 30, 30, 0)]


def test_metadata_round_trip(tmp_path):
    toml = '# scenario\nname = "γ-test"\n[world]\nsize_m = [10.0, 10.0]  # m\n'
    md = run_metadata(scenario_name="γ-test", run_id="run-42", mode="lockstep", seed=7, scenario_toml=toml,
                      extra={"team_count": "2"})
    for k in ("supcov_version", "zenoh_version", "mcap_version", "numpy_version", "python_version"):
        assert md["supcov"][k]
    path = tmp_path / "md.mcap"
    expected = write_file(path, n=50, metadata=md)
    got = read_metadata(path)
    assert got["supcov"] == md["supcov"] and got["scenario"] == {"toml": toml}
    # The recorder's own counters are the last metadata record of a finished file.
    assert got["recorder"]["messages_written"] == str(len(expected)) and got["recorder"]["dropped"] == "0"


def test_bad_metadata_and_arguments_are_refused_before_anything_starts(tmp_path):
    path = tmp_path / "x.mcap"
    with pytest.raises(TypeError, match=r"metadata\['supcov'\]\['seed'\]"):
        McapRecorder(path, {"supcov": {"seed": 3}})
    with pytest.raises(ValueError, match="compression"):
        McapRecorder(path, compression="gzip")
    with pytest.raises(ValueError, match="flush_interval_s"):
        McapRecorder(path, flush_interval_s=0)
    with pytest.raises(ValueError, match="chunk_size"):
        McapRecorder(path, chunk_size=0)
    assert not path.exists()
    rec = McapRecorder(path)
    with pytest.raises(RuntimeError, match="before start"):
        rec.write("a", b"", 1)
    rec.start()
    try:
        with pytest.raises(TypeError, match="key"):
            rec.write(123, b"", 1)  # type: ignore[arg-type]
        with pytest.raises(TypeError, match="payload"):
            rec.write("a", "text", 1)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="u64"):
            rec.write("a", b"", -1)
    finally:
        rec.finish()


# ---------------------------------------------------------------------------------------------
# Lifecycle
# ---------------------------------------------------------------------------------------------


def test_finish_is_idempotent_and_safe_on_every_path(tmp_path):
    # Never started: nothing created, finish() twice is harmless.
    never = McapRecorder(tmp_path / "never.mcap")
    st = never.finish()
    assert never.finish() == st and not st.finished
    assert not (tmp_path / "never.mcap").exists()

    path = tmp_path / "twice.mcap"
    rec = McapRecorder(path)
    rec.start()
    assert rec.write("k", b"1", 1)
    first = rec.finish()
    assert first.finished and first.messages_written == 1 and first.error is None
    assert rec.finish() == first
    assert is_finished(path)
    # Late traffic after finish() is refused and counted, never silently lost.
    assert rec.write("k", b"2", 2) is False
    assert rec.finish().dropped == 1 and rec.stats.dropped == 1
    with pytest.raises(RuntimeError, match="once"):
        rec.start()
    assert [r.payload for r in read_records(path)] == [b"1"]

    # An exception inside the with-block still finishes the file.
    path2 = tmp_path / "exc.mcap"
    with pytest.raises(KeyError):
        with McapRecorder(path2) as rec2:
            rec2.write("k", b"x", 5)
            raise KeyError("boom")
    assert is_finished(path2) and len(list(read_records(path2))) == 1


def test_bad_paths_give_clear_errors(tmp_path):
    missing_dir = tmp_path / "no-such-dir" / "run.mcap"
    with pytest.raises(FileNotFoundError, match="no-such-dir"):
        McapRecorder(missing_dir).start()
    with pytest.raises(IsADirectoryError):
        McapRecorder(tmp_path).start()
    existing = tmp_path / "existing.mcap"
    existing.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="overwrite=True"):
        McapRecorder(existing).start()
    assert existing.read_bytes() == b"precious"

    nofile = tmp_path / "absent.mcap"
    for fn in (read_records, read_metadata, mcap_info, is_finished):
        with pytest.raises(FileNotFoundError, match="absent.mcap"):
            fn(nofile)  # read_records raises at the call, before any iteration
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(McapFormatError, match="empty"):
        read_records(empty)
    with pytest.raises(McapFormatError, match="not an MCAP file"):
        mcap_info(existing)

    McapRecorder(existing, overwrite=True).finish()  # never started: the file is untouched
    assert existing.read_bytes() == b"precious"
    good = tmp_path / "good.mcap"
    write_file(good, n=10)
    with pytest.raises(ValueError, match="same file"):
        recover(good, good)
    with pytest.raises(FileExistsError, match="overwrite"):
        recover(good, existing)


def test_writer_thread_failure_is_reported_not_hidden(tmp_path):
    path = tmp_path / "fail.mcap"
    flushes: queue.Queue = queue.Queue()
    rec = McapRecorder(path, flush_interval_s=0.05, on_flush=flushes.put)
    rec.start()
    try:
        rec.write("k", b"ok", 1)
        flushes.get(timeout=WAIT_S)

        def disk_full(*_args, **_kw):
            raise OSError(28, "No space left on device")

        rec._writer.add_message = disk_full  # the next write fails inside the writer thread
        rec.write("k", b"lost", 2)
        deadline = time.monotonic() + WAIT_S
        while rec.stats.error is None:  # bounded wait on an observable state
            assert time.monotonic() < deadline, "writer error not reported"
            time.sleep(0.005)
        assert rec.write("k", b"after", 3) is False
    finally:
        st = rec.finish()  # must neither hang nor raise
    assert "No space left" in st.error and not st.finished
    assert st.dropped == 2 and st.messages_written == 1  # "lost" (failed) and "after" (refused)
    assert [r.payload for r in read_records(path)] == [b"ok"]  # readable up to the last flush
    if Path("/dev/full").exists():
        with pytest.raises(OSError, match="No space"):
            McapRecorder("/dev/full", overwrite=True).start()  # start() errors surface at once


def test_full_queue_drops_are_counted(tmp_path):
    path = tmp_path / "drops.mcap"
    entered, gate = threading.Event(), threading.Event()

    def on_flush(_info):
        entered.set()
        gate.wait(WAIT_S)  # hold the writer thread so the queue fills up

    rec = McapRecorder(path, flush_interval_s=0.01, max_queue=5, on_flush=on_flush)
    rec.start()
    try:
        assert rec.write("k", b"first", 1)
        assert entered.wait(WAIT_S), "no flush within the wait"
        accepted = [rec.write("k", b"%d" % i, 10 + i) for i in range(8)]
        assert accepted == [True] * 5 + [False] * 3
        assert rec.stats.dropped == 3 and rec.stats.queued == 5
    finally:
        gate.set()
        st = rec.finish()
    assert st.dropped == 3 and st.messages_written == 6 and st.error is None
    assert len(list(read_records(path))) == 6
    assert read_metadata(path)["recorder"]["dropped"] == "3"


# ---------------------------------------------------------------------------------------------
# Time-interval flush and recovery of unfinished files
# ---------------------------------------------------------------------------------------------


def test_time_interval_flush_makes_data_readable_while_recording(tmp_path):
    path = tmp_path / "live.mcap"
    interval = 0.1
    flushes: queue.Queue = queue.Queue()
    # chunk_size far above what is written: only the timer can close the chunk.
    rec = McapRecorder(path, {"supcov": {"run_id": "live"}}, flush_interval_s=interval, chunk_size=1 << 24,
                       on_flush=flushes.put)
    rec.start()
    try:
        # Header and metadata are on disk before the first message.
        assert not is_finished(path) and read_metadata(path) == {"supcov": {"run_id": "live"}}
        assert list(read_records(path)) == []
        t_write = time.monotonic()
        rec.write("k/a", b"one", 1_000)
        info = flushes.get(timeout=WAIT_S)
        latency = time.monotonic() - t_write
        assert info.messages_durable == 1 and info.flushes == 1
        assert interval * 0.9 <= latency <= interval + 2.0, latency
        assert [r.payload for r in read_records(path)] == [b"one"]  # the recorder is still running
        rec.write("k/b", b"two", 2_000)
        assert flushes.get(timeout=WAIT_S).messages_durable == 2
        assert [r.payload for r in read_records(path)] == [b"one", b"two"]
        assert mcap_info(path)["recovered"] and mcap_info(path)["message_count"] == 2
    finally:
        st = rec.finish()
    assert st.finished and st.flushes == 2 and is_finished(path)


def test_backlog_does_not_turn_into_one_flush_per_message(tmp_path):
    # A burst far faster than the writer: flushes must stay at most about one per interval
    # (a deadline anchored on accept times alone once gave a one-message chunk per message).
    path = tmp_path / "burst.mcap"
    interval, n = 0.05, 20_000
    rec = McapRecorder(path, flush_interval_s=interval, max_queue=n, fsync=False)
    rec.start()
    t0 = time.monotonic()
    try:
        for i in range(n):
            rec.write(f"k/{i % 7}", b"p" * 50, i)
    finally:
        st = rec.finish()
    elapsed = time.monotonic() - t0
    assert st.messages_written == n and st.dropped == 0
    assert st.flushes <= elapsed / interval + 2, (st.flushes, elapsed)
    assert mcap_info(path)["message_count"] == n


def test_torn_tail_at_any_offset_yields_a_prefix(tmp_path):
    # A killed writer can stop anywhere; whatever the cut, the reader returns the first n messages
    # written (those of the complete chunks), never garbage, never an exception.
    for compression in ("none", "zstd"):
        src = tmp_path / f"full-{compression}.mcap"
        written = write_file(src, n=200, compression=compression, chunk_size=700)
        data = src.read_bytes()
        with open(src, "rb") as f:
            chunks = SeekingReader(f).get_summary().chunk_indexes
        # Cuts around every chunk's start and end (the interesting places), plus a coarse sweep.
        cuts = {c for ci in chunks for edge in (ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length)
                for c in (edge - 1, edge, edge + 1, edge + 9)}
        cuts |= set(range(17, len(data), len(data) // 40)) | {len(data) - 1, len(data) - 8}
        cut_path = tmp_path / "cut.mcap"
        previous = 0
        for cut in sorted(c for c in cuts if 17 <= c < len(data)):
            cut_path.write_bytes(data[:cut])
            got = list(read_records(cut_path))
            assert not is_finished(cut_path)
            n = len(got)
            assert n >= previous, cut
            assert got == by_log_time(written[:n]), cut  # the first n written, in log-time order
            previous = n
        assert previous == len(written)  # a cut inside the summary or footer loses no message
        for cut in (0, 5, 12):
            cut_path.write_bytes(data[:cut])
            with pytest.raises(McapFormatError):
                read_records(cut_path)


def test_corrupt_chunk_raises_when_finished_and_is_skipped_by_recover(tmp_path):
    src = tmp_path / "corrupt.mcap"
    expected = write_file(src, n=200, compression="none", chunk_size=800)
    with open(src, "rb") as f:
        chunks = SeekingReader(f).get_summary().chunk_indexes
    victim = chunks[len(chunks) // 2]
    data = bytearray(src.read_bytes())
    data[victim.chunk_start_offset + victim.chunk_length - 2] ^= 0xFF  # inside the last payload
    src.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="crc"):
        list(read_records(src))
    dst = tmp_path / "corrupt-recovered.mcap"
    stats = recover(src, dst)
    assert stats.corrupt_chunks == 1 and stats.src_finished
    got = list(read_records(dst))
    assert 0 < len(expected) - len(got) < 200 and set(got) < set(expected)


KILL_CHILD = r"""
import sys, time
from supcov.mcap_io import McapRecorder, run_metadata
path, rate_hz, interval_s = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])

def on_flush(info):
    # The observable event the parent waits for: these messages are in the file now.
    print(f"flush {info.messages_durable} {info.file_bytes}", flush=True)

rec = McapRecorder(path, run_metadata(scenario_name="kill", run_id="k1", mode="realtime", seed=1),
                   flush_interval_s=interval_s, on_flush=on_flush)
rec.start()
print("started", flush=True)
i, t0, period = 0, time.monotonic(), 1.0 / rate_hz
while True:  # until SIGKILLed; finish() is never reached, as in a hard crash
    rec.write(f"supcov/t0/agent/{i % 3}/pose", i.to_bytes(8, "little"), time.time_ns(), sequence=i)
    i += 1
    time.sleep(max(0.0, t0 + i * period - time.monotonic()))  # paces the source at rate_hz
"""


@pytest.fixture(scope="module")
def killed_recording(tmp_path_factory):
    """A recorder in a child process, SIGKILLed after it reported three flushes."""
    path = tmp_path_factory.mktemp("killed") / "killed.mcap"
    interval, rate = 0.2, 500.0
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-c", KILL_CHILD, str(path), str(rate), str(interval)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(ln) for ln in proc.stdout], daemon=True).start()
    durable, flushes = 0, 0
    try:
        deadline = time.monotonic() + WAIT_S
        while flushes < 3:
            try:
                line = lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                pytest.fail(f"child reported {flushes} flushes in {WAIT_S} s; stderr: {proc.stderr.read()}")
            if line.startswith("flush"):
                flushes += 1
                durable = int(line.split()[1])
        # The kill lands between these two readings (a stall of this thread in between is not the recorder's).
        t_before_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        t_after_ns = time.time_ns()
        assert proc.wait(timeout=WAIT_S) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return {"path": path, "t_before_ns": t_before_ns, "t_after_ns": t_after_ns, "durable": durable,
            "interval_s": interval, "rate_hz": rate}


def test_sigkilled_recorder_loses_at_most_the_last_interval(killed_recording):
    k = killed_recording
    path = k["path"]
    assert not is_finished(path)
    recs = list(read_records(path))
    # Nothing missing in the middle: sequences are 0..n-1 (the child numbers every message).
    assert sorted(r.sequence for r in recs) == list(range(len(recs)))
    # Everything the recorder reported as flushed before the kill is there.
    assert len(recs) >= k["durable"] > 0
    # The lost window: wall time between the kill and the last recovered message.  The bound is
    # the flush interval plus one flush and scheduling noise (generous for a loaded 2-core box).
    # Judged from the reading before the kill; nothing can have been recorded after the one after it.
    last = max(r.log_time_ns for r in recs)
    assert last <= k["t_after_ns"], "a message recorded after the kill"
    lost_s = (k["t_before_ns"] - last) / 1e9
    assert lost_s <= k["interval_s"] + 1.0, lost_s
    md = read_metadata(path)
    assert md["supcov"]["run_id"] == "k1" and "recorder" not in md  # finish() never ran
    info = mcap_info(path)
    assert info["recovered"] and not info["finished"] and info["message_count"] == len(recs)
    assert "NOT finished" in format_info(info)


def test_recover_killed_file(killed_recording, tmp_path):
    src = killed_recording["path"]
    dst = tmp_path / "recovered.mcap"
    stats = recover(src, dst)
    assert is_finished(dst) and not stats.src_finished
    original = list(read_records(src))
    assert stats.messages == len(original) and stats.channels == 3 and stats.metadata == 1
    assert list(read_records(dst)) == original
    md = read_metadata(dst)
    recovery = md.pop("recovery")
    assert md == read_metadata(src)
    assert recovery["source"] == src.name and recovery["source_finished"] == "false"
    assert recovery["messages"] == str(len(original)) and recovery["corrupt_chunks"] == "0"
    a, b = mcap_info(src), mcap_info(dst)
    for k in ("message_count", "channel_count", "start_time_ns", "end_time_ns", "keys"):
        assert a[k] == b[k], k
    assert b["finished"] and "finished cleanly" in format_info(b)
    # Recovering a finished file is a faithful copy.
    dst2 = tmp_path / "again.mcap"
    assert recover(dst, dst2).src_finished
    assert list(read_records(dst2)) == original


def test_info_and_format(tmp_path):
    path = tmp_path / "info.mcap"
    md = run_metadata(scenario_name="info", run_id="r", mode="lockstep", scenario_toml="x = 1\n" * 40)
    with McapRecorder(path, md, compression="lz4") as rec:
        for i in range(101):  # 0..10 s at 10 Hz on one key, 1 Hz on another
            rec.write("a/fast", b"f", i * 100_000_000)
            if i % 10 == 0:
                rec.write("a/slow", b"s", i * 100_000_000)
    info = mcap_info(path)
    assert info["finished"] and not info["recovered"]
    assert info["message_count"] == 112 and info["channel_count"] == 2
    assert info["duration_s"] == pytest.approx(10.0)
    assert info["start_time_s"] == 0.0 and info["end_time_s"] == pytest.approx(10.0)
    assert info["start_time_iso"] == "1970-01-01T00:00:00Z"
    assert info["keys"]["a/fast"]["count"] == 101 and info["keys"]["a/fast"]["rate_hz"] == pytest.approx(10.1)
    assert info["keys"]["a/slow"]["rate_hz"] == pytest.approx(1.1)
    assert info["compression"] == {"lz4": info["chunk_count"]}
    assert info["metadata"]["supcov"]["run_id"] == "r"
    json.dumps(info)  # goes into the run summary as is
    text = format_info(info)
    for needle in ("finished cleanly", "Duration:          10.000000000 s", "Topic: a/fast", "Count: 101",
                   "10.10 Hz", "Encoding: msgpack", "lz4", "toml: <240 chars, 41 lines>"):
        assert needle in text, needle
    # Empty recording.
    empty = tmp_path / "empty-run.mcap"
    with McapRecorder(empty):
        pass
    e = mcap_info(empty)
    assert e["message_count"] == 0 and e["duration_s"] == 0.0 and e["start_time_ns"] is None
    assert "Messages:          0" in format_info(e)


# ---------------------------------------------------------------------------------------------
# Independent check with the official TypeScript reader
# ---------------------------------------------------------------------------------------------

needs_node = pytest.mark.skipif(
    NODE is None or not (JS_DIR / "node_modules" / "@mcap" / "core").is_dir(),
    reason="needs node and tests/js/node_modules: run `sh tests/js/install.sh`" if NODE else
    "needs node (Node.js >= 20) on PATH",
)


def node_validate(*paths: Path) -> list[dict]:
    """Run the Node validator on files (one Node start for all); one result dict per file."""
    out = subprocess.run([NODE, str(JS_DIR / "validate_mcap.mjs"), *map(str, paths)], capture_output=True,
                         text=True, timeout=120)
    results = [json.loads(line) for line in out.stdout.splitlines() if line.strip()]
    assert [r["file"] for r in results] == [str(p) for p in paths], (out.stdout, out.stderr)
    assert (out.returncode == 0) == all(r["ok"] for r in results), (out.returncode, results, out.stderr)
    return results


def python_counts(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for r in read_records(path):
        counts[r.key] = counts.get(r.key, 0) + 1
    return counts


@needs_node
def test_node_reads_finished_files(tmp_path):
    md = run_metadata(scenario_name="node", run_id="n1", mode="lockstep", scenario_toml="a = 1\n")
    paths = {}
    for compression in ("zstd", "lz4", "none"):
        paths[compression] = tmp_path / f"node-{compression}.mcap"
        write_file(paths[compression], n=400, compression=compression, metadata=md)
    for (compression, path), res in zip(paths.items(), node_validate(*paths.values())):
        assert res["ok"], res
        assert res["topics"] == python_counts(path)
        assert res["messageCount"] == sum(res["topics"].values()) and res["statistics"]
        assert res["dataSectionCrc"] == "ok"
        assert res["compression"] == {compression: res["chunkCount"]}
        assert res["metadata"] == read_metadata(path)


@needs_node
def test_node_reads_recovered_killed_file_and_rejects_the_raw_one(killed_recording, tmp_path):
    src = killed_recording["path"]
    dst = tmp_path / "node-recovered.mcap"
    recover(src, dst)
    raw, res = node_validate(src, dst)
    assert not raw["ok"]  # no footer: the indexed reader refuses it, as it should
    assert res["ok"], res
    assert res["topics"] == python_counts(src) == python_counts(dst)
    assert res["metadata"] == read_metadata(dst) and res["metadata"]["supcov"] == read_metadata(src)["supcov"]
    assert res["dataSectionCrc"] == "ok"


@needs_node
def test_node_detects_a_crc_mismatch(tmp_path):
    path = tmp_path / "node-crc.mcap"
    write_file(path, n=100, compression="none", chunk_size=600)
    with open(path, "rb") as f:
        ci = SeekingReader(f).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    data[ci.chunk_start_offset + ci.chunk_length - 2] ^= 0xFF
    path.write_bytes(bytes(data))
    (res,) = node_validate(path)
    assert not res["ok"] and "CRC" in res["error"]


def test_commands_that_read_a_recording_name_a_missing_file_and_a_folder_without_run_mcap(tmp_path, capsys):
    """`report` and `replay` check their input with one function before they start: one line, exit 2."""
    from supcov.app.cli import build_parser
    from supcov.mcap_io.segments import input_problem

    missing = tmp_path / "x.mcap"
    assert input_problem(tmp_path) == f"{tmp_path}: is a directory, not a run folder (no run.mcap in it)"
    assert input_problem(missing) == f"no such file: {missing}"
    for command in ("report", "replay"):
        for path, words in ((tmp_path, "not a run folder"), (missing, "no such file")):
            ns = build_parser().parse_args([command, str(path)])
            assert ns.func(ns) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and err[0].startswith(f"supcov {command}: ") and words in err[0], err
    (tmp_path / "run.mcap").write_bytes(b"")
    assert input_problem(tmp_path) is None and input_problem(tmp_path / "run.mcap") is None
