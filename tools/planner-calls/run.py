"""Per-call time of the ``nearest``/``partition`` planners, the block search against the whole-grid code.

Runs the ``supcov bench distributed`` scenario for N agents in process (supcov's Engine), records the
context of every plan call the supervisor makes, then times each call with the planners' block search
(supcov.planners) and with the whole-grid code they replaced (the reference of
tests/supervisor/test_planner_local.py), best of ``--repeat`` per call, and checks every pair of
targets is equal bit for bit. Run from the checkout, in its virtualenv:

    python tools/planner-calls/run.py --agents 64 --ticks 600 --planner nearest
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "supervisor"))

import supervisor.core as core  # noqa: E402
from supcov import planners  # noqa: E402
from supcov.app.bench_distributed import scenario_text  # noqa: E402
from supcov.app.engine import Engine  # noqa: E402
from supcov.scenario import parse_scenario  # noqa: E402
from test_planner_local import whole_grid_nearest, whole_grid_partition  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=64)
    ap.add_argument("--ticks", type=int, default=600)
    ap.add_argument("--planner", choices=("nearest", "partition"), default="nearest")
    ap.add_argument("--repeat", type=int, default=3)
    ns = ap.parse_args()
    sc = parse_scenario(scenario_text(ns.agents, ns.ticks), origin="bench scenario").with_planner(ns.planner)
    calls = []
    real = core.PlanContext

    def recording(**kw):
        ctx = real(**kw)
        calls.append(copy.deepcopy(ctx))
        return ctx

    core.PlanContext = recording
    t0 = time.perf_counter()
    Engine(sc, seed=sc.run.seed, strategy="supervised").run()
    run_s = time.perf_counter() - t0
    core.PlanContext = real
    new = planners.nearest if ns.planner == "nearest" else planners.partition
    old = whole_grid_nearest if ns.planner == "nearest" else whole_grid_partition
    t_old, t_new = [], []
    for ctx in calls:
        for fn, out in ((old, t_old), (new, t_new)):
            best = float("inf")
            for _ in range(ns.repeat):
                t = time.perf_counter()
                got = fn(ctx)
                best = min(best, time.perf_counter() - t)
            out.append(best)
        a, b = old(ctx), new(ctx)
        if not ((a is None and b is None) or (a is not None and b is not None and a.tobytes() == b.tobytes())):
            print(f"DIFFERENT targets: whole grid {a}, block {b}", file=sys.stderr)
            return 1
    ref = min(timeit_exp() for _ in range(5))
    print(f"{ns.planner}, {ns.agents} agents, {ns.ticks} ticks in process ({run_s:.1f} s): {len(calls)} plan calls, "
          f"every target equal bit for bit; grid {sc.domain.bounds if hasattr(sc, 'domain') else ''}")
    for name, ts in (("whole grid", t_old), ("block search", t_new)):
        ts = np.array(ts) * 1e3
        print(f"  {name:12s} ms per call: median {np.median(ts):.2f}, mean {ts.mean():.2f}, max {ts.max():.2f}, "
              f"total {ts.sum():.0f}")
    print(f"  host reference (np.exp, 33x33) {ref * 1e6:.2f} µs")
    return 0


def timeit_exp() -> float:
    x = np.random.default_rng(0).random((33, 33))
    t = time.perf_counter()
    for _ in range(100):
        np.exp(x)
    return (time.perf_counter() - t) / 100


if __name__ == "__main__":
    sys.exit(main())
