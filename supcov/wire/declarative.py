"""The declarative codec: a message to its msgpack map and back through its kind's field list, one field at a
time.  It alone decides which messages and payloads are refused, and with which error; the fast paths only
ever make the valid ones cheaper."""

from __future__ import annotations

from typing import Any, Callable

import msgpack

from supcov.wire.checks import _check_keys, _get_int, _put_int, _what
from supcov.wire.context import SCHEMA_VERSION, SEQ_MAX, WireContext, WireError
from supcov.wire.fields import _Decoding
from supcov.wire.schemas import _Spec


def _encode(spec: _Spec, obj: Any, seq: int) -> bytes:
    if not isinstance(obj, spec.cls):
        raise WireError(f"{spec.kind}: expected a {spec.cls.__name__}, got {_what(obj)}")
    out: dict[str, Any] = {"v": SCHEMA_VERSION, "type": spec.kind, "t": None, "k": None, "seq": None}  # in order
    _encode_one(out, "seq", seq, _put_seq, f"{spec.kind}.seq")
    for f, where in zip(spec.fields, spec.paths):
        _encode_one(out, f.name, getattr(obj, f.attr), f.enc, where)
    return msgpack.packb(out, use_bin_type=True)


def _put_seq(x: Any, where: str) -> int:
    return _put_int(x, where, 0, SEQ_MAX)


def _encode_one(out: dict, name: str, value: Any, enc: Callable[[Any, str], Any], where: str) -> None:
    try:
        out[name] = enc(value, where)
    except WireError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:  # e.g. a None where a float belongs
        raise WireError(f"{where}: cannot encode {_what(value)}: {str(exc)[:120]}") from None


def _decode_map(spec: _Spec, m: Any, ctx: WireContext) -> tuple[Any, int]:
    kind = spec.kind
    if type(m) is not dict:
        raise WireError(f"{kind}: payload must be a msgpack map, got {_what(m)}")
    # Version and type first: a payload from another version may well have other fields.
    v = m.get("v")
    if type(v) is not int:
        raise WireError(f"{kind}.v: schema version must be an integer, got {_what(v)}")
    if v != SCHEMA_VERSION:
        age = "newer" if v > SCHEMA_VERSION else "older"
        raise WireError(f"{kind}.v: schema version {v} is {age} than this codec's {SCHEMA_VERSION}; "
                        f"every process of a run needs the same supcov version")
    if m.get("type") != kind:
        raise WireError(f"{kind}.type: expected {kind!r}, got {_what(m.get('type'))}")
    if spec.optional and not spec.optional.keys() <= m.keys():
        m = {**spec.optional, **m}
    _check_keys(m, spec.keys, kind)
    seq = _get_int(m["seq"], f"{kind}.seq", 0, SEQ_MAX)
    st = _Decoding(ctx)
    values = {f.attr: f.dec(m[f.name], where, st) for f, where in zip(spec.fields, spec.paths)}
    obj = spec.cls(**values)
    if spec.finish is not None:
        spec.finish(obj)
    return obj, seq
