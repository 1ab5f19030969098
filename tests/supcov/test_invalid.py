"""Per-kind invalid counters: the reason classes (supcov.invalid) and their place in the stats message."""

from __future__ import annotations

import msgpack
import pytest

from supcov import wire
from supcov.invalid import REASONS, reason_of
from supcov.messages import NodeStats
from supcov.scenario import load_scenario

CTX = wire.WireContext.from_scenario(load_scenario("default"))
GOOD = NodeStats(t=1.0, k=20, role="agent", name="t0/1", invalid=3, dropped=0, deadline_misses=0, final=False,
                 invalid_by={"pose/field": 2, "clock/undecodable": 1})


def test_each_class_is_what_the_payload_shows():
    good = msgpack.unpackb(wire.encode(GOOD, 0))
    cases = {
        b"": "undecodable", b"\xc1\x00": "undecodable", msgpack.packb([1, 2]): "undecodable",
        msgpack.packb(None): "undecodable", b"\x00" * (wire.MAX_PAYLOAD + 1): "undecodable",
        msgpack.packb({**good, "v": 0}): "version", msgpack.packb({**good, "v": "1"}): "version",
        msgpack.packb({"type": "stats"}): "version",
        msgpack.packb({**good, "type": "pose"}): "type", msgpack.packb({"v": wire.SCHEMA_VERSION}): "type",
        msgpack.packb({**good, "k": -4}): "field", msgpack.packb({**good, "role": "pirate"}): "field",
        msgpack.packb({k: v for k, v in good.items() if k != "final"}): "field",
        msgpack.packb({**good, "invalid_by": {"pose": 1}}): "field",
    }
    for payload, reason in cases.items():
        with pytest.raises(wire.WireError):
            wire.decode("stats", payload, CTX)
        assert reason_of("stats", payload) == reason, payload[:40]
    assert set(cases.values()) == set(REASONS)


def test_stats_carry_the_counters_by_kind_and_reason():
    obj, seq = wire.decode("stats", wire.encode(GOOD, 5), CTX)
    assert obj == GOOD and seq == 5


@pytest.mark.parametrize("bad", [{"pose": 1}, {"pose/field": -1}, {"Pose/field": 1}, {"pose/field": 1.5},
                                 {f"{a}{b}/field": 1 for a in "abcdefghi" for b in "abcdefgh"},
                                 ["pose/field"]])
def test_hostile_counters_are_refused(bad):
    payload = msgpack.packb({**msgpack.unpackb(wire.encode(GOOD, 0)), "invalid_by": bad})
    with pytest.raises(wire.WireError, match="invalid_by|max_map_len"):   # too many: the unpacker's map limit
        wire.decode("stats", payload, CTX)


def test_every_kind_and_reason_fits_in_one_stats_message():
    names = {f"{kind}/{reason}": 1 for kind in (*wire.KINDS, "unknown") for reason in REASONS}
    stats = NodeStats(t=1.0, k=20, role="world", name="", invalid=len(names), dropped=0, deadline_misses=0,
                      final=True, invalid_by=names)
    assert wire.decode("stats", wire.encode(stats, 0), CTX)[0] == stats


def test_stats_of_a_recording_made_before_the_counters_still_decode():
    """invalid_by is optional on the wire (same schema version): an older recording's stats read as {}."""
    old = {k: v for k, v in msgpack.unpackb(wire.encode(GOOD, 2)).items() if k != "invalid_by"}
    obj, seq = wire.decode("stats", msgpack.packb(old), CTX)
    assert obj.invalid_by == {} and obj.invalid == 3 and seq == 2
