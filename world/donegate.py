"""The world's gate on a team's ``done``: the most any team's field can hold, from the world's own states.

A team's supervisor decides when its team is done and the world ends the run once every team
is.  The holder of a supervisor's certificate can say ``done`` whenever it likes; the one truth
no certificate but the world's can forge is where the robots really were.  A team's field is
its own agents' sensing plus what its peers' increments add, and every piece of it is a
segment of an agent's path sensed with intensity s ≤ 1 (``supcov.field.segment_increment``,
linear in s).  So no team's field can exceed ``B``: every robot's sensing at full intensity
along the world's own control-point path, tick by tick.  A ``done`` while ``B``'s covered
fraction is short of the goal by more than :data:`SLACK` (and, with ``e_goal``, ``B``'s error
is above it) is refused.

``B`` is kept as a histogram, not a field: each tick adds each robot's segment midpoint (the
point ``segment_increment`` samples a segment of one sub-step at) to one of Q² sub-cell
classes of the cell it lies in, weighted by the segment's duration (s).  Judging convolves
each class with its stamp, the sensor profile at the *nearest* point of that class's box of
side h/Q to each cell centre — an upper bound of the profile anywhere in the box — so ``B``
bounds the true full-intensity sensing from above.  A tick costs one scatter-add of N
numbers; a judgement one FFT per class over the grid (a few ms), and a refused team is
judged again only :data:`REJUDGE` s of simulated time later.

Pure numpy: the world node and the in-process engine feed it the same states.
"""

from __future__ import annotations

import math

import numpy as np

from supcov.field import error_density
from supcov.grid import Grid
from supcov.scenario import Scenario

SLACK = 0.01     # covered fraction a team's done may claim above B's: a realtime supervisor integrates
                 # chords between the poses that reached it, not the world's tick-by-tick segments
Q = 4            # sub-cell classes per axis: the stamp's box is h/Q wide (0.0625 m at h = 0.25 m)
REJUDGE = 1.0    # s of simulated time before a refused team's done is judged again
SUB_STEP = 8.0   # segment_increment's sub-step: no longer than R/8


