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
"""

from __future__ import annotations

import dataclasses
import math
import operator
import re
import struct
import threading
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Any, Callable, Iterator, Mapping, Sequence

import msgpack
import numpy as np

from supcov.keys import Keys, kind_of_key  # noqa: F401 - the key grammar lives in keys; re-exported for readers
from supcov.messages import (ROLES, AgentCmd, AgentPose, AgentState, Claims, Clock, CoverageIncrement, Guidance,
                             NodeStats, Patch,
                             Status, SupervisorPose)
from supcov.reference import MinJerk, Polyline
from supcov.scenario import Scenario, make_grid
from supcov.transition import Mode

# 2: guidance carries the supervisor's pose (sp, sv) and the agent's patch; 3: the pose carries the agent's
# command (cmd), and there is no cmd message any more
SCHEMA_VERSION = 3

# Limits on what a payload may make the decoder build.
MAX_PAYLOAD = 64 * 1024 * 1024   # bytes of one payload
MAX_STR = 256                    # characters of any string (team names are ≤ 32)
MAX_LIST = 65_536                # elements of any one msgpack array
MAX_MAP = 64                     # entries of any one msgpack map (the envelope has < 16)
MAX_POLYLINE_POINTS = 65_536     # waypoints of a Polyline reference
K_MAX = 2 ** 53                  # ticks and patch ticks (k · dt stays exact far beyond any run)
SEQ_MAX = 2 ** 63 - 1            # sequence numbers (int64 for readers in other languages)
# Budget of list elements + map entries per payload: a 64 MiB payload of tiny maps
# would otherwise become gigabytes of Python objects before any field is checked.
# The largest message (coverage, ~9 items per window, one window per agent) stays well inside.
ITEMS_BASE = 256
ITEMS_PER_AGENT = 16

DTYPE = "<f8"
_ITEMSIZE = 8


class WireError(ValueError):
    """A payload that cannot be encoded or is not a valid message; the text names the field."""


@dataclass(frozen=True)
class WireContext:
    """What decoding checks ids and sizes against: built once per run from its scenario."""

    teams: Mapping[str, int]     # team name → number of agents
    grid_shape: tuple[int, int]  # (ny, nx) cells

    def __post_init__(self) -> None:
        teams = dict(self.teams)
        if not all(isinstance(n, str) and type(s) is int and s >= 0 for n, s in teams.items()):
            raise ValueError(f"teams must map names to sizes ≥ 0, got {teams!r}")
        ny, nx = self.grid_shape
        if not (type(ny) is int and type(nx) is int and ny > 0 and nx > 0):
            raise ValueError(f"grid_shape must be two positive ints, got {self.grid_shape!r}")
        object.__setattr__(self, "teams", MappingProxyType(teams))  # read-only: shared by every decode
        object.__setattr__(self, "grid_shape", (ny, nx))

    @classmethod
    def from_scenario(cls, sc: Scenario) -> "WireContext":
        return cls(teams={t.name: t.size for t in sc.teams}, grid_shape=tuple(make_grid(sc).shape))

    @cached_property
    def n_agents(self) -> int:
        return sum(self.teams.values())

    @cached_property
    def max_items(self) -> int:
        """Budget of list elements + map entries in one payload (see ITEMS_BASE)."""
        return ITEMS_BASE + ITEMS_PER_AGENT * max(self.teams.values(), default=0)


# ---------------------------------------------------------------------------
# Leaf checks shared by the field codecs.  ``where`` is the field path, e.g. "pose.lhat".

def _what(v: Any) -> str:
    """A short description of a received value for messages (never the repr of something huge)."""
    if v is None or isinstance(v, (bool, float)):
        return repr(v)
    if isinstance(v, int):
        return repr(v) if abs(v) < 10 ** 20 else "a huge integer"
    if isinstance(v, str):
        return repr(v) if len(v) <= 40 else repr(v[:40]) + "..."
    if isinstance(v, (bytes, bytearray)):
        return repr(bytes(v)) if len(v) <= 16 else f"{len(v)} bytes"
    if isinstance(v, (list, tuple)):
        return f"a list of {len(v)}"
    if isinstance(v, dict):
        return f"a map of {len(v)}"
    return f"a {type(v).__name__}"


def _get_float(v: Any, where: str) -> float:
    if type(v) is not float:
        raise WireError(f"{where}: must be a float, got {_what(v)}")
    if not math.isfinite(v):
        raise WireError(f"{where}: must be finite, got {v!r}")
    return v


def _get_int(v: Any, where: str, lo: int, hi: int) -> int:
    if type(v) is not int:
        raise WireError(f"{where}: must be an integer, got {_what(v)}")
    if not lo <= v <= hi:
        raise WireError(f"{where}: {v} is outside [{lo}, {hi}]")
    return v


def _get_list(v: Any, where: str, lo: int, hi: int) -> list:
    if type(v) is not list:
        raise WireError(f"{where}: must be a list, got {_what(v)}")
    if not lo <= len(v) <= hi:
        raise WireError(f"{where}: has {len(v)} elements, expected {lo}..{hi}")
    return v


def _check_keys(m: dict, expected: frozenset, where: str) -> None:
    if m.keys() != expected:
        missing = sorted(expected - m.keys())
        if missing:
            raise WireError(f"{where}: missing field {missing[0]!r}")
        extra = next(k for k in m if k not in expected)
        raise WireError(f"{where}: unexpected field {_what(extra)}")


def _get_map(v: Any, where: str, keys: frozenset) -> dict:
    if type(v) is not dict:
        raise WireError(f"{where}: must be a map, got {_what(v)}")
    _check_keys(v, keys, where)
    return v


def _as_float(x: Any, where: str) -> float:
    if isinstance(x, (str, bytes)):  # float("1.5") would succeed
        raise WireError(f"{where}: must be a number, got {_what(x)}")
    return float(x)


def _put_float(x: Any, where: str) -> float:
    x = _as_float(x, where)
    if not math.isfinite(x):
        raise WireError(f"{where}: cannot send non-finite {x!r}")
    return x


def _put_int(x: Any, where: str, lo: int, hi: int) -> int:
    if isinstance(x, bool):
        raise WireError(f"{where}: must be an integer, got a bool")
    x = operator.index(x)  # np.int64 → int; a float raises TypeError
    if not lo <= x <= hi:
        raise WireError(f"{where}: {x} is outside [{lo}, {hi}]")
    return x


def _put_vec2(p: Any, where: str) -> list[float]:
    if len(p) != 2:
        raise WireError(f"{where}: must be a point (x, y), got {len(p)} values")
    return [_put_float(p[0], where), _put_float(p[1], where)]


def _get_vec2(v: Any, where: str) -> tuple[float, float]:
    _get_list(v, where, 2, 2)
    return _get_float(v[0], f"{where}[0]"), _get_float(v[1], f"{where}[1]")


_ARRAY_KEYS = frozenset({"dtype", "shape", "data"})


def _put_array(a: Any, where: str, ndim: int, cols: int | None = None) -> dict:
    arr = np.asarray(a, dtype=DTYPE)
    if arr.ndim != ndim or (cols is not None and arr.shape[-1] != cols):
        raise WireError(f"{where}: must have shape {'(n, 2)' if cols else f'{ndim} dimensions'}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise WireError(f"{where}: cannot send NaN or infinite values")
    return {"dtype": DTYPE, "shape": list(arr.shape), "data": arr.tobytes()}  # tobytes is C order


def _get_array(v: Any, where: str, dims: tuple[tuple[int, int], ...]) -> np.ndarray:
    """A float64 array whose axis n has a length in ``dims[n]`` (inclusive range)."""
    _get_map(v, where, _ARRAY_KEYS)
    if v["dtype"] != DTYPE:
        raise WireError(f"{where}.dtype: only {DTYPE!r} (little-endian float64) is accepted, got {_what(v['dtype'])}")
    shape = _get_list(v["shape"], f"{where}.shape", len(dims), len(dims))
    for n, (lo, hi) in zip(shape, dims):
        _get_int(n, f"{where}.shape", lo, hi)
    data = v["data"]
    if type(data) is not bytes:
        raise WireError(f"{where}.data: must be bin, got {_what(data)}")
    need = math.prod(shape) * _ITEMSIZE
    if len(data) != need:
        raise WireError(f"{where}.data: shape {shape} needs {need} bytes, got {len(data)}")
    # astype copies: the caller gets its own writable, native-order array, not a view of the payload.
    arr = np.frombuffer(data, dtype=DTYPE).astype(np.float64).reshape(shape)
    if not np.isfinite(arr).all():
        raise WireError(f"{where}: contains NaN or infinite values")
    return arr


def _get_block(i0: Any, j0: Any, a: Any, where: str, ctx: WireContext) -> tuple[int, int, np.ndarray]:
    """A block (i0, j0, values) of grid cells that must lie inside the grid."""
    ny, nx = ctx.grid_shape
    i0 = _get_int(i0, f"{where}.i0", 0, ny)
    j0 = _get_int(j0, f"{where}.j0", 0, nx)
    return i0, j0, _get_array(a, f"{where}.a", ((0, ny - i0), (0, nx - j0)))


# ---------------------------------------------------------------------------
# Field codecs: one _Field per wire field; a message kind is a tuple of them.

class _Dec:
    """Decoding state of one payload: the context and what was decoded so far (team before agent)."""

    __slots__ = ("ctx", "got")

    def __init__(self, ctx: WireContext):
        self.ctx, self.got = ctx, {}

    def team_size(self) -> int:
        return self.ctx.teams[self.got["team"]]


@dataclass(frozen=True, slots=True)
class _Field:
    name: str    # on the wire
    attr: str    # attribute of the message dataclass
    label: str   # type as written in docs/messages.md ("?" = may be nil)
    unit: str    # as written in docs/messages.md ("-" = none)
    enc: Callable[[Any, str], Any]
    dec: Callable[[Any, str, _Dec], Any]


def _float(name: str, unit: str, attr: str | None = None, positive: bool = False,
           unit_interval: bool = False) -> _Field:
    """A finite float; ``positive``: > 0; ``unit_interval``: in [0, 1] (a weight or an intensity)."""
    def check(x, where):
        if positive and not x > 0.0:
            raise WireError(f"{where}: must be > 0, got {x!r}")
        if unit_interval and not 0.0 <= x <= 1.0:
            raise WireError(f"{where}: must lie in [0, 1], got {x!r}")
        return x

    def enc(x, where):
        return check(_put_float(x, where), where)

    def dec(v, where, st):
        return check(_get_float(v, where), where)
    return _Field(name, attr or name, "float", unit, enc, dec)


def _float_or_nil(name: str, unit: str, attr: str, sentinel: float) -> _Field:
    """A float whose one non-finite value (−∞ or NaN) travels as nil."""
    is_sentinel = math.isnan if math.isnan(sentinel) else (lambda x: x == sentinel)

    def enc(x, where):
        x = _as_float(x, where)
        return None if is_sentinel(x) else _put_float(x, where)

    def dec(v, where, st):
        return sentinel if v is None else _get_float(v, where)
    return _Field(name, attr, "float?", unit, enc, dec)


def _int(name: str, lo: int, hi: int, unit: str = "-", attr: str | None = None) -> _Field:
    return _Field(name, attr or name, "int", unit, lambda x, where: _put_int(x, where, lo, hi),
                  lambda v, where, st: _get_int(v, where, lo, hi))


def _bool(name: str, attr: str | None = None) -> _Field:
    def enc(x, where):
        if not isinstance(x, (bool, np.bool_)):
            raise WireError(f"{where}: must be a bool, got {_what(x)}")
        return bool(x)

    def dec(v, where, st):
        if type(v) is not bool:
            raise WireError(f"{where}: must be a bool, got {_what(v)}")
        return v
    return _Field(name, attr or name, "bool", "-", enc, dec)


def _choice(name: str, allowed: tuple[str, ...]) -> _Field:
    def enc(x, where):
        if x not in allowed:
            raise WireError(f"{where}: must be one of {allowed}, got {_what(x)}")
        return x

    def dec(v, where, st):
        if type(v) is not str or v not in allowed:
            raise WireError(f"{where}: must be one of {allowed}, got {_what(v)}")
        return v
    return _Field(name, name, "str", "-", enc, dec)


_NAME = re.compile(r"(?:[A-Za-z0-9_-]+(?:/[A-Za-z0-9_-]+)*)?")


def _name(name: str) -> _Field:
    """A process name such as "t0/3": key segments joined by '/', or empty."""
    def check(v, where):
        if type(v) is not str or len(v) > 64 or not _NAME.fullmatch(v):
            raise WireError(f"{where}: must be a process name like 't0/3' (≤ 64 chars), got {_what(v)}")
        return v
    return _Field(name, name, "str", "-", check, lambda v, where, st: check(v, where))


def _counts(name: str) -> _Field:
    """Counters by name, {"pose/field": 3}: names of two key segments, at most MAX_COUNTERS of them."""
    def check(v, where):
        if type(v) is not dict or len(v) > MAX_COUNTERS:
            raise WireError(f"{where}: must be a map of at most {MAX_COUNTERS} counters, got {_what(v)}")
        for n, c in v.items():
            if type(n) is not str or len(n) > 64 or not _COUNTER.fullmatch(n):
                raise WireError(f"{where}: counter names are like 'pose/field', got {_what(n)}")
            _get_int(c, f"{where}.{n}", 0, SEQ_MAX)
        return dict(v)
    return _Field(name, name, "{str:int}", "-", check, lambda v, where, st: check(v, where))


MAX_COUNTERS = 64
_COUNTER = re.compile(r"[a-z_]{1,24}/[a-z_]{1,24}")


def _team() -> _Field:
    def enc(x, where):
        if not isinstance(x, str):
            raise WireError(f"{where}: must be a string, got {_what(x)}")
        return x

    def dec(v, where, st):
        if type(v) is not str:
            raise WireError(f"{where}: must be a string, got {_what(v)}")
        if v not in st.ctx.teams:
            raise WireError(f"{where}: unknown team {_what(v)}")
        st.got["team"] = v
        return v
    return _Field("team", "team", "str", "-", enc, dec)


def _agent() -> _Field:
    def dec(v, where, st):
        return _get_int(v, where, 0, st.team_size() - 1)
    return _Field("agent", "agent", "int", "-", lambda x, where: _put_int(x, where, 0, SEQ_MAX), dec)


_MODES = {int(m): m for m in Mode}


def _mode() -> _Field:
    def dec(v, where, st):
        if type(v) is not int or v not in _MODES:
            raise WireError(f"{where}: must be a mode number {sorted(_MODES)}, got {_what(v)}")
        return _MODES[v]
    return _Field("mode", "mode", "mode", "-", lambda x, where: int(Mode(x)), dec)


def _vec2(name: str, unit: str, attr: str | None = None) -> _Field:
    return _Field(name, attr or name, "[x,y]", unit, _put_vec2,
                  lambda v, where, st: np.array(_get_vec2(v, where)))


def _sup_pose(name: str, unit: str, attr: str, first: bool) -> _Field:
    """Half of the supervisor pose a guidance carries (``sp`` then ``sv``): a point, or nil for none.

    Both halves are nil or neither: a position without its velocity (or the reverse) is refused.
    """
    def enc(x, where):
        return None if x is None else _put_vec2(x, where)

    def dec(v, where, st):
        if first:
            st.got["sp"] = v is None
        elif st.got["sp"] != (v is None):
            raise WireError(f"{where.rsplit('.', 1)[0]}.sp and {where}: must both be points or both nil")
        return None if v is None else _get_vec2(v, where)
    return _Field(name, attr, "[x,y]?", unit, enc, dec)


_PATCH_KEYS = frozenset({"epoch", "i0", "j0", "a"})


def _attached_patch() -> _Field:
    """The agent's patch of the guidance's tick, nil for none: the fields of a patch message but its envelope.

    Decoded as (epoch, i0, j0, a); :func:`_finish_guidance` makes it a Patch of the guidance's t, k, team
    and agent, so an attached patch cannot claim another tick or agent than the guidance it rides on.
    """
    def enc(p, where):
        if p is None:
            return None
        if not isinstance(p, Patch):
            raise WireError(f"{where}: must be a Patch or None, got {_what(p)}")
        return {"epoch": _put_float(p.epoch, f"{where}.epoch"), "i0": _put_int(p.i0, f"{where}.i0", 0, SEQ_MAX),
                "j0": _put_int(p.j0, f"{where}.j0", 0, SEQ_MAX), "a": _put_array(p.a, f"{where}.a", 2)}

    def dec(v, where, st):
        if v is None:
            return None
        if type(v) is not dict:
            raise WireError(f"{where}: must be a map or nil, got {_what(v)}")
        _check_keys(v, _PATCH_KEYS, where)
        epoch = _get_float(v["epoch"], f"{where}.epoch")
        return (epoch, *_get_block(v["i0"], v["j0"], v["a"], where, st.ctx))
    return _Field("patch", "patch", "patch?", "-", enc, dec)


def _attached_cmd() -> _Field:
    """The agent's command of the pose's tick, nil for none: ``[speed, omega]`` (m/s, rad/s).

    Decoded as the pair; :func:`_finish_pose` makes it an AgentCmd of the pose's t, k, team and agent, so
    the command cannot claim another tick or agent than the pose it rides on.
    """
    def enc(c, where):
        if c is None:
            return None
        if not isinstance(c, AgentCmd):
            raise WireError(f"{where}: must be an AgentCmd or None, got {_what(c)}")
        return [_put_float(c.v, f"{where}.speed"), _put_float(c.omega, f"{where}.omega")]

    def dec(v, where, st):
        if v is None:
            return None
        _get_list(v, where, 2, 2)
        return _get_float(v[0], f"{where}[0]"), _get_float(v[1], f"{where}[1]")
    return _Field("cmd", "cmd", "[v,ω]?", "m/s,rad/s", enc, dec)


def _finish_pose(p: AgentPose) -> None:
    if p.cmd is not None:
        v, omega = p.cmd
        p.cmd = AgentCmd(t=p.t, k=p.k, team=p.team, agent=p.agent, v=v, omega=omega)


def _finish_guidance(g: Guidance) -> None:
    if g.patch is not None:
        epoch, i0, j0, a = g.patch
        g.patch = Patch(t=g.t, k=g.k, team=g.team, agent=g.agent, epoch=epoch, i0=i0, j0=j0, a=a)


def _points(name: str, unit: str, max_rows: Callable[[_Dec], int], attr: str | None = None) -> _Field:
    """An (n, 2) array of points, n ≤ max_rows(state)."""
    return _Field(name, attr or name, "f8[n,2]", unit, lambda x, where: _put_array(x, where, 2, 2),
                  lambda v, where, st: _get_array(v, where, ((0, max_rows(st)), (2, 2))))


def _patch_values() -> _Field:
    def dec(v, where, st):
        return _get_block(st.got["i0"], st.got["j0"], v, where.rsplit(".", 1)[0], st.ctx)[2]
    return _Field("a", "a", "f8[r,c]", "s", lambda x, where: _put_array(x, where, 2), dec)


def _cell(name: str, axis: int) -> _Field:
    """First row (axis 0) or column (axis 1) of a patch; remembered for the values that follow."""
    def dec(v, where, st):
        st.got[name] = _get_int(v, where, 0, st.ctx.grid_shape[axis])
        return v
    return _Field(name, name, "int", "cell", lambda x, where: _put_int(x, where, 0, SEQ_MAX), dec)


def _windows() -> _Field:
    """ΔA blocks [[i0, j0, f8[r,c]], ...]: one per agent and tick at most."""
    def enc(ws, where):
        out = []
        for n, (i0, j0, a) in enumerate(ws):
            w = f"{where}[{n}]"
            out.append([_put_int(i0, w, 0, SEQ_MAX), _put_int(j0, w, 0, SEQ_MAX), _put_array(a, w, 2)])
        return out

    def dec(v, where, st):
        out = []
        for n, w in enumerate(_get_list(v, where, 0, st.team_size())):
            wh = f"{where}[{n}]"
            _get_list(w, wh, 3, 3)
            out.append(_get_block(w[0], w[1], w[2], wh, st.ctx))
        return out
    return _Field("win", "windows", "[[i0,j0,f8[r,c]]]", "s", enc, dec)


def _mode_counts() -> _Field:
    """Agents per mode as {mode name: count}: names, because msgpack map keys are strings here."""
    names = {m.name: int(m) for m in Mode}

    def enc(modes, where):
        return {Mode(m).name: _put_int(c, where, 0, SEQ_MAX) for m, c in modes.items()}

    def dec(v, where, st):
        if type(v) is not dict:
            raise WireError(f"{where}: must be a map, got {_what(v)}")
        size, out = st.team_size(), {}
        for name, count in v.items():
            if name not in names:
                raise WireError(f"{where}: unknown mode {_what(name)}")
            out[names[name]] = _get_int(count, f"{where}.{name}", 0, size)
        if sum(out.values()) > size:
            raise WireError(f"{where}: counts add up to {sum(out.values())}, more than the team's {size} agents")
        return out
    return _Field("modes", "modes", "{mode:int}", "-", enc, dec)


def _agent_list(name: str, attr: str) -> _Field:
    def enc(xs, where):
        return [_put_int(x, where, 0, SEQ_MAX) for x in xs]

    def dec(v, where, st):
        size = st.team_size()
        out = [_get_int(x, f"{where}[{n}]", 0, size - 1) for n, x in enumerate(_get_list(v, where, 0, size))]
        if len(set(out)) != len(out):
            raise WireError(f"{where}: lists an agent twice")
        return out
    return _Field(name, attr, "[int]", "-", enc, dec)


# --- references (Guidance.reference) -----------------------------------------

REF_FIELDS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "minjerk": (("kind", "str", "-"), ("p0", "[x,y]", "m"), ("p1", "[x,y]", "m"), ("t0", "float", "s"),
                ("T", "float", "s")),
    "polyline": (("kind", "str", "-"), ("pts", "f8[n,2]", "m"), ("t0", "float", "s"), ("speed", "float", "m/s")),
}
"""Encoding of each reference kind: (wire field, type, unit), as tabled in docs/messages.md."""
REF_CLASSES: dict[str, type] = {"minjerk": MinJerk, "polyline": Polyline}
_REF_KEYS = {kind: frozenset(f[0] for f in fields) for kind, fields in REF_FIELDS.items()}


def _put_ref(r: Any, where: str) -> dict | None:
    if r is None:
        return None
    if isinstance(r, MinJerk):
        if not r.duration >= 0.0:
            raise WireError(f"{where}.T: must be ≥ 0, got {r.duration!r}")
        return {"kind": "minjerk", "p0": _put_vec2(r.p0, f"{where}.p0"), "p1": _put_vec2(r.p1, f"{where}.p1"),
                "t0": _put_float(r.t0, f"{where}.t0"), "T": _put_float(r.duration, f"{where}.T")}
    if isinstance(r, Polyline):
        if not r.speed > 0.0:
            raise WireError(f"{where}.speed: must be > 0, got {r.speed!r}")
        return {"kind": "polyline", "pts": _put_array(r.points, f"{where}.pts", 2, 2),
                "t0": _put_float(r.t0, f"{where}.t0"), "speed": _put_float(r.speed, f"{where}.speed")}
    raise WireError(f"{where}: must be MinJerk, Polyline or None, got {_what(r)}")


def _get_ref(v: Any, where: str, st: _Dec) -> MinJerk | Polyline | None:
    if v is None:
        return None
    if type(v) is not dict:
        raise WireError(f"{where}: must be a map or nil, got {_what(v)}")
    kind = v.get("kind")
    if type(kind) is not str or kind not in _REF_KEYS:
        raise WireError(f"{where}.kind: must be one of {sorted(_REF_KEYS)}, got {_what(kind)}")
    _check_keys(v, _REF_KEYS[kind], where)
    t0 = _get_float(v["t0"], f"{where}.t0")
    if kind == "minjerk":
        duration = _get_float(v["T"], f"{where}.T")
        if duration < 0.0:
            raise WireError(f"{where}.T: must be ≥ 0 s, got {duration!r}")
        return MinJerk(p0=_get_vec2(v["p0"], f"{where}.p0"), p1=_get_vec2(v["p1"], f"{where}.p1"),
                       t0=t0, duration=duration)
    pts = _get_array(v["pts"], f"{where}.pts", ((1, MAX_POLYLINE_POINTS), (2, 2)))
    speed = _get_float(v["speed"], f"{where}.speed")
    if not speed > 0.0:
        raise WireError(f"{where}.speed: must be > 0 m/s, got {speed!r}")
    return Polyline(points=tuple(map(tuple, pts.tolist())), t0=t0, speed=speed)


def _ref() -> _Field:
    return _Field("ref", "reference", "ref?", "-", _put_ref, _get_ref)


# ---------------------------------------------------------------------------
# The message kinds.  The kind string is also the name of its supcov.keys.Keys method.

_T = _float("t", "s")
_T_OR_NEVER = _float_or_nil("t", "s", "t", -math.inf)
_K = _int("k", -1, K_MAX, unit="tick")   # k = −1: guidance sent before the first tick


@dataclass(frozen=True, slots=True)
class _Spec:
    kind: str
    cls: type
    ids: tuple[str, ...]        # ids the key expression carries: (), ("team",) or ("team", "agent")
    fields: tuple[_Field, ...]  # t and k first
    # Fields added since a schema version: their wire value when a payload (an older recording) lacks them.
    optional: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    finish: Callable[[Any], None] | None = None  # completes a decoded message from its own fields
    keys: frozenset = field(init=False)  # every wire field, envelope included
    paths: tuple[str, ...] = field(init=False)  # "kind.field" of each field, for messages

    def __post_init__(self) -> None:
        names = ["v", "type", "seq", *(f.name for f in self.fields)]
        if len(set(names)) != len(names):  # e.g. a velocity called "v" would shadow the schema version
            raise AssertionError(f"{self.kind}: wire field names collide: {names}")
        object.__setattr__(self, "keys", frozenset(names))
        object.__setattr__(self, "paths", tuple(f"{self.kind}.{f.name}" for f in self.fields))


def _nbrs_max(st: _Dec) -> int:
    return st.ctx.n_agents


_SPECS: tuple[_Spec, ...] = (
    _Spec("clock", Clock, (), (_T, _K, _float("dt", "s", positive=True), _bool("done"))),
    _Spec("state", AgentState, ("team", "agent"), (
        _T, _K, _team(), _agent(), _float("x", "m"), _float("y", "m"), _float("theta", "rad"),
        _points("nbrs", "m", _nbrs_max, attr="neighbours"))),
    _Spec("pose", AgentPose, ("team", "agent"), (
        _T, _K, _team(), _agent(), _vec2("p", "m"), _float("theta", "rad"), _mode(), _float("gamma", "-", unit_interval=True),
        # A sensing intensity above 1 would sense more than the sensor's peak M can: one forged pose
        # with sense = 1e6 covered an agent's whole disc at once, and the rebuild from the poses agreed.
        _float("sense", "-", unit_interval=True), _vec2("u", "m/s"), _float_or_nil("lhat", "-", "lhat", math.nan),
        _attached_cmd()), finish=_finish_pose),
    _Spec("guidance", Guidance, ("team", "agent"), (
        _T_OR_NEVER, _K, _team(), _agent(), _mode(), _float_or_nil("t_sw", "s", "t_switch", -math.inf),
        _ref(), _int("patch_k", -1, K_MAX, unit="tick"), _sup_pose("sp", "m", "sup_p", True),
        _sup_pose("sv", "m/s", "sup_v", False), _attached_patch()), finish=_finish_guidance),
    _Spec("patch", Patch, ("team", "agent"), (
        _T, _K, _team(), _agent(), _float("epoch", "s"), _cell("i0", 0), _cell("j0", 1), _patch_values())),
    _Spec("supervisor_pose", SupervisorPose, ("team",), (
        _T, _K, _team(), _vec2("p", "m"), _vec2("vel", "m/s", attr="v"))),
    _Spec("status", Status, ("team",), (
        _T, _K, _team(), _float("frac", "-", attr="covered_fraction"), _float("e", "m²"), _mode_counts(),
        _bool("done"), _agent_list("lost", "lost"))),
    _Spec("coverage", CoverageIncrement, ("team",), (_T, _K, _team(), _windows())),
    _Spec("claims", Claims, ("team",), (
        _T, _K, _team(), _points("targets", "m", _Dec.team_size), _points("covering", "m", _Dec.team_size))),
    _Spec("stats", NodeStats, (), (
        _T, _K, _choice("role", ROLES), _name("name"), _int("invalid", 0, SEQ_MAX), _int("dropped", 0, SEQ_MAX),
        _int("misses", 0, SEQ_MAX, attr="deadline_misses"), _int("implausible", 0, SEQ_MAX), _bool("final"),
        _counts("invalid_by")), optional=MappingProxyType({"invalid_by": {}})),
)
_BY_KIND = {s.kind: s for s in _SPECS}
_BY_CLASS = {s.cls: s for s in _SPECS}
KINDS: tuple[str, ...] = tuple(_BY_KIND)
CLASSES: dict[str, type] = {s.kind: s.cls for s in _SPECS}
"""Message kind → dataclass of :mod:`supcov.messages`."""

ENVELOPE: tuple[tuple[str, str, str], ...] = (
    ("v", "int", "-"), ("type", "str", "-"), ("t", "float", "s"), ("k", "int", "tick"), ("seq", "int", "-"))
"""Fields every payload starts with: (wire field, type, unit)."""


def schema() -> dict[str, tuple[tuple[str, str, str], ...]]:
    """Per kind, its fields as (wire field, type, unit), as docs/messages.md tables them.

    Envelope fields are left out unless the kind types them differently (guidance's ``t`` may be nil).
    """
    env = set(ENVELOPE)
    return {s.kind: tuple((f.name, f.label, f.unit) for f in s.fields if (f.name, f.label, f.unit) not in env)
            for s in _SPECS}


# ---------------------------------------------------------------------------
# Encoding and decoding.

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


class _Budget:
    """Counts list elements and map entries while msgpack builds them; also refuses duplicate map keys."""

    __slots__ = ("left",)

    def __init__(self, items: int):
        self.left = items

    def _spend(self, n: int) -> None:
        self.left -= n
        if self.left < 0:
            raise WireError("payload has more list elements and map entries than any message of this run")

    def list_hook(self, items: list) -> list:
        self._spend(len(items))
        return items

    def pairs_hook(self, pairs: list) -> dict:
        self._spend(len(pairs))
        m = dict(pairs)
        if len(m) != len(pairs):
            raise WireError("payload has a map with a duplicate key")
        return m


def _no_duplicate_keys(pairs: list) -> dict:
    """``_Budget.pairs_hook`` without the count (see :func:`_unpack`)."""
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
    st = _Dec(ctx)
    values = {f.attr: f.dec(m[f.name], where, st) for f, where in zip(spec.fields, spec.paths)}
    obj = spec.cls(**values)
    if spec.finish is not None:
        spec.finish(obj)
    return obj, seq


# ---------------------------------------------------------------------------
# Fast paths of the hot kinds.
#
# An agent decodes a clock, its state and its guidance every tick, and the world and a supervisor decode
# every agent's pose; the declarative path above costs 14–58 µs a message, mostly in the per-field calls
# (msgpack itself is about a tenth).  A fast path takes the unpacked map of a *valid* message of its kind
# and builds the message with the same checks written inline; on anything it does not accept as it is —
# a wrong type, a value out of range, a missing or extra field, any exception — it returns None, and the
# declarative path decodes the map again, refusing it with its own error or accepting it.  So a fast path
# can only make a valid message cheaper: which payloads are refused, and with which error, is the
# declarative path's alone (tests/supcov/test_wire_fast.py checks both on mutated payloads).

_isfinite = math.isfinite


def _fast_array(v: Any, rows_max: int, cols_lo: int, cols_hi: int) -> np.ndarray | None:
    """``_get_array`` of a valid 2-D array (rows 0..rows_max, cols cols_lo..cols_hi), else None."""
    if type(v) is not dict or v.keys() != _ARRAY_KEYS or v["dtype"] != DTYPE:
        return None
    shape, data = v["shape"], v["data"]
    if type(shape) is not list or len(shape) != 2 or type(data) is not bytes:
        return None
    r, c = shape
    if type(r) is not int or type(c) is not int or not (0 <= r <= rows_max and cols_lo <= c <= cols_hi):
        return None
    if len(data) != r * c * _ITEMSIZE:
        return None
    arr = np.frombuffer(data, dtype=DTYPE).astype(np.float64).reshape(shape)
    return arr if np.isfinite(arr).all() else None


def _fast_pair(v: Any) -> tuple[float, float] | None:
    if type(v) is not list or len(v) != 2:
        return None
    a, b = v
    if type(a) is not float or type(b) is not float or not (_isfinite(a) and _isfinite(b)):
        return None
    return a, b


def _fast_ids(m: dict, kind: str, ctx: WireContext) -> bool:
    """The envelope, ``t`` aside, and (team, agent) of a valid message of ``kind``."""
    v, seq, k, team, agent = m["v"], m["seq"], m["k"], m["team"], m["agent"]
    if type(v) is not int or v != SCHEMA_VERSION or m["type"] != kind:
        return False
    if type(seq) is not int or not 0 <= seq <= SEQ_MAX or type(k) is not int or not -1 <= k <= K_MAX:
        return False
    if type(team) is not str or type(agent) is not int:
        return False
    size = ctx.teams.get(team)
    return size is not None and 0 <= agent < size


def _fast_clock(m: dict, ctx: WireContext) -> tuple[Clock, int] | None:
    if m.keys() != _CLOCK_KEYS:
        return None
    v, seq, t, k, dt, done = m["v"], m["seq"], m["t"], m["k"], m["dt"], m["done"]
    if type(v) is not int or v != SCHEMA_VERSION or m["type"] != "clock":
        return None
    if type(seq) is not int or not 0 <= seq <= SEQ_MAX or type(k) is not int or not -1 <= k <= K_MAX:
        return None
    if type(t) is not float or type(dt) is not float or type(done) is not bool:
        return None
    if not (_isfinite(t) and _isfinite(dt) and dt > 0.0):
        return None
    return Clock(t=t, k=k, dt=dt, done=done), seq


def _fast_state(m: dict, ctx: WireContext) -> tuple[AgentState, int] | None:
    if m.keys() != _STATE_KEYS or not _fast_ids(m, "state", ctx):
        return None
    t, x, y, th = m["t"], m["x"], m["y"], m["theta"]
    if type(t) is not float or type(x) is not float or type(y) is not float or type(th) is not float:
        return None
    if not (_isfinite(t) and _isfinite(x) and _isfinite(y) and _isfinite(th)):
        return None
    nbrs = _fast_array(m["nbrs"], ctx.n_agents, 2, 2)
    if nbrs is None:
        return None
    return AgentState(t=t, k=m["k"], team=m["team"], agent=m["agent"], x=x, y=y, theta=th, neighbours=nbrs), m["seq"]


def _fast_guidance(m: dict, ctx: WireContext) -> tuple[Guidance, int] | None:
    if m.keys() != _GUIDANCE_KEYS or not _fast_ids(m, "guidance", ctx):
        return None
    t, mode, t_sw, patch_k = m["t"], m["mode"], m["t_sw"], m["patch_k"]
    if t is None:
        t = -math.inf
    elif type(t) is not float or not _isfinite(t):
        return None
    if t_sw is None:
        t_sw = -math.inf
    elif type(t_sw) is not float or not _isfinite(t_sw):
        return None
    if type(mode) is not int or mode not in _MODES or type(patch_k) is not int or not -1 <= patch_k <= K_MAX:
        return None
    sp, sv = m["sp"], m["sv"]
    if sp is None or sv is None:
        if sp is not sv:  # one of the two halves of the supervisor's pose without the other
            return None
    else:
        sp, sv = _fast_pair(sp), _fast_pair(sv)
        if sp is None or sv is None:
            return None
    ref = m["ref"]
    if ref is not None:
        try:
            ref = _get_ref(ref, "guidance.ref", None)
        except WireError:
            return None
    patch = m["patch"]
    if patch is not None:
        if type(patch) is not dict or patch.keys() != _PATCH_KEYS:
            return None
        epoch, i0, j0 = patch["epoch"], patch["i0"], patch["j0"]
        ny, nx = ctx.grid_shape
        if type(epoch) is not float or not _isfinite(epoch):
            return None
        if type(i0) is not int or type(j0) is not int or not (0 <= i0 <= ny and 0 <= j0 <= nx):
            return None
        a = _fast_array(patch["a"], ny - i0, 0, nx - j0)
        if a is None:
            return None
        patch = (epoch, i0, j0, a)
    g = Guidance(t=t, k=m["k"], team=m["team"], agent=m["agent"], mode=_MODES[mode], t_switch=t_sw, reference=ref,
                 patch_k=patch_k, sup_p=sp, sup_v=sv, patch=patch)
    _finish_guidance(g)
    return g, m["seq"]


def _fast_pose(m: dict, ctx: WireContext) -> tuple[AgentPose, int] | None:
    if m.keys() != _POSE_KEYS or not _fast_ids(m, "pose", ctx):
        return None
    t, th, mode, gamma, sense, lhat = m["t"], m["theta"], m["mode"], m["gamma"], m["sense"], m["lhat"]
    if type(t) is not float or type(th) is not float or type(gamma) is not float or type(sense) is not float:
        return None
    if not (_isfinite(t) and _isfinite(th) and 0.0 <= gamma <= 1.0 and 0.0 <= sense <= 1.0):
        return None
    if lhat is None:
        lhat = math.nan
    elif type(lhat) is not float or not _isfinite(lhat):
        return None
    if type(mode) is not int or mode not in _MODES:
        return None
    p, u, cmd = _fast_pair(m["p"]), _fast_pair(m["u"]), m["cmd"]
    if p is None or u is None:
        return None
    if cmd is not None:
        cmd = _fast_pair(cmd)
        if cmd is None:
            return None
    pose = AgentPose(t=t, k=m["k"], team=m["team"], agent=m["agent"], p=np.array(p), theta=th, mode=_MODES[mode],
                     gamma=gamma, sense=sense, u=np.array(u), lhat=lhat, cmd=cmd)
    _finish_pose(pose)
    return pose, m["seq"]


_CLOCK_KEYS, _STATE_KEYS, _GUIDANCE_KEYS, _POSE_KEYS = (_BY_KIND[k].keys for k in ("clock", "state", "guidance", "pose"))
_FAST: dict[str, Callable[[dict, WireContext], tuple[Any, int] | None]] = {
    "clock": _fast_clock, "state": _fast_state, "guidance": _fast_guidance, "pose": _fast_pose}


# ---------------------------------------------------------------------------
# Encoder fast paths of the hot kinds.
#
# The world encodes every agent's state each tick, an agent its pose and a supervisor every agent's guidance; through the field codecs above a
# state costs about 20 µs, most of it the per-field calls.  A fast path reads the message's attributes,
# takes them only when they already have the exact types the cores make (a Python or numpy float64, a
# Python int, a native float64 ndarray, a Mode), applies the field codecs' checks inline and builds the
# same map in the same order for msgpack; anything else — another type, a value out of range, a
# non-finite float, any exception — returns None and the field codecs encode the message (or refuse it
# with their own error).  So the bytes are the declarative encoder's by construction, and which messages
# are refused is its decision alone (tests/supcov/test_wire.py compares the two on drawn and edge values).

_F8 = np.dtype(DTYPE)
_local = threading.local()   # one msgpack Packer per thread: packb builds one per call
_FLOAT_TYPES = frozenset({float, np.float64})
_ndarray = np.ndarray
_np_isfinite = np.isfinite


def _pack(m: Any) -> bytes:
    """``msgpack.packb(m, use_bin_type=True)``, with this thread's Packer."""
    packer = getattr(_local, "packer", None)
    if packer is None:
        packer = _local.packer = msgpack.Packer(use_bin_type=True)
    return packer.pack(m)


def _fast_f(x: Any) -> float | None:
    """``_put_float`` of a finite Python or numpy float64, else None (the field codec decides)."""
    if type(x) in _FLOAT_TYPES:
        x = float(x)
        if _isfinite(x):
            return x
    return None


def _fast_vec(p: Any) -> list[float] | None:
    """``_put_vec2`` of a (2,) float64 ndarray with finite values, else None."""
    if type(p) is _ndarray and p.shape == (2,) and p.dtype == _F8:
        a, b = p.tolist()
        if _isfinite(a) and _isfinite(b):
            return [a, b]
    return None


def _fast_points(a: Any) -> dict | None:
    """``_put_array(a, where, 2, 2)`` of an (n, 2) float64 ndarray with finite values, else None."""
    if type(a) is not _ndarray or a.dtype != _F8 or a.ndim != 2 or a.shape[1] != 2:
        return None
    n = a.size
    # A few values: their sum in Python floats is finite iff every value is, but for an overflow of finite
    # values (then the field codecs decide), and costs a fifth of np.isfinite(a).all() at this size.
    if n and not (_isfinite(sum(a.ravel().tolist())) if n <= 32 else _np_isfinite(a).all()):
        return None
    return {"dtype": DTYPE, "shape": list(a.shape), "data": a.tobytes()}


def _fast_tk(obj: Any, seq: Any) -> bool:
    """Envelope ints of the message: seq in [0, SEQ_MAX], k in [−1, K_MAX], exact ints."""
    k = obj.k
    return type(seq) is int and 0 <= seq <= SEQ_MAX and type(k) is int and -1 <= k <= K_MAX


def _fast_enc_state(obj: AgentState, seq: int) -> bytes | None:
    team, agent = obj.team, obj.agent
    if not _fast_tk(obj, seq) or type(team) is not str or type(agent) is not int or not 0 <= agent <= SEQ_MAX:
        return None
    t, x, y, th = _fast_f(obj.t), _fast_f(obj.x), _fast_f(obj.y), _fast_f(obj.theta)
    if t is None or x is None or y is None or th is None:
        return None
    nbrs = _fast_points(obj.neighbours)
    if nbrs is None:
        return None
    return _pack({"v": SCHEMA_VERSION, "type": "state", "t": t, "k": obj.k, "seq": seq, "team": team,
                  "agent": agent, "x": x, "y": y, "theta": th, "nbrs": nbrs})


def _fast_enc_pose(obj: AgentPose, seq: int) -> bytes | None:
    team, agent, mode, lhat, cmd = obj.team, obj.agent, obj.mode, obj.lhat, obj.cmd
    if not _fast_tk(obj, seq) or type(team) is not str or type(agent) is not int or not 0 <= agent <= SEQ_MAX:
        return None
    if type(mode) is not Mode:
        return None
    t, th, gamma, sense = _fast_f(obj.t), _fast_f(obj.theta), _fast_f(obj.gamma), _fast_f(obj.sense)
    if t is None or th is None or gamma is None or sense is None or not (0.0 <= gamma <= 1.0 and 0.0 <= sense <= 1.0):
        return None
    p, u = _fast_vec(obj.p), _fast_vec(obj.u)
    if p is None or u is None:
        return None
    if type(lhat) not in _FLOAT_TYPES:
        return None
    lhat = float(lhat)
    if lhat != lhat:   # NaN, "not evaluated", travels as nil
        lhat = None
    elif not _isfinite(lhat):
        return None
    if cmd is not None:
        if type(cmd) is not AgentCmd:
            return None
        cv, cw = _fast_f(cmd.v), _fast_f(cmd.omega)
        if cv is None or cw is None:
            return None
        cmd = [cv, cw]
    return _pack({"v": SCHEMA_VERSION, "type": "pose", "t": t, "k": obj.k, "seq": seq, "team": team,
                  "agent": agent, "p": p, "theta": th, "mode": int(mode), "gamma": gamma, "sense": sense, "u": u,
                  "lhat": lhat, "cmd": cmd})


def _fast_or_never(x: Any) -> Any:
    """``_float_or_nil`` with the −∞ sentinel: None for −∞, the float if finite, else ``_NO`` (not taken)."""
    if type(x) not in _FLOAT_TYPES:
        return _NO
    x = float(x)
    if _isfinite(x):
        return x
    return None if x == -math.inf else _NO


_NO = object()


def _fast_pair_enc(p: Any) -> list[float] | None:
    """``_put_vec2`` of a tuple of two floats (as the supervisor attaches its pose) or of a (2,) ndarray."""
    if type(p) is tuple and len(p) == 2:
        a, b = _fast_f(p[0]), _fast_f(p[1])
        return None if a is None or b is None else [a, b]
    return _fast_vec(p)


def _fast_enc_guidance(obj: Guidance, seq: int) -> bytes | None:
    team, agent, mode, patch_k, ref, sp, sv, patch = (obj.team, obj.agent, obj.mode, obj.patch_k, obj.reference,
                                                      obj.sup_p, obj.sup_v, obj.patch)
    if not _fast_tk(obj, seq) or type(team) is not str or type(agent) is not int or not 0 <= agent <= SEQ_MAX:
        return None
    if type(mode) is not Mode or type(patch_k) is not int or not -1 <= patch_k <= K_MAX:
        return None
    t, t_sw = _fast_or_never(obj.t), _fast_or_never(obj.t_switch)
    if t is _NO or t_sw is _NO:
        return None
    if ref is not None:
        if type(ref) is not MinJerk:   # a Polyline (rare) goes through the field codecs
            return None
        p0, p1, t0, T = _fast_pair_enc(ref.p0), _fast_pair_enc(ref.p1), _fast_f(ref.t0), _fast_f(ref.duration)
        if p0 is None or p1 is None or t0 is None or T is None or not T >= 0.0:
            return None
        ref = {"kind": "minjerk", "p0": p0, "p1": p1, "t0": t0, "T": T}
    if sp is not None:
        sp = _fast_pair_enc(sp)
        if sp is None:
            return None
    if sv is not None:
        sv = _fast_pair_enc(sv)
        if sv is None:
            return None
    if patch is not None:
        if type(patch) is not Patch:
            return None
        epoch, i0, j0, a = _fast_f(patch.epoch), patch.i0, patch.j0, patch.a
        if epoch is None or type(i0) is not int or type(j0) is not int or not (0 <= i0 <= SEQ_MAX and 0 <= j0 <= SEQ_MAX):
            return None
        if type(a) is not _ndarray or a.dtype != _F8 or a.ndim != 2 or not _np_isfinite(a).all():
            return None
        patch = {"epoch": epoch, "i0": i0, "j0": j0, "a": {"dtype": DTYPE, "shape": list(a.shape), "data": a.tobytes()}}
    return _pack({"v": SCHEMA_VERSION, "type": "guidance", "t": t, "k": obj.k, "seq": seq, "team": team,
                  "agent": agent, "mode": int(mode), "t_sw": t_sw, "ref": ref, "patch_k": patch_k, "sp": sp, "sv": sv,
                  "patch": patch})


_FAST_ENC: dict[type, Callable[[Any, int], bytes | None]] = {
    AgentState: _fast_enc_state, AgentPose: _fast_enc_pose, Guidance: _fast_enc_guidance}


# One tick's states, as the world puts them: every state of the tick shares the envelope's v, type, t and k,
# so the payload's bytes up to ``seq`` are packed once, each agent's team and index once per run, and a
# state's own fields in one struct call.  msgpack packs a map as its header followed by each key and value
# packed in turn, so these pieces joined are the bytes of packing the whole map (tests/supcov/test_wire.py
# compares them with wire.encode on every tick of engine runs and on drawn batches).
_STATE_XYT = struct.Struct(">3sd3sd7sd")    # "x", float64, "y", float64, "theta", float64 (msgpack: 0xcb + BE)
_STATE_IDS: dict[tuple[str, int], bytes] = {}   # (team, agent) → packed "team", team, "agent", agent
_STATE_IDS_MAX = 65_536


def _state_ids(team: str, agent: int) -> bytes:
    b = _STATE_IDS.get((team, agent))
    if b is None:
        b = b"".join(map(_pack, ("team", team, "agent", agent)))
        if len(_STATE_IDS) < _STATE_IDS_MAX:
            _STATE_IDS[team, agent] = b
    return b



_EMPTY_NBRS = b"".join(map(_pack, ("nbrs", {"dtype": DTYPE, "shape": [0, 2], "data": b""})))


def encode_each(msgs: Sequence[Any], seqs: Sequence[int]) -> Iterator[bytes]:
    """``encode(m, s)`` of each message and sequence number in turn, lazily (an error comes where that
    message's encode would raise it): the same bytes, with one tick's states (the same t and k) packed from
    pieces shared by the tick and by each agent."""
    t0 = k0 = prefix = None
    for msg, seq in zip(msgs, seqs):
        if type(msg) is AgentState and type(seq) is int and 0 <= seq <= SEQ_MAX:
            t, k, team, agent = msg.t, msg.k, msg.team, msg.agent
            if prefix is None and type(k) is int and -1 <= k <= K_MAX:
                t0, k0 = _fast_f(t), k
                if t0 is not None and t0 != 0.0:   # ±0 compare equal but differ in bits: no shared prefix
                    prefix = b"".join(map(_pack, ("v", SCHEMA_VERSION, "type", "state", "t", t0, "k", k0, "seq")))
                    prefix = b"\x8b" + prefix   # a map of 11 entries
            if (prefix is not None and type(t) in _FLOAT_TYPES and t == t0 and type(k) is int and k == k0
                    and type(team) is str and type(agent) is int and 0 <= agent <= SEQ_MAX):
                x, y, th, nb = _fast_f(msg.x), _fast_f(msg.y), _fast_f(msg.theta), msg.neighbours
                if x is not None and y is not None and th is not None:
                    if type(nb) is _ndarray and nb.shape == (0, 2) and nb.dtype == _F8:
                        nbrs = _EMPTY_NBRS
                    else:
                        nbrs = _fast_points(nb)
                        nbrs = None if nbrs is None else _pack("nbrs") + _pack(nbrs)
                    if nbrs is not None:
                        yield b"".join((prefix, _pack(seq), _state_ids(team, agent),
                                        _STATE_XYT.pack(b"\xa1x\xcb", x, b"\xa1y\xcb", y, b"\xa5theta\xcb", th), nbrs))
                        continue
        yield encode(msg, seq)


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


def decode(kind: str, data: bytes, ctx: WireContext) -> tuple[Any, int]:
    """Payload of message ``kind`` → (message, seq); raises :class:`WireError` on any bad payload."""
    return _decode(_spec_of_kind(kind), data, ctx)


def kind_of(obj: Any) -> str:
    """The kind string of a message object."""
    spec = _BY_CLASS.get(type(obj))
    if spec is None:
        raise WireError(f"not a wire message: {_what(obj)}")
    return spec.kind


class OnTheWire:
    """The in-process engine's bus messages as the processes put them on the wire (recordings made from it).

    Call it with each (key, message) the engine publishes; it returns the (key, message) pairs a distributed
    run would send for it: a pose waits for the command of its tick and then goes out carrying it (wire
    schema 3: the agent node does the same); a command without a pose of its tick has nothing to ride on
    and goes nowhere; every other message as it is.
    """

    def __init__(self, keys: Keys):
        self.keys = keys
        self._held: dict[tuple[str, int], AgentPose] = {}

    def __call__(self, key: str, msg: Any) -> list[tuple[str, Any]]:
        if isinstance(msg, AgentPose) and msg.cmd is None:
            self._held[msg.team, msg.agent] = msg
            return []
        if isinstance(msg, AgentCmd):
            pose = self._held.pop((msg.team, msg.agent), None)
            if pose is None or (pose.t, pose.k) != (msg.t, msg.k):
                return []
            return [(self.keys.pose(msg.team, msg.agent), dataclasses.replace(pose, cmd=msg))]
        return [(key, msg)]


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
