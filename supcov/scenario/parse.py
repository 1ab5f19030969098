"""TOML text to a validated :class:`~supcov.scenario.model.Scenario`: each table read with its types checked
and no key left over; the first problem is a :class:`ScenarioError` naming the key."""

from __future__ import annotations

import math
import tomllib
from dataclasses import fields
from typing import Any

from supcov.field import CoverageParams
from supcov.scenario.model import (Avoidance, Bump, Domain, Gains, Policy, Proximity, Robot, Run, Scenario,
                                   ScenarioError, Sensor, Start, SupervisorSpec, Team, Transition)
from supcov.scenario.checks import validate


def _parse_scenario(text: str, origin: str) -> Scenario:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{origin}: not valid TOML: {exc}") from None
    if not raw:  # nothing but white space and comments
        raise ScenarioError(f"{origin}: the file is empty (see `supcov scenarios` for complete examples)") from None
    try:
        sc = _build(raw, text)
        validate(sc)
    except ScenarioError as exc:
        raise ScenarioError(f"{origin}: {exc}") from None
    return sc


class _Table:
    """Reads one TOML table, checking types; leftover keys are errors."""

    def __init__(self, data: Any, where: str):
        if not isinstance(data, dict):
            raise ScenarioError(f"[{where}] must be a table")
        self.data, self.where, self.used = data, where, set()

    def _get(self, key: str, default: Any) -> Any:
        self.used.add(key)
        return self.data.get(key, default)

    def err(self, key: str, reason: str) -> ScenarioError:
        return ScenarioError(f"[{self.where}] {key}: {reason}")

    def number(self, key: str, default: float) -> float:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(key, f"must be a number, got {v!r}")
        if not math.isfinite(v):
            raise self.err(key, "must be finite")
        return float(v)

    def integer(self, key: str, default: int) -> int:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(key, f"must be an integer, got {v!r}")
        return v

    def text(self, key: str, default: str) -> str:
        v = self._get(key, default)
        if not isinstance(v, str):
            raise self.err(key, f"must be a string, got {v!r}")
        return v

    def boolean(self, key: str, default: bool) -> bool:
        v = self._get(key, default)
        if not isinstance(v, bool):
            raise self.err(key, f"must be true or false, got {v!r}")
        return v

    def vector(self, key: str, default: Any, size: int) -> tuple[float, ...]:
        v = self._get(key, default)
        return _vec(v, size, lambda r: self.err(key, r))

    def points(self, key: str, default: Any, size: int = 2, minimum: int = 0) -> tuple:
        v = self._get(key, default)
        if not isinstance(v, (list, tuple)):
            raise self.err(key, f"must be a list of [{', '.join('xyθ'[:size])}] points")
        pts = tuple(_vec(p, size, lambda r, i=i: self.err(key, f"point {i}: {r}")) for i, p in enumerate(v))
        if len(pts) < minimum:
            raise self.err(key, f"needs at least {minimum} points, got {len(pts)}")
        return pts

    def table(self, key: str) -> "_Table":
        return _Table(self._get(key, {}), f"{self.where}.{key}" if self.where else key)

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise ScenarioError(f"[{self.where or 'top level'}] unknown key {extra[0]!r}")


def _vec(v: Any, size: int, err) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != size:
        raise err(f"must be a list of {size} numbers, got {v!r}")
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise err(f"must be a list of {size} finite numbers, got {v!r}")
    return tuple(float(x) for x in v)


def _section(top: _Table, key: str, cls: type) -> Any:
    """Read a flat table of numbers/strings into dataclass ``cls`` using its defaults."""
    tab = top.table(key)
    values = {}
    for f in fields(cls):
        default = f.default
        if isinstance(default, bool):
            values[f.name] = tab.boolean(f.name, default)
        elif isinstance(default, int) and not isinstance(default, bool) and f.type in ("int", int):
            values[f.name] = tab.integer(f.name, default)
        elif isinstance(default, (int, float)):
            values[f.name] = tab.number(f.name, default)
        else:
            values[f.name] = tab.text(f.name, default)
    tab.done()
    return cls(**values)


def _build(raw: dict, text: str) -> Scenario:
    top = _Table(raw, "")
    name = top.text("name", "")
    description = top.text("description", "")
    run = _section(top, "run", Run)
    dom = top.table("domain")
    imp = dom.table("importance")
    bumps = []
    for i, b in enumerate(_list(imp, "bumps")):
        bt = _Table(b, f"domain.importance.bumps[{i}]")
        bumps.append(Bump(center=bt.vector("center", None, 2), sigma=bt.number("sigma", 1.0),
                          weight=bt.number("weight", 0.0)))
        bt.done()
    domain = Domain(bounds=dom.vector("bounds", Domain.bounds, 4), cell=dom.number("cell", Domain.cell),
                    polygon=dom.points("polygon", ()), importance_base=imp.number("base", 1.0),
                    holes=tuple(_Table({"hole": h}, f"domain.holes[{i}]").points("hole", h, minimum=3)
                                for i, h in enumerate(_list(dom, "holes"))),
                    bumps=tuple(bumps))
    imp.done()
    dom.done()
    teams = []
    for i, t in enumerate(_list(top, "teams")):
        tt = _Table(t, f"teams[{i}]")
        tname = tt.text("name", f"t{i}")
        tt.where = f"teams.{tname}"
        st = tt.table("start")
        start = Start(poses=st.points("poses", (), size=3), count=st.integer("count", 0),
                      center=st.vector("center", (0.0, 0.0), 2), radius=st.number("radius", 0.0),
                      min_spacing=st.number("min_spacing", Start.min_spacing))
        st.done()
        sv = tt.table("supervisor")
        sup = SupervisorSpec(path=sv.points("path", SupervisorSpec.path, minimum=1),
                             speed=sv.number("speed", 0.0), physical=sv.boolean("physical", False))
        sv.done()
        tt.done()
        teams.append(Team(name=tname, supervisor=sup, start=start))
    sc = Scenario(name=name, description=description, run=run, domain=domain,
                  sensor=_section(top, "sensor", Sensor), coverage=_section(top, "coverage", CoverageParams),
                  robot=_section(top, "robot", Robot), gains=_section(top, "gains", Gains),
                  avoidance=_section(top, "avoidance", Avoidance), proximity=_section(top, "proximity", Proximity),
                  transition=_section(top, "transition", Transition), policy=_section(top, "policy", Policy),
                  teams=tuple(teams), source=text)
    top.done()
    return sc


def _list(tab: _Table, key: str) -> list:
    v = tab._get(key, [])
    if not isinstance(v, list):
        raise tab.err(key, "must be a list")
    return v
