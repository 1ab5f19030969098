"""The msgpack wire codec: exact round trips, and hostile payloads that must end as WireError only."""

from __future__ import annotations

import copy
import dataclasses
import enum
import math
import struct

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from supcov import wire
from supcov.wire import checks, codec, declarative, fast_decode, fast_encode, schemas, unpack
from supcov.keys import Keys
from supcov.messages import (EMPTY2, AgentCmd, AgentPose, AgentState, Claims, Clock, CoverageIncrement, Guidance,
                             NodeStats, Patch, Status, SupervisorPose)
from supcov.reference import MinJerk, Polyline
from supcov.transition import Mode
from supcov.wire import WireContext, WireError

TEAMS = {"red": 3, "blue-2": 2}
NY, NX = 40, 60
CTX = WireContext(teams=TEAMS, grid_shape=(NY, NX))
KEYS = Keys(run="r1")
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _field(shape, seed=0):
    """Awkward float64 values: tiny, huge, negative zero, subnormal."""
    a = np.random.default_rng(seed).standard_normal(shape) * 10.0 ** np.random.default_rng(seed + 1).integers(
        -300, 300, shape)
    a.flat[0] = -0.0
    if a.size > 1:
        a.flat[1] = 5e-324
    return a


def samples() -> list:
    """At least one valid message of every kind under CTX, several for the interesting kinds."""
    return [
        Clock(t=0.0, k=0, dt=0.05),
        Clock(t=12.35, k=247, dt=0.05),
        AgentState(t=1.0, k=20, team="red", agent=2, x=-0.0, y=5e-324, theta=math.pi,
                   neighbours=np.array([[1.5, -2.25], [0.1, 1e300]])),
        AgentState(t=1.0, k=20, team="blue-2", agent=0, x=1.0, y=2.0, theta=-1.0, neighbours=EMPTY2.copy()),
        AgentPose(t=2.5, k=50, team="blue-2", agent=1, p=np.array([0.1, 0.2]), theta=-3.0, mode=Mode.TO_TRACKING,
                  gamma=0.37, sense=0.37, u=np.array([1 / 3, -2 / 3]), lhat=0.125,
                  cmd=AgentCmd(t=2.5, k=50, team="blue-2", agent=1, v=-0.25, omega=1 / 3)),
        AgentPose(t=2.5, k=50, team="red", agent=0, p=np.array([20.0, 20.0]), theta=0.0, mode=Mode.TRACKING,
                  gamma=0.0, sense=0.0, u=np.zeros(2), lhat=math.nan),
        # Wire schema 3: the pose carries the agent's command of its tick.
        AgentPose(t=2.5, k=50, team="red", agent=1, p=np.array([1.5, 2.0]), theta=0.5, mode=Mode.COVERAGE,
                  gamma=1.0, sense=1.0, u=np.array([0.5, 0.0]), lhat=0.5,
                  cmd=AgentCmd(t=2.5, k=50, team="red", agent=1, v=0.8, omega=-4.0)),
        Guidance(t=-math.inf, k=-1, team="red", agent=0, mode=Mode.COVERAGE, t_switch=-math.inf, reference=None,
                 patch_k=-1),
        Guidance(t=-0.05, k=-1, team="red", agent=2, mode=Mode.COVERAGE, t_switch=-math.inf, reference=None,
                 patch_k=-1, sup_p=(20.0, 20.0), sup_v=(0.0, 0.0)),
        Guidance(t=3.0, k=60, team="red", agent=1, mode=Mode.TO_TRACKING, t_switch=2.95,
                 reference=MinJerk(p0=(1.0, 2.0), p1=(3.0, 4.1), t0=3.95, duration=7.5), patch_k=60,
                 sup_p=(20.25, 19.5), sup_v=(0.1, -1 / 3),
                 patch=Patch(t=3.0, k=60, team="red", agent=1, epoch=2.95, i0=3, j0=50, a=_field((7, 10), 4))),
        Guidance(t=3.0, k=60, team="blue-2", agent=0, mode=Mode.TRACKING, t_switch=0.1,
                 reference=Polyline(points=((0.0, 0.0), (10.0, 0.0), (10.0, 1.5)), t0=0.1, speed=0.6), patch_k=60),
        Guidance(t=9.0, k=180, team="blue-2", agent=1, mode=Mode.DONE, t_switch=8.0,
                 reference=MinJerk(p0=(1.0, 1.0), p1=(1.0, 1.0), t0=8.0, duration=0.0), patch_k=175),
        Patch(t=3.0, k=60, team="blue-2", agent=0, epoch=2.95, i0=3, j0=50, a=_field((7, 10))),
        Patch(t=3.0, k=60, team="red", agent=2, epoch=2.95, i0=0, j0=0, a=_field((NY, NX), seed=3)),
        SupervisorPose(t=3.0, k=60, team="red", p=np.array([20.0, 20.0]), v=np.array([0.0, -0.1])),
        Status(t=3.0, k=60, team="red", covered_fraction=0.5, e=123.4, modes={1: 2, 3: 1}, done=False, lost=[]),
        Status(t=9.0, k=180, team="blue-2", covered_fraction=1.0, e=0.0, modes={5: 1}, done=True, lost=[1]),
        CoverageIncrement(t=3.0, k=60, team="red", windows=[(0, 0, _field((3, 4), 5)), (37, 55, _field((3, 5), 6))]),
        CoverageIncrement(t=3.0, k=60, team="blue-2", windows=[]),
        Claims(t=3.0, k=60, team="blue-2", targets=np.array([[1.0, 2.0]]), covering=EMPTY2.copy()),
        Claims(t=3.0, k=60, team="red", targets=EMPTY2.copy(), covering=np.array([[1.0, 2.0], [3.0, 4.0], [5, 6]])),
        NodeStats(t=3.0, k=60, role="agent", name="red/2", invalid=3, dropped=0, deadline_misses=1, final=False),
        NodeStats(t=9.0, k=180, role="world", name="", invalid=0, dropped=7, deadline_misses=0, final=True),
        Clock(t=9.0, k=180, dt=0.05, done=True),
    ]


SAMPLES = samples()
FIRST = {wire.kind_of(m): m for m in reversed(SAMPLES)}  # first sample of each kind


def assert_same(a, b, where="msg"):
    """Equal in type and value; floats and arrays bit for bit (NaN equals NaN)."""
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and b.dtype == np.float64, where
        assert a.shape == b.shape and np.ascontiguousarray(a, "<f8").tobytes() == b.astype("<f8").tobytes(), where
        assert b.flags.writeable, where
        return
    assert type(a) is type(b), f"{where}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, float):
        assert struct.pack("<d", a) == struct.pack("<d", b) or (math.isnan(a) and math.isnan(b)), f"{where}: {a} {b}"
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for n, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{n}]")
    elif isinstance(a, dict):
        assert list(a) == list(b) or a.keys() == b.keys(), where
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    else:
        assert a == b, f"{where}: {a!r} vs {b!r}"


def raw(msg) -> dict:
    return msgpack.unpackb(wire.encode(msg, 7))


def pack(d) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def reject(kind: str, data, *needles: str) -> WireError:
    """Decoding must raise WireError (nothing else), whose text contains every needle."""
    with pytest.raises(WireError) as info:
        wire.decode(kind, data, CTX)
    for needle in needles:
        assert needle in str(info.value), f"{needle!r} not in {str(info.value)!r}"
    return info.value


def decodes_or_wire_error(kind: str, data) -> None:
    try:
        wire.decode(kind, data, CTX)
    except WireError:
        pass


# ---------------------------------------------------------------------------
# Round trips

def test_samples_cover_every_kind():
    assert set(FIRST) == set(wire.KINDS) == set(wire.CLASSES)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_is_exact(msg):
    kind = wire.kind_of(msg)
    data = wire.encode(msg, 12345)
    back, seq = wire.decode(kind, data, CTX)
    assert seq == 12345
    assert_same(msg, back)


def test_envelope_fields_and_order():
    m = raw(SAMPLES[0])
    assert list(m)[:5] == ["v", "type", "t", "k", "seq"]
    assert m["v"] == wire.SCHEMA_VERSION == 3 and m["type"] == "clock" and m["seq"] == 7


def test_modes_and_references_come_back_typed():
    for msg in SAMPLES:
        back, _ = wire.decode(wire.kind_of(msg), wire.encode(msg, 0), CTX)
        if hasattr(msg, "mode"):
            assert type(back.mode) is Mode and back.mode == msg.mode
        if isinstance(msg, Guidance):
            assert back.reference == msg.reference
            if back.reference is not None:
                for t in (0.0, 3.0, 5.0, 20.0):  # same parameters, same trajectory
                    p0, v0 = msg.reference.at(t)
                    p1, v1 = back.reference.at(t)
                    assert p0.tobytes() == p1.tobytes() and v0.tobytes() == v1.tobytes()


def test_non_finite_sentinels_travel_as_nil():
    g = raw(FIRST["guidance"])
    assert g["t"] is None and g["t_sw"] is None
    assert raw(SAMPLES[5])["lhat"] is None  # the TRACKING pose: ℓ̂ not evaluated
    back, _ = wire.decode("pose", wire.encode(SAMPLES[5], 0), CTX)
    assert math.isnan(back.lhat)


