"""The recorder's ChunkWriter writes the file the mcap library's Writer writes for the same calls, byte for byte."""

from __future__ import annotations

import io
import random

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from supcov.mcap_io.chunks import ChunkWriter

_TYPES = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def _script(seed: int, n: int) -> list[tuple]:
    """A recorder's calls: metadata, channels registered at their first message, messages with log times that
    go back now and then, payloads from empty to several chunks' worth, u32 sequences, flushes, more metadata."""
    rng = random.Random(seed)
    ops: list[tuple] = [("meta", "supcov", {"seed": str(seed), "run": "r"})]
    topics = [f"supcov/r/agent/t0/{i}/pose" for i in range(rng.randint(1, 40))] + ["supcov/r/world/clock", "é/ü"]
    t = 1_700_000_000_000_000_000
    for _ in range(n):
        r = rng.random()
        if r < 0.02:
            ops.append(("flush",))
        elif r < 0.025:
            ops.append(("meta", f"m{rng.randint(0, 9)}", {"k": "v" * rng.randint(0, 50)}))
        else:
            t += rng.randint(-3_000_000, 50_000_000)
            size = rng.choice([0, 1, 60, 178, 500, 10_000, rng.randint(0, 3000)])
            ops.append(("msg", rng.choice(topics), max(t, 0), rng.choice([max(t - 1000, 0), t, 0, 2 ** 64 - 1]),
                        rng.randbytes(size) if rng.random() < 0.3 else bytes([size % 251]) * size,
                        rng.choice([0, 1, rng.randint(0, 2 ** 32 - 1), 2 ** 32 - 1])))
    ops.append(("meta", "recorder", {"messages_written": "?"}))
    return ops


def _play(writer, ops, library: bool) -> None:
    channels: dict[str, int] = {}
    writer.start(profile="", library="supcov/test; mcap-python")
    for op in ops:
        if op[0] == "meta":
            writer.add_metadata(op[1], op[2])
        elif op[0] == "flush":
            writer.flush()
        else:
            _, topic, log, pub, data, seq = op
            cid = channels.get(topic)
            if cid is None:
                cid = channels[topic] = (writer.register_channel(topic=topic, message_encoding="msgpack", schema_id=0)
                                         if library else writer.register_channel(topic, "msgpack"))
            writer.add_message(cid, log, data, pub, seq)
    writer.finish()


def _both(ops, chunk_size: int, compression: str) -> tuple[bytes, bytes]:
    a, b = io.BytesIO(), io.BytesIO()
    _play(Writer(a, chunk_size=chunk_size, compression=_TYPES[compression], enable_data_crcs=True), ops, True)
    _play(ChunkWriter(b, chunk_size=chunk_size, compression=compression), ops, False)
    return a.getvalue(), b.getvalue()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize("chunk_size", [1, 300, 64 * 1024, 1024 * 1024])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_same_calls_give_the_library_writers_file_byte_for_byte(seed, chunk_size, compression):
    ops = _script(seed, 600)
    lib, ours = _both(ops, chunk_size, compression)
    assert ours == lib
    # And it is a file the library reads back, every message in it.
    reader = make_reader(io.BytesIO(ours))
    assert sum(1 for _ in reader.iter_messages(log_time_order=False)) == sum(1 for op in ops if op[0] == "msg")
    assert reader.get_summary().statistics.chunk_count >= (2 if chunk_size <= 300 else 1)


@pytest.mark.parametrize("ops", [[], [("meta", "only", {"a": "b"})], [("flush",), ("flush",)],
                                 [("msg", "k", 5, 5, b"", 0), ("flush",), ("flush",), ("msg", "k", 4, 9, b"x", 3)]],
                         ids=["nothing", "metadata only", "flushes only", "one channel, two chunks"])
def test_edge_files_are_the_library_writers_too(ops):
    for compression in _TYPES:
        lib, ours = _both(ops, 1024, compression)
        assert ours == lib


def test_an_unflushed_chunk_is_not_on_the_stream_and_a_flushed_one_is():
    """What survives a crash: the open chunk only once it is flushed (or fills), as with the library's Writer."""
    out = io.BytesIO()
    w = ChunkWriter(out, chunk_size=1024 * 1024)
    w.start("", "x")
    cid = w.register_channel("k", "msgpack")
    before = len(out.getvalue())
    w.add_message(cid, 1, b"payload", 1, 0)
    assert len(out.getvalue()) == before
    w.flush()
    assert len(out.getvalue()) > before
    lib = io.BytesIO()
    lw = Writer(lib, chunk_size=1024 * 1024, enable_data_crcs=True)
    lw.start("", "x")
    lw.add_message(lw.register_channel(topic="k", message_encoding="msgpack", schema_id=0), 1, b"payload", 1, 0)
    lw.flush()
    assert out.getvalue() == lib.getvalue()
