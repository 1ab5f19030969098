"""The batched coverage law (several agents in one stacked call) equals the single-agent law to the bit."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from supcov.field import CoverageParams, coverage_gradient_xy, coverage_gradients_xy
from supcov.grid import Grid


def _bits(values) -> bytes:
    return b"".join(struct.pack("<d", v) for v in values)  # the sign of a zero counts


@pytest.mark.timeout(60)
@pytest.mark.parametrize("phi_kind", ["one", "float", "array"])
def test_batched_gradients_equal_the_single_agent_ones_bit_for_bit(phi_kind):
    grid = Grid(0.0, 0.0, 30.0, 20.0, 0.25)
    cp = CoverageParams()
    rng = np.random.default_rng(5)
    phi = {"one": 1.0, "float": 0.7, "array": rng.uniform(0.0, 1.0, grid.shape)}[phi_kind]
    m, r = 1.0, 4.0
    side = grid.disk_side(r)
    stacked = 0
    for trial in range(60):
        k = 1 + trial % 5
        fields = [rng.uniform(0.0, 4.0, grid.shape) for _ in range(k)]
        # Interior points, points whose window is clipped by the border, and points off the grid.
        points = [(float(rng.uniform(-1.0, 31.0)), float(rng.uniform(-1.0, 21.0))) for _ in range(k)]
        if trial % 3 == 0:
            points = [(float(rng.uniform(5.0, 25.0)), float(rng.uniform(5.0, 15.0))) for _ in range(k)]
        got = coverage_gradients_xy(grid, fields, phi, points, m, r, cp)
        want = [coverage_gradient_xy(grid, f, phi, x, y, m, r, cp) for f, (x, y) in zip(fields, points)]
        assert len(got) == k
        for n, (g, w) in enumerate(zip(got, want)):
            assert _bits(g) == _bits(w), f"trial {trial}, agent {n}: {g} != {w}"
        wins = [grid.disk_window(x, y, r) for x, y in points]
        stacked += sum(1 for w in wins if not w.empty and w.i0 + side <= grid.ny and w.j0 + side <= grid.nx) >= 2
    assert stacked >= 20  # most trials went through the stacked path, not the single-agent fallback


def test_disk_side_bounds_every_unclipped_disk_window():
    grid = Grid(0.0, 0.0, 50.0, 50.0, 0.25)
    rng = np.random.default_rng(2)
    for r in (0.3, 1.0, 2.6, 4.0, 7.3):
        side = grid.disk_side(r)
        shapes = {grid.disk_window(x, y, r).shape for x, y in rng.uniform(10.0, 40.0, (400, 2))}
        longest = max(max(s) for s in shapes)
        assert side - 1 <= longest <= side  # never exceeded (a bound that is tight, not merely safe)
