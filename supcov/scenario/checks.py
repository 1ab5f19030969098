"""Every range, relation and precondition the method relies on, checked on a built scenario: values,
the importance φ (≥ 0 everywhere), a reachable field, and the start poses (avoidance, proximity, inside)."""

from __future__ import annotations

import math

import numpy as np

from supcov.grid import distance_to_polyline, points_in_polygon
from supcov.scenario.derived import _importance_rows, _row_blocks, initial_poses, make_grid
from supcov.scenario.model import _NAME, MAX_AGENTS_PER_TEAM, MAX_CELLS, PLANNERS, Scenario, ScenarioError
from supcov.transition import RAMP_SHAPES


def _check(cond: bool, where: str, reason: str) -> None:
    if not cond:
        raise ScenarioError(f"[{where}]: {reason}")


def validate(sc: Scenario) -> None:
    """Every range, relation and precondition the method relies on; raises ScenarioError."""
    _check(bool(_NAME.match(sc.name)), "top level", f"name {sc.name!r} must match {_NAME.pattern}")
    r = sc.run
    _check(r.dt > 0, "run", "dt must be > 0 s")
    _check(r.t_max > r.dt, "run", "t_max must exceed dt")
    _check(0 < r.goal <= 1, "run", f"goal must be in (0, 1], got {r.goal}")
    _check(r.e_goal >= 0, "run", "e_goal must be ≥ 0")
    _check(r.seed >= 0, "run", f"seed must be an integer ≥ 0, got {r.seed}")
    d = sc.domain
    x0, y0, x1, y1 = d.bounds
    _check(x1 > x0 and y1 > y0, "domain", "bounds must be [xmin, ymin, xmax, ymax] with xmax > xmin, ymax > ymin")
    _check(d.cell > 0, "domain", "cell must be > 0 m")
    cells = ((x1 - x0) / d.cell) * ((y1 - y0) / d.cell)
    _check(cells <= MAX_CELLS, "domain", f"bounds/cell make {cells:.4g} grid cells; at most {MAX_CELLS:,} are "
           "supported (a coarser cell or a smaller domain)")
    try:
        make_grid(sc)
    except ValueError as exc:
        raise ScenarioError(f"[domain] bounds/cell: {exc}") from None
    _check(0 <= d.importance_base <= 1, "domain.importance", "base must be in [0, 1]")
    for i, b in enumerate(d.bumps):
        _check(b.sigma > 0, f"domain.importance.bumps[{i}]", "sigma must be > 0 m")
    _check(not d.polygon or len(d.polygon) >= 3, "domain", "polygon needs at least 3 points")
    _check(sc.sensor.M > 0 and sc.sensor.R > 0, "sensor", "M and R must be > 0")
    cp = sc.coverage
    _check(cp.k_star > 0, "coverage", "k_star must be > 0")
    _check(0 < cp.c_star < cp.c_max, "coverage", f"need 0 < c_star < c_max, got {cp.c_star} and {cp.c_max}")
    rb = sc.robot
    _check(rb.look_ahead > 0 and rb.v_max > 0 and rb.omega_max > 0, "robot", "look_ahead, v_max, omega_max must be > 0")
    _check(math.isfinite(rb.cmd_timeout) and rb.cmd_timeout >= r.dt, "robot",
           f"cmd_timeout must be a time in s of at least one tick (run.dt = {r.dt:g} s), got {rb.cmd_timeout!r}")
    g = sc.gains
    for key in ("k_c", "k_t", "k_a", "k_p"):
        _check(getattr(g, key) >= 0, "gains", f"{key} must be ≥ 0, got {getattr(g, key)}")
    _check(g.k_t > 0, "gains", "k_t must be > 0 (tracking must converge)")
    av, px = sc.avoidance, sc.proximity
    _check(0 < av.r_a < av.R_a, "avoidance", f"need 0 < r_a < R_a, got {av.r_a} and {av.R_a}")
    _check(av.r_a >= rb.body_diameter + 2 * rb.look_ahead - 1e-12, "avoidance",
           f"r_a = {av.r_a:g} m must be ≥ body_diameter + 2·look_ahead = {rb.body_diameter + 2 * rb.look_ahead:g} m")
    _check(0 < px.r_p < px.R_p, "proximity", f"need 0 < r_p < R_p, got {px.r_p} and {px.R_p}")
    tr = sc.transition
    _check(tr.tau_gamma > 0, "transition", "tau_gamma must be > 0 s")
    _check(tr.shape in RAMP_SHAPES, "transition", f"shape must be one of {RAMP_SHAPES}, got {tr.shape!r}")
    po = sc.policy
    _check(po.planner in PLANNERS, "policy", f"planner must be one of {PLANNERS}, got {po.planner!r}")
    _check(0 < po.eps_stuck < 1, "policy", "eps_stuck must be in (0, 1)")
    for key in ("tau_stuck", "v_ref", "t_min", "delta", "timeout", "patch_period"):
        _check(getattr(po, key) > 0, "policy", f"{key} must be > 0")
    _check(po.patch_margin >= 0, "policy", "patch_margin must be ≥ 0 m")
    _check(po.patch_period >= r.dt, "policy", "patch_period must be ≥ run.dt")
    _check(len(sc.teams) >= 1, "teams", "at least one [[teams]] entry is needed")
    names = [t.name for t in sc.teams]
    for t in sc.teams:
        w = f"teams.{t.name}"
        _check(bool(_NAME.match(t.name)), w, f"team name must match {_NAME.pattern}")
        _check(names.count(t.name) == 1, w, "team names must be unique")
        st = t.start
        _check(bool(st.poses) != (st.count > 0), f"{w}.start", "give either poses or count > 0 (not both)")
        if st.count:
            _check(st.radius > 0, f"{w}.start", "radius must be > 0 m when drawing poses")
            _check(st.count <= MAX_AGENTS_PER_TEAM, f"{w}.start", f"count must be ≤ {MAX_AGENTS_PER_TEAM}")
        sv = t.supervisor
        _check(sv.speed >= 0, f"{w}.supervisor", "speed must be ≥ 0 m/s")
        _check(len(sv.path) == 1 or sv.speed > 0, f"{w}.supervisor", "a path of several points needs speed > 0")
        _check(sv.speed < 0.5 * rb.v_max, f"{w}.supervisor",
               f"speed must be < v_max/2 = {0.5 * rb.v_max} m/s so agents can keep up")
    _check_importance(sc)
    _check_feasible(sc)
    check_initial_poses(sc, initial_poses(sc))


