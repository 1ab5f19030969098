"""Why a payload the codec rejected was rejected, in four classes, for the per-kind counters.

The codec (:mod:`supcov.wire`) says *that* a payload is bad and names the field in its error
text; a node's stats count *what* arrived: ``invalid_by["pose/field"]`` is the number of payloads
on pose keys that were messages of the right kind and version with a refused field.  The class is
found by looking at the payload again, in the codec's order, never by parsing error texts:

* ``undecodable`` — not msgpack, too large (in bytes or in items, as the codec counts them), or not a map;
* ``version`` — no integer schema version, or another version than this codec's;
* ``type`` — another message type than the key's (a junk name, or a transport fault delivering
  another kind);
* ``field`` — the right type and version, but a field missing, unexpected, of the wrong type, out of
  range, not finite, an unknown id, or ids that do not match the key.
"""

from __future__ import annotations

import msgpack

from supcov import wire
from supcov.wire.unpack import _Budget

REASONS = ("undecodable", "version", "type", "field")


# Items (list elements + map entries) a refused payload may make :func:`peek` build when the caller does not
# say its run's budget (``WireContext.max_items``): as many as one array may hold.
PEEK_ITEMS = wire.MAX_LIST


_LIMITS = dict(raw=False, strict_map_key=True, use_list=True, max_str_len=wire.MAX_STR, max_bin_len=wire.MAX_PAYLOAD,
               max_array_len=wire.MAX_LIST, max_map_len=wire.MAX_MAP, max_ext_len=0)


def peek(payload: bytes, max_items: int = PEEK_ITEMS) -> dict | None:
    """A refused payload's top-level map, unpacked within the codec's limits, or None (not one msgpack map).

    Never the payload unpacked whole: the codec counts items (``supcov.wire.unpack._Budget``) because a 64 MiB payload
    of tiny lists would become gigabytes of Python objects, and looking at a refused one again without
    that count undid it (measured: one 8 MiB payload of empty lists on the clock key, refused by the
    codec at once, cost an agent 7.2 s of CPU and 582 MB more memory to classify; 16 MiB 13.5 s and
    1.2 GB).  With the same limits the codec applies, a payload it could not unpack is None here too.
    """
    try:
        size = len(payload)
    except TypeError:
        return None
    if size > wire.MAX_PAYLOAD:
        return None
    try:
        if size <= max_items:
            # Every list element and map entry starts at a byte of its own: the count cannot be overrun, and
            # msgpack alone is a quarter of the cost with the hooks (a recording's every payload may come here).
            m = msgpack.unpackb(payload, **_LIMITS)
        else:
            # The codec's item count; a map keeps its last duplicate key (the codec refused those already).
            count = _Budget(max_items, build=dict)
            m = msgpack.unpackb(payload, list_hook=count.list_hook, object_pairs_hook=count.pairs_hook, **_LIMITS)
    except Exception:  # noqa: BLE001 - any junk, or more items than allowed
        return None
    return m if isinstance(m, dict) else None


def reason_of(kind: str, payload: bytes, max_items: int = PEEK_ITEMS) -> str:
    """The class of a payload on a key of message ``kind`` that the codec rejected (one of :data:`REASONS`);
    ``max_items``: the run's item budget (``WireContext.max_items``), see :func:`peek`."""
    m = peek(payload, max_items)
    if m is None:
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
