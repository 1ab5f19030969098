"""An independent rebuild of the coverage field: exact per-cell quadrature of the recorded motion.

Pure numpy; written from docs/method.md (§2, §10, §13), sharing no code with the supervisor's
integration (``supcov.field``) and not copying its merge order.

What it computes.  Between two consecutive samples an agent's control point moves on the straight
line from p0 to p1 and its sensing intensity s goes linearly from s0 to s1 over dt seconds (the
discretisation of method §10).  For a cell centre q the sensing it lays down is then

    ΔA(q) = dt · M/R⁴ · ∫₀¹ s(τ) · max(0, R² − ‖p0 + τ(p1 − p0) − q‖²)² dτ

and inside the disk the integrand is a polynomial of degree 5 in τ, so the integral is evaluated
in closed form on the τ-interval where the cell lies within R (the roots of a quadratic).  This is
the limit of ever finer sub-steps: no quadrature error on this side at all.

How far the supervisor may be from it.  The supervisor cuts each segment into n = ⌈|Δp| / (R/8)⌉
sub-steps and senses at each sub-step's midpoint (method §10).  The midpoint rule's error on
[0, 1] with n equal parts is at most max|F''| / (24 n²), where F(τ) = dt · s(τ) · S̃(p(τ)), and

    |F''| ≤ dt · (2 |Δs| · max‖∇S̃‖ · |Δp| + max(s0, s1) · max‖∇²S̃‖ · |Δp|²),
    max‖∇S̃‖ = 8M / (3√3 R)  (at d = R/√3),   max‖∇²S̃‖ = 8M / R²  (at d = R, along the radius).

(S̃ is C¹ with a bounded second derivative, which is all the error formula needs.)  The bound is
added up per cell over every segment whose disk reaches the cell: :attr:`IndependentRebuild.bound`.
A published A farther than that (plus rounding) from the exact one is an integration error.
"""

from __future__ import annotations

import math

import numpy as np

# ‖∇S̃‖ ≤ G1 · M/R and ‖∇²S̃‖ ≤ H2 · M/R² (see the module docstring).
G1 = 8.0 / (3.0 * math.sqrt(3.0))
H2 = 8.0
ROUNDING = 1e-12   # relative slack for summing thousands of float64 increments in another order


def _span(centres: np.ndarray, lo: float, hi: float) -> tuple[int, int]:
    """Indices [i0, i1) of the sorted ``centres`` lying in [lo, hi]."""
    return int(np.searchsorted(centres, lo, side="left")), int(np.searchsorted(centres, hi, side="right"))


