"""The encoder's fast paths: a state, pose or guidance as the cores make it to the declarative encoder's bytes
without the per-field calls, or None to leave it to the declarative encoder; and one tick's states packed
from shared pieces (:func:`supcov.wire.encode_each`).

The world encodes every agent's state each tick, an agent its pose and a supervisor every agent's guidance;
through the field kinds (:mod:`supcov.wire.fields`) a state costs about 20 µs, most of it the per-field
calls.  A fast path reads the message's attributes, takes them only when they already have the exact types
the cores make (a Python or numpy float64, a Python int, a native float64 ndarray, a Mode), applies the
field kinds' checks inline and builds the same map in the same order for msgpack; anything else — another
type, a value out of range, a non-finite float, any exception — returns None and the field kinds encode the
message (or refuse it with their own error).  So the bytes are the declarative encoder's by construction,
and which messages are refused is its decision alone (tests/supcov/test_wire.py compares the two on drawn
and edge values).
"""

from __future__ import annotations

import math
import struct
import threading
from typing import Any, Callable, Iterator, Sequence

import msgpack
import numpy as np

from supcov.messages import AgentCmd, AgentPose, AgentState, Guidance, Patch
from supcov.reference import MinJerk
from supcov.transition import Mode
from supcov.wire.context import DTYPE, K_MAX, SCHEMA_VERSION, SEQ_MAX

_isfinite = math.isfinite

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
    return {"dtype": DTYPE, "shape": list(a.shape), "data": a.tobytes()}   # _put_array's map, built inline


def _fast_ids(obj: Any, seq: Any) -> bool:
    """Envelope ints and ids of the message, as exact types: seq in [0, SEQ_MAX], k in [−1, K_MAX], a str team
    and an agent in [0, SEQ_MAX] (the decoder checks both against the run)."""
    k, agent = obj.k, obj.agent
    return (type(seq) is int and 0 <= seq <= SEQ_MAX and type(k) is int and -1 <= k <= K_MAX
            and type(obj.team) is str and type(agent) is int and 0 <= agent <= SEQ_MAX)


def _fast_enc_state(obj: AgentState, seq: int) -> bytes | None:
    if not _fast_ids(obj, seq):
        return None
    t, x, y, th = _fast_f(obj.t), _fast_f(obj.x), _fast_f(obj.y), _fast_f(obj.theta)
    if t is None or x is None or y is None or th is None:
        return None
    nbrs = _fast_points(obj.neighbours)
    if nbrs is None:
        return None
    return _pack({"v": SCHEMA_VERSION, "type": "state", "t": t, "k": obj.k, "seq": seq, "team": obj.team,
                  "agent": obj.agent, "x": x, "y": y, "theta": th, "nbrs": nbrs})


def _fast_enc_pose(obj: AgentPose, seq: int) -> bytes | None:
    mode, lhat, cmd = obj.mode, obj.lhat, obj.cmd
    if not _fast_ids(obj, seq) or type(mode) is not Mode:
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
    return _pack({"v": SCHEMA_VERSION, "type": "pose", "t": t, "k": obj.k, "seq": seq, "team": obj.team,
                  "agent": obj.agent, "p": p, "theta": th, "mode": int(mode), "gamma": gamma, "sense": sense, "u": u,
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
    mode, patch_k, ref, sp, sv, patch = obj.mode, obj.patch_k, obj.reference, obj.sup_p, obj.sup_v, obj.patch
    if not _fast_ids(obj, seq):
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
    return _pack({"v": SCHEMA_VERSION, "type": "guidance", "t": t, "k": obj.k, "seq": seq, "team": obj.team,
                  "agent": obj.agent, "mode": int(mode), "t_sw": t_sw, "ref": ref, "patch_k": patch_k, "sp": sp, "sv": sv,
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


def _encode_each(msgs: Sequence[Any], seqs: Sequence[int], encode: Callable[[Any, int], bytes]) -> Iterator[bytes]:
    """:func:`supcov.wire.encode_each`, with ``encode`` for every message the shared pieces do not take."""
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
