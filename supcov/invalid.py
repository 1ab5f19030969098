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

REASONS = ("undecodable", "version", "type", "field")


# Items (list elements + map entries) a refused payload may make :func:`peek` build when the caller does not
# say its run's budget (``WireContext.max_items``): as many as one array may hold.
PEEK_ITEMS = wire.MAX_LIST


class _TooMany(Exception):
    pass


def peek(payload: bytes, max_items: int = PEEK_ITEMS) -> dict | None:
    """A refused payload's top-level map, unpacked within the codec's limits, or None (not one msgpack map).

    Never the payload unpacked whole: the codec counts items (``wire._Budget``) because a 64 MiB payload
    of tiny lists would become gigabytes of Python objects, and looking at a refused one again without
    that count undid it (measured: one 8 MiB payload of empty lists on the clock key, refused by the
    codec at once, cost an agent 7.2 s of CPU and 582 MB more memory to classify; 16 MiB 13.5 s and
    1.2 GB).  With the same limits the codec applies, a payload it could not unpack is None here too.
    """
    try:
        if len(payload) > wire.MAX_PAYLOAD:
            return None
    except TypeError:
        return None
    left = [max_items]

    def spend(n: int) -> None:
        left[0] -= n
        if left[0] < 0:
            raise _TooMany

    def lists(items: list) -> list:
        spend(len(items))
        return items

    def pairs(items: list) -> dict:
        spend(len(items))
        return dict(items)

    try:
        m = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=True, list_hook=lists,
                            object_pairs_hook=pairs, max_str_len=wire.MAX_STR, max_bin_len=wire.MAX_PAYLOAD,
                            max_array_len=wire.MAX_LIST, max_map_len=wire.MAX_MAP, max_ext_len=0)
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