def test_arrays_travel_raw_little_endian():
    m = raw(FIRST["state"])["nbrs"]
    assert m == {"dtype": "<f8", "shape": [2, 2], "data": np.array([[1.5, -2.25], [0.1, 1e300]], "<f8").tobytes()}


def test_decoded_arrays_are_private_copies():
    msg = SAMPLES[12]
    data = wire.encode(msg, 0)
    first, _ = wire.decode("patch", data, CTX)
    first.a[:] = 99.0  # must not touch the payload or later decodes
    second, _ = wire.decode("patch", data, CTX)
    assert_same(msg.a, second.a)


def test_numpy_scalars_encode_like_python_numbers():
    msg = Clock(t=np.float64(1.0), k=np.int64(20), dt=np.float64(0.05), done=np.bool_(False))
    back, _ = wire.decode("clock", wire.encode(msg, np.int64(3)), CTX)
    assert back == Clock(t=1.0, k=20, dt=0.05) and type(back.k) is int and type(back.done) is bool
    pose = dataclasses.replace(SAMPLES[6], cmd=AgentCmd(t=2.5, k=50, team="red", agent=1, v=np.float64(0.5),
                                                         omega=np.float64(-1.0)))
    back, _ = wire.decode("pose", wire.encode(pose, 0), CTX)
    assert back.cmd == AgentCmd(t=2.5, k=50, team="red", agent=1, v=0.5, omega=-1.0) and type(back.cmd.v) is float


finite = st.floats(allow_nan=False, allow_infinity=False)
modest = st.floats(-1e150, 1e150)  # Polyline computes segment lengths: keep their squares finite
unit = st.floats(0.0, 1.0)   # weights and intensities: pose.gamma, pose.sense
ids = st.sampled_from([(team, i) for team, n in TEAMS.items() for i in range(n)])
ticks = st.integers(-1, wire.K_MAX)
modes = st.sampled_from(list(Mode))


def points(max_rows):
    return st.integers(0, max_rows).flatmap(lambda n: arrays(np.float64, (n, 2), elements=finite))


def vec2():
    return arrays(np.float64, (2,), elements=finite)


def block():
    return st.tuples(st.integers(0, NY), st.integers(0, NX)).flatmap(
        lambda ij: st.tuples(st.just(ij[0]), st.just(ij[1]), st.tuples(st.integers(0, min(NY - ij[0], 6)),
                                                                      st.integers(0, min(NX - ij[1], 6))).flatmap(
            lambda rc: arrays(np.float64, rc, elements=finite))))


references = st.none() | st.builds(MinJerk, p0=st.tuples(finite, finite), p1=st.tuples(finite, finite), t0=finite,
                                   duration=st.floats(0.0, 1e300)) | st.builds(
    Polyline, points=st.lists(st.tuples(modest, modest), min_size=1, max_size=5).map(tuple), t0=finite,
    speed=st.floats(min_value=5e-324, max_value=1e300))


def _msg(cls, **fields):
    return ids.flatmap(lambda ta: st.builds(cls, t=finite, k=ticks, team=st.just(ta[0]), agent=st.just(ta[1]),
                                            **fields))


def _team_msg(cls, **fields):
    return st.sampled_from(list(TEAMS)).flatmap(lambda team: st.builds(cls, t=finite, k=ticks, team=st.just(team),
                                                                       **fields))


any_message = st.one_of(
    st.builds(Clock, t=finite, k=ticks, dt=st.floats(min_value=5e-324, max_value=1e300)),
    _msg(AgentState, x=finite, y=finite, theta=finite, neighbours=points(sum(TEAMS.values()))),
    _msg(AgentPose, p=vec2(), theta=finite, mode=modes, gamma=unit, sense=unit, u=vec2(),
         lhat=finite | st.just(math.nan)),
    _msg(AgentPose, p=vec2(), theta=finite, mode=modes, gamma=unit, sense=unit, u=vec2(),
         lhat=finite | st.just(math.nan)).flatmap(lambda p: st.tuples(finite, finite).map(
             lambda vw: dataclasses.replace(p, cmd=AgentCmd(t=p.t, k=p.k, team=p.team, agent=p.agent, v=vw[0],
                                                            omega=vw[1])))),
    _msg(Guidance, mode=modes, t_switch=finite | st.just(-math.inf), reference=references,
         patch_k=ticks),
    _msg(Patch, epoch=finite, i0=st.just(0), j0=st.just(0), a=arrays(np.float64, st.tuples(
        st.integers(0, 5), st.integers(0, 5)), elements=finite)),
    _team_msg(SupervisorPose, p=vec2(), v=vec2()),
    _team_msg(Status, covered_fraction=finite, e=finite, modes=st.dictionaries(st.sampled_from([1, 2, 3, 4, 5]),
                                                                              st.integers(0, 0)),
              done=st.booleans(), lost=st.just([0, 1])),
    _team_msg(CoverageIncrement, windows=st.lists(block(), max_size=2)),
    _team_msg(Claims, targets=points(2), covering=points(2)),
)


@FAST
@given(msg=any_message, seq=st.integers(0, wire.SEQ_MAX))
def test_round_trip_of_generated_messages(msg, seq):
    kind = wire.kind_of(msg)
    back, seq2 = wire.decode(kind, wire.encode(msg, seq), CTX)
    assert seq2 == seq
    assert_same(msg, back)


def test_round_trip_of_a_real_run():
    """Every message a short two-team engine run publishes survives the wire bit for bit."""
    from supcov.app.engine import Engine
    from supcov.scenario import load_scenario

    sc = load_scenario("two-teams")
    ctx = WireContext.from_scenario(sc)
    engine = Engine(sc, run_id="wire")
    next_seq: dict[str, int] = {}
    kinds: set[str] = set()
    held: dict = {}

    def tap(key, msg):
        if isinstance(msg, AgentPose):
            held[msg.team, msg.agent] = msg
            return
        if isinstance(msg, AgentCmd):
            # The engine hands the command over on its own key, right after the pose; on the wire it rides on
            # the pose, as the agent node sends it.
            assert key == engine.keys.cmd(msg.team, msg.agent)
            pose = held.pop((msg.team, msg.agent))
            assert (pose.t, pose.k) == (msg.t, msg.k)
            msg = dataclasses.replace(pose, cmd=msg)
            key = engine.keys.pose(msg.team, msg.agent)
        assert wire.key_for(engine.keys, msg) == key
        data = wire.encode(msg, next_seq.get(key, 0))
        if type(msg) in fast_encode._FAST_ENC:  # the cores' own messages take the encoder's fast path, with its bytes
            assert fast_encode._FAST_ENC[type(msg)](msg, next_seq.get(key, 0)) == data
            assert declarative._encode(schemas._BY_CLASS[type(msg)], msg, next_seq.get(key, 0)) == data
        kind, back, seq = wire.decode_sample(engine.keys, key, data, ctx)
        assert seq == next_seq.get(key, 0)
        assert_same(msg, back, kind)
        next_seq[key] = seq + 1
        kinds.add(kind)

    engine.bus.tap(tap)
    engine.run(max_ticks=40)
    assert kinds == set(wire.KINDS) - {"stats"}  # the engine has no processes to report on


# ---------------------------------------------------------------------------
# Encoding refuses what it must not send

@pytest.mark.parametrize("bad", [
    AgentPose(t=math.nan, k=1, team="red", agent=0, p=np.zeros(2), theta=0.0, mode=Mode.COVERAGE, gamma=1.0, sense=1.0, u=np.zeros(2), lhat=0.0),
    AgentPose(t=1.0, k=1, team="red", agent=0, p=np.zeros(2), theta=0.0, mode=Mode.COVERAGE, gamma=1.0, sense=1.0, u=np.zeros(2), lhat=0.0,
              cmd=AgentCmd(t=1.0, k=1, team="red", agent=0, v=math.inf, omega=0.0)),
    AgentPose(t=1.0, k=1, team="red", agent=0, p=np.zeros(2), theta=0.0, mode=Mode.COVERAGE, gamma=1.0, sense=1.0, u=np.zeros(2), lhat=0.0,
              cmd=AgentCmd(t=1.0, k=1, team="red", agent=0, v="0.5", omega=0.0)),
    AgentPose(t=1.0, k=1, team="red", agent=0, p=np.zeros(2), theta=0.0, mode=Mode.COVERAGE, gamma=1.0, sense=1.0, u=np.zeros(2), lhat=0.0, cmd=(0.5, 0.0)),   # not an AgentCmd
    AgentPose(t=1.0, k=1.0, team="red", agent=0, p=np.zeros(2), theta=0.0, mode=Mode.COVERAGE, gamma=1.0, sense=1.0, u=np.zeros(2), lhat=0.0),
    AgentPose(t=1.0, k=-2, team="red", agent=0, p=np.zeros(2), theta=0.0, mode=Mode.COVERAGE, gamma=1.0, sense=1.0, u=np.zeros(2), lhat=0.0),
    AgentPose(t=1.0, k=1, team=3, agent=0, p=np.zeros(2), theta=0.0, mode=Mode.COVERAGE, gamma=1.0, sense=1.0, u=np.zeros(2), lhat=0.0),
    Guidance(t=1.0, k=1, team="red", agent=0, mode=Mode.COVERAGE, t_switch=math.inf, reference=None, patch_k=-1),
    Guidance(t=1.0, k=1, team="red", agent=0, mode=Mode.COVERAGE, t_switch=math.nan, reference=None, patch_k=-1),
    Guidance(t=math.inf, k=1, team="red", agent=0, mode=Mode.COVERAGE, t_switch=0.0, reference=None, patch_k=-1),
    Guidance(t=1.0, k=1, team="red", agent=0, mode=7, t_switch=0.0, reference=None, patch_k=-1),
    Guidance(t=1.0, k=1, team="red", agent=0, mode=Mode.TRACKING, t_switch=0.0, reference="lane", patch_k=-1),
    Guidance(t=1.0, k=1, team="red", agent=0, mode=Mode.TRACKING, t_switch=0.0,
             reference=MinJerk((0, 0), (1, math.nan), 0.0, 1.0), patch_k=-1),
    AgentPose(t=1.0, k=1, team="red", agent=0, p=np.zeros(2), theta=0.0, mode=Mode.COVERAGE, gamma=1.0, sense=1.0,
              u=np.zeros(2), lhat=-math.inf),
    AgentPose(t=1.0, k=1, team="red", agent=0, p=np.zeros(3), theta=0.0, mode=Mode.COVERAGE, gamma=1.0, sense=1.0,
              u=np.zeros(2), lhat=0.0),
    AgentState(t=1.0, k=1, team="red", agent=0, x=0.0, y=0.0, theta=0.0, neighbours=np.array([[0.0, math.nan]])),
    AgentState(t=1.0, k=1, team="red", agent=0, x=0.0, y=0.0, theta=0.0, neighbours=np.zeros((1, 3))),
    Status(t=1.0, k=1, team="red", covered_fraction=0.1, e=1.0, modes={9: 1}, done=False, lost=[]),
    Status(t=1.0, k=1, team="red", covered_fraction=0.1, e=1.0, modes={}, done=1, lost=[]),
], ids=lambda m: type(m).__name__)
def test_encoder_refuses_bad_values(bad):
    with pytest.raises(WireError):
        wire.encode(bad, 0)


