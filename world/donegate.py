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
classes of the cell it lies in (fewer on a huge grid, :data:`MAX_BINS`), weighted by the segment's duration (s).  Judging convolves
each class with its stamp, the sensor profile at the *nearest* point of that class's box of
side h/Q to each cell centre — an upper bound of the profile anywhere in the box — so ``B``
bounds the true full-intensity sensing from above.  A tick costs one scatter-add of N
numbers; a judgement one FFT per class over the grid (a few ms), and a refused team is
judged again only :data:`REJUDGE` s of simulated time later.

A world's checkpoint carries the gate (:meth:`DoneGate.state`, and every :data:`SNAPSHOT_EVERY` ticks a copy of
the histogram, :meth:`DoneGate.snapshot`), so a restarted world judges as the one that never stopped.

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
Q = 4            # sub-cell classes per axis: the stamp's box is h/Q wide (0.0625 m at h = 0.25 m) ...
MAX_BINS = 1 << 22   # ... fewer (2, then 1) where Q² × lattice cells would exceed this (32 MiB of float64)
REJUDGE = 1.0    # s of simulated time before a refused team's done is judged again
SUB_STEP = 8.0   # segment_increment's sub-step: no longer than R/8
STATE_VERSION = 1    # of :meth:`DoneGate.state`'s layout: a checkpoint of another version restores a blind gate
SNAPSHOT_EVERY = 200  # ticks between copies of the histogram a checkpoint carries; between them, the ticks' points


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
        # Lattice: the grid plus a margin a sensor still reaches it from.  A sample beyond it is moved to its
        # nearest point (the projection onto a box never moves a point away from one inside it, so the bound
        # holds); a margin capped at the grid's size keeps a huge R from making the lattice huge.
        self.reach = int(math.ceil(self.r / grid.h)) + 1   # cells
        self.pad = min(self.reach, max(grid.ny, grid.nx))
        self.ly, self.lx = grid.ny + 2 * self.pad, grid.nx + 2 * self.pad
        # The stamp's half-width: no further than from one end of the lattice to the other.  Transforms of the
        # lattice plus that width make the convolution linear (nothing wraps onto the grid).
        self.wy, self.wx = min(self.reach, self.ly - 1), min(self.reach, self.lx - 1)
        self.fy, self.fx = self.ly + self.wy, self.lx + self.wx
        self.q = next(q for q in (Q, 2, 1) if q == 1 or q * q * self.fy * self.fx <= MAX_BINS)
        self.hist = np.zeros(self.q * self.q * self.ly * self.lx)   # (class, row, col) flattened: seconds sensed
        self.prev: np.ndarray | None = None   # control points of the last tick observed, (N, 2) m
        self.k = -1                           # that tick
        self.blind = False                    # ticks were missed (a world restarted without its gate): no bound
        self._stamps = self._make_stamps()
        self._origin = np.array([grid.x0 - self.pad * grid.h, grid.y0 - self.pad * grid.h])   # lattice (0, 0), m
        self._inv_h = 1.0 / grid.h
        self._top = np.array([self.lx, self.ly]) * (1 - 1e-12)   # the lattice's far edge, just inside
        self._cache: tuple[int, float, float] | None = None   # (tick, covered fraction, e) of B
        self._refused_at: dict[str, int] = {}                 # team → tick of its last refusal
        self._why = ""
        # What a checkpoint carries of the histogram (see state()): a compact copy taken every SNAPSHOT_EVERY
        # ticks, and the ticks observed since, whose replay onto the copy rebuilds the histogram bit for bit.
        self._snap: dict | None = None
        self._gen = 0   # how many copies taken (with a restored gate's before it): names the newest one
        self._tail: list[tuple[int, np.ndarray]] = []

    # --- the bound ---------------------------------------------------------------
    def _make_stamps(self) -> np.ndarray:
        """rfft2 of each class's stamp, the profile's max over the class's box, offset (di, dj) at
        (di mod fy, dj mod fx)."""
        q, h, r2 = self.q, self.grid.h, self.r * self.r
        oy, ox = np.arange(-self.wy, self.wy + 1), np.arange(-self.wx, self.wx + 1)
        cy_off, cx_off = oy + 0.5, ox + 0.5    # cell centres relative to the sample's cell corner, in cells
        rows, cols = np.ix_(oy % self.fy, ox % self.fx)
        out = []
        for cy in range(q):
            dy = np.maximum(0.0, np.maximum(cy / q - cy_off, cy_off - (cy + 1) / q)) * h
            for cx in range(q):
                dx = np.maximum(0.0, np.maximum(cx / q - cx_off, cx_off - (cx + 1) / q)) * h
                g = np.maximum(0.0, r2 - (dy * dy)[:, None] - (dx * dx)[None, :])
                stamp = np.zeros((self.fy, self.fx))
                stamp[rows, cols] = (self.m / self.r ** 4) * g * g
                out.append(np.fft.rfft2(stamp))
        return np.stack(out)

    def observe(self, k: int, cps: np.ndarray) -> None:
        """The world's control points (N, 2) m of tick ``k``: every robot's segment since the last tick seen."""
        if self._snap is None or len(self._tail) >= SNAPSHOT_EVERY:
            self._snap, self._tail, self._gen = self._snapshot(), [], self._gen + 1
        self._step(k, np.array(cps, dtype=float).reshape(-1, 2))

    def _step(self, k: int, cps: np.ndarray) -> None:
        if (self.prev is None and k != 0) or (self.prev is not None and k != self.k + 1):
            self.blind = True   # a gap (a world restarted without the gate's state): what happened in it is unknown
        if self.prev is not None and k > self.k and not self.blind:
            self._add(self.prev, cps, (k - self.k) * self.dt)
        self.prev, self.k = cps, k
        self._tail.append((k, cps.tobytes()))   # bytes: cheap to pickle into every checkpoint

    def _add(self, p0: np.ndarray, p1: np.ndarray, seconds: float) -> None:
        # segment_increment cuts a segment into n sub-steps of at most R/8 and samples each at its midpoint;
        # one tick's motion is far shorter than R/8, so n is 1 but after a jump.
        d, q = p1 - p0, self.q
        n = max(1, math.ceil(math.sqrt(float(np.max(np.einsum("ij,ij->i", d, d)))) / (self.r / SUB_STEP)))
        for i in range(n):
            uv = (p0 + ((i + 0.5) / n) * d - self._origin) * self._inv_h   # lattice coordinates, cells
            np.clip(uv, 0.0, self._top, out=uv)   # onto the lattice (see __init__); NaN stays NaN
            ok = np.isfinite(uv).all(axis=1)
            if not ok.all():
                uv = uv[ok]
            cell = np.floor(uv)
            cls = ((uv - cell) * q).astype(np.int64)
            np.minimum(cls, q - 1, out=cls)
            cell = cell.astype(np.int64)
            idx = ((cls[:, 1] * q + cls[:, 0]) * self.ly + cell[:, 1]) * self.lx + cell[:, 0]
            np.add.at(self.hist, idx, seconds / n)

    # --- checkpoint ----------------------------------------------------------------
    def _snapshot(self) -> dict:
        """The histogram and the tick it is at, as few bytes as it takes: its non-zero bins (int32 index +
        float64 seconds, 12 bytes each) while that is smaller than the dense array (8 bytes a bin)."""
        nz = np.flatnonzero(self.hist)
        hist = (("sparse", nz.astype(np.int32).tobytes(), self.hist[nz].tobytes())
                if 12 * nz.size < self.hist.nbytes else ("dense", self.hist.tobytes()))
        return {"hist": hist, "k": self.k, "prev": None if self.prev is None else self.prev.copy(),
                "blind": self.blind}

    def snapshot(self) -> tuple[int, dict | None]:
        """(number, copy) of the histogram's newest copy (plain data).  It changes only every
        :data:`SNAPSHOT_EVERY` ticks, so a world stores each copy once, beside its checkpoints, and each
        checkpoint names the copy it goes with; at most the dense size, q² × lattice cells × 8 bytes."""
        return self._gen, self._snap

    def state(self) -> dict:
        """What a restarted world needs besides :meth:`snapshot`'s copy ``snap_gen`` to judge as this gate
        would (for :meth:`restore`; plain data): at most :data:`SNAPSHOT_EVERY` ticks of control points
        (N × 16 bytes each) and the teams' pending refusals — a bound fixed by the scenario, not by the run."""
        return {"version": STATE_VERSION, "q": self.q, "shape": (self.ly, self.lx), "slack": self.slack,
                "snap_gen": self._gen, "tail": list(self._tail), "refused_at": dict(self._refused_at),
                "why": self._why}

    def restore(self, st, snap) -> str | None:
        """Take :meth:`state`'s ``st`` and :meth:`snapshot`'s copy ``snap`` (number ``st["snap_gen"]``; None
        if the gate had taken none, or it is lost); None once done, else why not: then the gate is blind and
        allows every done, as one that missed ticks.  Both come from the world's own state directory."""
        if not isinstance(st, dict) or st.get("version") != STATE_VERSION:
            why = "the checkpoint has no done gate" if not isinstance(st, dict) else \
                f"the checkpoint's done gate is of version {st.get('version')!r}, this one {STATE_VERSION}"
        elif st.get("q") != self.q or tuple(st.get("shape", ())) != (self.ly, self.lx) or st.get("slack") != self.slack:
            why = "the checkpoint's done gate is of another lattice"
        elif snap is None and st.get("snap_gen"):
            why = f"the done gate's histogram copy {st.get('snap_gen')} is lost"
        else:
            why = None
        if why is not None:
            self.blind = True
            return why
        self.hist = np.zeros_like(self.hist)
        if snap is not None:
            kind, *data = snap["hist"]
            if kind == "sparse":
                self.hist[np.frombuffer(data[0], dtype=np.int32)] = np.frombuffer(data[1], dtype=np.float64)
            else:
                self.hist[:] = np.frombuffer(data[0], dtype=np.float64)
            self.k, self.blind = snap["k"], snap["blind"]
            self.prev = None if snap["prev"] is None else np.array(snap["prev"], dtype=float)
        self._snap, self._tail, self._cache, self._gen = snap, [], None, st["snap_gen"]
        for k, cps in st["tail"]:   # the same additions in the same order: the same float64 sums
            self._step(k, np.frombuffer(cps, dtype=np.float64).reshape(-1, 2).copy())
        self._refused_at, self._why = dict(st["refused_at"]), st["why"]
        return None

    def bound(self) -> np.ndarray:
        """B on the grid (ny, nx): the most sensing any team's field can hold at the tick last observed."""
        hist = self.hist.reshape(self.q * self.q, self.ly, self.lx)
        acc = np.zeros(self._stamps.shape[1:], dtype=complex)
        for c in range(self.q * self.q):   # one class at a time: a transform of the lattice in memory, not q²
            acc += np.fft.rfft2(hist[c], s=(self.fy, self.fx)) * self._stamps[c]
        full = np.fft.irfft2(acc, s=(self.fy, self.fx))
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
