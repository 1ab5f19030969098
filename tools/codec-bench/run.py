"""Per-message CPU of the wire codec's hot paths, old against new, on the messages of a real engine run.

Run from the repository root: ``python tools/codec-bench/run.py [--scenario two-teams] [--ticks 200]``.
Each figure is thread CPU time (time.thread_time_ns) per message, the median of --repeat passes over every
captured message of that kind; the host reference (np.exp on a 33 × 33 window) is printed with them.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import io

from mcap.writer import CompressionType, Writer

from supcov import wire
from supcov.mcap_io.chunks import ChunkWriter
from supcov.app.bench_speed import host_reference_us
from supcov.app.engine import Engine
from supcov.messages import AgentCmd, AgentPose, AgentState
from supcov.scenario import load_scenario


def capture(name: str, ticks: int) -> dict[type, list]:
    engine = Engine(load_scenario(name), run_id="codec-bench")
    held, got = {}, {}

    def tap(key, msg):
        if isinstance(msg, AgentPose):
            held[msg.team, msg.agent] = msg
            return
        if isinstance(msg, AgentCmd):
            msg = dataclasses.replace(held.pop((msg.team, msg.agent)), cmd=msg)
        got.setdefault(type(msg), []).append(msg)

    engine.bus.tap(tap)
    engine.run(max_ticks=ticks)
    return got


def per_message_us(fn, msgs, repeat: int) -> float:
    runs = []
    for _ in range(repeat):
        t0 = time.thread_time_ns()
        for n, m in enumerate(msgs):
            fn(m, n)
        runs.append((time.thread_time_ns() - t0) / len(msgs) / 1e3)
    return statistics.median(runs)


def write_us(make, records, flush_every: int, repeat: int) -> tuple[float, bytes]:
    """Thread CPU per message of writing ``records`` (topic, payload) to an MCAP file in memory, median of
    ``repeat``; compression and flushes (every ``flush_every`` messages) included.  Also the file's bytes."""
    runs, data = [], b""
    for _ in range(repeat):
        out = io.BytesIO()
        t0 = time.thread_time_ns()
        w, library = make(out)
        w.start(profile="", library="bench")
        channels = {}
        for n, (topic, payload) in enumerate(records):
            cid = channels.get(topic)
            if cid is None:
                cid = channels[topic] = (w.register_channel(topic=topic, message_encoding="msgpack", schema_id=0)
                                         if library else w.register_channel(topic, "msgpack"))
            w.add_message(cid, 1_000_000 * n, payload, 1_000_000 * n, n)
            if n % flush_every == flush_every - 1:
                w.flush()
        w.finish()
        runs.append((time.thread_time_ns() - t0) / len(records) / 1e3)
        data = out.getvalue()
    return statistics.median(runs), data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="two-teams")
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    got = capture(a.scenario, a.ticks)
    print(f"host reference (np.exp, 33×33) {host_reference_us():.2f} µs")
    for cls in wire._FAST_ENC:
        msgs = got[cls]
        spec = wire._BY_CLASS[cls]
        assert all(wire.encode(m, n) == wire._encode(spec, m, n) for n, m in enumerate(msgs))
        old = per_message_us(lambda m, n: wire._encode(spec, m, n), msgs, a.repeat)
        new = per_message_us(wire.encode, msgs, a.repeat)
        print(f"encode {spec.kind:9s} ({len(msgs)} messages): declarative {old:6.2f} µs, fast path {new:6.2f} µs")
    # One tick's states together (the world) against one by one.
    ticks: dict[int, list] = {}
    for m in got[AgentState]:
        ticks.setdefault(m.k, []).append(m)
    batches = [(sts, list(range(len(sts)))) for k, sts in sorted(ticks.items()) if k > 0]
    n_states = sum(len(b[0]) for b in batches)
    assert all(list(wire.encode_each(*b)) == [wire.encode(m, q) for m, q in zip(*b)] for b in batches)
    one = per_message_us(lambda b, n: [wire.encode(m, q) for m, q in zip(*b)], batches, a.repeat) * len(batches) / n_states
    each = per_message_us(lambda b, n: list(wire.encode_each(*b)), batches, a.repeat) * len(batches) / n_states
    print(f"encode a tick's states ({len(batches)} ticks of {n_states // len(batches)}): one by one {one:6.2f} µs, "
          f"together {each:6.2f} µs per state")
    # The recorder's writer on every message of the run, as payloads on their keys.
    from supcov.keys import Keys
    keys = Keys(run="codec-bench")
    records = [(wire.key_for(keys, m), wire.encode(m, n)) for ms in got.values() for n, m in enumerate(ms)
               if wire.kind_of(m) != "stats"]
    small = [r for r in records if "/pose" in r[0] or "/state" in r[0]]
    for records, name, kind in ((records, "zstd", CompressionType.ZSTD), (records, "none", CompressionType.NONE),
                                (small, "zstd", CompressionType.ZSTD)):
        size = sum(len(p) for _, p in records) / len(records)
        lib_us, lib_file = write_us(lambda out: (Writer(out, chunk_size=1024 * 1024, compression=kind,  # noqa: B023
                                                        enable_data_crcs=True), True), records, 1400, a.repeat)
        new_us, new_file = write_us(lambda out: (ChunkWriter(out, chunk_size=1024 * 1024, compression=name), False),  # noqa: B023
                                    records, 1400, a.repeat)
        assert new_file == lib_file
        print(f"MCAP writer ({len(records)} messages, mean payload {size:.0f} B, {name}, a flush every 1,400): "
              f"mcap Writer {lib_us:.2f} µs, ChunkWriter {new_us:.2f} µs per message (files byte for byte equal)")


if __name__ == "__main__":
    main()
