"""Payload bytes to msgpack objects under the limits: size, string, list and map lengths, the item budget,
no duplicate keys; what msgpack refuses becomes a :class:`WireError`."""

from __future__ import annotations

from typing import Any

import msgpack

from supcov.wire.checks import _what
from supcov.wire.context import MAX_LIST, MAX_MAP, MAX_PAYLOAD, MAX_STR, WireContext, WireError


class _Budget:
    """Counts list elements and map entries while msgpack builds them; ``build`` makes each map from its
    (key, value) pairs: by default refusing duplicate keys, as the codec does."""

    __slots__ = ("left", "build")

    def __init__(self, items: int, build=None):
        self.left = items
        self.build = build or _no_duplicate_keys

    def _spend(self, n: int) -> None:
        self.left -= n
        if self.left < 0:
            raise WireError("payload has more list elements and map entries than any message of this run")

    def list_hook(self, items: list) -> list:
        self._spend(len(items))
        return items

    def pairs_hook(self, pairs: list) -> dict:
        self._spend(len(pairs))
        return self.build(pairs)


def _no_duplicate_keys(pairs: list) -> dict:
    """A map from msgpack's (key, value) pairs, refused if a key comes twice (a dict would keep the last)."""
    m = dict(pairs)
    if len(m) != len(pairs):
        raise WireError("payload has a map with a duplicate key")
    return m



def _unpack(data: Any, ctx: WireContext, kind: str) -> Any:
    try:
        size = memoryview(data).nbytes
    except TypeError:
        raise WireError(f"{kind}: payload must be bytes, got {_what(data)}") from None
    if size > MAX_PAYLOAD:
        raise WireError(f"{kind}: payload of {size} bytes exceeds the {MAX_PAYLOAD}-byte limit")
    try:
        if size <= ctx.max_items:
            # Every list element and map entry starts at a byte of its own, so a payload of at most max_items
            # bytes cannot overrun the budget: only the duplicate-key check is left (a pose, a state with a few
            # neighbours, a clock: one Python call per map instead of one per list and map, and no _Budget).
            # The limits are spelled out in both calls: passed as **kwargs they cost unpackb ~0.9 µs a call.
            return msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True,
                                   object_pairs_hook=_no_duplicate_keys,
                                   max_str_len=MAX_STR, max_bin_len=MAX_PAYLOAD, max_array_len=MAX_LIST,
                                   max_map_len=MAX_MAP, max_ext_len=0)
        budget = _Budget(ctx.max_items)
        return msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True,
                               list_hook=budget.list_hook, object_pairs_hook=budget.pairs_hook,
                               max_str_len=MAX_STR, max_bin_len=MAX_PAYLOAD, max_array_len=MAX_LIST,
                               max_map_len=MAX_MAP, max_ext_len=0)
    except WireError as exc:
        raise WireError(f"{kind}: {exc}") from None
    except Exception as exc:  # msgpack's own errors, bad UTF-8, unhashable keys, too deep nesting...
        raise WireError(f"{kind}: not a valid msgpack payload ({type(exc).__name__}: {str(exc)[:120]})") from None
