"""The msgpack wire codec (architecture §2): each message of :mod:`supcov.messages` to and from bytes.

Pure (msgpack + numpy, no Zenoh).  A payload is one msgpack map: the envelope
``v`` (schema version), ``type`` (message kind), ``t`` (sim time, s), ``k``
(tick), ``seq`` (per-publisher sequence number), then the kind's fields.  Every
field, with its type and unit, is listed in docs/messages.md; a test checks that
table against :func:`schema`, so the two cannot drift apart.

Conventions on the wire:

* Floats are msgpack float64 and round-trip bit-exactly (the lockstep run must
  equal the in-process engine).  An integer where a float belongs, or a bool
  where an integer belongs, is a type error.
* Every float on the wire is finite.  The three fields whose value in memory may
  be non-finite send it as ``nil``: ``guidance.t`` and ``guidance.t_sw`` (−∞,
  "before any guidance / any switch") and ``pose.lhat`` (NaN, "not evaluated").
  ``nil`` rather than a float −∞/NaN because it is explicit and survives
  JSON-minded readers; any other non-finite value is refused on both sides.
* Points are ``[x, y]`` float pairs; variable-size arrays are maps
  ``{"dtype": "<f8", "shape": [...], "data": <bin>}`` of raw little-endian float64.
* Decoding validates everything against a :class:`WireContext` (team names and
  sizes, grid shape) and raises :class:`WireError` — and nothing else — naming
  the field and the problem.  Sizes are capped before anything big is built.

The package, one concern a module:

* :mod:`~supcov.wire.context`: the schema version, the limits, :class:`WireError`, :class:`WireContext`;
* :mod:`~supcov.wire.checks`: leaf checks of single values (floats, ints, points, arrays);
* :mod:`~supcov.wire.fields`: the field kinds, each with its encoder, decoder, type and unit;
* :mod:`~supcov.wire.schemas`: the message kinds as field lists, and :func:`schema`;
* :mod:`~supcov.wire.unpack`: payload bytes to msgpack objects under the limits;
* :mod:`~supcov.wire.declarative`: the field-by-field encoder and decoder, which alone decide what is refused;
* :mod:`~supcov.wire.fast_decode`, :mod:`~supcov.wire.fast_encode`: the hot kinds' fast paths, which give
  the declarative codec's result bit for bit or hand the message back to it;
* :mod:`~supcov.wire.codec`: the entry points below; :mod:`~supcov.wire.on_the_wire`: :class:`OnTheWire`.
"""

from __future__ import annotations

from supcov.keys import Keys, kind_of_key  # noqa: F401 - the key grammar lives in keys; re-exported for readers
from supcov.wire.codec import decode, decode_sample, encode, encode_each, key_for, kind_of
from supcov.wire.context import (DTYPE, ITEMS_BASE, ITEMS_PER_AGENT, K_MAX, MAX_LIST, MAX_MAP, MAX_PAYLOAD,
                                 MAX_POLYLINE_POINTS, MAX_STR, SCHEMA_VERSION, SEQ_MAX, WireContext, WireError)
from supcov.wire.fields import MAX_COUNTERS, REF_CLASSES, REF_FIELDS
from supcov.wire.on_the_wire import OnTheWire
from supcov.wire.schemas import CLASSES, ENVELOPE, KINDS, schema

__all__ = [
    "CLASSES", "DTYPE", "ENVELOPE", "ITEMS_BASE", "ITEMS_PER_AGENT", "KINDS", "K_MAX", "MAX_COUNTERS", "MAX_LIST",
    "MAX_MAP", "MAX_PAYLOAD", "MAX_POLYLINE_POINTS", "MAX_STR", "REF_CLASSES", "REF_FIELDS", "SCHEMA_VERSION",
    "SEQ_MAX", "Keys", "OnTheWire", "WireContext", "WireError", "decode", "decode_sample", "encode", "encode_each",
    "key_for", "kind_of", "kind_of_key", "schema",
]