@pytest.mark.parametrize("seq", [-1, 2 ** 63, 1.0, True, None])
def test_encoder_refuses_bad_seq(seq):
    with pytest.raises(WireError, match="seq"):
        wire.encode(SAMPLES[0], seq)


def test_encoder_refuses_non_messages():
    for obj in (None, {"t": 1.0}, MinJerk((0, 0), (1, 1), 0.0, 1.0)):
        with pytest.raises(WireError):
            wire.encode(obj, 0)


# ---------------------------------------------------------------------------
# Hostile payloads: WireError, naming the field, and nothing else

@pytest.mark.parametrize("data", [b"", b"\xc1", b"\x00", b"\xc0", pack([1, 2]), pack("clock"), pack(3.5),
                                  b"\xa2\xff\xfe", pack(msgpack.ExtType(1, b"x")), pack({"v": 1}) + b"\x00"])
def test_not_a_message(data):
    reject("clock", data, "clock")


@pytest.mark.parametrize("data", [None, "a string", 17, [b"\x80"], object()])
def test_not_bytes(data):
    reject("clock", data, "bytes")


def test_bytes_like_payloads_are_accepted():
    data = wire.encode(SAMPLES[0], 0)
    for view in (bytearray(data), memoryview(data)):
        assert wire.decode("clock", view, CTX)[0] == SAMPLES[0]


def test_unknown_kind():
    with pytest.raises(WireError, match="unknown message kind"):
        wire.decode("teleport", wire.encode(SAMPLES[0], 0), CTX)


@FAST
@given(data=st.binary(max_size=300), kind=st.sampled_from(wire.KINDS))
def test_random_bytes(data, kind):
    decodes_or_wire_error(kind, data)


msgpackable = st.recursive(
    st.none() | st.booleans() | st.integers(-2 ** 63, 2 ** 64 - 1) | st.floats() | st.text(max_size=12)
    | st.binary(max_size=24),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=25)


@FAST
@given(obj=msgpackable, kind=st.sampled_from(wire.KINDS))
def test_arbitrary_msgpack_objects(obj, kind):
    decodes_or_wire_error(kind, pack(obj))


@FAST
@given(msg=st.sampled_from(SAMPLES), data=st.data())
def test_one_field_replaced_by_anything(msg, data):
    m = raw(msg)
    key = data.draw(st.sampled_from(sorted(m)) | st.text(max_size=6), label="key")
    m[key] = data.draw(msgpackable, label="value")
    decodes_or_wire_error(wire.kind_of(msg), pack(m))


@FAST
@given(msg=st.sampled_from(SAMPLES), data=st.data())
def test_one_byte_flipped(msg, data):
    payload = bytearray(wire.encode(msg, 3))
    at = data.draw(st.integers(0, len(payload) - 1))
    payload[at] ^= data.draw(st.integers(1, 255))
    decodes_or_wire_error(wire.kind_of(msg), bytes(payload))


@pytest.mark.parametrize("kind", wire.KINDS)
def test_every_truncation(kind):
    data = wire.encode(FIRST[kind], 3)
    assert len(data) < 20_000
    for n in range(len(data)):
        reject(kind, data[:n], kind)


BAD_VALUES = [True, 7, 2.5, "x", b"x", [], [1.0, 2.0], {}, None, -(2 ** 63), 2 ** 64 - 1]


def _label(kind: str, name: str) -> str:
    return {f: t for f, t, _ in wire.schema()[kind]}.get(name, "")


def _valid_type(kind: str, name: str, orig, value) -> bool:
    """Whether ``value`` has a type the field accepts (its value may still be out of range)."""
    label = _label(kind, name)
    ok = {type(orig)} | ({type(None)} if label.endswith("?") else set()) | ({float} if label == "float?" else set())
    return type(value) in ok


@pytest.mark.parametrize("msg", list(FIRST.values()) + [SAMPLES[9], SAMPLES[10]], ids=lambda m: type(m).__name__)
def test_wrong_type_in_every_field(msg):
    kind = wire.kind_of(msg)
    base = raw(msg)
    for name, orig in base.items():
        for bad in BAD_VALUES:
            if _valid_type(kind, name, orig, bad):
                continue
            m = dict(base, **{name: bad})
            reject(kind, pack(m), f"{kind}.{name}")


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_floats_rejected_everywhere(value):
    """Even the −∞/NaN sentinel fields take only nil, never a non-finite float."""
    for msg in SAMPLES:
        kind, base = wire.kind_of(msg), raw(msg)
        for name, orig in base.items():
            if type(orig) is float or _label(kind, name) == "float?":
                reject(kind, pack(dict(base, **{name: value})), f"{kind}.{name}", "finite")


def _with_array(msg, name, data: bytes, shape, dtype="<f8"):
    m = raw(msg)
    m[name] = {"dtype": dtype, "shape": shape, "data": data}
    return pack(m)


def test_bad_arrays():
    msg = FIRST["state"]  # nbrs: (n, 2), n ≤ 5 agents
    two = np.array([[1.0, 2.0]]).tobytes()
    reject("state", _with_array(msg, "nbrs", np.array([[1.0, np.nan]]).tobytes(), [1, 2]), "state.nbrs", "NaN")
    reject("state", _with_array(msg, "nbrs", np.array([[np.inf, 0.0]]).tobytes(), [1, 2]), "state.nbrs")
    for dtype in ("<f4", ">f8", "float64", "<i8", "|b1", 8, None):
        reject("state", _with_array(msg, "nbrs", two, [1, 2], dtype), "state.nbrs.dtype")
    reject("state", _with_array(msg, "nbrs", two, [2, 2]), "state.nbrs.data", "needs 32 bytes")
    reject("state", _with_array(msg, "nbrs", two + b"\x00", [1, 2]), "state.nbrs.data")
    reject("state", _with_array(msg, "nbrs", two, [1, 2, 1]), "state.nbrs.shape")
    reject("state", _with_array(msg, "nbrs", two, [2]), "state.nbrs.shape")
    reject("state", _with_array(msg, "nbrs", two, [1, 3]), "state.nbrs.shape")
    reject("state", _with_array(msg, "nbrs", two, [-1, 2]), "state.nbrs.shape")
    reject("state", _with_array(msg, "nbrs", two, [True, 2]), "state.nbrs.shape")
    reject("state", _with_array(msg, "nbrs", two, [1.0, 2]), "state.nbrs.shape")
    reject("state", _with_array(msg, "nbrs", two, "1,2"), "state.nbrs.shape")
    reject("state", _with_array(msg, "nbrs", "text", [1, 2]), "state.nbrs.data")
    # Claimed sizes far beyond the data, or beyond what the run can have.
    reject("state", _with_array(msg, "nbrs", two, [2 ** 40, 2]), "state.nbrs.shape")
    reject("state", _with_array(msg, "nbrs", two, [2 ** 64 - 1, 2 ** 64 - 1]), "state.nbrs.shape")
    six = np.zeros((6, 2)).tobytes()
    reject("state", _with_array(msg, "nbrs", six, [6, 2]), "state.nbrs.shape", "outside [0, 5]")
    m = raw(msg)
    m["nbrs"]["extra"] = 1
    reject("state", pack(m), "state.nbrs", "unexpected field 'extra'")
    del m["nbrs"]["extra"], m["nbrs"]["data"]
    reject("state", pack(m), "state.nbrs", "missing field 'data'")


