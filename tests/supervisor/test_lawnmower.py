"""Boustrophedon baseline: lane profile, lane design, lane layout, assignment and routes."""

from __future__ import annotations

import numpy as np
import pytest

from supcov.field import CoverageParams, segment_increment
from supcov.grid import Grid
from supervisor.lawnmower import assign_lanes, lane_design, pass_profile, plan_lanes, route

CP = CoverageParams()


@pytest.mark.parametrize("m, r, v", [(1.0, 4.0, 1.0), (2.0, 3.0, 0.4)])
def test_pass_profile_is_the_integral_of_the_sensor_along_a_pass(m, r, v):
    """A₁(y) = (1/v) ∫ S̃(x² + y²) dx = (16 M / (15 R⁴ v)) (R² − y²)^{5/2}."""
    x = np.linspace(-r, r, 200001)
    for y in np.linspace(0, r * 1.1, 12):
        s = (m / r ** 4) * np.maximum(0.0, r * r - x * x - y * y) ** 2
        quad = np.trapezoid(s, x) / v
        assert float(pass_profile(np.array(y), m, r, v)) == pytest.approx(quad, rel=1e-6, abs=1e-12)


def test_pass_profile_matches_the_grid_accumulation():
    grid = Grid(0.0, 0.0, 60.0, 20.0, 0.25)
    m, r, v = 1.0, 4.0, 0.8
    p0, p1 = np.array([5.0, 10.0]), np.array([55.0, 10.0])
    win, inc = segment_increment(grid, p0, p1, 1.0, 1.0, 50.0 / v, m, r)
    a = np.zeros(grid.shape)
    a[win.index] = inc
    j = int(np.argmin(np.abs(grid.xc - 30.0)))
    prof = pass_profile(grid.yc - 10.0, m, r, v)
    assert np.allclose(a[:, j], prof, rtol=0.01, atol=0.01 * prof.max())


@pytest.mark.parametrize("m, r, v_max", [(1.0, 4.0, 1.0), (1.0, 4.0, 0.3), (0.5, 2.0, 2.0)])
def test_lane_design_covers_every_point_once(m, r, v_max):
    w, v = lane_design(m, r, CP.a_star, v_max)
    assert 0 < v <= v_max and 0 < w <= 2 * r
    y = np.linspace(0.0, w, 2001)
    n = np.arange(-int(np.ceil(r / w)) - 2, int(np.ceil(r / w)) + 3)
    total = pass_profile(y[:, None] - n[None, :] * w, m, r, v).sum(axis=1)
    assert total.min() >= 1.1 * CP.a_star * (1 - 2e-3)      # one pass of every lane covers (margin 1.1)
    # No other spacing does markedly better at the same guarantee (w·v is the swept-area rate).
    for w2 in np.linspace(0.1 * r, 1.9 * r, 19):
        y2 = np.linspace(0.0, w2, 2001)
        n2 = np.arange(-int(np.ceil(r / w2)) - 2, int(np.ceil(r / w2)) + 3)
        unit = pass_profile(y2[:, None] - n2[None, :] * w2, m, r, 1.0).sum(axis=1).min()
        v2 = min(v_max, unit / (1.1 * CP.a_star))
        assert w2 * v2 <= w * v * 1.02


@pytest.mark.parametrize("along_x", [True, False])
def test_lanes_cover_every_cell_of_the_domain(along_x):
    grid = Grid(0.0, 0.0, 30.0, 20.0, 0.5)
    c = grid.centres()
    phi = np.ones(grid.shape)
    phi[((c - (10.0, 12.0)) ** 2).sum(-1) < 9.0] = 0.0                # a hole
    phi[(c[..., 0] > 22.0) & (c[..., 1] > 15.0)] = 0.0                  # a missing corner
    spacing = 3.3
    lanes = plan_lanes(grid, phi, spacing, along_x)
    ax_across, ax_along = (1, 0) if along_x else (0, 1)
    centres = np.array([l[0, ax_across] for l in lanes])
    assert (np.diff(centres) > 0).all() and (np.diff(centres) <= spacing + 1e-9).all()
    for l in lanes:
        assert l[0, ax_across] == l[1, ax_across]                       # straight, axis-aligned lanes
    half = np.diff(centres).max() / 2 + grid.h / 2
    for pt in c[phi > 0]:
        near = [l for l in lanes if abs(l[0, ax_across] - pt[ax_across]) <= half + 1e-9]
        assert any(min(l[:, ax_along]) - 1e-9 <= pt[ax_along] <= max(l[:, ax_along]) + 1e-9 for l in near)


@pytest.mark.parametrize("interleave", [False, True])
def test_lane_assignment_is_a_partition(interleave):
    lanes = [np.array([[0.0, y], [20.0, y]]) for y in np.arange(1.0, 30.0, 3.0)]
    starts = np.array([[10.0, 28.0], [10.0, 2.0], [10.0, 15.0]])
    groups = assign_lanes(lanes, starts, interleave)
    assert len(groups) == len(starts)
    flat = [tuple(l.ravel()) for g in groups for l in g]
    assert sorted(flat) == sorted(tuple(l.ravel()) for l in lanes)   # every lane exactly once
    if interleave:
        assert sorted(len(g) for g in groups) == sorted(len(lanes[i::3]) for i in range(3))
    else:
        # Contiguous blocks, handed out by position across the lanes: the agent at y = 2 gets the
        # lowest block, the one at y = 28 the highest.
        ys = [[l[0, 1] for l in g] for g in groups]
        assert max(ys[1]) < min(ys[2]) and max(ys[2]) < min(ys[0])


def test_route_visits_lanes_boustrophedon():
    lanes = [np.array([[0.0, y], [20.0, y]]) for y in (2.0, 5.0, 8.0)]
    pts = route(np.array([18.0, 0.0]), lanes)
    assert np.allclose(pts[0], (18.0, 0.0))
    assert len(pts) == 1 + 2 * len(lanes)
    # Each lane is entered at the end nearer the previous point, and run end to end.
    assert np.allclose(pts[1:], [[20, 2], [0, 2], [0, 5], [20, 5], [20, 8], [0, 8]])
