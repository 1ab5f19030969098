"""The world refuses a team's ``done`` that its robots' own paths rule out (world/donegate.py).

With ``--secure`` only a team's supervisor may publish its status, but the holder of that certificate
can say ``done`` at any tick; before the gate the world took it and ended the run at once (refuted only
afterwards, by the done check).  The gate's bound B — every robot's sensing at full intensity along the
world's control-point path — must never be below what a genuine supervisor can have integrated (else
a genuine ``done`` is refused and lockstep stops being ``supcov sim``), and must be tight enough to
refuse an early one.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from supcov.app.engine import Engine
from supcov.field import segment_increment
from supcov.scenario import make_grid, make_importance, parse_scenario
from world.donegate import DoneGate

DATA = Path(__file__).resolve().parents[1] / "data"


def scenario(name: str, goal: float, e_goal: float = 0.0):
    text = (DATA / f"{name}.toml").read_text().replace("goal = 0.999", f"goal = {goal}")
    return parse_scenario(text.replace("e_goal = 0.0", f"e_goal = {e_goal}"), origin=name)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("radius, classes, spread", [(4.0, 4, 3.0), (4.0, 1, 3.0), (40.0, 4, 3.0), (40.0, 4, 60.0)],
                         ids=["4x4-classes", "one-class", "sensor-wider-than-the-margin", "samples-moved-onto-the-lattice"])
def test_the_bound_is_at_least_every_full_power_segment_a_supervisor_can_integrate(monkeypatch, radius, classes,
                                                                                    spread):
    """B ≥ Σ segment_increment(s = 1) of the same per-tick segments, in every cell, for walks that leave the
    grid and jump (several sub-steps); and B is no trivial bound (within 10 % of it in total).  Also with one
    sub-cell class (a huge grid's) and with a sensor that reaches beyond the lattice's margin (R = 40 m on a
    16 m grid, whose margin is capped at the grid's size), with samples far beyond it moved onto the lattice."""
    import world.donegate as dg

    if classes == 1:
        monkeypatch.setattr(dg, "MAX_BINS", 1)
    sc = parse_scenario((DATA / "tiny.toml").read_text().replace("R = 4.0 ", f"R = {radius} "), origin="tiny")
    grid = make_grid(sc)
    gate = DoneGate(sc, grid, make_importance(sc, grid))
    assert gate.q == classes and (radius < 10 or gate.pad < gate.reach)
    rng = np.random.default_rng(7)
    n, ticks = 6, 600
    p = rng.uniform(-spread, 16.0 + spread, size=(n, 2))       # the grid is [0, 16]²: some start outside it
    exact = np.zeros(grid.shape)
    prev = None
    for k in range(ticks):
        p = p + rng.normal(0.0, 0.05, size=(n, 2))
        if k % 97 == 50:
            p[k % n] += rng.uniform(-2.0, 2.0, size=2)   # a jump of a few sub-steps (R/8 = 0.5 m)
        gate.observe(k, p)
        if prev is not None:
            for i in range(n):
                win, inc = segment_increment(grid, prev[i], p[i], 1.0, 1.0, sc.run.dt, sc.sensor.M, sc.sensor.R)
                if inc is not None:
                    exact[win.index] += inc
        prev = p.copy()
    b = gate.bound()
    assert exact.max() > sc.coverage.a_star   # the walks did cover ground
    assert (b >= exact).all(), float((b - exact).min())
    # Measured: 1.03, 1.12 (one class: a cell-wide box), 1.001; samples 60 m out, moved onto the lattice 16 m
    # out, sense far more there than they did (31 times in all): still a bound, only a looser one.
    if spread < 10:
        assert b.sum() <= (1.10 if classes == 4 else 1.25) * exact.sum()


def test_the_gate_of_the_largest_grid_a_scenario_may_have_stays_small():
    """2²² cells (the scenario limit, hostile-bus.md): one sub-cell class, tens of MiB, not a GiB."""
    from supcov.grid import Grid

    sc = scenario("tiny", 0.999)
    grid = Grid(0.0, 0.0, 2048.0, 2048.0, 1.0)   # (a scenario this large fails other checks first)
    assert grid.nx * grid.ny == 1 << 22
    gate = DoneGate(sc, grid, np.ones(grid.shape))
    assert gate.q == 1
    assert gate.hist.nbytes + gate._stamps.nbytes < 100 * 2 ** 20


def test_the_judge_refuses_short_allows_met_and_a_gap_leaves_it_blind():
    sc = scenario("tiny", 0.5)
    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    gate = DoneGate(sc, grid, phi, slack=0.0)
    still = np.array([[8.0, 8.0]])
    for k in range(10):
        gate.observe(k, still)
    why = gate.judge("t0")
    assert why is not None and "short of the goal 0.5" in why
    assert gate.judge("t0") == why   # judged again only a second of simulated time later
    # Three passes along the square at 0.5 m/s, rows 5.5 m apart: that covers well over half of it.
    k = 10
    for y in (2.5, 8.0, 13.5):
        for x in np.arange(0.0, 16.0, 0.1):
            for _ in range(4):
                gate.observe(k, np.array([[x, y]]))
                k += 1
    assert gate.stats()[0] >= 0.5
    assert gate.judge("t0") is None and gate.judge("t1") is None
    # ... and a gate that missed ticks (a restarted world) cannot refute.
    blind = DoneGate(sc, grid, phi)
    blind.observe(500, still)
    assert blind.blind and blind.judge("t0") is None


def test_an_error_goal_counts_as_for_the_supervisor():
    """With e_goal, a done is possible once B's error is at most e_goal (e only falls as A grows)."""
    sc = scenario("tiny", 0.999, e_goal=1e9)
    grid = make_grid(sc)
    gate = DoneGate(sc, grid, make_importance(sc, grid), slack=0.0)
    gate.observe(0, np.array([[8.0, 8.0]]))
    assert gate.judge("t0") is None


def lying(eng: Engine, teams: set[str], lie_from: int) -> None:
    """Make the engine's supervisors of ``teams`` say done from tick ``lie_from`` on (what a compromised one sends)."""
    for sup in eng.supervisors:
        if sup.team not in teams:
            continue
        real = sup.step

        def step(t, k, real=real):
            out = real(t, k)
            if k >= lie_from:
                out.status = dataclasses.replace(out.status, done=True, covered_fraction=1.0)
            return out

        sup.step = step


@pytest.mark.timeout(120)
def test_a_supervisors_early_done_does_not_end_the_run():
    """Before: the engine (like the world process) ended tiny at the liar's tick 200 (10 s; T_LB for the goal
    0.8 is 12.4 s… of the least area, here ~6 s).  Now the run goes on until the robots' paths allow it."""
    sc = scenario("tiny", 0.8)
    honest = Engine(sc)
    res = honest.run()
    assert honest.done_refused == 0
    t_honest = res.ticks
    eng = Engine(sc)
    lying(eng, {"t0"}, 200)
    res = eng.run()
    assert res.ticks > 200 + 40, "the liar's done ended the run"
    assert eng.done_refused > 0
    assert any("t0's done refused" in e and "short of the goal 0.8" in e for e in eng.events), eng.events
    # The bound passed the goal (that is when the liar's done was taken), no later than the honest end + a rejudge.
    frac, _ = eng.gate.stats()
    assert frac >= 0.8
    assert res.ticks <= t_honest + 21


@pytest.mark.timeout(120)
def test_genuine_dones_of_two_teams_are_never_refused():
    """Each team's field is its own sensing plus its peer's increments: B, every robot's, bounds both."""
    sc = scenario("tiny-two-teams", 0.9)
    eng = Engine(sc)
    res = eng.run()
    assert all(s.done for s in eng._status.values()) and res.ticks < int(sc.run.t_max / sc.run.dt)
    assert eng.done_refused == 0, eng.events


def _walk(n: int, ticks: int, seed: int = 3):
    """Control points (N, 2) m of ``ticks`` ticks: a random walk over tiny's 16 m square, some of it outside."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 16.0, size=(n, 2))
    out = []
    for _ in range(ticks):
        p = p + rng.normal(0.0, 0.05, size=(n, 2))
        out.append(p.copy())
    return out


@pytest.mark.timeout(60)
@pytest.mark.parametrize("cut", [0, 1, 137, 200, 201, 455])
def test_the_gate_restored_from_a_checkpoint_judges_as_the_one_that_never_stopped(cut):
    """A world checkpoints its gate at the start of tick ``cut`` (before observing it), is killed, and a new world
    restores it from the pickled checkpoint: from then on both hold the same histogram bit for bit and give the
    same judgement of the same liar's done, tick by tick (refusals, the rejudge pause and the final allowance).
    Cuts at 0, mid-copy, on and just after a histogram copy (every SNAPSHOT_EVERY ticks), and after two."""
    import pickle

    import world.donegate as dg

    sc = scenario("tiny", 0.5)
    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    path = _walk(3, 700)
    still = DoneGate(sc, grid, phi, slack=0.0)
    for k in range(cut):
        still.observe(k, path[k])
        if k % 50 == 7:
            still.judge("t0")   # refusals before the cut: their pause must carry over
    # What the world writes: the state into the tick's checkpoint, the histogram's copy into a file of its own.
    gen, snap = still.snapshot()
    ckpt = pickle.loads(pickle.dumps({"gate": still.state(), "copy": snap}, protocol=pickle.HIGHEST_PROTOCOL))
    assert len(ckpt["gate"]["tail"]) <= dg.SNAPSHOT_EVERY and ckpt["gate"]["snap_gen"] == gen
    restarted = DoneGate(sc, grid, phi, slack=0.0)
    assert restarted.restore(ckpt["gate"], ckpt["copy"]) is None
    assert np.array_equal(restarted.hist, still.hist) and restarted.k == still.k
    verdicts = {"still": [], "restarted": []}
    for k in range(cut, len(path)):
        for gate, name in ((still, "still"), (restarted, "restarted")):
            gate.observe(k, path[k])
            verdicts[name].append(gate.judge("t0"))
    assert not restarted.blind
    assert np.array_equal(restarted.hist, still.hist)
    assert verdicts["restarted"] == verdicts["still"]
    assert any(v is not None for v in verdicts["still"]), "the liar was never refused: the test judges nothing"
    assert restarted.stats() == still.stats()


def test_a_checkpoint_without_the_gate_or_of_another_version_restores_a_gate_that_takes_every_done():
    sc = scenario("tiny", 0.999)
    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    still = np.array([[8.0, 8.0]])
    good = DoneGate(sc, grid, phi, slack=0.0)
    for k in range(20):
        good.observe(k, still)
    assert good.judge("t0") is not None   # a gate that saw the ticks refuses this done ...
    _, snap = good.snapshot()
    other = dict(good.state(), version=good.state()["version"] + 1)
    for st, copy, why in ((None, None, "has no done gate"), (other, snap, "of version"),
                          (dict(good.state(), shape=(1, 1)), snap, "another lattice"),
                          (good.state(), None, "histogram copy 1 is lost")):
        gate = DoneGate(sc, grid, phi, slack=0.0)
        assert why in gate.restore(st, copy)
        gate.observe(20, still)
        assert gate.blind and gate.judge("t0") is None   # ... one restored without its state cannot


def test_the_checkpointed_gate_of_the_default_scenario_is_bounded():
    """A tick's checkpoint carries at most SNAPSHOT_EVERY ticks of control points, whatever the run's length; the
    histogram's copy (a file of its own, rewritten every SNAPSHOT_EVERY ticks) is sparse while that is smaller
    and never more than the dense q² × lattice × 8 bytes (4.8 MB on default)."""
    import pickle

    import world.donegate as dg
    from supcov.scenario import load_scenario

    sc = load_scenario("default")
    grid = make_grid(sc)
    gate = DoneGate(sc, grid, make_importance(sc, grid))
    n = 10
    for k, p in enumerate(_walk(n, 2 * dg.SNAPSHOT_EVERY + 1)):
        gate.observe(k, p * 2.5)
        assert len(pickle.dumps(gate.state())) <= dg.SNAPSHOT_EVERY * (16 * n + 64) + 4096
    assert len(pickle.dumps(gate.snapshot()[1])) < 64 * 1024   # a short walk: a few thousand bins, sparse
    gate.hist[:] = 1.0                # every bin sensed: the dense copy is the worst case
    worst = len(pickle.dumps(gate._snapshot()))
    assert gate.hist.nbytes == 4_817_408 and worst <= gate.hist.nbytes + 4096, worst


def test_the_state_directory_keeps_a_side_file_whole_and_checks_it(tmp_path):
    """The world's histogram copies: written whole or not at all, refused when torn or not the one named."""
    from supcov.checkpoint import Identity, StateDir

    store = StateDir(tmp_path, Identity("r", "world", "", "0" * 64, 1, "s", "lockstep", 3))
    crc = store.put_blob("gate.3", b"abc" * 1000)
    assert store.get_blob("gate.3", crc) == b"abc" * 1000
    store.blob_path("gate.3").write_bytes(b"abc" * 999)    # torn
    assert store.get_blob("gate.3", crc) is None
    store.drop_blob("gate.3")
    store.drop_blob("gate.3")                              # already gone: nothing to do
    assert store.get_blob("gate.3", crc) is None and not list(tmp_path.glob("*.tmp"))
