"""φ and the grid-wide scenario checks in blocks of rows: the whole-grid results, in a small fraction of the memory.

Every process of a run builds φ and validates its scenario when it starts; on the whole grid at once that
was a start-up peak of about 90 MB at a 200 m field (0.25 m cells), which each of 100 agent processes paid.
"""

import dataclasses
import tracemalloc

import numpy as np
import pytest

from supcov.scenario import checks, derived
from supcov.grid import points_in_polygon
from supcov.app.bench_distributed import scenario_text
from supcov.scenario import ScenarioError, load_scenario, make_grid, make_importance, parse_scenario


def whole_grid_importance(sc, grid):
    """φ computed on all cell centres at once (the form before blocks): the oracle."""
    c = grid.centres()
    phi = np.full(grid.shape, sc.domain.importance_base)
    for b in sc.domain.bumps:
        phi += b.weight * np.exp(-((c - np.asarray(b.center)) ** 2).sum(axis=-1) / (2.0 * b.sigma ** 2))
    np.minimum(phi, 1.0, out=phi)
    if sc.domain.polygon:
        phi[~points_in_polygon(c, np.asarray(sc.domain.polygon))] = 0.0
    for hole in sc.domain.holes:
        phi[points_in_polygon(c, np.asarray(hole))] = 0.0
    return phi


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", ["default", "irregular", "moving-supervisor", "two-teams"])
def test_importance_in_blocks_is_the_whole_grid_importance_bit_for_bit(name):
    sc = load_scenario(name)
    grid = make_grid(sc)
    assert grid.ny > derived._ROWS  # more than one block of rows
    got, want = make_importance(sc, grid), whole_grid_importance(sc, grid)
    assert got.shape == want.shape and got.tobytes() == want.tobytes()
    if name == "irregular":  # the polygon, hole and bump masks are in play
        assert (got == 0).any() and 0 < got.max() <= 1 and len(np.unique(got)) > 100


@pytest.mark.timeout(60)
def test_a_200_m_field_is_built_and_checked_in_a_few_mb():
    """φ of 800 × 800 cells is 5.1 MB; building it and validating the scenario peak well below the whole-grid
    form's ~90 MB of temporaries (tracemalloc sees numpy's allocations)."""
    text = scenario_text(100, 20)  # the bench's 100-agent field: 200 m × 200 m
    tracemalloc.start()
    try:
        sc = parse_scenario(text, origin="200 m")
        _, peak_check = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        phi = make_importance(sc, make_grid(sc))
        _, peak_phi = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert phi.shape == (800, 800)
    assert peak_check < 12e6, f"validating a 200 m scenario peaked at {peak_check / 1e6:.1f} MB"
    assert peak_phi < phi.nbytes + 6e6, f"building φ peaked at {peak_phi / 1e6:.1f} MB for a {phi.nbytes / 1e6:.1f} MB φ"
    assert phi.tobytes() == whole_grid_importance(sc, make_grid(sc)).tobytes()


@pytest.mark.timeout(60)
def test_a_bump_that_makes_importance_negative_names_the_first_lowest_cell():
    """The error names the cell of the lowest φ in row-major order, found across blocks of rows."""
    sc = load_scenario("irregular")
    grid = make_grid(sc)
    bumps = sc.domain.bumps
    assert bumps, "irregular has importance bumps"
    b = bumps[0]
    deep = dataclasses.replace(b, weight=-5.0)
    bad = dataclasses.replace(sc, domain=dataclasses.replace(sc.domain, bumps=type(bumps)((deep, *bumps[1:]))))
    # The oracle: whole-grid φ after the first bump, its argmin.
    c = grid.centres()
    phi = np.full(grid.shape, bad.domain.importance_base)
    phi += deep.weight * np.exp(-((c - np.asarray(deep.center)) ** 2).sum(axis=-1) / (2.0 * deep.sigma ** 2))
    n = np.unravel_index(np.argmin(phi), phi.shape)
    with pytest.raises(ScenarioError) as e:
        checks._check_importance(bad)
    msg = str(e.value)
    assert msg.startswith("[domain.importance.bumps[0]] weight: -5")
    assert f"φ = {phi[n]:.3g} < 0" in msg and f"at ({c[n][0]:g}, {c[n][1]:g}) m" in msg
