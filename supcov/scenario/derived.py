"""Derived quantities every process needs, built once from the scenario: the grid, the importance φ on
it (in blocks of rows), the sensing masses, the run's seed and the start poses (m, rad)."""

from __future__ import annotations

import math

import numpy as np

from supcov.field import sensing_mass
from supcov.grid import Grid, points_in_polygon
from supcov.scenario.model import Scenario, ScenarioError, Team


def make_grid(sc: Scenario) -> Grid:
    x0, y0, x1, y1 = sc.domain.bounds
    return Grid(x0, y0, x1, y1, sc.domain.cell)


# Rows of cells per block in the grid-wide computations below.  Every process builds φ and checks the
# scenario when it starts: done on the whole grid at once, the (ny, nx, 2) centres and their temporaries
# were about 90 MB at a 200 m × 200 m field of 0.25 m cells, a peak each of 100 agent processes paid and
# kept (freed heap that the allocator does not return).  Block by block the same element-wise operations
# give the same values to the bit, in a few MB.
_ROWS = 32


def _row_blocks(grid: Grid):
    """(i0, i1, centres of rows i0..i1−1 as an (i1−i0, nx, 2) array, m), block after block."""
    for i0 in range(0, grid.ny, _ROWS):
        i1 = min(grid.ny, i0 + _ROWS)
        xx, yy = np.meshgrid(grid.xc, grid.yc[i0:i1])
        yield i0, i1, np.stack([xx, yy], axis=-1)


def _importance_rows(sc: Scenario, c: np.ndarray) -> np.ndarray:
    """φ at the cell centres ``c`` (..., 2): zero outside the polygon and in holes, capped at 1."""
    phi = np.full(c.shape[:-1], sc.domain.importance_base)
    for b in sc.domain.bumps:
        d2 = ((c - np.asarray(b.center)) ** 2).sum(axis=-1)
        phi += b.weight * np.exp(-d2 / (2.0 * b.sigma ** 2))
    np.minimum(phi, 1.0, out=phi)
    if sc.domain.polygon:
        phi[~points_in_polygon(c, np.asarray(sc.domain.polygon))] = 0.0
    for hole in sc.domain.holes:
        phi[points_in_polygon(c, np.asarray(hole))] = 0.0
    return phi


def make_importance(sc: Scenario, grid: Grid) -> np.ndarray:
    """φ on the grid: zero outside the polygon and in holes, capped at 1 (built in blocks of rows)."""
    phi = np.empty(grid.shape)
    for i0, i1, c in _row_blocks(grid):
        phi[i0:i1] = _importance_rows(sc, c)
    return phi


def sensing_masses(sc: Scenario) -> list[float]:
    return [sensing_mass(sc.sensor.M, sc.sensor.R)] * sc.n_agents


def run_seed(sc: Scenario, seed: int | None = None) -> int:
    """The seed of a run: ``seed`` if given, else the scenario's ``run.seed`` (the one place this is decided)."""
    return sc.run.seed if seed is None else int(seed)


def initial_poses(sc: Scenario, seed: int | None = None) -> np.ndarray:
    """(N, 3) body states in the global agent order; drawn poses use ``seed`` (default run.seed)."""
    rng = np.random.default_rng(run_seed(sc, seed))
    out = []
    for t in sc.teams:
        if t.start.poses:
            out.extend(t.start.poses)
        else:
            out.extend(_draw_poses(t, sc, rng, out))
    return np.asarray(out, dtype=float).reshape(-1, 3)


def _draw_poses(team: Team, sc: Scenario, rng: np.random.Generator, placed: list) -> list:
    from supcov.unicycle import control_point

    st = team.start
    pts = [control_point(np.asarray(p, dtype=float), sc.robot.look_ahead) for p in placed]
    pts += [np.asarray(t.supervisor.path[0]) for t in sc.teams if t.supervisor.physical]
    poses = []
    for _ in range(200 * st.count):
        if len(poses) == st.count:
            break
        rad = st.radius * math.sqrt(rng.random())
        ang = 2.0 * math.pi * rng.random()
        theta = 2.0 * math.pi * rng.random() - math.pi
        pose = np.array([st.center[0] + rad * math.cos(ang), st.center[1] + rad * math.sin(ang), theta])
        cp = control_point(pose, sc.robot.look_ahead)
        if all(np.hypot(*(cp - q)) >= st.min_spacing for q in pts):
            poses.append(tuple(pose))
            pts.append(cp)
    if len(poses) < st.count:
        raise ScenarioError(f"[teams.{team.name}.start]: cannot place {st.count} agents "
                            f"{st.min_spacing} m apart in a disk of radius {st.radius} m")
    return poses
