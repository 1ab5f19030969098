"""Discretisation (method §2, §10): cell sums × h² approximate the integrals the method relies on."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supcov.field import segment_increment, sensing_mass, sensor_profile
from supcov.grid import Grid, Window, distance_to_polyline, points_in_polygon


def grid_mass(grid: Grid, p, m: float, r: float) -> float:
    """Σ_cells S̃(‖c − p‖²) h² over the whole grid (no windowing: an independent sum)."""
    c = grid.centres()
    d2 = ((c - np.asarray(p, dtype=float)) ** 2).sum(axis=-1)
    return float(sensor_profile(d2, m, r).sum()) * grid.cell_area


# The midpoint (cell-centre) rule is second order for a C¹ integrand with a C⁰ second
# derivative: its relative error is O((h/R)²) with a small constant (the leading h²
# term ∝ ∫ΔS̃ vanishes because ∇S̃ = 0 on the rim).  (h/R)²/2 is therefore a safe,
# resolution-aware tolerance: 2e-3 at h/R = 1/16, 8e-3 at 1/8.
@pytest.mark.parametrize("m, r, h", [(1.0, 4.0, 0.25), (2.5, 4.0, 0.25), (0.3, 2.0, 0.25),
                                     (1.0, 1.0, 0.125), (4.0, 6.0, 0.5)])
@settings(max_examples=15, deadline=None, database=None)
@given(fx=st.floats(0.0, 1.0), fy=st.floats(0.0, 1.0), ix=st.integers(-3, 3), iy=st.integers(-3, 3))
def test_grid_sum_of_sensor_profile_is_sensing_mass(m, r, h, fx, fy, ix, iy):
    size = 4 * r + 8 * h
    grid = Grid(0.0, 0.0, size, size, h)
    # Anywhere relative to the cells: on a centre (f = 0.5), on a corner (f = 0) or in between.
    p = (size / 2 + (ix + fx) * h, size / 2 + (iy + fy) * h)
    exact = math.pi * m * r * r / 3.0
    assert sensing_mass(m, r) == pytest.approx(exact, rel=1e-15)
    got = grid_mass(grid, p, m, r)
    assert abs(got - exact) / exact <= 0.5 * (h / r) ** 2


def test_grid_sum_converges_with_refinement():
    """The discretisation error does shrink as h/R → 0 (averaged over offsets, not a lucky point)."""
    m, r = 1.0, 2.0
    rng = np.random.default_rng(3)
    offsets = rng.random((12, 2))
    errs = []
    for h in (0.5, 0.25, 0.125):
        size = 4 * r + 8 * h
        grid = Grid(0.0, 0.0, size, size, h)
        e = [abs(grid_mass(grid, (size / 2 + ox * h, size / 2 + oy * h), m, r) / sensing_mass(m, r) - 1)
             for ox, oy in offsets]
        errs.append(max(e))
    assert errs[2] < errs[1] < errs[0]
    assert errs[2] < 0.25 * errs[0]


@settings(max_examples=25, deadline=None, database=None)
@given(x=st.floats(2.0, 18.0), y=st.floats(2.0, 18.0), dx=st.floats(-1.5, 1.5), dy=st.floats(-1.5, 1.5),
       s0=st.floats(0.0, 1.0), s1=st.floats(0.0, 1.0), dt=st.floats(0.01, 2.0))
def test_segment_increment_mass(x, y, dx, dy, s0, s1, dt):
    """Sensing added over a segment away from the boundary: Σ ΔA h² = π M R²/3 · dt · mean(s)."""
    grid = Grid(-10.0, -10.0, 30.0, 30.0, 0.25)
    m, r = 1.3, 3.0
    win, inc = segment_increment(grid, np.array([x, y]), np.array([x + dx, y + dy]), s0, s1, dt, m, r)
    expected = sensing_mass(m, r) * dt * 0.5 * (s0 + s1)
    if s0 <= 0.0 and s1 <= 0.0:
        assert inc is None
        return
    got = 0.0 if inc is None else float(inc.sum()) * grid.cell_area
    # Discretisation (h/R)² plus the midpoint rule in s when one end is exactly 0 (a kink is
    # impossible: s is linear, so the midpoint rule is exact in s).
    assert got == pytest.approx(expected, rel=0.5 * (grid.h / r) ** 2, abs=1e-12)
    # The window holds every cell within R of the segment and nothing is sensed outside it.
    if inc is not None:
        assert inc.shape == win.shape
        assert (inc >= 0).all()
        assert not inc.flags.writeable


def test_segment_window_covers_all_cells_within_r():
    grid = Grid(0.0, 0.0, 20.0, 20.0, 0.25)
    p0, p1, r = np.array([5.1, 6.3]), np.array([7.9, 5.2]), 3.0
    win, inc = segment_increment(grid, p0, p1, 1.0, 1.0, 1.0, 1.0, r)
    full = np.zeros(grid.shape)
    full[win.index] = inc
    c = grid.centres()
    d = distance_to_polyline(c, np.array([p0, p1]))
    # Sub-steps are ≤ R/8 long, so every point of the path is within R/16 of a sample:
    # every cell closer than R − R/16 to the path got sensing ...
    assert (full[d < r - r / 16] > 0).all()
    # ... and nothing beyond R of the path did.
    assert (full[d > r] == 0).all()


# --- Grid geometry --------------------------------------------------------------

def test_grid_shape_and_centres():
    grid = Grid(-2.0, 1.0, 3.0, 4.0, 0.5)
    assert grid.shape == (6, 10)
    c = grid.centres()
    assert c.shape == (6, 10, 2)
    # Cell (i, j) has centre (x0 + (j + ½) h, y0 + (i + ½) h): row = y, column = x.
    assert np.allclose(c[2, 7], (-2.0 + 7.5 * 0.5, 1.0 + 2.5 * 0.5))
    assert grid.cell_area == 0.25


@pytest.mark.parametrize("box", [(0, 0, 10, 10.1), (0, 0, 10.3, 10)])
def test_grid_rejects_partial_cells(box):
    with pytest.raises(ValueError):
        Grid(*box, 0.25)


@pytest.mark.parametrize("args", [(0, 0, 10, 10, 0.0), (0, 0, 0, 10, 0.5), (0, 5, 10, 5, 0.5)])
def test_grid_rejects_degenerate(args):
    with pytest.raises(ValueError):
        Grid(*args)


@settings(max_examples=60, deadline=None, database=None)
@given(xmin=st.floats(-3, 13), ymin=st.floats(-3, 13), w=st.floats(0, 8), hgt=st.floats(0, 8))
def test_window_is_exactly_the_centres_in_the_box(xmin, ymin, w, hgt):
    grid = Grid(0.0, 0.0, 10.0, 10.0, 0.5)
    win = grid.window(xmin, ymin, xmin + w, ymin + hgt)
    inside_x = (grid.xc >= xmin) & (grid.xc <= xmin + w)
    inside_y = (grid.yc >= ymin) & (grid.yc <= ymin + hgt)
    mask = np.zeros(grid.shape, dtype=bool)
    mask[win.index] = True
    expected = inside_y[:, None] & inside_x[None, :]
    assert (mask == expected).all()


@settings(max_examples=40, deadline=None, database=None)
@given(x=st.floats(-2, 12), y=st.floats(-2, 12), r=st.floats(0.1, 5))
def test_disk_window_contains_the_disk(x, y, r):
    grid = Grid(0.0, 0.0, 10.0, 10.0, 0.25)
    win = grid.disk_window(x, y, r)
    c = grid.centres()
    in_disk = ((c - (x, y)) ** 2).sum(-1) <= r * r
    mask = np.zeros(grid.shape, dtype=bool)
    mask[win.index] = True
    assert not (in_disk & ~mask).any()


@settings(max_examples=60, deadline=None, database=None)
@given(x=st.floats(0.0, 9.999), y=st.floats(0.0, 9.999))
def test_cell_of_contains_point(x, y):
    grid = Grid(0.0, 0.0, 10.0, 10.0, 0.25)
    i, j = grid.cell_of(x, y)
    assert abs(grid.xc[j] - x) <= grid.h / 2 + 1e-12
    assert abs(grid.yc[i] - y) <= grid.h / 2 + 1e-12


def test_cell_of_clips_to_grid():
    grid = Grid(0.0, 0.0, 10.0, 10.0, 0.25)
    assert grid.cell_of(-5.0, 50.0) == (grid.ny - 1, 0)


def test_window_intersect_and_empty():
    a, b = Window(0, 5, 2, 8), Window(3, 9, 6, 12)
    assert a.intersect(b) == Window(3, 5, 6, 8)
    assert a.intersect(Window(6, 9, 0, 3)).empty
    assert Window(2, 2, 0, 4).empty and not Window(2, 3, 0, 4).empty


def test_points_in_polygon_square_and_concave():
    sq = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], dtype=float)
    pts = np.array([[1, 1], [3.9, 0.1], [5, 2], [-0.1, 2], [2, 4.5]])
    assert points_in_polygon(pts, sq).tolist() == [True, True, False, False, False]
    # An L shape: the notch is outside.
    ell = np.array([[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4]], dtype=float)
    pts = np.array([[1, 3], [3, 1], [3, 3]])
    assert points_in_polygon(pts, ell).tolist() == [True, True, False]


@settings(max_examples=30, deadline=None, database=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 5))
def test_distance_to_polyline_brute_force(seed, k):
    rng = np.random.default_rng(seed)
    path = rng.uniform(-5, 5, (k, 2))
    pts = rng.uniform(-8, 8, (50, 2))
    got = distance_to_polyline(pts, path)
    # Brute force: densely sampled path (error ≤ half the sampling step).
    if k == 1:
        dense = path
        tol = 1e-12
    else:
        dense = np.concatenate([a + np.linspace(0, 1, 2001)[:, None] * (b - a) for a, b in zip(path[:-1], path[1:])])
        tol = max(np.linalg.norm(b - a) for a, b in zip(path[:-1], path[1:])) / 2000
    brute = np.linalg.norm(pts[:, None] - dense[None], axis=-1).min(axis=1)
    assert (got <= brute + 1e-12).all()
    assert (brute - got <= tol + 1e-12).all()