def test_huge_but_consistent_array_is_refused_by_its_limit():
    msg = FIRST["claims"]  # blue-2 has 2 agents
    n = 100_000
    reject("claims", _with_array(msg, "targets", bytes(16 * n), [n, 2]), "claims.targets.shape")


def _mutate(msg, **changes):
    m = raw(msg)
    m.update(changes)
    return pack(m)


@pytest.mark.parametrize("kind, changes, needle", [
    ("pose", {"team": "green"}, "pose.team: unknown team 'green'"),
    ("pose", {"team": ""}, "pose.team"),
    ("pose", {"team": "x" * 300}, "max_str_len"),     # longer than MAX_STR: refused while unpacking
    ("pose", {"team": "red", "agent": 3}, "pose.agent: 3 is outside [0, 2]"),
    ("pose", {"agent": -1}, "pose.agent"),
    ("pose", {"team": "blue-2", "agent": 2}, "pose.agent"),
    ("pose", {"k": -2}, "pose.k"),
    ("pose", {"k": wire.K_MAX + 1}, "pose.k"),
    ("pose", {"seq": -1}, "pose.seq"),
    ("pose", {"seq": 2 ** 63}, "pose.seq"),
    ("pose", {"cmd": [0.5]}, "pose.cmd: has 1 elements, expected 2..2"),
    ("pose", {"cmd": [0.5, 0.0, 0.0]}, "pose.cmd"),
    ("pose", {"cmd": [1, 0.0]}, "pose.cmd[0]: must be a float"),
    ("pose", {"cmd": [0.5, math.inf]}, "pose.cmd[1]: must be finite"),
    ("pose", {"cmd": {"v": 0.5, "omega": 0.0}}, "pose.cmd: must be a list"),
    ("clock", {"dt": 0.0}, "clock.dt: must be > 0"),
    ("clock", {"dt": -0.05}, "clock.dt"),
    ("pose", {"mode": 0}, "pose.mode"),
    ("pose", {"mode": 6}, "pose.mode"),
    ("pose", {"p": [1.0]}, "pose.p"),
    ("pose", {"p": [1.0, 2.0, 3.0]}, "pose.p"),
    # A sensing intensity or blend weight outside [0, 1]: sense = 1e6 once covered a whole disc in one tick.
    ("pose", {"sense": 1e6}, "pose.sense: must lie in [0, 1]"),
    ("pose", {"sense": 1.0000000000000002}, "pose.sense: must lie in [0, 1]"),
    ("pose", {"sense": -0.5}, "pose.sense: must lie in [0, 1]"),
    ("pose", {"gamma": 2.0}, "pose.gamma: must lie in [0, 1]"),
    ("pose", {"gamma": -1e-300}, "pose.gamma: must lie in [0, 1]"),
    ("pose", {"u": [1.0, 2]}, "pose.u[1]"),
    ("patch", {"i0": -1}, "patch.i0"),
    ("patch", {"i0": NY + 1}, "patch.i0"),
    ("patch", {"j0": 51}, "patch.a.shape"),          # 10 columns from 51 pass the 60-column grid
    ("patch", {"i0": 34}, "patch.a.shape"),          # 7 rows from 34 pass the 40-row grid
    ("status", {"modes": {"BOGUS": 1}}, "status.modes: unknown mode 'BOGUS'"),
    ("status", {"modes": {"COVERAGE": 4}}, "status.modes.COVERAGE: 4 is outside [0, 3]"),
    ("status", {"modes": {"COVERAGE": 2, "DONE": 2}}, "status.modes: counts add up to 4"),
    ("status", {"modes": {"COVERAGE": -1}}, "status.modes.COVERAGE"),
    ("status", {"modes": {"COVERAGE": True}}, "status.modes.COVERAGE"),
    ("status", {"modes": {"1": 1}}, "status.modes"),
    ("status", {"lost": [0, 0]}, "status.lost: lists an agent twice"),
    ("status", {"lost": [3]}, "status.lost[0]"),
    ("status", {"lost": [0, 1, 2, 0]}, "status.lost: has 4 elements"),
    ("status", {"lost": [0, 1, 0]}, "status.lost"),
    ("status", {"done": 1}, "status.done"),
    ("guidance", {"patch_k": -2}, "guidance.patch_k"),
    ("guidance", {"ref": {"kind": "spline"}}, "guidance.ref.kind"),
    ("guidance", {"ref": {"kind": "minjerk"}}, "guidance.ref: missing field"),
    ("guidance", {"ref": {"kind": "minjerk", "p0": [0.0, 0.0], "p1": [1.0, 1.0], "t0": 0.0, "T": -1.0}},
     "guidance.ref.T"),
    ("guidance", {"ref": {"kind": "minjerk", "p0": [0.0, 0.0], "p1": [1.0, 1.0], "t0": 0.0, "T": 1.0, "x": 1}},
     "guidance.ref: unexpected field 'x'"),
    ("guidance", {"ref": {"kind": "minjerk", "p0": [0.0], "p1": [1.0, 1.0], "t0": 0.0, "T": 1.0}},
     "guidance.ref.p0"),
    ("guidance", {"ref": {"kind": "polyline", "pts": {"dtype": "<f8", "shape": [0, 2], "data": b""}, "t0": 0.0,
                          "speed": 1.0}}, "guidance.ref.pts.shape"),
    ("guidance", {"ref": {"kind": "polyline", "pts": {"dtype": "<f8", "shape": [1, 2], "data": bytes(16)},
                          "t0": 0.0, "speed": 0.0}}, "guidance.ref.speed: must be > 0"),
    ("coverage", {"team": "blue-2", "win": [[0, 0, checks._put_array(np.ones((1, 1)), "", 2)]] * 3},
     "coverage.win: has 3 elements"),
    ("coverage", {"win": [[0, 0]]}, "coverage.win[0]"),
    ("coverage", {"win": [[0, 59, checks._put_array(np.ones((1, 2)), "", 2)]]}, "coverage.win[0].a.shape"),
    ("coverage", {"win": [[-1, 0, checks._put_array(np.ones((1, 1)), "", 2)]]}, "coverage.win[0].i0"),
    ("coverage", {"win": [(0, 0, 5)]}, "coverage.win[0].a"),
    ("claims", {"team": "blue-2", "covering": checks._put_array(np.ones((3, 2)), "", 2)}, "claims.covering.shape"),
])
def test_out_of_range_and_unknown_ids(kind, changes, needle):
    reject(kind, _mutate(FIRST[kind], **changes), needle)


@pytest.mark.parametrize("version, word", [(0, "older"), (1, "older"), (2, "older"), (4, "newer"), (-5, "older"), (2 ** 40, "newer")])
def test_schema_version_mismatch(version, word):
    err = reject("pose", _mutate(FIRST["pose"], v=version), "pose.v", "schema version", word)
    assert str(version) in str(err)


@pytest.mark.parametrize("version", ["1", 1.0, True, None, [1]])
def test_schema_version_wrong_type(version):
    reject("pose", _mutate(FIRST["pose"], v=version), "pose.v")


def test_missing_version_and_fields():
    m = raw(FIRST["pose"])
    for name in list(m):
        reject("pose", pack({k: v for k, v in m.items() if k != name}), "pose")
    del m["lhat"]
    reject("pose", pack(m), "pose: missing field 'lhat'")


def test_other_version_is_rejected_before_its_fields_are_looked_at():
    m = raw(FIRST["pose"])
    m["v"], m["new_field"] = wire.SCHEMA_VERSION + 1, 1.0
    reject("pose", pack(m), "newer")


def test_wrong_type_tag():
    reject("pose", wire.encode(FIRST["state"], 0), "pose.type: expected 'pose', got 'state'")
    reject("pose", _mutate(FIRST["pose"], type="POSE"), "pose.type")
    reject("pose", _mutate(FIRST["pose"], type=None), "pose.type")


def test_unexpected_and_odd_keys():
    m = raw(FIRST["pose"])
    reject("pose", pack(dict(m, extra=1)), "pose: unexpected field 'extra'")
    reject("pose", pack({**m, b"agent": 1}), "unexpected field")  # bin, not str
    reject("pose", pack({1: 2}), "pose")                            # int keys: refused while unpacking


def test_duplicate_keys():
    m = raw(FIRST["pose"])
    body = b"".join(pack(k) + pack(v) for k, v in m.items()) + pack("agent") + pack(0)
    data = b"\xde" + (len(m) + 1).to_bytes(2, "big") + body   # map16: a pose has 15 fields
    reject("pose", data, "duplicate")


def test_deep_nesting():
    reject("pose", b"\x91" * 200_000 + b"\xc0", "pose")
    m = raw(FIRST["pose"])
    m.pop("team")
    body = b"".join(pack(k) + pack(v) for k, v in m.items()) + pack("team") + b"\x91" * 5_000 + b"\xc0"
    reject("pose", bytes([0x80 | (len(m) + 1)]) + body, "pose")
    reject("pose", b"\x81\xa1a" * 5_000 + b"\xc0", "pose")  # nested maps


