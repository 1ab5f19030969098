"""``supcov sim``: one scenario through the in-process engine, with a run folder."""

from __future__ import annotations

import sys

from supcov.analysis.summary import summarise, summary_table
from supcov.app.engine import Engine
from supcov.app.progress import Progress
from supcov.app.rundir import make_run_dir, write_summary
from supcov.scenario import Scenario, load_scenario


def prepare(scenario: str | Scenario, planner: str | None) -> Scenario:
    """Load a scenario by name or path and apply a planner override."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    return sc.with_planner(planner)


def simulate(sc: Scenario, *, seed: int | None, strategy: str, progress=None):
    """Run the engine; returns (engine result, summary dict)."""
    engine = Engine(sc, seed=seed, strategy=strategy)
    result = engine.run(progress=progress)
    summary = summarise(sc, result.log.arrays(), strategy=strategy, seed=engine.seed, wall_time=result.wall_time)
    summary["timeouts"] = sum(1 for e in result.events if "timed out" in e)
    return result, summary


def run_sim(scenario: str, *, seed: int | None, strategy: str, planner: str | None, out: str | None,
            figures: bool = True, quiet: bool = False) -> int:
    sc = prepare(scenario, planner)
    seed = sc.run.seed if seed is None else seed
    run_dir = make_run_dir(out, sc.name, strategy, seed)
    progress = Progress(sc.run.t_max, sc.run.goal, enabled=not quiet)
    try:
        result, summary = simulate(sc, seed=seed, strategy=strategy, progress=progress)
    finally:
        progress.close()
    write_summary(run_dir, summary)
    if figures:
        from supcov.analysis.figures import write_figures

        write_figures(sc, result.log.arrays(), result.final_field, run_dir)
    print(summary_table(summary))
    print(f"  run folder                     {run_dir}")
    if not summary["goal_reached"]:
        print(f"supcov: goal {sc.run.goal} not reached within t_max = {sc.run.t_max} s", file=sys.stderr)
        return 1
    return 0
