"""Coverage field: sensing, accumulated information, error and coverage law (method §2–4, §10).

Pure numpy.  ``A`` is the accumulated sensing ∫ Σ_i S_i dτ on the grid (s · sensing
level), shape ``(ny, nx)`` (see :mod:`supcov.grid`).  Everything per step touches
only the window of cells within R of the moving agent; nothing here costs
O(whole grid) except the explicit full scans (:meth:`CoverageField.recompute`,
:func:`uncovered_mask`), which planners may call rarely.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from supcov.grid import Grid, Window


@dataclass(frozen=True)
class CoverageParams:
    """Q = C** (1 − exp(−k* A)); a point is covered when Q ≥ C* (method §2)."""

    c_star: float = 1.0   # C*, desired coverage level (-)
    c_max: float = 1.05   # C**, asymptote of Q, > C* (-)
    k_star: float = 1.0   # k*, 1/(s · sensing level)

    @property
    def a_star(self) -> float:
        """A* = −ln(1 − C*/C**)/k*: the A at which a point counts as covered."""
        return -math.log(1.0 - self.c_star / self.c_max) / self.k_star

    @property
    def w_uncovered(self) -> float:
        """W at Q = 0: h′(C*) k* C** = 3 C*² k* C**."""
        return 3.0 * self.c_star ** 2 * self.k_star * self.c_max


def sensing_mass(m: float, r: float) -> float:
    """∫ S̃ over the plane = π M R² / 3 (sensing level · m² per s)."""
    return math.pi * m * r * r / 3.0


def sensor_profile(d2: np.ndarray, m: float, r: float) -> np.ndarray:
    """S̃(d²) = (M/R⁴) max(0, R² − d²)² for squared distances ``d2`` (m²)."""
    g = np.maximum(0.0, r * r - d2)
    return (m / r ** 4) * g * g


def q_of_a(a: np.ndarray, cp: CoverageParams) -> np.ndarray:
    """Coverage level Q from accumulated sensing A."""
    return cp.c_max * -np.expm1(-cp.k_star * a)


def _deficit(a: np.ndarray, cp: CoverageParams) -> tuple[np.ndarray, np.ndarray]:
    """(max(0, C* − Q), E) with E = exp(−k* A), so that C** − Q = C** E; fresh arrays."""
    e = np.multiply(a, -cp.k_star)  # −k* A, then E in place: one allocation fewer on the hot path
    np.exp(e, out=e)
    d = np.multiply(e, cp.c_max)
    d -= cp.c_max - cp.c_star
    np.maximum(d, 0.0, out=d)
    return d, e


def error_density(a: np.ndarray, cp: CoverageParams) -> np.ndarray:
    """h(C* − Q) = max(0, C* − Q)³, the integrand of e before φ (a fresh array)."""
    d = np.multiply(a, -cp.k_star)  # the same operations as _deficit, in one buffer: no E kept
    np.exp(d, out=d)
    d *= cp.c_max
    d -= cp.c_max - cp.c_star
    np.maximum(d, 0.0, out=d)
    out = np.multiply(d, d)
    out *= d
    return out


def w_of_a(a: np.ndarray, cp: CoverageParams) -> np.ndarray:
    """W = h′(C* − Q) · k* (C** − Q) = 3 max(0, C* − Q)² k* (C** − Q)  (method §3)."""
    d, e = _deficit(a, cp)
    return (3.0 * cp.k_star * cp.c_max) * d * d * e


def _clipped_paraboloid(grid: Grid, win: Window, x: float, y: float,
                        r2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """max(0, R² − ‖p̃ − (x, y)‖²) on the window's cell centres (a fresh array), and the offsets dx, dy."""
    dx = grid.xc[win.j0:win.j1] - x
    dy = grid.yc[win.i0:win.i1] - y
    g = (r2 - dy * dy)[:, None] - dx * dx
    np.maximum(g, 0.0, out=g)
    return g, dx, dy


def segment_increment(grid: Grid, p0: np.ndarray, p1: np.ndarray, s0: float, s1: float,
                      dt: float, m: float, r: float) -> tuple[Window, np.ndarray | None]:
    """Sensing added while an agent moves from ``p0`` to ``p1`` (m) in ``dt`` s.

    The sensing intensity (γ for the supervised law) goes linearly from ``s0`` to
    ``s1``.  The segment is cut into sub-steps no longer than R/8 and each is
    integrated with the midpoint rule, so the result does not depend on how often
    poses arrive (method §10).  Returns the touched window and the increment of A on
    it (None when nothing was sensed); the increment is read-only.
    """
    if dt <= 0.0 or (s0 <= 0.0 and s1 <= 0.0):
        return Window(0, 0, 0, 0), None
    return _segment_increment(grid, float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1]),
                              float(s0), float(s1), float(dt), float(m), float(r))