def test_memory_bombs():
    reject("pose", bytes(wire.MAX_PAYLOAD + 1), "exceeds")                           # too big, not even parsed
    reject("pose", b"\xc6\xff\xff\xff\xff" + b"x", "pose")                            # bin claiming 4 GiB
    reject("pose", b"\xdd\xff\xff\xff\xff" + b"\xc0", "pose")                         # array claiming 2³² items
    reject("pose", b"\xdf\xff\xff\xff\xff", "pose")                                   # map claiming 2³² entries
    reject("pose", b"\xdb\xff\xff\xff\xff" + b"a" * 10, "pose")                       # str claiming 4 GiB
    many_maps = b"\xdd" + (50_000).to_bytes(4, "big") + b"\x81\xa0\xc0" * 50_000     # 50 000 tiny maps
    reject("pose", many_maps, "list elements and map entries")
    lists = b"\x9f" + (b"\xdc\xff\xff" + b"\xc0" * 0xFFFF) * 15                     # 15 lists of 65535 nils
    reject("pose", lists, "list elements and map entries")
    reject("pose", pack({str(n): None for n in range(wire.MAX_MAP + 1)}), "max_map_len")
    reject("pose", pack([None] * (wire.MAX_LIST + 1)), "max_array_len")
    reject("pose", pack(bytes(100)), "pose")  # bin: fine for msgpack, not a map


def _unpack_with_budget(data, ctx):
    """What unpack._unpack did for every payload before small ones skipped the count: the budget on each list and
    map, and the duplicate-key check; counted here independently of unpack._Budget."""
    left = [ctx.max_items]

    def spend(n):
        left[0] -= n
        if left[0] < 0:
            raise WireError("over budget")

    def lists(items):
        spend(len(items))
        return items

    def pairs(ps):
        spend(len(ps))
        m = dict(ps)
        if len(m) != len(ps):
            raise WireError("payload has a map with a duplicate key")
        return m
    try:
        return msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True, list_hook=lists,
                               object_pairs_hook=pairs, max_str_len=wire.MAX_STR, max_bin_len=wire.MAX_PAYLOAD,
                               max_array_len=wire.MAX_LIST, max_map_len=wire.MAX_MAP, max_ext_len=0)
    except WireError as e:
        return ("refused", str(e))
    except Exception:  # noqa: BLE001 - msgpack's own errors
        return ("refused", "msgpack")


_SMALL_CTX = WireContext(teams={"a": 0}, grid_shape=(1, 1))   # the smallest budget a run can have
_dense = st.recursive(st.none() | st.integers(-32, 127) | st.sampled_from(["a", "b", ""]),
                      lambda inner: st.lists(inner, max_size=40) | st.lists(
                          st.tuples(st.sampled_from(["a", "b", "c", ""]), inner), max_size=6), max_leaves=400)


def _pack_pairs(v) -> bytes:
    """msgpack of v, where a list of (key, value) tuples becomes a map (duplicate keys kept)."""
    if isinstance(v, list) and v and all(isinstance(x, tuple) for x in v):
        return (bytes([0x80 | len(v)]) if len(v) < 16 else b"\xde" + len(v).to_bytes(2, "big")) + b"".join(
            _pack_pairs(k) + _pack_pairs(x) for k, x in v)
    if isinstance(v, list):
        return (bytes([0x90 | len(v)]) if len(v) < 16 else b"\xdc" + len(v).to_bytes(2, "big")) + b"".join(
            _pack_pairs(x) for x in v)
    return pack(v)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tree=_dense)
def test_a_payload_of_at_most_max_items_bytes_unpacks_as_with_the_budget(tree):
    """Small payloads skip the item count (one item, one byte at least): dense trees of 1-byte items, duplicate
    keys and all, unpack to the same objects and are refused for the same duplicates as with the count."""
    data = _pack_pairs(tree)
    for ctx in (_SMALL_CTX, CTX):
        want = _unpack_with_budget(data, ctx)
        try:
            got = unpack._unpack(data, ctx, "pose")
        except WireError as e:
            got = ("refused", "payload has a map with a duplicate key" if "duplicate" in str(e) else
                   "over budget" if "list elements" in str(e) else "msgpack")
        assert got == want


