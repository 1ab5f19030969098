"""``supcov sim``: one scenario through the in-process engine, with a run folder."""

from __future__ import annotations

import sys

from supcov.analysis.summary import summarise, summary_table
from supcov.app.engine import Engine, EngineResult
from supcov.app.progress import Progress
from supcov.app.rundir import make_run_dir, write_summary
from supcov.scenario import RunSpec, resolve_run


def simulate(spec: RunSpec, *, progress=None):
    """Run the engine on a resolved run; returns (engine result, summary dict)."""
    engine = Engine(spec.scenario, seed=spec.seed, strategy=spec.strategy)
    result = engine.run(progress=progress)
    return result, sim_summary(spec, result)


def sim_summary(spec: RunSpec, result: EngineResult) -> dict:
    """summary.json of an engine run: the run's metrics plus `timeouts`."""
    summary = summarise(spec.scenario, result.log.arrays(), strategy=spec.strategy, seed=spec.seed,
                        wall_time=result.wall_time)
    # Each supervisor counts, per agent, the deployments its mode machine ended by the tracking timeout.
    summary["timeouts"] = sum(tr.timeouts for s in result.supervisors for tr in s.tracks)
    return summary


def run_sim(scenario: str, *, seed: int | None, strategy: str, planner: str | None, out: str | None,
            figures: bool = True, quiet: bool = False) -> int:
    spec = resolve_run(scenario, seed=seed, strategy=strategy, planner=planner)
    sc = spec.scenario
    run_dir = make_run_dir(out, sc.name, strategy, spec.seed)
    progress = Progress(sc.run.t_max, sc.run.goal, enabled=not quiet)
    try:
        result, summary = simulate(spec, progress=progress)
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