def _check_importance(sc: Scenario) -> None:
    """φ must stay in [0, 1]: a negative bump may lower the base, never below zero (ℓ̂ and e assume φ ≥ 0)."""
    grid = make_grid(sc)
    # Per bump, the lowest φ after it and its first cell in row-major order, over all blocks of rows.
    low = [(math.inf, (0, 0))] * len(sc.domain.bumps)
    for i0, _, c in _row_blocks(grid):
        phi = np.full(c.shape[:-1], sc.domain.importance_base)
        for i, b in enumerate(sc.domain.bumps):
            phi += b.weight * np.exp(-((c - np.asarray(b.center)) ** 2).sum(axis=-1) / (2.0 * b.sigma ** 2))
            if b.weight < 0:
                n = np.unravel_index(np.argmin(phi), phi.shape)
                if phi[n] < low[i][0]:
                    low[i] = (float(phi[n]), (i0 + int(n[0]), int(n[1])))
    for i, b in enumerate(sc.domain.bumps):
        if b.weight < 0 and low[i][0] < 0:
            i_row, j_col = low[i][1]
            x, y = grid.xc[j_col], grid.yc[i_row]
            raise ScenarioError(f"[domain.importance.bumps[{i}]] weight: {b.weight:g} makes φ = {low[i][0]:.3g} < 0 "
                                f"at ({x:g}, {y:g}) m; φ must stay ≥ 0")


def _outside_domain(sc: Scenario, xy: np.ndarray) -> str | None:
    """Why the point ``xy`` (m) is not on the ground to cover, or None if it is."""
    x0, y0, x1, y1 = sc.domain.bounds
    if not (x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1):
        return f"outside the domain bounds [{x0:g}, {y0:g}, {x1:g}, {y1:g}] m"
    if sc.domain.polygon and not points_in_polygon(xy, np.asarray(sc.domain.polygon)):
        return "outside the domain polygon"
    for h, hole in enumerate(sc.domain.holes):
        if points_in_polygon(xy, np.asarray(hole)):
            return f"inside hole {h} of the domain"
    return None


def _check_feasible(sc: Scenario) -> None:
    """method §5: every cell with φ > 0 lies within r_p + R/2 of a position the supervisor takes."""
    grid = make_grid(sc)
    reach = sc.proximity.r_p + sc.sensor.R / 2
    important = bad = 0
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for _, _, c in _row_blocks(grid):
        phi = _importance_rows(sc, c)
        important += int((phi > 0).sum())
        best = np.full(c.shape[:-1], np.inf)
        for t in sc.teams:
            best = np.minimum(best, distance_to_polyline(c, np.asarray(t.supervisor.path)))
        out = (phi > 0) & (best > reach)
        if out.any():
            pts = c[out]
            bad += len(pts)
            lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
    if not important:
        raise ScenarioError("[domain]: no cell has importance > 0")
    if bad:
        raise ScenarioError(
            f"[proximity] r_p: {bad} cells with φ > 0 lie farther than r_p + R/2 = {reach:g} m from "
            f"every supervisor position, in x ∈ [{lo[0]:g}, {hi[0]:g}] m, y ∈ [{lo[1]:g}, {hi[1]:g}] m")


def check_initial_poses(sc: Scenario, poses: np.ndarray) -> None:
    """Avoidance (d > r_a) and proximity (d < R_p to the own supervisor) must hold at t = 0."""
    from supcov.unicycle import control_point

    cps = control_point(poses, sc.robot.look_ahead)
    ids = sc.agent_ids()
    for a in range(len(cps)):
        for b in range(a + 1, len(cps)):
            d = float(np.hypot(*(cps[a] - cps[b])))
            if d <= sc.avoidance.r_a:
                raise ScenarioError(f"[teams] start: agents {ids[a][0]}/{ids[a][1]} and {ids[b][0]}/{ids[b][1]} "
                                    f"start {d:.3f} m apart, not more than r_a = {sc.avoidance.r_a} m")
    for a, (team, idx) in enumerate(ids):
        ps = np.asarray(sc.team(team).supervisor.path[0])
        d = float(np.hypot(*(cps[a] - ps)))
        if d >= sc.proximity.R_p:
            raise ScenarioError(f"[teams.{team}.start]: agent {idx} starts {d:.2f} m from its supervisor, "
                                f"not less than R_p = {sc.proximity.R_p} m")
        if sc.team(team).supervisor.physical and d <= sc.avoidance.r_a:
            raise ScenarioError(f"[teams.{team}.start]: agent {idx} starts {d:.3f} m from its supervisor "
                                f"vehicle, not more than r_a = {sc.avoidance.r_a} m")
    for a, (team, idx) in enumerate(ids):
        why = _outside_domain(sc, poses[a, :2])
        if why:
            x, y = poses[a, :2]
            raise ScenarioError(f"[teams.{team}.start]: agent {idx} starts at ({x:g}, {y:g}) m, {why}")
