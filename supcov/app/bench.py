"""``supcov bench coverage``: strategies × scenarios × seeds, side by side in one run.

Each cell shows medians over the seeds of the ratio T_cov / T_LB (lower is
better; ∞ when the goal was not reached), of the worst |du/dt| and of its 99th
percentile (m/s²), and the smallest separation (m, the minimum over seeds).  Runs go through the same
engine as ``supcov sim``, in a process pool.  The JSON (``-o``) also has, for each run that reached its goal,
the four factors of its ratio and the agent-seconds not sensed (:func:`time_factors`), and how many
deployments the agents made (:func:`deployments`).
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from supcov.scenario import PLANNERS, STRATEGIES, ScenarioError, load_scenario, scenario_names
from supcov.transition import Mode

# `supervised/richest` is left out: slower than `swift` in every scenario (README), it only lengthened the run.
DEFAULT_ROWS = ("supervised/nearest", "supervised/dwell", "supervised/partition", "supervised/swift",
                "supervised/ends", "supervised-sensing/swift", "switching/nearest", "lawnmower")


def parse_row(row: str) -> tuple[str, str | None]:
    """``strategy[/planner]`` → (strategy, planner or None)."""
    strategy, _, planner = row.partition("/")
    if strategy not in STRATEGIES:
        raise ScenarioError(f"bench row {row!r}: strategy must be one of {STRATEGIES}")
    if planner and planner not in PLANNERS:
        raise ScenarioError(f"bench row {row!r}: planner must be one of {PLANNERS}")
    return strategy, planner or None


def shipped_scenarios() -> list[str]:
    return scenario_names()


def time_factors(t: np.ndarray, sense: np.ndarray, masses: np.ndarray, t_cover: float, a: np.ndarray,
                 phi: np.ndarray, cell_area: float, a_star: float) -> dict[str, float]:
    """Where T_cov/T_LB comes from: ``blind`` · ``outside`` · ``overshoot`` · ``short`` equals it exactly.

    ``t`` (K,) s and ``sense`` (K, N) are the agents' logged sensing intensities (NaN: no pose),
    ``masses`` (N,) each agent's sensing per second at full intensity (πMR²/3, m²·s/s), ``a`` the
    team's final A and ``phi`` φ on the grid (cells of ``cell_area`` m²).
    ``blind``: what the agents could have sensed in ``t_cover`` s over what they sensed (1: always on);
    ``outside``: what they sensed over what fell on φ > 0 ground (off-grid and φ = 0 sensing is lost);
    ``overshoot``: what fell on φ > 0 ground over its useful part, Σ min(A, A*) (1: no cell beyond A*);
    ``short``: A*·area(φ > 0) over that useful part (≥ 1; > 1 by what the goal leaves uncovered).
    ``unsensed``: agent-seconds not sensed, Σ over agents of ``t_cover`` − ∫ intensity dt (s). With agents
    of equal mass, T_cov/T_LB = outside · overshoot · short + unsensed / (n · T_LB), exactly: the ratio as
    what the sensed ground costs plus what the unsensed time costs (docs/choices.md).
    Sensing goes linearly between consecutive poses, as the supervisor integrates it.
    """
    sensed = 0.0
    unsensed = 0.0
    for n in range(sense.shape[1]):
        ok = ~np.isnan(sense[:, n])
        tn, sn = t[ok], sense[ok, n]
        on = float(np.sum(np.diff(tn) * 0.5 * (sn[1:] + sn[:-1]))) if len(tn) > 1 else 0.0
        sensed += float(masses[n]) * on
        unsensed += t_cover - on
    ground = phi > 0
    inside = float(a[ground].sum()) * cell_area
    useful = float(np.minimum(a[ground], a_star).sum()) * cell_area
    need = a_star * float(np.count_nonzero(ground)) * cell_area
    nan = float("nan")
    return {"blind": t_cover * float(np.sum(masses)) / sensed if sensed > 0 else nan,
            "outside": sensed / inside if inside > 0 else nan,
            "overshoot": inside / useful if useful > 0 else nan,
            "short": need / useful if useful > 0 else nan,
            "unsensed": unsensed}


def deployments(mode: np.ndarray) -> int:
    """How many times an agent left COVERAGE for a tracking mode (TO_TRACKING, or TRACKING without a ramp).

    ``mode`` (K, N) is the logged mode per tick and agent (0: no pose that tick, skipped); a start in a
    tracking mode (the lawnmower's lanes) is not counted.
    """
    count = 0
    tracking = (int(Mode.TO_TRACKING), int(Mode.TRACKING))
    for n in range(mode.shape[1]):
        m = mode[:, n][mode[:, n] != 0]
        count += int(np.count_nonzero((m[:-1] == int(Mode.COVERAGE)) & np.isin(m[1:], tracking)))
    return count


def _one(job: tuple[str, str, str | None, int]) -> dict:
    scenario, strategy, planner, seed = job
    from supcov.app.sim import simulate
    from supcov.scenario import make_grid, make_importance, resolve_run, sensing_masses

    spec = resolve_run(scenario, seed=seed, strategy=strategy, planner=planner)
    result, s = simulate(spec)
    row = {"scenario": scenario, "row": f"{strategy}/{planner}" if planner else strategy, "seed": seed,
           "ratio": s["ratio"], "max_du_dt": s["max_du_dt"], "p99_du_dt": s["p99_du_dt"], "min_pair_distance": s["min_pair_distance"],
           "collision_free": s["collision_free"], "proximity_kept": s["proximity_kept"],
           "goal_reached": s["goal_reached"], "wall_time": s["wall_time"], "sim_time": s["sim_time"]}
    if s["t_cover"] is not None:  # the ratio's factors (docs/choices.md, "Where the supervised scheme's time goes")
        sc = spec.scenario
        grid = make_grid(sc)
        arr = result.log.arrays()
        row.update(time_factors(arr.t, arr.sense, np.asarray(sensing_masses(sc)), s["t_cover"], result.final_field,
                                make_importance(sc, grid), grid.cell_area, sc.coverage.a_star))
        row["deployments"] = deployments(arr.mode)
    return row


def _cell(results: list[dict]) -> str:
    ratios = [r["ratio"] if r["ratio"] is not None else math.inf for r in results]
    ratio = statistics.median(ratios)
    du = statistics.median(r["max_du_dt"] for r in results)
    p99 = statistics.median(r["p99_du_dt"] for r in results)
    seps = [r["min_pair_distance"] for r in results if r["min_pair_distance"] is not None]
    sep = f"{min(seps):.2f}" if seps else "—"
    flag = "" if all(r["collision_free"] and r["proximity_kept"] for r in results) else "!"
    return f"{ratio:5.2f} {du:7.1f} {p99:5.2f} {sep}{flag}"


def format_table(results: list[dict], rows: list[str], scenarios: list[str]) -> str:
    head = ("ratio T_cov/T_LB (median) · max|du/dt| m/s² (median) · p99 |du/dt| m/s² (median) · "
            "min separation m (min); ! = a guarantee broken")
    width = max(len(r) for r in rows) + 2
    col = 28
    lines = [head, " " * width + "".join(f"{s:>{col}}" for s in scenarios)]
    for row in rows:
        cells = []
        for s in scenarios:
            sel = [r for r in results if r["row"] == row and r["scenario"] == s]
            cells.append(_cell(sel) if sel else "—")
        lines.append(f"{row:<{width}}" + "".join(f"{c:>{col}}" for c in cells))
    return "\n".join(lines)


def run_coverage_bench(scenarios: list[str] | None, seeds: list[int], strategies: list[str] | None,
                       out: str | None, jobs: int = 2) -> int:
    rows = list(strategies or DEFAULT_ROWS)
    parsed = [parse_row(r) for r in rows]
    scenarios = scenarios or shipped_scenarios()
    for s in scenarios:
        load_scenario(s)  # fail early, with the scenario's own error
    jobs_list = [(s, st, pl, seed) for s in scenarios for st, pl in parsed for seed in seeds]
    print(f"bench coverage: {len(jobs_list)} runs ({len(rows)} rows × {len(scenarios)} scenarios × "
          f"{len(seeds)} seeds) on {jobs} processes", file=sys.stderr)
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        results = []
        for r in pool.map(_one, jobs_list):
            results.append(r)
            print(f"  {r['scenario']:<18} {r['row']:<20} seed {r['seed']}: ratio "
                  f"{r['ratio'] if r['ratio'] is None else round(r['ratio'], 2)}, p99 |du/dt| {r['p99_du_dt']:.2f}, "
                  f"min separation {r['min_pair_distance']}, safe {r['collision_free'] and r['proximity_kept']}",
                  file=sys.stderr)
    rows = [f"{st}/{pl}" if pl else st for st, pl in parsed]
    print(format_table(results, rows, scenarios))
    print(f"({time.perf_counter() - start:.0f} s wall)")
    if out:
        Path(out).write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    return 0
