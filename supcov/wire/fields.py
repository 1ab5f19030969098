"""The field kinds: one :class:`_Field` per wire field, with its encoder, its decoder, and its type and unit
as docs/messages.md tables them; also the encoding of the references a guidance carries.

A field's encoder takes the message attribute and the field path and returns the wire value; its decoder
takes the received value, the path and the payload's :class:`_Decoding` (context, and ids decoded so far: a
team before its agent) and returns the attribute.  Each field names its unit (m, s, rad, m/s, tick, cell).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from supcov.messages import AgentCmd, AgentPose, Guidance, Patch
from supcov.reference import MinJerk, Polyline
from supcov.transition import Mode
from supcov.wire.checks import (_as_float, _check_keys, _get_array, _get_block, _get_float, _get_int, _get_list,
                                _get_vec2, _put_array, _put_float, _put_int, _put_vec2, _what)
from supcov.wire.context import MAX_POLYLINE_POINTS, SEQ_MAX, WireContext, WireError


class _Decoding:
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
    dec: Callable[[Any, str, _Decoding], Any]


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
        return None if v is None else _get_vec2(v, where)
    return _Field("cmd", "cmd", "[v,ω]?", "m/s,rad/s", enc, dec)


def _finish_pose(p: AgentPose) -> None:
    if p.cmd is not None:
        v, omega = p.cmd
        p.cmd = AgentCmd(t=p.t, k=p.k, team=p.team, agent=p.agent, v=v, omega=omega)


def _finish_guidance(g: Guidance) -> None:
    if g.patch is not None:
        epoch, i0, j0, a = g.patch
        g.patch = Patch(t=g.t, k=g.k, team=g.team, agent=g.agent, epoch=epoch, i0=i0, j0=j0, a=a)


def _points(name: str, unit: str, max_rows: Callable[[_Decoding], int], attr: str | None = None) -> _Field:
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


def _get_ref(v: Any, where: str, st: _Decoding) -> MinJerk | Polyline | None:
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
