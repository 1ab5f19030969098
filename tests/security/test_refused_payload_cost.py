"""A refused payload costs a receiver no more to count than to refuse.

The codec counts a payload's items while msgpack builds them (supcov.wire.unpack._Budget), so that a payload of many tiny
lists or maps is refused before it becomes gigabytes of Python objects.  A node then classifies the refused
payload for its per-kind counters (supcov.invalid) and for the cross-key check (supcov.node.payload_kind):
that second look unpacked it whole, without the count.  Measured before the fix: one 8 MiB payload of empty
lists, put by a stranger on the clock key, which the codec refuses at once, cost an agent 7.2 s of CPU and
582 MB more memory (16 MiB: 13.5 s and 1.2 GB; the wire allows 64 MiB, and every agent, the supervisor and
the world read the clock).
"""

from __future__ import annotations

import struct
import tracemalloc
from pathlib import Path

import msgpack
import pytest

from supcov import wire
from supcov.invalid import peek, reason_of
from supcov.node import NodeConfig, Runtime, payload_kind

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.toml"
MIB = 1024 * 1024


def _empty_lists(n: int) -> bytes:
    """A map whose one value is an array of ``n`` empty arrays: n + 2 bytes, n + 1 items."""
    return b"\x81\xa1a\xdd" + struct.pack(">I", n) + b"\x90" * n


def _peak(f) -> int:
    """Bytes allocated at the peak of ``f()`` (beyond what was allocated before)."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        f()
        return tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


@pytest.mark.timeout(120)
@pytest.mark.parametrize("payload", [_empty_lists(MIB), b"\xdd" + struct.pack(">I", 16) + (b"\xdc\xff\xff" + b"\x80" * 65535) * 16],
                         ids=["one-list-of-1M", "16-lists-of-64k-maps"])
def test_a_refused_payload_of_tiny_items_is_counted_without_building_them(payload):
    """Before: ~70 MB allocated to classify one 1 MiB payload; now what the codec itself builds before it refuses:
    at most its budget of items, plus one array's worth (wire.MAX_LIST) of empty containers, which cost no items
    (some 9 MiB, the second case), whatever the payload's size."""
    rt = Runtime(NodeConfig(scenario=str(TINY), run_id="r", mode="lockstep"), "agent", "t0/0")
    key = rt.keys.clock()
    with pytest.raises(wire.WireError):
        wire.decode_sample(rt.keys, key, payload, rt.ctx)
    peak = _peak(lambda: rt.decode(key, payload))
    assert rt.invalid == 1 and rt.invalid_by == {"clock/undecodable": 1}
    assert peak < 16 * MIB, f"{peak / MIB:.1f} MiB allocated to count one refused payload"


def test_peek_applies_the_codecs_limits_and_classifies_what_the_codec_could_unpack_as_before():
    """Within the codec's limits peek gives the map the codec unpacked (so the classes stay those of the field
    checks); beyond them (items, lengths, non-str keys, ext types) None, as the codec could not unpack it either."""
    good = {"v": wire.SCHEMA_VERSION, "type": "clock", "t": 0.0, "k": 0, "seq": 1, "dt": 0.05, "done": "no"}
    assert peek(msgpack.packb(good)) == good and reason_of("clock", msgpack.packb(good)) == "field"
    assert payload_kind(msgpack.packb(good)) == "clock"
    assert reason_of("clock", msgpack.packb({**good, "v": 2})) == "version"
    assert reason_of("pose", msgpack.packb(good)) == "type"
    too_many = msgpack.packb({**good, "x": [[] for _ in range(300)]})
    assert peek(too_many, max_items=300) is None and peek(too_many) is not None
    for bad in (msgpack.packb({1: 2}), msgpack.packb({"v": "x" * 300}), b"\x81\xa1v\xd4\x01\x00", b"\x81\xa1v",
                msgpack.packb(good) + b"\x00", msgpack.packb([good])):
        assert peek(bad) is None and reason_of("clock", bad) == "undecodable" and payload_kind(bad) is None