def exact_sensing(xc: np.ndarray, yc: np.ndarray, p0, p1, s0: float, s1: float, dt: float, m: float,
                  r: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact sensing (s · level) on the cell centres ``yc × xc`` (m) of a straight, linearly weighted segment.

    Returns ``(inc, reach)``: ``inc`` of shape (len(yc), len(xc)), and ``reach`` (bool, same shape)
    marking the cells the disk of radius ``r`` (m) touches at some point of the segment.
    """
    ax = float(p0[0]) - xc[None, :]            # p0 − q, m
    ay = float(p0[1]) - yc[:, None]
    dx, dy = float(p1[0]) - float(p0[0]), float(p1[1]) - float(p0[1])
    a2 = dx * dx + dy * dy                     # ‖Δp‖², m²
    b = ax * dx + ay * dy                      # (p0 − q)·Δp
    c = ax * ax + ay * ay                      # ‖p0 − q‖²
    r2 = r * r
    if a2 == 0.0:
        inside = c < r2
        lo = np.zeros_like(c)
        hi = np.where(inside, 1.0, 0.0)
    else:
        disc = b * b - a2 * (c - r2)           # ‖p(τ) − q‖² = R² has real roots iff disc > 0
        root = np.sqrt(np.maximum(disc, 0.0))
        lo = np.clip((-b - root) / a2, 0.0, 1.0)
        hi = np.clip((-b + root) / a2, 0.0, 1.0)
        hi = np.where(disc > 0.0, hi, lo)
    reach = hi > lo
    # g(τ) = R² − ‖p(τ) − q‖² = c0 + c1 τ + c2 τ²; the integrand s(τ) g(τ)², a quintic in τ.
    c0, c1, c2 = r2 - c, -2.0 * b, -a2
    q0, q1, q2, q3, q4 = c0 * c0, 2.0 * c0 * c1, c1 * c1 + 2.0 * c0 * c2, 2.0 * c1 * c2, c2 * c2
    ds = s1 - s0
    coef = (s0 * q0, s0 * q1 + ds * q0, s0 * q2 + ds * q1, s0 * q3 + ds * q2, s0 * q4 + ds * q3, ds * q4)

    def antiderivative(tau: np.ndarray) -> np.ndarray:
        acc = coef[5] / 6.0
        for j in range(4, -1, -1):
            acc = acc * tau + coef[j] / (j + 1)
        return acc * tau

    inc = np.where(reach, antiderivative(hi) - antiderivative(lo), 0.0)
    inc *= dt * m / r ** 4
    return inc, reach


def midpoint_error_bound(p0, p1, s0: float, s1: float, dt: float, m: float, r: float) -> float:
    """Largest error (s) the R/8 sub-stepped midpoint rule of method §10 can make on one cell for this segment."""
    dist = math.hypot(float(p1[0]) - float(p0[0]), float(p1[1]) - float(p0[1]))
    n = max(1, math.ceil(dist / (r / 8.0)))
    f2 = dt * (2.0 * abs(s1 - s0) * G1 * m / r * dist + max(s0, s1) * H2 * m / r ** 2 * dist * dist)
    return f2 / (24.0 * n * n)


class IndependentRebuild:
    """Every team's A from the recorded poses by exact quadrature, tick by tick, with an error bound.

    ``p`` (K, N, 2) control points (m), ``sense`` (K, N), ``t`` (K,) s, ``team_of`` (N,), and
    ``lost`` (K, N) bool: the agent was lost at that tick (its team's status says so).  A supervisor
    integrates the finite samples of agents not lost; a segment joins two consecutive such samples
    of an agent, unless the agent was lost in between (then its sensing restarts from the later
    sample, method §13).  Team ti's view at
    tick k is its own agents' sensing up to k plus the other teams' sensing up to k − 1 (method §8).
    """

    def __init__(self, xc: np.ndarray, yc: np.ndarray, m: float, r: float, t: np.ndarray, p: np.ndarray,
                 sense: np.ndarray, team_of: np.ndarray, lost: np.ndarray, n_teams: int):
        self.xc, self.yc, self.m, self.r = np.asarray(xc, float), np.asarray(yc, float), float(m), float(r)
        self.t, self.p, self.sense, self.team_of, self.lost = t, p, sense, team_of, lost
        self.counted = np.isfinite(p).all(axis=2) & np.isfinite(sense) & ~lost
        shape = (len(self.yc), len(self.xc))
        self.own = [np.zeros(shape) for _ in range(n_teams)]       # team's own sensing up to tick i
        self.before = [np.zeros(shape) for _ in range(n_teams)]    # the same up to tick i − 1
        self.bound = np.zeros(shape)                               # Σ midpoint error bounds, all teams
        self._fresh: list[tuple[int, tuple[slice, slice], np.ndarray]] = []   # tick i's increments
        self._prev: dict[int, int] = {}      # agent → tick index of its last counted sample
        self.segments = 0
        self.i = -1

    def _segment(self, n: int, ia: int, ib: int) -> None:
        r = self.r
        p0, p1 = self.p[ia, n], self.p[ib, n]
        s0, s1 = float(self.sense[ia, n]), float(self.sense[ib, n])
        dt = float(self.t[ib] - self.t[ia])
        if not dt > 0.0 or (s0 <= 0.0 and s1 <= 0.0):
            return
        i0, i1 = _span(self.yc, min(p0[1], p1[1]) - r, max(p0[1], p1[1]) + r)
        j0, j1 = _span(self.xc, min(p0[0], p1[0]) - r, max(p0[0], p1[0]) + r)
        if i1 <= i0 or j1 <= j0:
            return
        inc, reach = exact_sensing(self.xc[j0:j1], self.yc[i0:i1], p0, p1, s0, s1, dt, self.m, r)
        win = (slice(i0, i1), slice(j0, j1))
        self.own[int(self.team_of[n])][win] += inc
        self.bound[win] += np.where(reach, midpoint_error_bound(p0, p1, s0, s1, dt, self.m, r), 0.0)
        self._fresh.append((int(self.team_of[n]), win, inc))
        self.segments += 1

    def step(self) -> None:
        """Integrate the segments ending at the next tick index."""
        for ti, win, inc in self._fresh:     # what was tick i's becomes "up to the previous tick"
            self.before[ti][win] += inc
        self._fresh = []
        self.i += 1
        i = self.i
        for n in np.flatnonzero(self.counted[i]):
            n = int(n)
            ia = self._prev.get(n)
            if ia is not None:
                self._segment(n, ia, i)
            self._prev[n] = i
        for n in np.flatnonzero(self.lost[i]):   # lost at this tick: the next counted sample starts afresh
            self._prev.pop(int(n), None)

    def view(self, ti: int, win: tuple[slice, slice] | None = None) -> np.ndarray:
        """Team ``ti``'s field at the current tick on ``win`` (default: the whole grid), a fresh array."""
        win = win or (slice(None), slice(None))
        out = self.own[ti][win].copy()
        for tj, before in enumerate(self.before):
            if tj != ti:
                out += before[win]
        return out

    def tolerance(self, a: np.ndarray, win: tuple[slice, slice] | None = None) -> np.ndarray:
        """Per-cell accepted |A_published − A_exact| on ``win``: the summed bound plus rounding."""
        win = win or (slice(None), slice(None))
        return self.bound[win] + ROUNDING * np.maximum(1.0, np.abs(a))


def coverage_numbers(a: np.ndarray, phi: np.ndarray, cell_area: float, c_star: float, c_max: float,
                     k_star: float) -> tuple[float, float]:
    """(covered fraction, e in m²) of a field A, from method §2–3 directly.

    Q = C**(1 − e^(−k* A)); e = Σ φ h² max(0, C* − Q)³; covered where Q ≥ C*, i.e. A ≥ A*.
    """
    q = c_max * (1.0 - np.exp(-k_star * a))
    e = float(np.sum(np.maximum(0.0, c_star - q) ** 3 * phi)) * cell_area
    a_star = -math.log(1.0 - c_star / c_max) / k_star
    total = float(np.sum(phi))
    frac = float(np.sum(phi[a >= a_star])) / total if total > 0 else 1.0
    return frac, e
