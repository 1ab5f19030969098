"""Another team's coverage increments: no more sensing than that team's agents can have done.

A supervisor merges its peers' increments into its own field.  Before the gate, an increment of
any size (negative too) on a peer's key was merged: one "all covered" window from a rogue peer —
with ``--secure`` the holder of that team's supervisor certificate, on a plain bus anyone — ended
this team's task at once.  The gate (``supcov/plausible.py``, ``IncrementGate``) charges every
window the least agent-seconds of sensing it needs and refuses a peer that spends more than its
agents have had.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from supcov.app.engine import Engine
from supcov.mcap_io import read_records
from supcov.messages import CoverageIncrement
from supcov.plausible import IncrementGate, kernel_lattice_sum
from supcov.scenario import load_scenario, make_grid
from supcov import wire

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "supcov" / "app"))
from test_hostile_bus import Attacker  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data"
TWO_TEAMS = DATA / "tiny-two-teams.toml"


def _gate(sc) -> IncrementGate:
    grid = make_grid(sc)
    return IncrementGate({t.name: t.size for t in sc.teams}, sc.sensor.M, sc.sensor.R, grid.h, grid.shape, sc.run.dt)


def test_the_kernel_lattice_sum_is_the_discs_volume_in_cells():
    # ∫ (1 − d²/R²)² dA = πR²/3; in cells of h², for R ≫ h the lattice sum is that to within a cell or so.
    for r, h in [(4.0, 0.25), (2.0, 0.1), (1.0, 0.25)]:
        cont = math.pi * r * r / 3 / (h * h)
        assert abs(kernel_lattice_sum(r, h) - cont) < 0.02 * cont + 1.0


@pytest.mark.timeout(120)
def test_every_genuine_increment_passes_and_forged_ones_are_refused():
    sc = load_scenario(str(TWO_TEAMS))
    gate = _gate(sc)
    eng = Engine(sc)
    seen, refused = [0], []

    def tap(key, msg):
        if isinstance(msg, CoverageIncrement):
            why = gate.judge(msg.team, msg.k, msg.t, msg.windows)
            if why is not None:
                refused.append((msg.k, why))
            gate.accept(msg.team, msg.windows)
            seen[0] += 1

    eng.bus.tap(tap)
    eng.run(max_ticks=200)   # 10 s: agents sensing at full power most of the time
    assert seen[0] > 350 and refused == []
    t = 200 * sc.run.dt
    # The budget is not slack: a genuine team spends most of its agent-seconds (it senses most of the time).
    assert gate.spent["t1"] > 0.6 * 2 * t

    grid = make_grid(sc)
    everything = [(0, 0, np.full(grid.shape, 10.0))]
    assert "agent-seconds" in gate.judge("t1", 200, t, everything)
    assert gate.judge("t1", 200, t, [(0, 0, -np.ones((3, 3)))]) == "negative sensing"
    assert "outside the grid" in gate.judge("t1", 200, t, [(grid.shape[0] - 2, 0, np.zeros((3, 3)))])
    three = [(0, 0, np.zeros((1, 1)))] * 3
    assert "2 agents" in gate.judge("t1", 200, t, three)
    # What is left of the budget can still be spent (n perfect sensors): the gate bounds, it does not judge intent.
    small = [(10, 10, np.full((4, 4), 0.01))]
    assert gate.judge("t1", 200, t, small) is None


@pytest.mark.timeout(300)
def test_a_forged_all_covered_increment_of_another_team_does_not_end_this_team(tmp_path):
    """Live: before the gate, team t0's supervisor merged the forgery and reported done at t ≈ 1 s."""
    sc_file = tmp_path / "short.toml"
    sc_file.write_text(TWO_TEAMS.read_text().replace("t_max = 600.0", "t_max = 4.0"))
    run = Attacker(tmp_path, scenario=str(sc_file))
    grid = make_grid(run.sc)
    run.wait_tick(10)
    k = first = run.poll()
    log_path = run.dir / "logs" / "supervisor-t0.log"
    last = round(run.sc.run.t_max / run.dt)
    # Ahead of the genuine increments of the coming ticks (a tick's first increment is the one merged; a
    # forgery after it is dropped as a repeat), again for the newest tick until t0's supervisor has judged one.
    # The attacker's view of the newest tick lags behind the run's on a starved host, so one forgery a
    # round goes 30 ticks ahead too: nothing genuine can be there yet, and it is judged for sure.
    deadline = time.monotonic() + 120
    while run.proc.poll() is None and time.monotonic() < deadline and "agent-seconds" not in log_path.read_text():
        for kk in sorted({*range(k + 2, k + 6), min(k + 30, last)}):
            run.put(CoverageIncrement(t=kk * run.dt, k=kk, team="t1", windows=[(0, 0, np.full(grid.shape, 10.0))]))
        time.sleep(0.05)  # pacing of the forgeries, not a synchronisation
        k = max(k, run.poll())
    code, out, err = run.finish()
    k = first
    statuses = []
    ctx = wire.WireContext.from_scenario(run.sc)
    for rec in read_records(run.dir / "run.mcap"):
        if rec.key == run.keys.status("t0"):
            msg, _ = wire.decode("status", rec.payload, ctx)
            statuses.append(msg)
    assert statuses and max(s.k for s in statuses) >= k + 20, "the run did not go on past the forgeries"
    assert not any(s.done for s in statuses), [s for s in statuses if s.done][:1]
    assert max(s.covered_fraction for s in statuses) < 0.5
    s = run.summary()
    assert not s["goal_reached"]
    assert code == 1
    # At least one forgery landed ahead of the genuine increment of its tick and was judged and refused (one
    # landing after it is dropped as a repeat, unjudged): without that, the test would prove nothing.
    log = (run.dir / "logs" / "supervisor-t0.log").read_text()
    assert "agent-seconds" in log, log[-3000:]
    assert s["implausible_messages"] >= 1
