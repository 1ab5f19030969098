"""Run metrics (method §11): the fields of ``summary.json``, documented in docs/summary.md."""

from __future__ import annotations

import math

import numpy as np

from supcov.analysis.log import RunArrays
from supcov.field import lower_bound_time
from supcov.scenario import Scenario, make_grid, make_importance, sensing_masses
from supcov.transition import Mode
from supcov.unicycle import control_point


def min_pair_distance_per_tick(p: np.ndarray) -> np.ndarray:
    """(K,) smallest distance between any two agents' control points at each tick (m); inf if < 2 agents."""
    K, N, _ = p.shape
    out = np.full(K, np.inf)
    if N < 2:
        return out
    iu, ju = np.triu_indices(N, 1)
    chunk = max(1, 2_000_000 // max(1, len(iu)))
    for a in range(0, K, chunk):
        d = np.linalg.norm(p[a:a + chunk, iu] - p[a:a + chunk, ju], axis=-1)
        out[a:a + chunk] = np.nanmin(np.where(np.isnan(d), np.inf, d), axis=1)
    return out


def supervisor_distance(arr: RunArrays) -> np.ndarray:
    """(K, N) distance from each agent to its own supervisor (m); NaN where either is missing."""
    return np.linalg.norm(arr.p - arr.ps[:, arr.team_of], axis=-1)


def world_control_points(sc: Scenario, arr: RunArrays) -> np.ndarray:
    """(Kw, N, 2) control points from the world's states (lost robots held where they stopped), m."""
    return control_point(arr.wstate, sc.robot.look_ahead)


def world_speeds(arr: RunArrays, dt: float) -> np.ndarray:
    """(Kw−1, N) body speed between consecutive world ticks, m/s; NaN where a state was not published."""
    if len(arr.wk) < 2:
        return np.zeros((0, arr.wstate.shape[1] if arr.wstate.ndim == 3 else 0))
    d = np.linalg.norm(np.diff(arr.wstate[:, :, :2], axis=0), axis=-1)
    span = np.diff(arr.wk).astype(float)[:, None] * dt
    both = arr.wfresh[1:] & arr.wfresh[:-1]
    return np.where(both, d / span, np.nan)


def control_rates(arr: RunArrays) -> np.ndarray:
    """‖u(t+Δt) − u(t)‖/Δt (m/s²) for every agent and pair of consecutive ticks before DONE, flattened."""
    if len(arr.t) < 2:
        return np.zeros(0)
    du = np.linalg.norm(np.diff(arr.u, axis=0), axis=-1) / np.diff(arr.t)[:, None]
    live = (arr.mode[1:] != Mode.DONE) & (arr.mode[:-1] != Mode.DONE) & (arr.mode[1:] > 0) & (arr.mode[:-1] > 0)
    return du[live & np.isfinite(du)]


def max_control_rate(arr: RunArrays, dt: float) -> tuple[float, np.ndarray]:
    """max ‖u(t+Δt) − u(t)‖/Δt over agents and consecutive ticks before DONE (m/s²), and per tick."""
    if len(arr.t) < 2:
        return 0.0, np.zeros(0)
    du = np.linalg.norm(np.diff(arr.u, axis=0), axis=-1) / np.diff(arr.t)[:, None]
    live = (arr.mode[1:] != Mode.DONE) & (arr.mode[:-1] != Mode.DONE) & (arr.mode[1:] > 0) & (arr.mode[:-1] > 0)
    du = np.where(live & np.isfinite(du), du, 0.0)
    per_tick = du.max(axis=1) if du.size else np.zeros(0)
    return float(per_tick.max()) if per_tick.size else 0.0, per_tick


# A recorded pose further than this from the control point of the world's state of the same tick
# is not what the robot did (m; a genuine pose differs by rounding of the control point only).
POSE_WORLD_TOL = 1e-6
# Rounding slack of the speed limit check (relative): the exact arc integration moves a robot by
# at most v_max·dt per tick.
SPEED_REL_TOL = 1e-9


def poses_off_world(sc: Scenario, arr: RunArrays, tol: float = POSE_WORLD_TOL) -> int:
    """How many recorded poses are not at the control point of the world's state of their tick."""
    if not len(arr.wk) or not len(arr.k):
        return 0
    wrow = {int(k): r for r, k in enumerate(arr.wk)}
    rows = [(i, wrow[int(k)]) for i, k in enumerate(arr.k) if int(k) in wrow]
    if not rows:
        return 0
    pi, wi = np.array(rows).T
    wcp = world_control_points(sc, arr)[wi]
    d = np.linalg.norm(arr.p[pi] - wcp, axis=-1)
    seen = np.isfinite(arr.p[pi, :, 0]) & arr.wfresh[wi]
    return int(np.count_nonzero(seen & ~(d <= tol)))


def goal_lower_bound(sc: Scenario, t_lb: float) -> float:
    """Least time (s) in which the goal can be reached: T_LB for the least area that holds the goal's φ-weight.

    T_LB (``t_lb``, s) is for all of φ > 0; a goal below 1 is met by covering the cells of highest φ first,
    so its bound scales with their share of that area.  With ``e_goal`` > 0 the task may also end on the
    error, for which this gives no bound: 0.
    """
    if sc.run.e_goal > 0:
        return 0.0
    phi = make_importance(sc, make_grid(sc))
    w = np.sort(phi[phi > 0].ravel())[::-1]
    if not w.size:
        return 0.0
    # Cells needed: the first n of the heaviest whose weight reaches goal·Σφ (rounding: the goal's own test).
    need = int(np.searchsorted(np.cumsum(w), sc.run.goal * float(w.sum()) * (1.0 - 1e-12))) + 1
    return t_lb * min(need, w.size) / w.size


def impossible_results(s: dict, sc: Scenario, arr: RunArrays) -> list[str]:
    """One line per result the physics or the world's own record rules out (from a summary and its arrays)."""
    out = []
    bound = goal_lower_bound(sc, s["t_lb"]) if s.get("t_cover") is not None else 0.0
    if s.get("t_cover") is not None and s["t_cover"] < bound:
        what = "T_LB" if bound == s["t_lb"] else f"T_LB for the goal {sc.run.goal:g}"
        out.append(f"T_cov = {s['t_cover']:.4g} s is below the lower bound {what} = {bound:.4g} s: no team can "
                   "cover that fast")
    if s.get("max_speed") is not None and s["max_speed"] > sc.robot.v_max * (1 + SPEED_REL_TOL):
        out.append(f"a robot moved at {s['max_speed']:.4g} m/s in the world's states, above v_max = "
                   f"{sc.robot.v_max:g} m/s")
    off = poses_off_world(sc, arr)
    if off:
        out.append(f"{off} recorded poses are not where the world's states put the robot (more than "
                   f"{POSE_WORLD_TOL:g} m off): forged or corrupted")
    if arr.wconflicts:
        out.append(f"{arr.wconflicts} world states were recorded twice with different values: one of each forged")
    if arr.sconflicts:
        out.append(f"{arr.sconflicts} team statuses were recorded twice for one tick with different values: one of "
                   "each forged (those ticks count as without a status)")
    return out


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def summarise(sc: Scenario, arr: RunArrays, *, strategy: str, seed: int, wall_time: float,
              mode: str = "inprocess", extra: dict | None = None) -> dict:
    """The summary dictionary (JSON-ready; SI units; documented in docs/summary.md)."""
    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    t_lb = lower_bound_time(grid, phi, sc.coverage, sensing_masses(sc))
    done = [d for d in arr.done_t]
    goal_reached = bool(done) and all(d is not None for d in done)
    t_cover = max(done) if goal_reached else None
    e0 = float((sc.coverage.c_star ** 3) * phi.sum() * grid.cell_area)
    covered_final = min((float(c[-1]) for c in arr.covered if len(c)), default=0.0)
    e_final = max((float(e[-1]) for e in arr.error if len(e)), default=e0)
    # Safety from the world's states when the run has them (every run since they are recorded): an
    # agent's own poses can be forged, stop when it freezes, and miss a robot that is lost.
    if len(arr.wk):
        wcp = world_control_points(sc, arr)
        pair = min_pair_distance_per_tick(wcp)
        sup_d = np.linalg.norm(wcp - arr.wps[:, arr.team_of], axis=-1)
        speeds = world_speeds(arr, sc.run.dt)
        max_speed = float(np.nanmax(speeds)) if np.isfinite(speeds).any() else 0.0
    else:
        pair = min_pair_distance_per_tick(arr.p)
        sup_d = supervisor_distance(arr)
        max_speed = None
    min_pair = float(pair.min()) if pair.size else math.inf
    max_sup = float(np.nanmax(sup_d)) if np.isfinite(sup_d).any() else math.nan
    # A physical supervisor is an obstacle too (method §6): its clearance counts for collisions.
    physical = np.array([sc.team(team).supervisor.physical for team, _ in sc.agent_ids()], dtype=bool)
    vehicle_d = sup_d[:, physical]
    clearance = float(np.nanmin(vehicle_d)) if vehicle_d.size and np.isfinite(vehicle_d).any() else None
    max_du, _ = max_control_rate(arr, sc.run.dt)
    rates = control_rates(arr)
    p99_du = float(np.percentile(rates, 99)) if rates.size else 0.0
    ids = sc.agent_ids()
    agents = {}
    dt = sc.run.dt
    for n, (team, idx) in enumerate(ids):
        col = arr.mode[:, n]
        agents[f"{team}/{idx}"] = {
            "mode_time": {m.name: float(np.count_nonzero(col == m)) * dt for m in Mode},
            "distance_travelled": float(np.nansum(np.linalg.norm(np.diff(arr.p[:, n], axis=0), axis=-1))),
        }
    out = {
        "scenario": sc.name,
        "strategy": strategy,
        "planner": sc.policy.planner if strategy != "lawnmower" else "lanes",
        "seed": seed,
        "mode": mode,
        "n_agents": sc.n_agents,
        "n_teams": len(sc.teams),
        "goal": sc.run.goal,
        "goal_reached": goal_reached,
        "t_cover": _finite(t_cover),
        "t_lb": t_lb,
        "ratio": _finite(t_cover / t_lb) if t_cover is not None else None,
        "covered_fraction": covered_final,
        "e0": e0,
        "e_final": e_final,
        "min_pair_distance": _finite(min_pair),
        "r_a": sc.avoidance.r_a,
        "min_supervisor_clearance": clearance,
        "collision_free": bool(min_pair > sc.avoidance.r_a and (clearance is None or clearance > sc.avoidance.r_a)),
        "max_supervisor_distance": _finite(max_sup),
        "R_p": sc.proximity.R_p,
        "proximity_kept": bool(max_sup < sc.proximity.R_p),
        "max_speed": max_speed,
        "v_max": sc.robot.v_max,
        "safety_from": "world" if len(arr.wk) else "poses",
        "max_du_dt": max_du,
        "p99_du_dt": p99_du,
        "sim_time": float(arr.t[-1]) if len(arr.t) else 0.0,
        "wall_time": wall_time,
        "realtime_factor": (float(arr.t[-1]) / wall_time) if len(arr.t) and wall_time > 0 else None,
        "ticks": int(len(arr.t)),
        "agents": agents,
    }
    if extra:
        out.update(extra)
    out["impossible"] = impossible_results(out, sc, arr)
    return out


def summary_table(s: dict) -> str:
    """A readable table of the main figures of a summary."""
    def fmt(v, unit=""):
        if v is None:
            return "—"
        if isinstance(v, bool):
            return "yes" if v else "NO"
        if isinstance(v, float):
            return f"{v:.4g}{unit}"
        if isinstance(v, (list, tuple)):  # for people: "none" or "t0/1, t0/3", never a Python list
            return ", ".join(map(str, v)) if v else "none"
        return f"{v}{unit}"
    rows = [
        ("scenario / strategy / planner", f"{s['scenario']} / {s['strategy']} / {s['planner']} (seed {s['seed']})"),
        ("goal reached", f"{fmt(s['goal_reached'])} (covered {s['covered_fraction']:.4f} of goal {s['goal']})"),
        ("coverage time T_cov", fmt(s["t_cover"], " s")),
        ("lower bound T_LB", fmt(s["t_lb"], " s")),
        ("ratio T_cov / T_LB", fmt(s["ratio"])),
        ("coverage error e0 → e", f"{s['e0']:.4g} → {s['e_final']:.4g}"),
        ("min pair distance", f"{fmt(s['min_pair_distance'], ' m')} (r_a {s['r_a']} m, collision-free {fmt(s['collision_free'])})"),
        ("max supervisor distance", f"{fmt(s['max_supervisor_distance'], ' m')} (R_p {s['R_p']} m, kept {fmt(s['proximity_kept'])})"),
        ("|du/dt| max / 99th pct", f"{fmt(s['max_du_dt'], ' m/s²')} / {fmt(s['p99_du_dt'], ' m/s²')}"),
        ("sim time / wall time", f"{s['sim_time']:.1f} s / {s['wall_time']:.2f} s"
                                  + (f" ({s['realtime_factor']:.0f}× real time)" if s.get("realtime_factor") else "")),
    ]
    if "lost_agents" in s:
        said = lost_in_words(s["lost_agents"])
        if s["lost_agents"] and "lost_at_end" in s:
            said += f"; still lost at the end: {s['lost_at_end']}"
        rows.append(("lost agents", said))
    for key in ("deadline_misses", "invalid_messages", "implausible_messages", "dropped_messages"):
        if key in s:
            rows.append((key.replace("_", " "), fmt(s[key])))
    width = max(len(r[0]) for r in rows)
    return "\n".join(f"  {name:<{width}}  {value}" for name, value in rows)


def lost_in_words(entries: list) -> str:
    """``lost_agents`` for people: ``t0/1 (lost 3.2 s, back 9.1 s), t0/3 (lost 12 s)``, or ``none``.

    Also reads the older forms a summary.json may hold: bare names, and ``{"agent", "t"}`` without spells
    (the first time it was lost, whether it came back unknown).
    """
    out = []
    for e in entries:
        if not isinstance(e, dict):
            out.append(str(e))
            continue
        spells = e.get("spells")
        if spells is None:
            out.append(f"{e.get('agent')} (lost {e['t']:.4g} s)" if "t" in e else str(e.get("agent")))
            continue
        said = [f"lost {sp['lost']:.4g} s" + (f", back {sp['back']:.4g} s" if sp.get("back") is not None else "")
                for sp in spells]
        out.append(f"{e.get('agent')} ({'; '.join(said)})")
    return ", ".join(out) if out else "none"
