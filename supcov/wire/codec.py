"""The entry points: :func:`encode`, :func:`decode`, :func:`encode_each`, :func:`kind_of`, and a message's key
expression (:func:`key_for`, :func:`decode_sample`).  Each takes a hot kind's fast path when there is one
and the declarative codec otherwise."""

from __future__ import annotations

from typing import Any, Iterator, Sequence

from supcov.keys import Keys, kind_of_key
from supcov.wire import fast_decode, fast_encode, schemas
from supcov.wire.checks import _what
from supcov.wire.context import WireContext, WireError
from supcov.wire.declarative import _decode_map, _encode
from supcov.wire.fast_encode import _encode_each
from supcov.wire.schemas import KINDS, _Spec
from supcov.wire.unpack import _unpack

# The tables every call looks up, bound by assignment rather than imported by name: CPython 3.11 compiles
# ``name.get(...)`` of a name a ``from ... import`` binds as an attribute load and a call instead of a method
# call, which cost each encode and decode about 0.3 µs.
_BY_CLASS, _BY_KIND = schemas._BY_CLASS, schemas._BY_KIND
_FAST, _FAST_ENC = fast_decode._FAST, fast_encode._FAST_ENC


def _decode(spec: _Spec, data: Any, ctx: WireContext) -> tuple[Any, int]:
    if not isinstance(ctx, WireContext):
        raise TypeError(f"ctx must be a WireContext, got {type(ctx).__name__}")  # a caller bug, not a bad payload
    try:
        m = _unpack(data, ctx, spec.kind)
        fast = _FAST.get(spec.kind)
        if fast is not None and type(m) is dict:
            try:
                got = fast(m, ctx)
            except Exception:  # noqa: BLE001 - anything unforeseen: the declarative path decides
                got = None
            if got is not None:
                return got
        return _decode_map(spec, m, ctx)
    except WireError:
        raise
    except Exception as exc:  # safety net: whatever slips past the checks is still just a bad message
        raise WireError(f"{spec.kind}: undecodable payload ({type(exc).__name__}: {str(exc)[:120]})") from None


def _spec_of_kind(kind: str) -> _Spec:
    spec = _BY_KIND.get(kind) if isinstance(kind, str) else None
    if spec is None:
        raise WireError(f"unknown message kind {_what(kind)}; expected one of {', '.join(KINDS)}")
    return spec


def encode(obj: Any, seq: int) -> bytes:
    """Any message of :mod:`supcov.messages` → payload; ``seq`` is the publisher's sequence number (≥ 0)."""
    spec = _BY_CLASS.get(type(obj))
    if spec is None:
        raise WireError(f"not a wire message: {_what(obj)}")
    fast = _FAST_ENC.get(type(obj))
    if fast is not None:
        try:
            data = fast(obj, seq)
        except Exception:  # noqa: BLE001 - anything unforeseen: the field codecs decide
            data = None
        if data is not None:
            return data
    return _encode(spec, obj, seq)


def encode_each(msgs: Sequence[Any], seqs: Sequence[int]) -> Iterator[bytes]:
    """``encode(m, s)`` of each message and sequence number in turn, lazily (an error comes where that
    message's encode would raise it): the same bytes, with one tick's states (the same t and k) packed from
    pieces shared by the tick and by each agent."""
    return _encode_each(msgs, seqs, encode)


def decode(kind: str, data: bytes, ctx: WireContext) -> tuple[Any, int]:
    """Payload of message ``kind`` → (message, seq); raises :class:`WireError` on any bad payload."""
    return _decode(_spec_of_kind(kind), data, ctx)


def kind_of(obj: Any) -> str:
    """The kind string of a message object."""
    spec = _BY_CLASS.get(type(obj))
    if spec is None:
        raise WireError(f"not a wire message: {_what(obj)}")
    return spec.kind


# ---------------------------------------------------------------------------
# Key expressions ↔ kinds.

def key_for(keys: Keys, obj: Any) -> str:
    """The key expression a message object is published on."""
    spec = _BY_CLASS.get(type(obj))
    if spec is None:
        raise WireError(f"not a wire message: {_what(obj)}")
    if spec.kind == "stats":
        return keys.stats(obj.role, obj.name)
    return getattr(keys, spec.kind)(*(getattr(obj, i) for i in spec.ids))


def decode_sample(keys: Keys, key: str, data: bytes, ctx: WireContext) -> tuple[str, Any, int]:
    """A received (key, payload) → (kind, message, seq); the ids in the payload must match the key's."""
    info = kind_of_key(keys, key)
    if info is None:
        raise WireError(f"key {_what(key)} is not a message key of run {keys.run!r}")
    obj, seq = decode(info.kind, data, ctx)
    spec = _BY_KIND[info.kind]
    for name in spec.ids:
        if getattr(obj, name) != getattr(info, name):
            raise WireError(f"{info.kind}.{name}: payload says {_what(getattr(obj, name))} "
                            f"but it arrived on {key!r}")
    if info.kind == "stats" and keys.stats(obj.role, obj.name) != key:
        # A report is a heartbeat of the process its key names: one naming another process is refused.
        raise WireError(f"stats: a report of {_what(obj.role)} {_what(obj.name)} arrived on {key!r}")
    return info.kind, obj, seq
