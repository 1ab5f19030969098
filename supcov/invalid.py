"""Why a payload the codec rejected was rejected, in four classes, for the per-kind counters.

The codec (:mod:`supcov.wire`) says *that* a payload is bad and names the field in its error
text; a node's stats count *what* arrived: ``invalid_by["pose/field"]`` is the number of payloads
on pose keys that were messages of the right kind and version with a refused field.  The class is
found by looking at the payload again, in the codec's order, never by parsing error texts:

* ``undecodable`` — not msgpack, too large, or not a map;
* ``version`` — no integer schema version, or another version than this codec's;
* ``type`` — another message type than the key's (a junk name, or a transport fault delivering
  another kind);
* ``field`` — the right type and version, but a field missing, unexpected, of the wrong type, out of
  range, not finite, an unknown id, or ids that do not match the key.
"""

from __future__ import annotations

import msgpack

from supcov import wire

REASONS = ("undecodable", "version", "type", "field")


def reason_of(kind: str, payload: bytes) -> str:
    """The class of a payload on a key of message ``kind`` that the codec rejected (one of :data:`REASONS`)."""
    try:
        if len(payload) > wire.MAX_PAYLOAD:
            return "undecodable"
        m = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # noqa: BLE001 - any junk
        return "undecodable"
    if not isinstance(m, dict):
        return "undecodable"
    v = m.get("v")
    if type(v) is not int or v != wire.SCHEMA_VERSION:
        return "version"
    if m.get("type") != kind:
        return "type"
    return "field"


def counter_key(kind: str | None, reason: str) -> str:
    """``kind/reason``, the key of a per-kind counter; ``unknown/...`` for a key that names no message kind."""
    return f"{kind or 'unknown'}/{reason}"
