"""Supervisor motion along its path, paced by coverage (method §7, [ours])."""

from __future__ import annotations

import numpy as np
import pytest

from supcov.grid import Grid, distance_to_polyline
from supervisor.motion import PathMotion

GRID = Grid(0.0, 0.0, 60.0, 20.0, 0.5)
PHI = np.ones(GRID.shape)
C = GRID.centres()
A_STAR = 3.0
PATH = np.array([[5.0, 10.0], [55.0, 10.0]])
REACH = 8.0


def test_fixed_supervisor_never_moves():
    m = PathMotion(np.array([[20.0, 10.0]]), 0.0, GRID, PHI, REACH)
    assert not m.moving
    for _ in range(5):
        assert not m.advance(np.zeros(GRID.shape), A_STAR, 0.1).any()
    assert np.allclose(m.position(), (20.0, 10.0))


def test_position_along_polyline():
    path = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 10.0]])
    m = PathMotion(path, 1.0, GRID, PHI, REACH)
    assert m.length == pytest.approx(11.0)
    assert np.allclose(m.position(0.0), (0, 0)) and np.allclose(m.position(5.0), (3, 4))
    assert np.allclose(m.position(8.0), (3, 7)) and np.allclose(m.position(99.0), (3, 10))
    assert np.allclose(m.position(-1.0), (0, 0))


def test_moves_at_speed_when_everything_behind_is_covered():
    m = PathMotion(PATH, 0.4, GRID, PHI, REACH)
    a = np.full(GRID.shape, 2 * A_STAR)
    dt = 0.5
    p_prev = m.position()
    for k in range(400):
        v = m.advance(a, A_STAR, dt)
        p = m.position()
        assert np.allclose(v, (p - p_prev) / dt)          # v takes p(t) to p(t + dt)
        assert np.linalg.norm(v) <= 0.4 + 1e-12
        p_prev = p
    assert np.allclose(m.position(), PATH[-1])              # reached the end and stays there
    assert not m.advance(a, A_STAR, dt).any()


def test_waits_for_uncovered_cells_it_would_leave_behind():
    """The supervisor never advances so far that an uncovered cell that was within reach drops out."""
    m = PathMotion(PATH, 0.5, GRID, PHI, REACH)
    a = np.full(GRID.shape, 2 * A_STAR)
    # A few uncovered spots spread along the strip; they get covered one by one over time.
    spots = np.array([[3.0, 3.0], [14.0, 17.0], [22.0, 2.0], [40.0, 18.0], [58.0, 10.0]])
    uncovered = np.zeros(GRID.shape, dtype=bool)
    for s in spots:
        uncovered |= ((C - s) ** 2).sum(-1) < 1.0
    a[uncovered] = 0.0
    dt = 0.25
    s_reached = 0.0
    for k in range(2000):
        if k % 150 == 149 and uncovered.any():         # cover the oldest remaining spot
            idx = np.flatnonzero(uncovered.ravel())
            first = idx[np.argmin(C.reshape(-1, 2)[idx, 0])]
            x0 = C.reshape(-1, 2)[first, 0]
            done = uncovered & (np.abs(C[..., 0] - x0) < 2.0)
            a[done], uncovered[done] = 2 * A_STAR, False
        m.advance(a, A_STAR, dt)
        s_reached = max(s_reached, m.s)
        p = m.position()
        # Every uncovered cell already passed within reach (on the part of the path travelled so far)
        # is still within reach now (the path is straight, so "within reach" is one interval of s).
        travelled = np.array([PATH[0], p])
        was_near = distance_to_polyline(C[uncovered], travelled) <= REACH
        if was_near.any():
            assert (np.linalg.norm(C[uncovered][was_near] - p, axis=1) <= REACH + 1e-9).all()
    assert not uncovered.any() and np.allclose(m.position(), PATH[-1])


def test_cells_never_within_reach_hold_it_at_the_nearest_approach():
    """A cell farther than r_p from the whole path holds the supervisor where it passes closest."""
    grid = Grid(0.0, 0.0, 60.0, 30.0, 0.5)
    c = grid.centres()
    a = np.full(grid.shape, 2 * A_STAR)
    far = ((c - (30.0, 28.0)) ** 2).sum(-1) < 0.5       # 18 m from the path at y = 10
    a[far] = 0.0
    m = PathMotion(PATH, 1.0, grid, np.ones(grid.shape), REACH)
    for _ in range(200):
        m.advance(a, A_STAR, 0.5)
    assert m.position()[0] == pytest.approx(30.0, abs=0.5)


def test_phi_zero_cells_never_hold_it():
    phi = PHI.copy()
    hole = ((C - (10.0, 10.0)) ** 2).sum(-1) < 4.0
    phi[hole] = 0.0
    a = np.full(GRID.shape, 2 * A_STAR)
    a[hole] = 0.0
    m = PathMotion(PATH, 1.0, GRID, phi, REACH)
    for _ in range(200):
        m.advance(a, A_STAR, 0.5)
    assert np.allclose(m.position(), PATH[-1])
