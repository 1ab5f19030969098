"""The decoder's fast paths: a valid clock, state, guidance or pose from its unpacked map without the per-field
calls, or None to leave the map to the declarative decoder.

An agent decodes a clock, its state and its guidance every tick, and the world and a supervisor decode every
agent's pose; the declarative decoder (:mod:`supcov.wire.declarative`) costs 14–58 µs a message, mostly in
the per-field calls (msgpack itself is about a tenth).  A fast path takes the unpacked map of a *valid*
message of its kind and builds the message with the same checks written inline; on anything it does not
accept as it is — a wrong type, a value out of range, a missing or extra field, any exception — it returns
None, and the declarative decoder decodes the map again, refusing it with its own error or accepting it.  So
a fast path can only make a valid message cheaper: which payloads are refused, and with which error, is the
declarative decoder's alone (tests/supcov/test_wire.py checks both on mutated payloads).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from supcov.messages import AgentPose, AgentState, Clock, Guidance
from supcov.wire.checks import _ARRAY_KEYS
from supcov.wire.context import _ITEMSIZE, DTYPE, K_MAX, SCHEMA_VERSION, SEQ_MAX, WireContext, WireError
from supcov.wire.fields import _MODES, _PATCH_KEYS, _finish_guidance, _finish_pose, _get_ref
from supcov.wire.schemas import _BY_KIND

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
    # The envelope checks of _fast_ids written out again: a call more costs a clock 4 %.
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