class DoneGate:
    """Upper bound ``B`` (s · sensing level) on every team's field, and the judge of a team's ``done``.

    Feed :meth:`observe` the world's control points of every tick in order; ask :meth:`judge`.
    """

    def __init__(self, sc: Scenario, grid: Grid, phi: np.ndarray, slack: float = SLACK):
        """``slack``: covered fraction a done may claim above B's (:data:`SLACK`; 0 in lockstep, where a
        supervisor integrates exactly the world's segments, and only round-off separates its field from B)."""
        self.sc, self.grid, self.phi, self.slack = sc, grid, phi, slack
        self.m, self.r = sc.sensor.M, sc.sensor.R
        self.dt = sc.run.dt
        self.pad = int(math.ceil(self.r / grid.h)) + 1   # cells beyond the grid a sensor still reaches it from
        self.ly, self.lx = grid.ny + 2 * self.pad, grid.nx + 2 * self.pad
        self.hist = np.zeros(Q * Q * self.ly * self.lx)   # (class, row, col) flattened: seconds sensed
        self.prev: np.ndarray | None = None   # control points of the last tick observed, (N, 2) m
        self.k = -1                           # that tick
        self.blind = False                    # ticks were missed (a restarted world): no bound
        self._stamps = self._make_stamps()
        self._origin = np.array([grid.x0 - self.pad * grid.h, grid.y0 - self.pad * grid.h])   # lattice (0, 0), m
        self._inv_h = 1.0 / grid.h
        self._shape_xy = np.array([self.lx, self.ly])
        self._cache: tuple[int, float, float] | None = None   # (tick, covered fraction, e) of B
        self._refused_at: dict[str, int] = {}                 # team → tick of its last refusal
        self._why = ""

    # --- the bound ---------------------------------------------------------------
    def _make_stamps(self) -> np.ndarray:
        """rfft2 of each class's stamp on the padded lattice: the profile's max over the class's box."""
        w, h, r2 = self.pad, self.grid.h, self.r * self.r
        off = np.arange(-w, w + 1) + 0.5          # cell centres relative to the sample's cell corner, in cells
        stamps = np.zeros((Q * Q, self.ly, self.lx))
        for cy in range(Q):
            dy = np.maximum(0.0, np.maximum(cy / Q - off, off - (cy + 1) / Q)) * h
            for cx in range(Q):
                dx = np.maximum(0.0, np.maximum(cx / Q - off, off - (cx + 1) / Q)) * h
                g = np.maximum(0.0, r2 - (dy * dy)[:, None] - (dx * dx)[None, :])
                s = (self.m / self.r ** 4) * g * g
                # Circular layout: offset (di, dj) lands at index (di mod ly, dj mod lx).
                stamps[cy * Q + cx][np.ix_(np.arange(-w, w + 1) % self.ly, np.arange(-w, w + 1) % self.lx)] = s
        return np.fft.rfft2(stamps)

    def observe(self, k: int, cps: np.ndarray) -> None:
        """The world's control points (N, 2) m of tick ``k``: every robot's segment since the last tick seen."""
        cps = np.asarray(cps, dtype=float)
        if (self.prev is None and k != 0) or (self.prev is not None and k != self.k + 1):
            self.blind = True   # a gap (a restart from a checkpoint): what happened in it is unknown
        if self.prev is not None and k > self.k and not self.blind:
            self._add(self.prev, cps, (k - self.k) * self.dt)
        self.prev, self.k = cps.copy(), k

    def _add(self, p0: np.ndarray, p1: np.ndarray, seconds: float) -> None:
        # segment_increment cuts a segment into n sub-steps of at most R/8 and samples each at its midpoint;
        # one tick's motion is far shorter than R/8, so n is 1 but after a jump.
        d = p1 - p0
        n = max(1, math.ceil(math.sqrt(float(np.max(np.einsum("ij,ij->i", d, d)))) / (self.r / SUB_STEP)))
        for i in range(n):
            uv = (p0 + ((i + 0.5) / n) * d - self._origin) * self._inv_h   # lattice coordinates, cells
            cell = np.floor(uv)
            ok = (cell >= 0).all(axis=1) & (cell < self._shape_xy).all(axis=1)   # NaN fails both
            if not ok.all():
                uv, cell = uv[ok], cell[ok]
            cls = ((uv - cell) * Q).astype(np.int64)
            np.minimum(cls, Q - 1, out=cls)
            cell = cell.astype(np.int64)
            idx = ((cls[:, 1] * Q + cls[:, 0]) * self.ly + cell[:, 1]) * self.lx + cell[:, 0]
            np.add.at(self.hist, idx, seconds / n)

    def bound(self) -> np.ndarray:
        """B on the grid (ny, nx): the most sensing any team's field can hold at the tick last observed."""
        h = np.fft.rfft2(self.hist.reshape(Q * Q, self.ly, self.lx))
        full = np.fft.irfft2((h * self._stamps).sum(axis=0), s=(self.ly, self.lx))
        # The stamp's centre sits at offset 0: a sample in lattice cell (i, j) lands on (i, j), i.e. grid
        # cell (i − pad, j − pad).  FFT round-off is ~1e-15 of the largest value: lifted above it.
        b = full[self.pad:self.pad + self.grid.ny, self.pad:self.pad + self.grid.nx]
        return np.maximum(b, 0.0) * (1 + 1e-9) + 1e-12 * float(np.abs(full).max(initial=0.0))

    def stats(self) -> tuple[float, float]:
        """(covered fraction, e in m²) of B, as ``CoverageField`` counts them (cached per tick)."""
        if self._cache is None or self._cache[0] != self.k:
            b, cp, phi = self.bound(), self.sc.coverage, self.phi
            area = self.grid.cell_area
            total = float(phi.sum()) * area
            frac = float(phi[b >= cp.a_star].sum()) * area / total if total > 0 else 1.0
            e = float((error_density(b, cp) * phi).sum()) * area
            self._cache = (self.k, frac, e)
        return self._cache[1], self._cache[2]

    # --- the judge ---------------------------------------------------------------
    def judge(self, team: str) -> str | None:
        """None if team ``team``'s ``done`` at the tick last observed is possible, else why it is not.

        A blind gate (ticks it never saw) cannot refute and allows.  After a refusal the same team
        is refused without a new judgement for :data:`REJUDGE` s of simulated time: B grows slowly,
        and a supervisor repeating ``done`` every tick must not cost an FFT per tick.
        """
        if self.blind or self.prev is None:
            return None
        last = self._refused_at.get(team)
        if last is not None and (self.k - last) * self.dt < REJUDGE:
            return self._why
        frac, e = self.stats()
        goal, e_goal = self.sc.run.goal, self.sc.run.e_goal
        e0 = self.sc.coverage.c_star ** 3 * float(self.phi.sum()) * self.grid.cell_area   # e of an empty field
        if frac >= goal - self.slack or (e_goal > 0 and e <= e_goal + self.slack * e0):
            self._refused_at.pop(team, None)
            return None
        self._refused_at[team] = self.k
        self._why = (f"the robots' own paths, sensed at full power, cover at most {frac:.4f} by t = "
                     f"{self.k * self.dt:.2f} s, short of the goal {goal:g}"
                     + (f" (less {self.slack:g})" if self.slack else ""))
        return self._why
