"""A stranger's bytes against the codec's fast paths: byte-level differential fuzzing.

``wire.decode`` takes two shortcuts a declarative decoder does not: a payload of at most
``ctx.max_items`` bytes is unpacked without counting its items (``unpack._unpack``), and a map that looks
like a valid clock, state, guidance or pose is built by ``fast_decode._FAST`` without the field codecs.  Both
must be invisible: for any bytes, ``wire.decode`` gives what the declarative decoder gives (the items
counted by ``unpack._Budget`` on every payload, then ``wire_declarative._decode_map``) — the same message bit for bit,
or a ``WireError`` with the same text.

tests/supcov/test_wire.py mutates *unpacked maps* and packs them again; the hostile payloads here are
made at the byte level, which a map cannot express: duplicate keys, non-str keys (bin, int, nil, float),
ext types, float32 numbers, ints in wider encodings than needed, truncated and trailing bytes, lengths
declared far beyond the data, deep nesting, invalid UTF-8, and entries in another order.
"""

from __future__ import annotations

import math
import struct

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from supcov import wire
from supcov.messages import EMPTY2, AgentCmd, AgentPose, AgentState, Clock, Guidance, Patch
from supcov.reference import MinJerk, Polyline
from supcov.transition import Mode
from supcov.wire import WireContext, WireError
from supcov.wire import declarative as wire_declarative, fast_decode, schemas, unpack

# max_items = 256 + 16·3 = 304 bytes: poses, clocks and small states take the uncounted unpack, guidances
# with a patch and states with many neighbours the counted one.
CTX = WireContext(teams={"red": 3, "blue": 2}, grid_shape=(12, 16))
BIG = WireContext(teams={"red": 3, "blue": 2, "crowd": 40}, grid_shape=(12, 16))   # max_items 896

SAMPLES = [
    Clock(t=0.0, k=0, dt=0.05),
    Clock(t=12.35, k=247, dt=0.05, done=True),
    AgentState(t=1.0, k=20, team="red", agent=2, x=-0.0, y=5e-324, theta=math.pi,
               neighbours=np.array([[1.5, -2.25], [0.1, 1e300]])),
    AgentState(t=1.0, k=20, team="blue", agent=0, x=1.0, y=2.0, theta=-1.0, neighbours=EMPTY2.copy()),
    AgentState(t=1.0, k=20, team="red", agent=0, x=1.0, y=2.0, theta=-1.0,
               neighbours=np.arange(10.0).reshape(5, 2)),
    AgentPose(t=2.5, k=50, team="blue", agent=1, p=np.array([0.1, 0.2]), theta=-3.0, mode=Mode.TO_TRACKING,
              gamma=0.37, sense=1.0, u=np.array([1 / 3, -2 / 3]), lhat=0.125,
              cmd=AgentCmd(t=2.5, k=50, team="blue", agent=1, v=-0.25, omega=1 / 3)),
    AgentPose(t=2.5, k=50, team="red", agent=0, p=np.array([20.0, 20.0]), theta=0.0, mode=Mode.TRACKING,
              gamma=0.0, sense=0.0, u=np.zeros(2), lhat=math.nan),
    Guidance(t=-math.inf, k=-1, team="red", agent=0, mode=Mode.COVERAGE, t_switch=-math.inf, reference=None,
             patch_k=-1),
    Guidance(t=3.0, k=60, team="red", agent=1, mode=Mode.TO_TRACKING, t_switch=2.95,
             reference=MinJerk(p0=(1.0, 2.0), p1=(3.0, 4.1), t0=3.95, duration=7.5), patch_k=60,
             sup_p=(20.25, 19.5), sup_v=(0.1, -1 / 3),
             patch=Patch(t=3.0, k=60, team="red", agent=1, epoch=2.95, i0=3, j0=10,
                         a=np.linspace(0.0, 1.0, 18).reshape(3, 6))),
    Guidance(t=3.0, k=60, team="blue", agent=0, mode=Mode.TRACKING, t_switch=0.1,
             reference=Polyline(points=((0.0, 0.0), (10.0, 0.0)), t0=0.1, speed=0.6), patch_k=60),
]
PAYLOADS = [(wire.kind_of(m), wire.encode(m, 7)) for m in SAMPLES]


