"""``supcov bench speed``: how fast the in-process engine runs, and that no tick costs O(grid).

Two measurements side by side in one run, medians over ``repeat`` runs:

1. the full ``default`` scenario: simulated seconds per wall second (the target is ≥ 100), and per
   CPU second of this process (on a shared host the wall time also counts the other users' turns
   on the cores; the CPU time does not);
2. the two forms of the agents' step side by side, alternated run by run on the first ``ticks`` ticks
   of ``default`` (CPU time of this process per tick, and its ratio to the first): the step in (2,)
   numpy arrays (agent/vector_core.py, the code before the float step) and the step in Python floats
   (what the engine and every agent process run).  Both give the same run to the bit
   (tests/agent/test_float_step.py);
3. the same 4 agents for a fixed number of ticks on square domains of side 40, 80 and 160 m
   (grids of 25,600 to 409,600 cells): wall time per tick and its ratio to the 40 m domain.
   Ticks cost about the same whatever the grid size, because sensing, e and the covered
   fraction are updated on windows around the agents; only replanning scans the grid.
"""

from __future__ import annotations

import re
import statistics
import time

from supcov.app.engine import Engine
from supcov.scenario import load_scenario, parse_scenario


def _scaled_default(side: float) -> str:
    """default.toml with a square domain of ``side`` m, supervisor in the middle, r_p/R_p scaled."""
    text = load_scenario("default").source
    half = side / 2
    r_p = half * 2 ** 0.5 - 1.5  # keeps every cell within r_p + R/2 of the centre
    text = text.replace("bounds = [0.0, 0.0, 40.0, 40.0]", f"bounds = [0.0, 0.0, {side}, {side}]")
    text = re.sub(r"r_p = 26\.5 ", f"r_p = {r_p:.2f} ", text)
    text = re.sub(r"R_p = 30\.0 ", f"R_p = {r_p + 3.5:.2f} ", text)
    return text.replace("[[20.0, 20.0]]", f"[[{half}, {half}]]").replace("center = [20.0, 20.0]",
                                                                          f"center = [{half}, {half}]")


def host_reference_us() -> float:
    """Best time of np.exp over one 33 × 33 sensing window (µs): how fast this host is right now.

    Shared machines change speed by up to 2× over minutes; quote it with the factors so
    they can be compared (about 1.2 µs on the project's 2-core machines when quiet).
    """
    import timeit

    import numpy as np

    a = np.random.default_rng(0).random((33, 33))
    return min(timeit.repeat(lambda: np.exp(a), number=20000, repeat=5)) / 20000 * 1e6


def run_speed_bench(repeat: int = 3, ticks: int = 2000) -> int:
    print(f"host reference: np.exp on a 33×33 window takes {host_reference_us():.2f} µs")
    sc = load_scenario("default")
    factors, cpu_factors = [], []
    for _ in range(repeat):
        cpu0 = time.process_time()
        res = Engine(sc).run()
        cpu = time.process_time() - cpu0
        factors.append(res.ticks * sc.run.dt / res.wall_time)
        cpu_factors.append(res.ticks * sc.run.dt / cpu)
    print(f"default, full run ({res.ticks} ticks): {statistics.median(factors):.0f}× real time "
          f"(median of {repeat}; runs: {', '.join(f'{f:.0f}' for f in factors)})")
    print(f"default, per CPU second of this process: {statistics.median(cpu_factors):.0f}× "
          f"(median of {repeat}; runs: {', '.join(f'{f:.0f}' for f in cpu_factors)})")
    paths = (("agent step in (2,) arrays (before)", {"reference": True}),
             ("agent step in floats (now)", {}))
    cpu: dict[str, list[float]] = {name: [] for name, _ in paths}
    for _ in range(repeat):  # alternated, so that a change of the host's speed weighs on every path alike
        for name, kw in paths:
            eng = Engine(sc, **kw)
            cpu0 = time.process_time()
            eng.run(max_ticks=ticks)
            cpu[name].append((time.process_time() - cpu0) / ticks)
    first = statistics.median(cpu[paths[0][0]])
    print(f"\n{'path of the agents':<36} {'CPU µs/tick':>11} {'× before':>8} {'× real time/CPU s':>17}"
          f"   (default, first {ticks} ticks, median of {repeat}, alternated)")
    for name, _ in paths:
        per_tick = statistics.median(cpu[name])
        print(f"{name:<36} {per_tick * 1e6:>11.0f} {per_tick / first:>8.2f} {sc.run.dt / per_tick:>17.0f}")
    rows = []
    for side in (40.0, 80.0, 160.0):
        s = parse_scenario(_scaled_default(side), origin=f"default scaled to {side:g} m")
        per_tick = []
        for _ in range(repeat):
            eng = Engine(s)
            start = time.perf_counter()
            eng.run(max_ticks=ticks)
            per_tick.append((time.perf_counter() - start) / ticks)
        rows.append((side, int(side / s.domain.cell) ** 2, statistics.median(per_tick)))
    base = rows[0][2]
    print(f"\n{'domain':>10} {'cells':>9} {'µs/tick':>9} {'× 40 m':>7}   ({ticks} ticks, 4 agents, median of {repeat})")
    for side, cells, t in rows:
        print(f"{side:>8.0f} m {cells:>9,} {t * 1e6:>9.0f} {t / base:>7.2f}")
    return 0