def test_the_item_budget_still_counts_above_max_items_bytes():
    nils = pack([[None] * 15] * (_SMALL_CTX.max_items // 15 + 1))   # > max_items one-byte items
    assert len(nils) > _SMALL_CTX.max_items
    with pytest.raises(WireError, match="list elements and map entries"):
        unpack._unpack(nils, _SMALL_CTX, "pose")
    assert unpack._unpack(nils, CTX, "pose") == msgpack.unpackb(nils)   # within a bigger run's budget


def test_context_from_scenario():
    from supcov.scenario import load_scenario

    sc = load_scenario("default")
    ctx = WireContext.from_scenario(sc)
    assert dict(ctx.teams) == {"t0": 4} and ctx.grid_shape == (160, 160) and ctx.n_agents == 4
    with pytest.raises(TypeError):
        wire.decode("clock", wire.encode(SAMPLES[0], 0), {"t0": 4})
    with pytest.raises(ValueError):
        WireContext(teams={"a": -1}, grid_shape=(1, 1))
    with pytest.raises(ValueError):
        WireContext(teams={"a": 1}, grid_shape=(0, 1))


# ---------------------------------------------------------------------------
# Key expressions

def _key(keys: Keys, kind: str, team="red", agent=2) -> str:
    if kind == "stats":
        return keys.stats("agent", f"{team}/{agent}")
    args = {(): (), ("team",): (team,), ("team", "agent"): (team, agent)}[schemas._BY_KIND[kind].ids]
    return getattr(keys, kind)(*args)


@pytest.mark.parametrize("kind", wire.KINDS)
def test_kind_of_key_inverts_keys(kind):
    for keys in (KEYS, Keys(run="r-2", root="lab/supcov")):
        info = wire.kind_of_key(keys, _key(keys, kind, "blue-2", 1))
        ids = schemas._BY_KIND[kind].ids
        assert info == (kind, "blue-2" if ids else None, 1 if "agent" in ids else None)
        assert info.kind == kind
    msg = FIRST[kind]
    if kind == "stats":
        assert wire.key_for(KEYS, msg) == KEYS.stats(msg.role, msg.name)
        return
    assert wire.key_for(KEYS, msg) == _key(KEYS, kind, getattr(msg, "team", None), getattr(msg, "agent", None))


@pytest.mark.parametrize("key", [
    "supcov/r1", "supcov/r1/", "supcov/r1/world", "supcov/r2/world/clock", "other/r1/world/clock",
    "supcov/r1/world/clock/x", "supcov/r1/alive/agent/red/0", "supcov/r1/alive/world",
    "supcov/r1/world/red/01/state", "supcov/r1/world/red/-1/state", "supcov/r1/world/red/1.0/state",
    "supcov/r1/world/red/x/state", "supcov/r1/world/red/0/pose", "supcov/r1/agent/red/0/state",
    "supcov/r1/agent/red/0/guidance", "supcov/r1/supervisor/red/agent/0/pose", "supcov/r1/supervisor/red/cmd",
    "supcov/r1/supervisor/red", "supcov/r1/supervisor/**", "supcov/r1/agent/*/0/pose", "supcov/r1/agent/r d/0/pose",
    "supcov/r1/agent/red/0/pose/", "supcov/r1/agent/red/1234567890/pose", "supcov/r1/agent/red/١/pose",
    "supcov/r1/supervisor/$team/status", "supcov/r10/world/clock", "supcov/r1world/clock",
])
def test_keys_that_are_not_messages(key):
    assert wire.kind_of_key(KEYS, key) is None


def test_kind_of_key_is_not_fooled_by_team_names():
    for team in ("agent", "clock", "pose", "supervisor", "world"):
        assert wire.kind_of_key(KEYS, KEYS.supervisor_pose(team)) == ("supervisor_pose", team, None)
        assert wire.kind_of_key(KEYS, KEYS.state(team, 0)) == ("state", team, 0)
        assert wire.kind_of_key(KEYS, KEYS.guidance(team, 3)) == ("guidance", team, 3)


def test_decode_sample_checks_the_key_against_the_payload():
    msg = FIRST["pose"]  # blue-2/1
    data = wire.encode(msg, 4)
    kind, back, seq = wire.decode_sample(KEYS, KEYS.pose("blue-2", 1), data, CTX)
    assert (kind, seq) == ("pose", 4)
    assert_same(msg, back)
    with pytest.raises(WireError, match="pose.agent"):
        wire.decode_sample(KEYS, KEYS.pose("blue-2", 0), data, CTX)
    with pytest.raises(WireError, match="pose.team"):
        wire.decode_sample(KEYS, KEYS.pose("red", 1), data, CTX)
    with pytest.raises(WireError, match="state.type"):
        wire.decode_sample(KEYS, KEYS.state("blue-2", 1), data, CTX)
    with pytest.raises(WireError, match="not a message key"):   # since schema 3 the command rides on the pose
        wire.decode_sample(KEYS, KEYS.cmd("blue-2", 1), data, CTX)
    with pytest.raises(WireError, match="not a message key"):
        wire.decode_sample(KEYS, KEYS.alive("agent", "blue-2", 1), data, CTX)


class _Colour(enum.Enum):
    RED = 1


def test_error_messages_stay_short():
    m = raw(FIRST["pose"])
    m["team"] = ["x" * 200] * 100
    err = reject("pose", pack(m), "pose.team")
    assert len(str(err)) < 200
    assert checks._what(_Colour.RED) == "a _Colour"


def test_guidance_carries_the_supervisor_pose_whole_or_not_at_all():
    """sp and sv travel together: a position without its velocity (or the reverse) is refused, both nil is none."""
    g = SAMPLES[9]
    assert isinstance(g, Guidance) and g.sup_p is not None
    back, _ = wire.decode("guidance", wire.encode(g, 3), CTX)
    assert back.sup_p == g.sup_p and back.sup_v == g.sup_v and type(back.sup_p) is tuple
    for name in ("sp", "sv"):
        reject("guidance", _mutate(g, **{name: None}), "guidance.sp and guidance.sv", "both")
    none, _ = wire.decode("guidance", _mutate(g, sp=None, sv=None), CTX)
    assert none.sup_p is None and none.sup_v is None


def test_a_patch_rides_on_its_guidance_and_is_checked_like_a_patch_message():
    """The attached patch decodes to a Patch of the guidance's own tick and agent, bit for bit, and gets the
    checks of a patch message: inside the grid, finite, no field missing or extra."""
    g = SAMPLES[9]
    back, _ = wire.decode("guidance", wire.encode(g, 3), CTX)
    assert_same(back.patch, g.patch, "patch")
    assert (back.patch.t, back.patch.k, back.patch.team, back.patch.agent) == (g.t, g.k, g.team, g.agent)
    m = raw(g)
    assert sorted(m["patch"]) == ["a", "epoch", "i0", "j0"]
    reject("guidance", pack(dict(m, patch=dict(m["patch"], j0=NX - 5))), "guidance.patch.a", "shape")
    reject("guidance", pack(dict(m, patch=dict(m["patch"], i0=NY + 1))), "guidance.patch.i0")
    reject("guidance", pack(dict(m, patch={k: v for k, v in m["patch"].items() if k != "epoch"})),
           "guidance.patch", "missing field 'epoch'")
    reject("guidance", pack(dict(m, patch=dict(m["patch"], k=60))), "guidance.patch", "unexpected field")
    reject("guidance", pack(dict(m, patch=dict(m["patch"], epoch=math.inf))), "guidance.patch.epoch", "finite")
    nan = np.array(g.patch.a)
    nan[0, 0] = np.nan
    reject("guidance", pack(dict(m, patch=dict(m["patch"], a=dict(m["patch"]["a"], data=nan.tobytes())))),
           "guidance.patch.a", "NaN")
    assert wire.decode("guidance", pack(dict(m, patch=None)), CTX)[0].patch is None


def test_a_command_rides_on_its_pose_and_is_of_the_poses_own_tick_and_agent():
    """Wire schema 3: the pose carries the agent's command as [speed, omega], decoded to an AgentCmd of the
    pose's own t, k, team and agent (a command cannot claim another tick or agent than its pose), bit for bit;
    nil is a pose without one; there is no cmd message any more."""
    p = SAMPLES[4]
    back, _ = wire.decode("pose", wire.encode(p, 3), CTX)
    assert back.cmd == AgentCmd(t=p.t, k=p.k, team=p.team, agent=p.agent, v=p.cmd.v, omega=p.cmd.omega)
    assert struct.pack("<2d", back.cmd.v, back.cmd.omega) == struct.pack("<2d", p.cmd.v, p.cmd.omega)
    m = raw(p)
    assert m["cmd"] == [p.cmd.v, p.cmd.omega]
    assert wire.decode("pose", pack(dict(m, cmd=None)), CTX)[0].cmd is None
    assert "cmd" not in wire.KINDS and AgentCmd not in wire.CLASSES.values()
    with pytest.raises(WireError, match="not a wire message"):
        wire.encode(p.cmd, 0)


def test_the_engines_messages_on_the_wire_carry_each_command_on_its_pose():
    """OnTheWire (recordings made from the engine): a pose goes out once the command of its tick comes, carrying
    it, on the pose key; a command without its pose goes nowhere; every other message passes as it is."""
    keys = Keys(run="w")
    on = wire.OnTheWire(keys)
    pose = dataclasses.replace(SAMPLES[5], cmd=None)
    cmd = AgentCmd(t=pose.t, k=pose.k, team=pose.team, agent=pose.agent, v=0.5, omega=0.25)
    assert on(keys.pose(pose.team, pose.agent), pose) == []
    [(key, out)] = on(keys.cmd(cmd.team, cmd.agent), cmd)
    assert key == keys.pose(pose.team, pose.agent) and out.cmd is cmd and out.p is pose.p and pose.cmd is None
    assert on(keys.cmd(cmd.team, cmd.agent), cmd) == []          # its pose withheld: nothing to ride on
    on(keys.pose(pose.team, pose.agent), pose)
    assert on(keys.cmd(cmd.team, cmd.agent), dataclasses.replace(cmd, k=cmd.k + 1, t=cmd.t + 0.05)) == []
    clock = SAMPLES[0]
    assert on(keys.clock(), clock) == [(keys.clock(), clock)]


# --- fast paths of the hot kinds ----------------------------------------------------------------------------
# fast_decode._FAST decodes a valid clock, state, guidance or pose without the per-field calls and hands anything it
# does not accept as it is to the declarative path.  Two properties: on every valid sample it is the path
# taken and gives the declarative path's message bit for bit; on mutated payloads it never accepts what the
# declarative path refuses, nor gives another message than it.

HOT = [m for m in SAMPLES if wire.kind_of(m) in fast_decode._FAST]
_NAN8, _INF8 = struct.pack("<d", math.nan), struct.pack("<d", math.inf)
HOSTILE = [None, True, False, 0, 1, -1, 2, 5, 60, 2 ** 53, 2 ** 53 + 1, 2 ** 63, -0.0, 0.0, 0.5, 1.0, 1.5, -1e300,
           math.nan, math.inf, -math.inf, "", "red", "blue-2", "green", "<f8", "<f4", "state", "pose", b"",
           b"\x00" * 8, b"\x00" * 16, _NAN8 * 2, _INF8 + b"\x00" * 8, struct.pack("<2d", 1e308, 1e308), [], [1.0],
           [1.0, 2.0], [1.0, math.nan], [1, 2], [0, 2], [1, 2, 3], [2.0, 1.0, 0.5], {}, {"a": 1}]


def _map_of(msg) -> dict:
    return msgpack.unpackb(wire.encode(msg, 7), raw=False)


def _paths(v, path=()):
    """Every (container path, key or index) inside an unpacked payload."""
    items = v.items() if isinstance(v, dict) else enumerate(v) if isinstance(v, list) else ()
    for k, x in items:
        yield path, k
        yield from _paths(x, path + (k,))


def _at(m, path):
    for k in path:
        m = m[k]
    return m


def _generic(kind, m):
    try:
        return declarative._decode_map(schemas._BY_KIND[kind], m, CTX)
    except WireError as e:
        return e


@pytest.mark.timeout(60)
@pytest.mark.parametrize("n", range(len(HOT)))
def test_a_valid_hot_message_takes_the_fast_path_and_equals_the_declarative_decoding(n):
    msg = HOT[n]
    kind, m = wire.kind_of(msg), _map_of(msg)
    fast = fast_decode._FAST[kind](m, CTX)
    assert fast is not None, f"the fast path refused a valid {kind}"
    generic = declarative._decode_map(schemas._BY_KIND[kind], m, CTX)
    assert fast[1] == generic[1] == 7
    assert_same(generic[0], fast[0])
    assert_same(msg, fast[0])


def _check_fast_against_generic(kind, m):
    generic = _generic(kind, m)
    try:
        fast = fast_decode._FAST[kind](m, CTX)
    except Exception:  # noqa: BLE001 - allowed: codec._decode then takes the declarative path
        fast = None
    if fast is not None:
        assert not isinstance(generic, WireError), f"fast path accepted what the codec refuses: {generic}"
        assert fast[1] == generic[1]
        assert_same(generic[0], fast[0])
    # And through the public entry point: the same message, or the same error.
    try:
        public = wire.decode(kind, msgpack.packb(m, use_bin_type=True), CTX)
    except WireError as e:
        assert isinstance(generic, WireError) and str(e) == f"{generic}"
    else:
        assert not isinstance(generic, WireError), f"decode accepted what the codec refuses: {generic}"
        assert_same(generic[0], public[0])
    return fast is not None, not isinstance(generic, WireError)


@pytest.mark.timeout(120)
def test_every_single_field_mutation_of_a_hot_message_decodes_as_the_declarative_path_says():
    """Each field of each sample (nested ones too) set to each hostile value, dropped, or joined by an extra
    field: the fast path accepts only what the declarative path accepts, as the same message."""
    outcomes = set()
    for msg in HOT:
        kind, base = wire.kind_of(msg), _map_of(msg)
        for path, k in list(_paths(base)):
            here = _at(base, path + (k,))
            # Array data of the right length with a NaN or an infinity in it, besides the hostile values.
            poisoned = [bad + here[8:] for bad in (_NAN8, _INF8)] if isinstance(here, bytes) and len(here) >= 8 else []
            for value in [*HOSTILE, *poisoned, "drop"]:
                m = copy.deepcopy(base)
                parent = _at(m, path)
                if isinstance(value, str) and value == "drop":
                    if isinstance(parent, dict):
                        del parent[k]
                    else:
                        parent.pop(k)
                else:
                    parent[k] = copy.deepcopy(value)
                outcomes.add(_check_fast_against_generic(kind, m))
            if isinstance(_at(base, path + (k,)), dict):
                m = copy.deepcopy(base)
                _at(m, path + (k,))["extra"] = 1.0
                outcomes.add(_check_fast_against_generic(kind, m))
    # Mutations the codec accepts (another valid value) and refuses both occurred, and the fast path took some.
    assert outcomes >= {(True, True), (False, False)}


@pytest.mark.timeout(120)
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_the_fast_path_never_accepts_what_the_declarative_path_refuses_nor_decodes_otherwise(data):
    msg = data.draw(st.sampled_from(HOT), label="sample")
    kind, m = wire.kind_of(msg), _map_of(msg)
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        paths = list(_paths(m))
        op = data.draw(st.sampled_from(["set", "set", "set", "drop", "add"]), label="op")
        if op == "add" or not paths:
            where = _at(m, data.draw(st.sampled_from([()] + [p + (k,) for p, k in paths
                                                            if isinstance(_at(m, p + (k,)), dict)]), label="in"))
            where[data.draw(st.sampled_from(["extra", "t", "dtype", "sp", "k"]), label="key")] = 1.0
            continue
        path, k = data.draw(st.sampled_from(paths), label="at")
        parent = _at(m, path)
        if op == "drop":
            if isinstance(parent, dict):
                del parent[k]
            else:
                parent.pop(k)
        else:
            parent[k] = copy.deepcopy(data.draw(st.sampled_from(HOSTILE), label="value"))  # HOSTILE stays as is
    _check_fast_against_generic(kind, m)


# --- encoder fast paths ------------------------------------------------------------------------------------
# fast_encode._FAST_ENC encodes a state, a pose or a guidance whose attributes have the types the cores make without the field
# codecs, and hands anything else to them.  Two properties: on messages as the cores make them it is the path
# taken and gives the declarative encoder's bytes; on any attribute set to an awkward or wrong value,
# wire.encode gives the declarative encoder's bytes or its error, word for word.

HOT_ENC = [m for m in SAMPLES if type(m) in fast_encode._FAST_ENC]
_SPEC_OF = {cls: schemas._BY_CLASS[cls] for cls in fast_encode._FAST_ENC}


def _declarative(obj, seq):
    try:
        return declarative._encode(_SPEC_OF[type(obj)], obj, seq)
    except Exception as e:  # noqa: BLE001 - compared by type and text with the public path's
        return (type(e), str(e))


def _public(obj, seq):
    try:
        return wire.encode(obj, seq)
    except Exception as e:  # noqa: BLE001
        return (type(e), str(e))


def _check_encoders(obj, seq) -> bool:
    """wire.encode gives the declarative bytes or error; the fast path itself gives those bytes or None.
    True if the fast path took the message."""
    want = _declarative(obj, seq)
    assert _public(obj, seq) == want
    try:
        fast = fast_encode._FAST_ENC[type(obj)](obj, seq)
    except Exception:  # noqa: BLE001 - allowed: wire.encode then takes the declarative path
        fast = None
    if fast is not None:
        assert isinstance(want, bytes), f"the fast path encoded what the declarative encoder refuses: {want}"
        assert fast == want
    return fast is not None


class _Str(str):
    pass


_big = np.array([[1.0, 2.0], [3.0, -0.0]]).astype(">f8")
_strided = np.arange(12, dtype=np.float64).reshape(6, 2)[::2]
_fortran = np.asfortranarray(np.array([[1.5, 2.5], [3.5, 4.5], [5.5, 6.5]]))
EDGE_SCALARS = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1e308, -1.7976931348623157e308, 0.5, 1.0,
                1.0000000000000002, 0.9999999999999999, -1e-300, math.pi, math.nan, -math.nan, math.inf, -math.inf,
                np.float64(0.25), np.float64(-0.0), np.float64(math.nan), np.float64(math.inf), np.float32(0.1),
                np.float16(1.5), 0, 1, -1, 2, 2 ** 53, 2 ** 53 + 1, 2 ** 63 - 1, 2 ** 63, -(2 ** 70), True, False,
                np.int64(3), np.int32(-1), np.bool_(True), None, "1.5", "red", "", _Str("red"), "x" * 300, b"1",
                bytearray(b"1.5"), Mode.TRACKING, 7]
EDGE_ARRAYS = [EMPTY2, np.zeros((0, 2)), np.array([[1.5, -2.25]]), np.array([[0.1, 1e300], [5e-324, -0.0]]),
               np.array([[1.0, math.nan]]), np.array([[math.inf, 0.0]]), np.array([[1.0, 2.0]], dtype=np.float32),
               np.array([[1, 2]]), _big, _strided, _fortran, np.zeros((2, 3)), np.zeros((2,)), np.zeros((2, 2, 1)),
               np.array([1.0, 2.0]), np.array([1.0, math.nan]), np.array([1.0, 2.0], dtype=">f8"),
               np.array([1.0, 2.0, 3.0])[::2], np.array([1, 2]), np.array([3.0, 4.0])[None, :], [[1.0, 2.0]],
               [1.0, 2.0], (1.0, 2.0), (np.float64(1.0), 2), [1.0], np.zeros(3), np.ma.masked_array([1.0, 2.0])]
EDGE_CMDS = [None, AgentCmd(t=2.5, k=50, team="red", agent=1, v=0.8, omega=-4.0),
             AgentCmd(t=2.5, k=50, team="red", agent=1, v=np.float64(-0.0), omega=np.float64(1e-300)),
             AgentCmd(t=2.5, k=50, team="red", agent=1, v=math.nan, omega=0.0),
             AgentCmd(t=2.5, k=50, team="red", agent=1, v=0.0, omega=-math.inf),
             AgentCmd(t=2.5, k=50, team="red", agent=1, v=1, omega=True),
             AgentCmd(t=2.5, k=50, team="red", agent=1, v="1", omega=0.0), (0.1, 0.2), [0.1, 0.2], 0.5]
def _minjerk(**kw):
    base = dict(p0=(1.0, 2.0), p1=(3.0, 4.1), t0=3.95, duration=7.5)
    return MinJerk(**{**base, **kw})


def _patch(**kw):
    base = dict(t=3.0, k=60, team="red", agent=1, epoch=2.95, i0=3, j0=50, a=_field((7, 10), 4))
    return Patch(**{**base, **kw})


EDGE_REFS = [None, _minjerk(), _minjerk(duration=0.0), _minjerk(duration=-0.0), _minjerk(duration=-1.0),
             _minjerk(duration=math.nan), _minjerk(duration=math.inf), _minjerk(t0=math.nan), _minjerk(t0=np.float64(2.0)),
             _minjerk(duration=np.float64(1.5)), _minjerk(p0=(math.inf, 0.0)), _minjerk(p1=(0.0, math.nan)),
             _minjerk(p0=(-0.0, 5e-324)), _minjerk(duration=3), _minjerk(t0=True),
             Polyline(points=((0.0, 0.0), (10.0, 0.0)), t0=0.1, speed=0.6),
             Polyline(points=((0.0, 0.0),), t0=0.1, speed=-1.0), (1.0, 2.0), "minjerk"]
EDGE_PATCHES = [None, _patch(), _patch(a=np.zeros((0, 0))), _patch(a=np.zeros((3, 0))), _patch(a=_field((NY, NX), 3)),
                _patch(a=np.array([[1.0, math.nan]])), _patch(a=np.array([[math.inf]])), _patch(a=_big),
                _patch(a=_strided), _patch(a=_fortran), _patch(a=np.zeros(4)), _patch(a=np.zeros((2, 2, 2))),
                _patch(a=np.ones((2, 2), dtype=np.float32)), _patch(a=[[1.0, 2.0]]), _patch(epoch=math.nan),
                _patch(epoch=np.float64(1.0)), _patch(epoch=1), _patch(i0=-1), _patch(j0=2 ** 63), _patch(i0=np.int64(2)),
                _patch(i0=True), _patch(i0=1.0), (2.95, 3, 50, np.zeros((1, 1))), "patch"]
EDGE_PAIRS = [(20.0, 20.0), (np.float64(20.25), np.float64(-0.0)), (1.0, math.nan), (math.inf, 1.0), (1, 2),
              (1.0, 2.0, 3.0), (1.0,), [1.0, 2.0], (True, 1.0), ("1", 2.0), (None, 1.0)]
EDGE_SEQS = [0, 7, wire.SEQ_MAX, wire.SEQ_MAX + 1, -1, np.int64(3), np.uint64(5), True, 1.0, None, "3"]
EDGE_VALUES = EDGE_SCALARS + EDGE_ARRAYS + EDGE_CMDS + EDGE_REFS + EDGE_PATCHES + EDGE_PAIRS + list(Mode)


# A guidance along a Polyline (the lawnmower's, a few a run) is left to the field codecs.
TAKEN_ENC = [m for m in HOT_ENC if not isinstance(getattr(m, "reference", None), Polyline)]


@pytest.mark.parametrize("n", range(len(TAKEN_ENC)))
def test_a_hot_message_as_the_cores_make_it_takes_the_encoder_fast_path_with_the_declarative_bytes(n):
    msg = TAKEN_ENC[n]
    for seq in (0, 7, 2 ** 31, wire.SEQ_MAX):
        fast = fast_encode._FAST_ENC[type(msg)](msg, seq)
        assert fast is not None, f"the fast path refused a valid {wire.kind_of(msg)}"
        assert fast == declarative._encode(_SPEC_OF[type(msg)], msg, seq) == wire.encode(msg, seq)


@pytest.mark.timeout(120)
def test_every_attribute_of_a_hot_message_set_to_an_edge_value_encodes_as_the_declarative_encoder_does():
    """Each attribute of each state, pose and guidance sample set to each edge value (floats of every class, numpy
    scalars, wrong types, arrays of every shape, dtype, byte order and layout, commands, references, patches,
    supervisor poses, modes), and each edge seq."""
    taken = {False: 0, True: 0}
    for msg in HOT_ENC:
        for seq in EDGE_SEQS:
            taken[_check_encoders(msg, seq)] += 1
        for f in dataclasses.fields(msg):
            for value in EDGE_VALUES:
                taken[_check_encoders(dataclasses.replace(msg, **{f.name: value}), 7)] += 1
    # Both paths were exercised: the fast path took the valid variants, the field codecs the rest.
    assert taken[True] > 100 and taken[False] > 100, taken


_enc_value = st.sampled_from(EDGE_SCALARS) | finite | st.floats(0.0, 1.0)
_enc_array = st.sampled_from(EDGE_ARRAYS) | points(5) | vec2() | arrays(
    st.sampled_from([np.float64, np.dtype(">f8"), np.float32]), st.sampled_from([(2,), (0, 2), (3, 2), (2, 2)]),
    elements=st.floats(-1e6, 1e6, width=32) | st.sampled_from([math.nan, math.inf, -0.0]))


@pytest.mark.timeout(120)
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_drawn_hot_messages_encode_as_the_declarative_encoder_does(data):
    """Several attributes at once, drawn from valid values (most of the time) and edge ones."""
    msg = data.draw(st.sampled_from(HOT_ENC), label="sample")
    changes = {}
    for f in dataclasses.fields(msg):
        if data.draw(st.booleans(), label=f"change {f.name}"):
            if f.name in ("neighbours", "p", "u"):
                changes[f.name] = data.draw(_enc_array, label=f.name)
            elif f.name == "cmd":
                changes[f.name] = data.draw(st.sampled_from(EDGE_CMDS) | st.tuples(_enc_value, _enc_value).map(
                    lambda vw: AgentCmd(t=0.0, k=0, team="red", agent=0, v=vw[0], omega=vw[1])), label="cmd")
            elif f.name == "reference":
                changes[f.name] = data.draw(st.sampled_from(EDGE_REFS) | references, label="reference")
            elif f.name == "patch":
                changes[f.name] = data.draw(st.sampled_from(EDGE_PATCHES) | _enc_array.map(lambda a: _patch(a=a)),
                                            label="patch")
            elif f.name in ("sup_p", "sup_v"):
                changes[f.name] = data.draw(st.sampled_from(EDGE_PAIRS) | st.none() | st.tuples(_enc_value, _enc_value),
                                            label=f.name)
            elif f.name == "mode":
                changes[f.name] = data.draw(st.sampled_from([*Mode, 0, 3, 9, None, 2.0]), label="mode")
            elif f.name in ("k", "agent", "patch_k"):
                changes[f.name] = data.draw(st.integers(-3, 2 ** 64) | st.sampled_from(EDGE_SCALARS), label=f.name)
            else:
                changes[f.name] = data.draw(_enc_value, label=f.name)
    seq = data.draw(st.integers(0, wire.SEQ_MAX) | st.sampled_from(EDGE_SEQS), label="seq")
    _check_encoders(dataclasses.replace(msg, **changes), seq)


# --- one tick's states encoded together (the world) ---------------------------------------------------------

def _each(msgs, seqs) -> list:
    """wire.encode_each's items, an error as (type, text) in the place where it came (and nothing after it)."""
    out, it = [], wire.encode_each(msgs, seqs)
    while True:
        try:
            out.append(next(it))
        except StopIteration:
            return out
        except Exception as e:  # noqa: BLE001 - compared with encode's own
            return out + [(type(e), str(e))]


def _one_by_one(msgs, seqs) -> list:
    out = []
    for m, s in zip(msgs, seqs):
        got = _public(m, s)
        out.append(got)
        if not isinstance(got, bytes):
            return out
    return out


def test_every_tick_of_engine_runs_encodes_together_as_one_by_one_and_takes_the_shared_path(monkeypatch):
    from supcov.app.engine import Engine
    from supcov.scenario import load_scenario

    ticks: dict = {}
    for name in ("two-teams", "default"):
        engine = Engine(load_scenario(name), run_id="each")
        engine.bus.tap(lambda key, msg, name=name: isinstance(msg, AgentState) and ticks.setdefault(
            (name, msg.k), []).append(msg))
        engine.run(max_ticks=60)
    assert any(len(st.neighbours) for sts in ticks.values() for st in sts), "no state with neighbours"
    rng = np.random.default_rng(0)
    for sts in ticks.values():
        seqs = [int(x) for x in rng.choice([0, 1, 127, 128, 255, 256, 65535, 65536, 2 ** 32 - 1, 2 ** 32,
                                            wire.SEQ_MAX], len(sts))]
        assert _each(sts, seqs) == _one_by_one(sts, seqs)
    # Past tick 0 (whose t = 0.0 is not shared) a tick's states never go through wire.encode one by one.  The
    # one-by-one encoder is patched where encode_each looks it up (supcov.wire.codec), and a clock, which has
    # no shared path, shows the patch is seen.
    calls = []
    monkeypatch.setattr(codec, "encode", lambda m, s: calls.append(m))
    clock = Clock(t=1.0, k=1, dt=0.05)
    list(wire.encode_each([clock], [0]))
    assert calls == [clock]
    calls.clear()
    for (name, k), sts in ticks.items():
        if k > 0:
            list(wire.encode_each(sts, range(len(sts))))
    assert calls == []


_STATES = [m for m in SAMPLES if type(m) is AgentState]


@pytest.mark.timeout(120)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_drawn_batches_encode_together_as_one_by_one(data):
    """States of one tick and of others (t of the same value in another type or sign, ±0, another k), with
    edge values in any field, among other kinds, with edge sequence numbers: the same bytes, and an error in
    the same place."""
    t0 = data.draw(st.sampled_from([1.0, 0.0, -0.0, 2.5, np.float64(1.0), 1e300]), label="t0")
    k0 = data.draw(st.sampled_from([20, 0, -1, wire.K_MAX, wire.K_MAX + 1, np.int64(20)]), label="k0")
    msgs = []
    for n in range(data.draw(st.integers(0, 8), label="length")):
        base = data.draw(st.sampled_from(_STATES + HOT_ENC), label=f"base {n}")
        changes = {}
        if type(base) is AgentState:
            changes = {"t": t0, "k": k0}
            for f in ("t", "k", "team", "agent", "x", "y", "theta", "neighbours"):
                if data.draw(st.integers(0, 5), label=f"change {f}") == 0:
                    changes[f] = data.draw(_enc_array if f == "neighbours" else st.sampled_from(
                        [t0, -0.0, 0.0, 1.0, 2, k0, k0 + 1, "red", "blue-2", 0, 1, 2 ** 63] + EDGE_SCALARS), label=f)
        msgs.append(dataclasses.replace(base, **changes))
    seqs = data.draw(st.lists(st.integers(0, wire.SEQ_MAX) | st.sampled_from(EDGE_SEQS + [127, 128, 2 ** 32]),
                              min_size=len(msgs), max_size=len(msgs)), label="seqs")
    assert _each(msgs, seqs) == _one_by_one(msgs, seqs)


def _st(n=0, **kw):
    return dataclasses.replace(_STATES[n % len(_STATES)], **kw)


@pytest.mark.parametrize("msgs", [
    [_st(0, t=1.0), _st(1, t=2.0)], [_st(0, t=1.0), _st(1, t=1.0 + 2 ** -52)], [_st(0, t=0.0), _st(1, t=-0.0)],
    [_st(0, t=-0.0), _st(1, t=0.0)], [_st(0, t=1.0), _st(1, t=np.float64(1.0))], [_st(0, t=1.0), _st(1, t=1)],
    [_st(0, k=20), _st(1, k=21)], [_st(0, k=20), _st(1, k=np.int64(20))], [_st(0, k=20), _st(1, k=True)],
    [_st(0, t=math.nan), _st(1)], [_st(0, k=2 ** 60), _st(1, k=2 ** 60), _st(0)], [_st(0), _st(1, theta=math.inf)],
    [_st(0), _st(1, x=np.float64(-0.0), y=5e-324)], [_st(0), _st(1, team="green")], [_st(0), _st(1, agent=-1)],
    [_st(0), _st(1, neighbours=np.zeros((0, 2), dtype=">f8"))], [_st(0), _st(1, neighbours=np.zeros((0, 3)))],
    [_st(0), SAMPLES[0], _st(1)], [_st(0, x="1"), _st(1)]],
    ids=lambda ms: "-".join(type(m).__name__ for m in ms))
def test_a_tick_of_states_that_do_not_share_t_or_k_or_hold_edge_values_encodes_as_one_by_one(msgs):
    for seqs in ([0] * len(msgs), [127, 128, 2 ** 32][:len(msgs)], [wire.SEQ_MAX, -1, 0][:len(msgs)]):
        assert _each(msgs, seqs) == _one_by_one(msgs, seqs)