def declarative(kind: str, data: bytes, ctx: WireContext):
    """What the codec decides without its shortcuts: every payload's items counted, the field codecs."""
    spec = schemas._BY_KIND[kind]
    if len(data) > wire.MAX_PAYLOAD:
        return WireError(f"{kind}: payload of {len(data)} bytes exceeds the {wire.MAX_PAYLOAD}-byte limit")
    budget = unpack._Budget(ctx.max_items)
    try:
        m = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True, list_hook=budget.list_hook,
                            object_pairs_hook=budget.pairs_hook, max_str_len=wire.MAX_STR,
                            max_bin_len=wire.MAX_PAYLOAD, max_array_len=wire.MAX_LIST, max_map_len=wire.MAX_MAP,
                            max_ext_len=0)
    except WireError as exc:
        return WireError(f"{kind}: {exc}")
    except Exception as exc:  # noqa: BLE001 - as unpack._unpack words it
        return WireError(f"{kind}: not a valid msgpack payload ({type(exc).__name__}: {str(exc)[:120]})")
    try:
        return wire_declarative._decode_map(spec, m, ctx)
    except WireError as exc:
        return exc


def public(kind: str, data: bytes, ctx: WireContext):
    try:
        return wire.decode(kind, data, ctx)
    except WireError as exc:
        return exc


def _bits(v):
    """A decoded value in a form where equal means bit for bit (floats by their bytes, arrays by dtype and data)."""
    if isinstance(v, float):
        return ("f", struct.pack("<d", v))
    if isinstance(v, np.ndarray):
        return ("a", v.dtype.str, v.shape, v.tobytes(), v.flags.writeable)
    if isinstance(v, (tuple, list)):
        return (type(v).__name__, tuple(map(_bits, v)))
    if hasattr(v, "__dataclass_fields__"):
        return (type(v).__name__, tuple((f, _bits(getattr(v, f))) for f in v.__dataclass_fields__))
    return (type(v).__name__, v)


def assert_agree(kind: str, data: bytes, ctx: WireContext = CTX) -> bool:
    """wire.decode and the declarative decoder agree on ``data``; True if the payload was accepted."""
    want, got = declarative(kind, data, ctx), public(kind, data, ctx)
    if isinstance(want, WireError) or isinstance(got, WireError):
        assert type(got) is type(want) and str(got) == str(want), f"{data!r}: decode {got!r}, declarative {want!r}"
        return False
    assert got[1] == want[1] and _bits(got[0]) == _bits(want[0]), f"{data!r}: decode {got!r}, declarative {want!r}"
    return True


# --- raw msgpack pieces --------------------------------------------------------------------------------------

def _pairs(data: bytes) -> list[tuple[bytes, bytes]]:
    """A valid payload's top-level map as (packed key, packed value) pieces, in order."""
    m = msgpack.unpackb(data, raw=False)
    return [(msgpack.packb(k, use_bin_type=True), msgpack.packb(v, use_bin_type=True)) for k, v in m.items()]


def _map(pairs: list[tuple[bytes, bytes]], declared: int | None = None) -> bytes:
    n = len(pairs) if declared is None else declared
    head = bytes([0x80 | n]) if n < 16 else b"\xde" + struct.pack(">H", n)
    return head + b"".join(k + v for k, v in pairs)


def _wide_int(n: int) -> list[bytes]:
    """``n`` in every msgpack int encoding that holds it (a decoder must take them all as the same int)."""
    out = []
    for code, fmt, lo, hi in ((0xcc, ">B", 0, 2 ** 8 - 1), (0xcd, ">H", 0, 2 ** 16 - 1), (0xce, ">I", 0, 2 ** 32 - 1),
                              (0xcf, ">Q", 0, 2 ** 64 - 1), (0xd0, ">b", -2 ** 7, 2 ** 7 - 1),
                              (0xd1, ">h", -2 ** 15, 2 ** 15 - 1), (0xd2, ">i", -2 ** 31, 2 ** 31 - 1),
                              (0xd3, ">q", -2 ** 63, 2 ** 63 - 1)):
        if lo <= n <= hi:
            out.append(bytes([code]) + struct.pack(fmt, n))
    return out


def _f32(x: float) -> bytes:
    return b"\xca" + struct.pack(">f", x)


