"""Supervisor motion: fixed, or along a scenario path paced by coverage (method §7, [ours]).

A moving supervisor advances along its path at ``speed`` but never so far that a
still-uncovered cell falls out of easy reach: each cell gets the last arc length
``s_last`` from which it is within ``r_p`` (or, for cells never that close, the
arc length of nearest approach), and the supervisor may not pass the smallest
``s_last`` of any uncovered cell.  Cells sorted by ``s_last`` make this an
amortised O(1) check per tick.
"""

from __future__ import annotations

import numpy as np

from supcov.grid import Grid

# Path sampling step for s_last, as a fraction of the cell size.
_SAMPLE_FRACTION = 0.5


class PathMotion:
    def __init__(self, path: np.ndarray, speed: float, grid: Grid, phi: np.ndarray, reach: float):
        self.path = np.asarray(path, dtype=float).reshape(-1, 2)
        self.speed = float(speed)
        seg = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.cum[-1])
        self.s = 0.0
        self._order = np.zeros(0, dtype=np.int64)
        self._s_last = np.zeros(0)
        self._ptr = 0
        if self.length > 0 and self.speed > 0:
            self._prepare(grid, phi, reach)

    @property
    def moving(self) -> bool:
        return self.length > 0 and self.speed > 0

    def position(self, s: float | None = None) -> np.ndarray:
        s = self.s if s is None else s
        if self.length == 0:
            return self.path[0].copy()
        s = min(max(s, 0.0), self.length)
        k = min(int(np.searchsorted(self.cum, s, side="right")) - 1, len(self.path) - 2)
        f = (s - self.cum[k]) / (self.cum[k + 1] - self.cum[k]) if self.cum[k + 1] > self.cum[k] else 0.0
        return self.path[k] + f * (self.path[k + 1] - self.path[k])

    def _prepare(self, grid: Grid, phi: np.ndarray, reach: float) -> None:
        n = max(2, int(np.ceil(self.length / (_SAMPLE_FRACTION * grid.h))) + 1)
        samples_s = np.linspace(0.0, self.length, n)
        samples = np.array([self.position(s) for s in samples_s])
        flat = np.flatnonzero(phi.ravel() > 0)
        centres = grid.centres().reshape(-1, 2)[flat]
        s_last = np.empty(len(flat))
        chunk = 4096
        for a in range(0, len(flat), chunk):
            c = centres[a:a + chunk]
            d = np.linalg.norm(c[:, None, :] - samples[None, :, :], axis=-1)
            within = d <= reach
            last = np.where(within.any(axis=1), n - 1 - np.argmax(within[:, ::-1], axis=1), np.argmin(d, axis=1))
            s_last[a:a + chunk] = samples_s[last]
        order = np.argsort(s_last, kind="stable")
        self._order = flat[order]
        self._s_last = s_last[order]

    def allowed(self, a_flat: np.ndarray, a_star: float) -> float:
        """Farthest arc length the supervisor may reach now (m)."""
        while self._ptr < len(self._order) and a_flat[self._order[self._ptr]] >= a_star:
            self._ptr += 1
        return self.length if self._ptr >= len(self._order) else float(self._s_last[self._ptr])

    def advance(self, a: np.ndarray, a_star: float, dt: float) -> np.ndarray:
        """Move for one step of ``dt`` s; returns the velocity (m/s) that takes p(t) to p(t + dt)."""
        if not self.moving:
            return np.zeros(2)
        target = min(self.s + self.speed * dt, self.allowed(a.ravel(), a_star), self.length)
        target = max(target, self.s)
        v = (self.position(target) - self.position(self.s)) / dt
        self.s = target
        return v
