"""``supcov bench coverage``: strategies × scenarios × seeds, side by side in one run.

Each cell shows medians over the seeds of the ratio T_cov / T_LB (lower is
better; ∞ when the goal was not reached), of the worst |du/dt| and of its 99th
percentile (m/s²), and the smallest separation (m, the minimum over seeds).  Runs go through the same
engine as ``supcov sim``, in a process pool.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from supcov.scenario import PLANNERS, STRATEGIES, ScenarioError, load_scenario, scenario_names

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


def _one(job: tuple[str, str, str | None, int]) -> dict:
    scenario, strategy, planner, seed = job
    from supcov.app.sim import simulate
    from supcov.scenario import resolve_run

    _, s = simulate(resolve_run(scenario, seed=seed, strategy=strategy, planner=planner))
    return {"scenario": scenario, "row": f"{strategy}/{planner}" if planner else strategy, "seed": seed,
            "ratio": s["ratio"], "max_du_dt": s["max_du_dt"], "p99_du_dt": s["p99_du_dt"], "min_pair_distance": s["min_pair_distance"],
            "collision_free": s["collision_free"], "proximity_kept": s["proximity_kept"],
            "goal_reached": s["goal_reached"], "wall_time": s["wall_time"], "sim_time": s["sim_time"]}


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