ATOMS = [
    b"\xc0", b"\xc2", b"\xc3", b"\x00", b"\x01", b"\xff", b"\x7f", b"\xcf" + b"\xff" * 8, b"\xd3" + b"\x80" + b"\x00" * 7,
    b"\xd3" + b"\xff" * 8, _f32(0.5), _f32(1.0), _f32(math.nan), _f32(math.inf), _f32(3.4e38), _f32(1e-45),
    b"\xcb" + struct.pack(">d", math.nan), b"\xcb" + struct.pack(">d", -math.inf), b"\xcb" + struct.pack(">d", -0.0),
    b"\xcb" + struct.pack(">d", 2.5), b"\xcb" + struct.pack(">d", 1e308),
    b"\xd4\x01\x00", b"\xd4\xff\x00", b"\xd6\xff\x00\x00\x00\x00", b"\xc7\x00\x05", b"\xc7\x00\xff", b"\xc7\x01\x05\x00",
    b"\xa0", b"\xa3red", b"\xa4blue", b"\xa5state", b"\xa4pose", b"\xa5clock", b"\xa8guidance", b"\xa3<f8", b"\xa2\xc3\x28",
    b"\xd9\xff" + b"a" * 255, b"\xda\x01\x01" + b"a" * 257, b"\xc4\x00", b"\xc4\x03red", b"\xc4\x08" + b"\x00" * 8,
    b"\x90", b"\x91\xcb" + struct.pack(">d", 1.0), b"\x92" + (b"\xcb" + struct.pack(">d", 1.0)) * 2,
    b"\x92" + _f32(1.0) * 2, b"\x92\x01\x02", b"\x80", b"\x81\xa1a\x01", b"\x91" * 40 + b"\xc0", b"\x81\xa1a" * 40 + b"\xc0",
    b"\xdd\xff\xff\xff\xff", b"\xdf\xff\xff\xff\xff", b"\xdb\xff\xff\xff\xff", b"\xc6\xff\xff\xff\xff",
    b"\xdc\x00\x02\x01\x02", b"\xde\x00\x00", b"\xc1",
]
KEYS = [b"\xc4\x01v", b"\xc4\x04type", b"\x00", b"\x01", b"\xc0", b"\xc3", b"\xcb" + struct.pack(">d", 1.0), b"\x90",
        b"\xa0", b"\xa5extra", b"\xa1V", b"\xa2v\x00", b"\xa2\xc3\x28", b"\xd4\x01\x00"]


def _mutate(pairs: list[tuple[bytes, bytes]], data: st.DataObject) -> list[tuple[bytes, bytes]]:
    pairs = list(pairs)
    n = data.draw(st.integers(0, len(pairs) - 1), label="entry")
    key, value = pairs[n]
    op = data.draw(st.sampled_from(["value", "value", "key", "dup", "dup-same", "drop", "swap", "wide", "f32",
                                    "nest"]), label="op")
    if op == "value":
        pairs[n] = (key, data.draw(st.sampled_from(ATOMS), label="atom"))
    elif op == "key":
        pairs[n] = (data.draw(st.sampled_from(KEYS), label="key"), value)
    elif op == "dup":   # the same key twice, the second with another value (which one would win?)
        pairs.insert(data.draw(st.integers(0, len(pairs)), label="at"), (key, data.draw(st.sampled_from(ATOMS))))
    elif op == "dup-same":
        pairs.append((key, value))
    elif op == "drop":
        del pairs[n]
    elif op == "swap":
        m = data.draw(st.integers(0, len(pairs) - 1), label="with")
        pairs[n], pairs[m] = pairs[m], pairs[n]
    elif op == "wide":   # an int in a wider encoding, or a float64 narrowed to float32 where it is exact
        v = msgpack.unpackb(value, raw=False)
        if type(v) is int:
            pairs[n] = (key, data.draw(st.sampled_from(_wide_int(v) or [value]), label="wide"))
    elif op == "f32":
        v = msgpack.unpackb(value, raw=False)
        if type(v) is float and (math.isnan(v) or float(np.float32(v)) == v):
            pairs[n] = (key, _f32(v))
        elif type(v) is list and all(type(x) is float for x in v):
            pairs[n] = (key, bytes([0x90 | len(v)]) + b"".join(_f32(x) for x in v))
    elif op == "nest":   # the value wrapped in a one-element list or map
        pairs[n] = (key, data.draw(st.sampled_from([b"\x91" + value, b"\x81" + key + value])))
    return pairs


