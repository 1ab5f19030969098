"""The message kinds: each kind's class, key ids and field list, from which both the declarative encoder and
decoder work and :func:`schema` tables what docs/messages.md must say.  A kind's name is also the name of
its :class:`supcov.keys.Keys` method."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, Mapping

from supcov.messages import (ROLES, AgentPose, AgentState, Claims, Clock, CoverageIncrement, Guidance, NodeStats,
                             Patch, Status, SupervisorPose)
from supcov.wire.context import K_MAX, SEQ_MAX
from supcov.wire.fields import (_agent, _agent_list, _attached_cmd, _attached_patch, _bool, _cell, _choice, _counts,
                                _Decoding, _Field, _finish_guidance, _finish_pose, _float, _float_or_nil, _int,
                                _mode, _mode_counts, _name, _patch_values, _points, _ref, _sup_pose, _team, _vec2,
                                _windows)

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


def _nbrs_max(st: _Decoding) -> int:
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
        _T, _K, _team(), _points("targets", "m", _Decoding.team_size),
        _points("covering", "m", _Decoding.team_size))),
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