# An agent and its supervisor integrate the very same segment; when both live in one
# process (the in-process engine) the second call is a cache hit with an identical result.
@functools.lru_cache(maxsize=512)
def _segment_increment(grid: Grid, x0: float, y0: float, x1: float, y1: float, s0: float, s1: float,
                       dt: float, m: float, r: float) -> tuple[Window, np.ndarray | None]:
    win = grid.window(min(x0, x1) - r, min(y0, y1) - r, max(x0, x1) + r, max(y0, y1) + r)
    if win.empty:
        return win, None
    n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / (r / 8.0)))
    r2 = r * r
    scale = (m / r ** 4) * dt / n
    inc = None
    for k in range(n):
        f = (k + 0.5) / n
        s = s0 + f * (s1 - s0)
        if s <= 0.0:
            continue
        g, _, _ = _clipped_paraboloid(grid, win, x0 + f * (x1 - x0), y0 + f * (y1 - y0), r2)
        g *= g
        g *= s * scale
        if inc is None:
            inc = g
        else:
            inc += g
    if inc is not None:
        inc.setflags(write=False)
    return win, inc


def coverage_gradient(grid: Grid, a: np.ndarray, phi: np.ndarray | float, p: np.ndarray,
                      m: float, r: float, cp: CoverageParams) -> tuple[np.ndarray, float]:
    """∇_p ℓ_i and ℓ_i at control point ``p`` (method §4).

    ℓ_i = ∫ W S̃_i φ dp̃ is what agent i would remove from e per second at full power;
    its gradient is ∫ W (4M/R⁴) max(0, R² − d²)(p̃ − p) φ dp̃, so ū_i = k_c ∇_p ℓ_i.
    ``phi`` is the (ny, nx) importance field, or one float when φ is that value on the whole
    grid (see :func:`uniform_value`; a φ of 1 then costs nothing, and the result is the same to the bit).
    Returns ``(grad, ell)`` with grad in (error units)/(m·s) and ell in (error units)/s.
    """
    gx, gy, ell = coverage_gradient_xy(grid, a, phi, float(p[0]), float(p[1]), m, r, cp)
    return np.array([gx, gy]), ell


def coverage_gradient_xy(grid: Grid, a: np.ndarray, phi: np.ndarray | float, x: float, y: float,
                         m: float, r: float, cp: CoverageParams) -> tuple[float, float, float]:
    """:func:`coverage_gradient` at p = (x, y) (m) as three floats ``(∂ℓ/∂x, ∂ℓ/∂y, ℓ)`` (no (2,) array)."""
    win = grid.disk_window(x, y, r)
    if win.empty:
        return 0.0, 0.0, 0.0
    g, dx, dy = _clipped_paraboloid(grid, win, x, y, r * r)
    idx = win.index
    d, e = _deficit(a[idx], cp)  # W = 3 k* C** · d² E
    d *= d
    d *= e
    if isinstance(phi, np.ndarray):
        d *= phi[idx]
    elif phi != 1.0:
        d *= phi
    d *= g  # (W φ g) / (3 k* C**)
    w_scale = 3.0 * cp.k_star * cp.c_max * grid.cell_area * m / r ** 4
    ell = float(np.vdot(d, g)) * w_scale
    gx = float(np.add.reduce(d @ dx))
    gy = float(np.add.reduce(dy @ d))
    return gx * (4.0 * w_scale), gy * (4.0 * w_scale), ell


def uniform_value(phi: np.ndarray) -> float | None:
    """φ's one value if it is the same in every cell (a box domain without bumps), else None."""
    first = float(phi.flat[0]) if phi.size else 1.0
    return first if bool((phi == first).all()) else None


def normalised_potential(ell: float, m: float, r: float, cp: CoverageParams) -> float:
    """ℓ̂ = ℓ / (ℓ over fully uncovered ground with φ = 1) ∈ [0, 1] for φ ≤ 1."""
    return ell / (sensing_mass(m, r) * cp.w_uncovered)


def lower_bound_time(grid: Grid, phi: np.ndarray, cp: CoverageParams, masses: list[float]) -> float:
    """T_LB = A* · area(φ > 0) / Σ_i π M_i R_i² / 3 (s): sensing-limited lower bound (method §11)."""
    area = float(np.count_nonzero(phi > 0)) * grid.cell_area
    return cp.a_star * area / float(sum(masses))