def _finish(payload: bytes, data: st.DataObject) -> bytes:
    end = data.draw(st.sampled_from(["as is", "as is", "truncate", "trail", "count+1", "count-1"]), label="end")
    if end == "truncate" and len(payload) > 1:
        return payload[:data.draw(st.integers(0, len(payload) - 1), label="cut")]
    if end == "trail":
        return payload + data.draw(st.sampled_from([b"\x00", b"\xc0", b"\x80", payload]), label="tail")
    return payload


@pytest.mark.timeout(120)
@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_hostile_bytes_decode_as_the_declarative_decoder_says(data):
    """Byte-level mutations of valid payloads of every fast-path kind (and a guidance along a Polyline): the
    same message or the same error, in a context where a payload takes the uncounted unpack and in one where
    a larger budget makes more of them take it."""
    kind, payload = data.draw(st.sampled_from(PAYLOADS), label="sample")
    pairs = _pairs(payload)
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        pairs = _mutate(pairs, data) or pairs
    declared = None
    if data.draw(st.integers(0, 5), label="miscount") == 0:
        declared = max(0, len(pairs) + data.draw(st.sampled_from([-1, 1, 30]), label="by"))
    raw = _finish(_map(pairs, declared), data)
    ctx = data.draw(st.sampled_from([CTX, BIG]), label="ctx")
    assert_agree(kind, raw, ctx)


def test_every_sample_is_accepted_and_every_single_atom_or_key_in_every_entry_agrees():
    """Exhaustive over one mutation: each top-level value replaced by each hostile atom, each key by each hostile
    key, each entry duplicated (same and other value), dropped, narrowed; and every truncation of each payload."""
    accepted = refused = 0
    for kind, payload in PAYLOADS:
        assert assert_agree(kind, payload), kind
        pairs = _pairs(payload)
        variants = []
        for n, (key, value) in enumerate(pairs):
            variants += [pairs[:n] + [(key, a)] + pairs[n + 1:] for a in ATOMS]
            variants += [pairs[:n] + [(k, value)] + pairs[n + 1:] for k in KEYS]
            variants += [pairs + [(key, value)], [(key, b"\xc0")] + pairs, pairs + [(key, b"\xc0")],
                         pairs[:n] + pairs[n + 1:]]
            v = msgpack.unpackb(value, raw=False)
            if type(v) is int:
                variants += [pairs[:n] + [(key, w)] + pairs[n + 1:] for w in _wide_int(v)]
            if type(v) is float and float(np.float32(v)) == v:
                variants.append(pairs[:n] + [(key, _f32(v))] + pairs[n + 1:])
        for ps in variants:
            ok = assert_agree(kind, _map(ps))
            accepted, refused = accepted + ok, refused + (not ok)
        for cut in range(len(payload)):
            assert not assert_agree(kind, payload[:cut])
        assert not assert_agree(kind, payload + b"\xc0")
    # Both outcomes occurred (another valid encoding of the same value is accepted: wider ints, float32).
    assert accepted > 50 and refused > 1000, (accepted, refused)


def test_a_float32_or_a_wide_int_on_the_wire_decodes_to_the_same_message_through_the_fast_path():
    """Another valid encoding of the same values is the same message, and it takes the fast path (not only the
    declarative one): a stranger cannot make a receiver spend the slow path's time with an odd encoding."""
    kind, payload = "pose", wire.encode(SAMPLES[5], 7)
    pairs = [(k, _f32(0.5) if k == b"\xa5gamma" else v) for k, v in _pairs(payload)]
    pairs = [(k, b"\xcf" + struct.pack(">Q", 50) if k == b"\xa1k" else v) for k, v in pairs]
    m = msgpack.unpackb(_map(pairs), raw=False)
    assert fast_decode._FAST[kind](m, CTX) is not None
    got, seq = wire.decode(kind, _map(pairs), CTX)
    assert (got.gamma, got.k, seq) == (0.5, 50, 7)
