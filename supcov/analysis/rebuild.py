"""Coverage rebuilt from recorded poses alone, the way the supervisors integrate it.

Independent of what the supervisors published (no patches, fields or increments are
read): each agent's sensing between consecutive valid samples with the field core's
:func:`supcov.field.segment_increment`, a NaN gap bridged from the last sample
before it, but none across ticks its team's status lists it as lost; each team merges the other teams' increments of earlier ticks first,
sorted by (time, team), then its own agents in order — as ``SupervisorCore`` does.
"""

from __future__ import annotations

import numpy as np

from supcov.analysis.log import RunArrays
from supcov.field import error_density, segment_increment
from supcov.grid import Window
from supcov.messages import TIME_SLACK
from supcov.scenario import Scenario, make_grid


class Rebuild:
    """Every team's A, rebuilt tick by tick from the poses in ``arr`` as the supervisors integrate.

    ``team_a[ti]`` is team ti's field after its step at the current tick; ``total`` is the
    sum of all teams' own sensing (what :func:`supcov.analysis.figures.accumulate` gives).
    Call :meth:`step` to integrate the next tick; :attr:`i` is the tick index done (−1: none).
    """

    def __init__(self, sc: Scenario, arr: RunArrays, lost: np.ndarray | None = None):
        self.sc, self.arr = sc, arr
        self.grid = make_grid(sc)
        self.teams = [t.name for t in sc.teams]
        self.team_a = [np.zeros(self.grid.shape) for _ in self.teams]
        self.total = np.zeros(self.grid.shape)
        self.members = [np.flatnonzero(arr.team_of == ti) for ti in range(len(self.teams))]  # agent order
        self.ok = np.isfinite(arr.p).all(axis=2) & np.isfinite(arr.sense)
        # (K, N) agent listed lost in its team's status: not integrated, and no segment across the loss
        # (a re-admitted agent's sensing restarts from its first pose back, as SupervisorCore.readmit).
        self.lost = np.zeros(self.ok.shape, dtype=bool) if lost is None else lost
        self.ok &= ~self.lost
        self.last: list[tuple[float, np.ndarray, float] | None] = [None] * arr.p.shape[1]
        # Per receiving team: other teams' increments (t, team name, windows) not merged yet.
        self.pending: list[list[tuple[float, str, list]]] = [[] for _ in self.teams]
        self.i = -1

    @property
    def k(self) -> int:
        """Tick number of the state held (−1 before the first)."""
        return int(self.arr.k[self.i]) if self.i >= 0 else -1

    def _own(self, ti: int, t: float) -> list[tuple[Window, np.ndarray]]:
        """Segments of team ti's agents ending at tick index i (SupervisorCore._integrate)."""
        sc, arr, i = self.sc, self.arr, self.i
        out = []
        for n in self.members[ti]:
            if self.lost[i, n]:
                self.last[n] = None
            if not self.ok[i, n]:
                continue
            p, s = arr.p[i, n], float(arr.sense[i, n])
            prev = self.last[n]
            if prev is not None and t > prev[0]:
                win, inc = segment_increment(self.grid, prev[1], p, prev[2], s, t - prev[0], sc.sensor.M, sc.sensor.R)
                if inc is not None:
                    out.append((win, inc))
            if prev is None or t > prev[0]:
                self.last[n] = (t, p, s)
        return out

    def step(self) -> None:
        self.i += 1
        t = float(self.arr.t[self.i])
        own = [self._own(ti, t) for ti in range(len(self.teams))]
        for ti, name in enumerate(self.teams):
            a = self.team_a[ti]
            # Peers first, as SupervisorCore._merge_peers: increments of earlier ticks, by (time, team).
            ready = [m for m in self.pending[ti] if m[0] < t - TIME_SLACK]
            if ready:
                self.pending[ti] = [m for m in self.pending[ti] if not m[0] < t - TIME_SLACK]
                for _, _, windows in sorted(ready, key=lambda m: (m[0], m[1])):
                    for win, inc in windows:
                        a[win.index] += inc
            for win, inc in own[ti]:
                a[win.index] += inc
                self.total[win.index] += inc
            for tj in range(len(self.teams)):
                if tj != ti and own[ti]:
                    self.pending[tj].append((t, name, own[ti]))


def coverage_stats(sc: Scenario, a: np.ndarray, phi: np.ndarray, cell_area: float) -> tuple[float, float]:
    """(covered fraction, e in m²) of a field A on the whole grid, as CoverageField.recompute."""
    cp = sc.coverage
    e = float((error_density(a, cp) * phi).sum()) * cell_area
    total = float(phi.sum()) * cell_area
    frac = float(phi[a >= cp.a_star].sum()) * cell_area / total if total > 0 else 1.0
    return frac, e


class SensingTotal:
    """Σ of every agent's sensing A (s), fed one pose at a time: :attr:`Rebuild.total` for a live stream.

    Each pose adds the segment from the agent's previous sample (a gap bridged from the
    last sample before it), integrated with :func:`supcov.field.segment_increment` as
    :class:`Rebuild` does; feed each tick's poses in agent order to sum in the same order.
    """

    def __init__(self, sc: Scenario):
        self.sc = sc
        self.grid = make_grid(sc)
        self.total = np.zeros(self.grid.shape)
        self.last: dict[object, tuple[float, np.ndarray, float]] = {}

    def add(self, agent: object, t: float, p: np.ndarray, s: float) -> None:
        """Agent ``agent``'s sample at time ``t`` (s): control point ``p`` (m), sensing intensity ``s`` (-)."""
        if not (np.isfinite(p).all() and np.isfinite(s)):
            return
        prev = self.last.get(agent)
        if prev is not None and t > prev[0]:
            win, inc = segment_increment(self.grid, prev[1], p, prev[2], s, t - prev[0], self.sc.sensor.M,
                                         self.sc.sensor.R)
            if inc is not None:
                self.total[win.index] += inc
        if prev is None or t > prev[0]:
            self.last[agent] = (t, np.array(p, dtype=float), float(s))