class CoverageField:
    """A on the grid, optionally with incrementally maintained e and covered fraction.

    With ``track=True`` the error e = Σ h(C* − Q) φ h² and the φ-weighted covered
    area are kept up to date on every touched window; e is updated by subtracting
    a non-negative decrease, so it is non-increasing to the last bit.
    """

    def __init__(self, grid: Grid, phi: np.ndarray, cp: CoverageParams, track: bool = True):
        if phi.shape != grid.shape:
            raise ValueError(f"phi has shape {phi.shape}, grid is {grid.shape}")
        self.grid, self.phi, self.cp, self.track = grid, phi, cp, track
        self.a = np.zeros(grid.shape)
        self.a_star = cp.a_star
        self.phi_total = float(phi.sum()) * grid.cell_area  # ∫ φ, m²
        if track:
            self._phi_area = phi * grid.cell_area
            self._phi_area_value = uniform_value(self._phi_area)  # φ h² if the same everywhere, else None
            self.load(self.a)

    @property
    def covered_fraction(self) -> float:
        """φ-weighted share of D with Q ≥ C*."""
        return self.covered_weight / self.phi_total if self.phi_total > 0 else 1.0

    @property
    def uncovered_cells(self) -> int:
        """Number of cells with φ > 0 still below A*."""
        return self._uncovered_count

    def add(self, win: Window, inc: np.ndarray) -> None:
        """A[win] += inc, keeping the statistics in step."""
        if win.empty:
            return
        view = self.a[win.index]
        view += inc  # in place: no write-back of the window
        if self.track:
            self._refresh(win)

    def set(self, win: Window, values: np.ndarray) -> None:
        """A[win] = values (an agent adopting its supervisor's patch); untracked fields only."""
        if self.track:
            raise RuntimeError("set() would break the monotone statistics; use load()")
        if not win.empty:
            self.a[win.index] = values

    def load(self, a: np.ndarray) -> None:
        """Replace the whole of A (restoring a snapshot) and rebuild the statistics. O(grid)."""
        if a.shape != self.grid.shape:
            raise ValueError(f"field has shape {a.shape}, grid is {self.grid.shape}")
        self.a = np.array(a, dtype=np.float64)
        if self.track:
            self._term = error_density(self.a, self.cp) * self._phi_area
            self.e = float(self._term.sum())
            # Cells outside the domain count as covered from the start, so they never count.
            self._covered = (self.a >= self.a_star) | (self.phi <= 0)
            counted = self._covered & (self.phi > 0)
            self.covered_weight = float(self._phi_area[counted].sum())
            self._uncovered_count = int(np.count_nonzero(~self._covered))

    def _refresh(self, win: Window) -> None:
        idx = win.index
        a = self.a[idx]
        new_term = error_density(a, self.cp)
        # h(C* − Q) φ h²; on a uniform φ the product with one float is the same, to the bit, as with the array
        new_term *= self._phi_area[idx] if self._phi_area_value is None else self._phi_area_value
        old_term = self._term[idx]
        # A only grows, so the window's error only falls; the clamp keeps e non-increasing to the bit.
        decrease = float(np.add.reduce(old_term, None)) - float(np.add.reduce(new_term, None))
        if decrease > 0.0:
            self.e = max(0.0, self.e - decrease)
        old_term[...] = new_term
        covered = self._covered[idx]
        fresh = np.greater(a >= self.a_star, covered)  # reached A* now and not before: covered & ~was
        if fresh.any():
            self.covered_weight += float(self._phi_area[idx][fresh].sum())
            self._uncovered_count -= int(np.count_nonzero(fresh))
            covered |= fresh

    def recompute(self) -> tuple[float, float]:
        """Full-grid e and covered fraction from A (a check, O(grid))."""
        e = float((error_density(self.a, self.cp) * self.phi).sum()) * self.grid.cell_area
        cov = float(self.phi[self.a >= self.a_star].sum()) * self.grid.cell_area
        return e, (cov / self.phi_total if self.phi_total > 0 else 1.0)


def uncovered_within(a: np.ndarray, phi: np.ndarray, grid: Grid, p: np.ndarray, radius: float,
                     a_star: float) -> bool:
    """Whether any cell with φ > 0 and A < A* has its centre within ``radius`` (m) of ``p``."""
    x, y = float(p[0]), float(p[1])
    win = grid.disk_window(x, y, radius)
    if win.empty:
        return False
    g, _, _ = _clipped_paraboloid(grid, win, x, y, radius * radius)
    idx = win.index
    return bool(((g > 0.0) & (a[idx] < a_star) & (phi[idx] > 0)).any())


def uncovered_mask(a: np.ndarray, phi: np.ndarray, cp: CoverageParams) -> np.ndarray:
    """Cells with φ > 0 and Q < C*, shape (ny, nx) bool. O(grid)."""
    return (phi > 0) & (a < cp.a_star)
