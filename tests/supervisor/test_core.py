"""Supervisor core: mode machine, integration, done detection, lost agents, team exchange (method §1, §5, §8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supcov.field import segment_increment
from supcov.messages import AgentPose
from supcov.reference import MinJerk, minjerk_duration
from supcov.scenario import load_scenario, make_grid, make_importance, parse_scenario
from supcov.transition import Mode, gamma
from supervisor.core import SupervisorCore

SC = load_scenario("default")
GRID = make_grid(SC)
PHI = make_importance(SC, GRID)
TEAM = SC.teams[0].name
DT = SC.run.dt
TAU = SC.transition.tau_gamma
PO = SC.policy
A_STAR = SC.coverage.a_star
CENTRES = GRID.centres()
PS = np.asarray(SC.teams[0].supervisor.path[0])
HOLE = (np.array([16.0, 16.0]), 2.0)   # uncovered ground ~4.4 m from the stuck agent at (12, 21)


def make(sc=SC, strategy="supervised", team=None, peers=None):
    grid = make_grid(sc)
    sup = SupervisorCore(sc, team or sc.teams[0].name, strategy, grid, make_importance(sc, grid), peers=peers)
    sup.initial()
    return sup


def pose(i, k, p, lhat=0.5, sense=1.0, team=TEAM, dt=DT, mode=Mode.COVERAGE):
    return AgentPose(t=k * dt, k=k, team=team, agent=i, p=np.asarray(p, dtype=float), theta=0.0, mode=mode,
                     gamma=1.0, sense=sense, u=np.zeros(2), lhat=lhat)


def covered_except(*holes):
    """A ≥ A* everywhere except disks (centre, radius) where A = 0."""
    a = np.full(GRID.shape, 1.01 * A_STAR)
    for c, r in holes:
        a[((CENTRES - c) ** 2).sum(-1) <= r * r] = 0.0
    return a


def guidance_of(out, i):
    return next(g for g in out.guidance if g.agent == i)


def uncovered_points(sup):
    mask = (sup.phi > 0) & (sup.field.a < A_STAR)
    return CENTRES[mask]


# --- Boolean condition 1: stuck → TO_TRACKING ---------------------------------------------

def test_stuck_for_tau_stuck_starts_a_deployment():
    sup = make()
    p = np.array([12.0, 21.0])
    sup.field.load(covered_except((np.array([20.0, 8.0]), 3.0), (np.array([5.0, 35.0]), 2.0)))
    n_stuck = int(round(PO.tau_stuck / DT))
    outs = []
    for k in range(n_stuck + 1):
        sup.on_pose(pose(0, k, p, lhat=0.2 * PO.eps_stuck, sense=0.0))
        outs.append(sup.step(k * DT, k))
    for out in outs[:-1]:
        assert guidance_of(out, 0).mode == Mode.COVERAGE and guidance_of(out, 0).reference is None
    g = guidance_of(outs[-1], 0)
    t_s = n_stuck * DT
    assert g.mode == Mode.TO_TRACKING and g.t_switch == pytest.approx(t_s)
    ref = g.reference
    assert isinstance(ref, MinJerk)
    assert np.allclose(ref.p0, p)                           # starts where the agent is ...
    assert ref.t0 == pytest.approx(t_s + TAU)               # ... held there during the γ ramp
    dist = float(np.hypot(*(np.asarray(ref.p1) - p)))
    assert ref.duration == pytest.approx(minjerk_duration(dist, PO.v_ref, PO.t_min))
    # The target is the nearest uncovered cell (φ > 0), here inside B(p_s, r_p).
    pts = uncovered_points(sup)
    assert np.linalg.norm(pts - p, axis=1).min() == pytest.approx(dist, abs=1e-9)
    assert np.linalg.norm(np.asarray(ref.p1) - PS) <= SC.proximity.r_p + 1e-9


def test_stuck_timer_restarts_when_lhat_recovers_and_nan_never_counts():
    sup = make()
    p = np.array([12.0, 21.0])
    sup.field.load(covered_except(HOLE))
    eps = PO.eps_stuck
    n = int(round(PO.tau_stuck / DT))
    # Below ε for almost τ_stuck, one tick above, then below again: the timer restarts.
    lhats = [0.5 * eps] * (n - 1) + [2 * eps] + [0.5 * eps] * n + [0.5 * eps]
    modes = []
    for k, lh in enumerate(lhats):
        sup.on_pose(pose(0, k, p, lhat=lh, sense=0.0))
        modes.append(guidance_of(sup.step(k * DT, k), 0).mode)
    first = modes.index(Mode.TO_TRACKING)
    assert first == n + n      # restarted at tick n, switched τ_stuck later
    # An unknown ℓ̂ (NaN: not evaluated) never counts as stuck.
    sup2 = make()
    sup2.field.load(covered_except(HOLE))
    for k in range(3 * n):
        sup2.on_pose(pose(0, k, p, lhat=math.nan, sense=0.0))
        assert guidance_of(sup2.step(k * DT, k), 0).mode == Mode.COVERAGE


# --- the whole cycle ------------------------------------------------------------------------

def drive_cycle(sup, position_during_tracking, n_ticks, p_start=(12.0, 21.0), dt=DT, keep_outputs=False):
    """Stuck agent 0; during TO_TRACKING/TRACKING its reported position is ``position_during_tracking(t, ref)``."""
    p = np.asarray(p_start, dtype=float)
    rows = []   # (k, t, mode, t_switch, reference, events)
    ref = None
    for k in range(n_ticks):
        t = k * dt
        mode = rows[-1][2] if rows else Mode.COVERAGE
        if ref is not None and mode in (Mode.TO_TRACKING, Mode.TRACKING):
            p = np.asarray(position_during_tracking(t, ref), dtype=float)
        lhat = 0.1 * PO.eps_stuck if mode == Mode.COVERAGE and ref is None else 0.5
        sup.on_pose(pose(0, k, p, lhat=lhat, sense=0.0, dt=dt))
        out = sup.step(t, k)
        g = guidance_of(out, 0)
        if g.reference is not None:
            ref = g.reference
        rows.append((k, t, g.mode, g.t_switch, g.reference, out.events) + ((out,) if keep_outputs else ()))
    return rows


def transitions(rows):
    return [(r[0], r[2]) for n, r in enumerate(rows) if n == 0 or r[2] != rows[n - 1][2]]


def test_full_cycle_with_perfect_tracking():
    sup = make()
    sup.field.load(covered_except(HOLE))
    rows = drive_cycle(sup, lambda t, ref: ref.at(t)[0], 600)
    tr = transitions(rows)
    assert [m for _, m in tr[:5]] == [Mode.COVERAGE, Mode.TO_TRACKING, Mode.TRACKING, Mode.TO_COVERAGE,
                                      Mode.COVERAGE]
    (k1, _), (k2, _), (k3, _), (k4, _) = tr[1:5]
    t1, t2, t3, t4 = (rows[k][1] for k in (k1, k2, k3, k4))
    ref = rows[k1][4]
    # TO_TRACKING lasts τ_γ; TRACKING's switch time is the end of the ramp.
    assert t2 == pytest.approx(t1 + TAU) and rows[k2][3] == pytest.approx(t1 + TAU)
    # Arrival is checked only once the reference has ended: the first tick at or after t0 + T.
    assert t3 >= ref.t_end - 1e-9 and t3 < ref.t_end + DT
    assert rows[k3][3] == pytest.approx(t3)
    assert t4 == pytest.approx(t3 + TAU) and rows[k4][3] == pytest.approx(t3 + TAU)
    assert sup.tracks[0].target is None and sup.tracks[0].timeouts == 0
    assert not any("timed out" in e for r in rows for e in r[5])


def test_early_arrival_waits_for_the_reference_end():
    sup = make()
    sup.field.load(covered_except(HOLE))
    rows = drive_cycle(sup, lambda t, ref: ref.p1, 600)   # teleported onto the target at once
    tr = dict((m, k) for k, m in reversed(transitions(rows)))
    ref = rows[tr[Mode.TO_TRACKING]][4]
    assert rows[tr[Mode.TO_COVERAGE]][1] >= ref.t_end - 1e-9
    assert rows[tr[Mode.TO_COVERAGE]][1] < ref.t_end + DT


@pytest.mark.parametrize("offset, arrives", [(0.9, True), (1.1, False)])
def test_arrival_tolerance_delta(offset, arrives):
    sup = make()
    sup.field.load(covered_except(HOLE))
    rows = drive_cycle(sup, lambda t, ref: np.asarray(ref.at(t)[0]) + (0.0, offset * PO.delta), 600)
    tr = dict((m, k) for k, m in reversed(transitions(rows)))
    ref = rows[tr[Mode.TO_TRACKING]][4]
    t_back = rows[tr[Mode.TO_COVERAGE]][1]
    if arrives:
        assert t_back < ref.t_end + DT
    else:
        assert t_back >= ref.t_end + PO.timeout - 1e-9


def test_unreachable_target_times_out_back_to_coverage():
    sup = make()
    sup.field.load(covered_except(HOLE))
    rows = drive_cycle(sup, lambda t, ref: ref.p0, 900)   # blocked: never leaves its start
    tr = transitions(rows)
    assert [m for _, m in tr[:5]] == [Mode.COVERAGE, Mode.TO_TRACKING, Mode.TRACKING, Mode.TO_COVERAGE,
                                      Mode.COVERAGE]
    k3 = tr[3][0]
    ref = rows[tr[1][0]][4]
    assert rows[k3][1] >= ref.t_end + PO.timeout - 1e-9 and rows[k3][1] < ref.t_end + PO.timeout + DT
    assert any("timed out" in e for e in rows[k3][5])
    assert sup.tracks[0].timeouts == 1


@pytest.mark.parametrize("shape", ["smoothstep", "quintic"])
@pytest.mark.parametrize("tau", [1.0, 0.93])
def test_gamma_seen_by_the_agent_is_continuous_through_a_cycle(shape, tau):
    """The agent evaluates γ at tick k from the guidance of tick k − 1 (architecture §3): with the supervisor's
    switch times, γ never moves faster than the ramp's peak slope, even when τ_γ is not a whole number of ticks."""
    text = SC.source.replace("tau_gamma = 1.0 ", f"tau_gamma = {tau} ").replace(
        'shape = "smoothstep"', f'shape = "{shape}"')
    sc = parse_scenario(text)
    assert sc.transition.tau_gamma == tau and sc.transition.shape == shape
    sup = make(sc)
    sup.field.load(covered_except(HOLE))
    rows = drive_cycle(sup, lambda t, ref: ref.at(t)[0], 600)
    assert [m for _, m in transitions(rows)[:5]] == [1, 2, 3, 4, 1]
    g = [gamma(rows[k - 1][2], rows[k - 1][3], rows[k][1], tau, shape) for k in range(1, len(rows))]
    slope = {"smoothstep": 1.5, "quintic": 30 / 16}[shape]
    assert max(abs(b - a) for a, b in zip(g, g[1:])) <= slope * DT / tau + 1e-12
    assert min(g) == 0.0 and max(g) == 1.0


def test_patches_go_to_covering_agents_only():
    sup = make()
    sup.field.load(covered_except(HOLE))
    p = np.array([30.0, 30.0])
    sup.on_pose(pose(1, 0, p))
    out = sup.step(0.0, 0)
    patch = next(pt for pt in out.patches if pt.agent == 1)
    radius = SC.sensor.R + SC.robot.v_max * PO.patch_period + PO.patch_margin
    win = GRID.disk_window(*p, radius)
    assert (patch.i0, patch.j0, patch.a.shape) == (win.i0, win.j0, win.shape)
    assert np.array_equal(patch.a, sup.field.a[win.index]) and patch.epoch == 0.0
    # During a deployment: a patch every tick except in TRACKING (the coverage law is off there).
    sup = make()
    sup.field.load(covered_except(HOLE))
    rows = drive_cycle(sup, lambda t, ref: ref.at(t)[0], 600, keep_outputs=True)
    for k, t, mode, _, _, _, out in rows:
        sent = any(pt.agent == 0 for pt in out.patches)
        assert sent == (mode != Mode.TRACKING), (k, mode)


# --- integration -----------------------------------------------------------------------------

def random_walks(rng, n_agents, n_ticks):
    p = PS + rng.uniform(-6, 6, (n_agents, 2))
    out = []
    for _ in range(n_ticks):
        p = p + rng.normal(0, 0.05, p.shape)
        out.append(p.copy())
    return out


def test_integration_independent_of_pose_arrival_order():
    rng = np.random.default_rng(0)
    walks = random_walks(rng, 4, 150)
    senses = rng.uniform(0, 1, (150, 4))
    a, b = make(), make()
    for k, ps in enumerate(walks):
        msgs = [pose(i, k, ps[i], sense=float(senses[k, i])) for i in range(4)]
        for m in msgs:
            a.on_pose(m)
        order = rng.permutation(4)
        for i in order:
            b.on_pose(msgs[i])
            if rng.random() < 0.3 and k:   # a late duplicate of an older pose must not matter
                b.on_pose(pose(int(i), k - 1, walks[k - 1][i], sense=float(senses[k - 1, i])))
        oa, ob = a.step(k * DT, k), b.step(k * DT, k)
        assert oa.status.e == ob.status.e
    assert np.array_equal(a.field.a, b.field.a)
    # And it is what the agents sensed: Σ over agents and ticks of their segments.
    expected = np.zeros(GRID.shape)
    for i in range(4):
        for k in range(1, len(walks)):
            w, inc = segment_increment(GRID, walks[k - 1][i], walks[k][i], senses[k - 1, i], senses[k, i], DT,
                                       SC.sensor.M, SC.sensor.R)
            if inc is not None:
                expected[w.index] += inc
    assert np.allclose(a.field.a, expected, rtol=1e-12, atol=1e-15)


def test_missing_pose_is_integrated_over_the_gap():
    """If an agent's pose skips ticks, the next one integrates the whole gap (no sensing is lost)."""
    a = make()
    p0, p1 = np.array([10.0, 10.0]), np.array([10.6, 10.2])
    a.on_pose(pose(0, 0, p0))
    a.step(0.0, 0)
    for k in (1, 2, 3):
        a.step(k * DT, k)
    a.on_pose(pose(0, 4, p1))
    a.step(4 * DT, 4)
    w, inc = segment_increment(GRID, p0, p1, 1.0, 1.0, 4 * DT, SC.sensor.M, SC.sensor.R)
    expected = np.zeros(GRID.shape)
    expected[w.index] = inc
    assert np.allclose(a.field.a, expected)


# --- done ------------------------------------------------------------------------------------

def test_done_when_goal_fraction_reached():
    sup = make()
    hole_c = np.array([10.0, 10.0])
    sup.field.load(covered_except((hole_c, 1.2)))
    assert sup.field.covered_fraction < SC.run.goal
    done_k = None
    for k in range(400):
        sup.on_pose(pose(0, k, hole_c))
        sup.on_pose(pose(1, k, (30.0, 30.0)))
        out = sup.step(k * DT, k)
        if done_k is None:
            if out.status.covered_fraction >= SC.run.goal:
                done_k = k
                assert out.status.done
                assert any("task done" in e for e in out.events)
            else:
                assert not out.status.done
        else:
            assert out.status.done and not out.events       # sticky, announced once
    assert done_k is not None
    assert {guidance_of(out, i).mode for i in (0, 1)} == {Mode.DONE}
    assert all(guidance_of(out, i).reference is None for i in (0, 1))
    assert out.status.modes == {int(Mode.DONE): 2, int(Mode.COVERAGE): 2}  # agents 2, 3 never reported


def test_done_when_error_below_e_goal():
    text = SC.source.replace("e_goal = 0.0 ", "e_goal = 0.5 ")
    sc = parse_scenario(text)
    sup = make(sc)
    sup.field.load(covered_except((np.array([10.0, 10.0]), 3.0)))   # 0.9 % uncovered: goal not met
    k = 0
    while not sup.done and k < 2000:
        sup.on_pose(pose(0, k, (10.0, 10.0)))
        out = sup.step(k * DT, k)
        k += 1
    assert sup.done
    assert out.status.e <= 0.5 and out.status.covered_fraction < sc.run.goal


# --- lost agents ---------------------------------------------------------------------------

X = np.array([8.0, 20.0])    # two uncovered blobs
Y = np.array([32.0, 20.0])


def deploy_two(lose_first: bool):
    """Agent 0 deploys into blob X; later agent 1, whose nearest uncovered ground is X, gets stuck."""
    sup = make()
    sup.field.load(covered_except((X, 1.5), (Y, 1.5)))
    n = int(round(PO.tau_stuck / DT))
    p0, p1_far, p1_near = np.array([8.0, 26.0]), np.array([30.0, 35.0]), np.array([16.0, 20.0])
    k = 0
    for _ in range(n + 1):
        sup.on_pose(pose(0, k, p0, lhat=0.0, sense=0.0))
        sup.on_pose(pose(1, k, p1_far, lhat=0.5, sense=0.0))
        out = sup.step(k * DT, k)
        k += 1
    target0 = sup.tracks[0].target
    assert guidance_of(out, 0).mode == Mode.TO_TRACKING and np.linalg.norm(target0 - X) <= 1.5
    if lose_first:
        sup.mark_lost(0, k * DT)
    for _ in range(n + 1):
        sup.on_pose(pose(0, k, p0, lhat=0.0, sense=0.0))   # ignored once lost
        sup.on_pose(pose(1, k, p1_near, lhat=0.0, sense=0.0))
        out = sup.step(k * DT, k)
        k += 1
    assert guidance_of(out, 1).mode == Mode.TO_TRACKING
    return sup, out, target0


def test_claimed_target_excludes_2r_around_it():
    sup, out, target0 = deploy_two(lose_first=False)
    t1 = sup.tracks[1].target
    assert np.linalg.norm(t1 - target0) > 2 * SC.sensor.R
    assert np.linalg.norm(t1 - Y) <= 1.5


def test_lost_agent_target_is_released():
    sup, out, target0 = deploy_two(lose_first=True)
    assert sup.tracks[0].target is None and sup.tracks[0].reference is None
    assert out.status.lost == [0]
    assert all(g.agent != 0 for g in out.guidance)
    assert 0 not in [p.agent for p in out.patches]
    # Agent 1 now goes to the nearest uncovered ground: the blob agent 0 had claimed.
    assert np.linalg.norm(sup.tracks[1].target - X) <= 1.5
    # Poses from the lost agent are ignored: they would have sensed nothing anyway (sense 0), but
    # they are not even buffered.
    sup.on_pose(pose(0, 10_000, (1.0, 1.0)))
    assert 0 not in sup._poses


# --- multi-team exchange (method §8) ---------------------------------------------------------

def test_two_teams_share_coverage_increments():
    sc = load_scenario("two-teams")
    names = [t.name for t in sc.teams]
    sups = {n: make(sc, team=n, peers=names) for n in names}
    grid = make_grid(sc)
    rng = np.random.default_rng(2)
    pos = {n: np.asarray(sc.team(n).supervisor.path[0]) + rng.uniform(-3, 3, (sc.team(n).size, 2)) for n in names}
    for k in range(60):
        outs = {}
        for n in names:
            for i in range(sc.team(n).size):
                pos[n][i] = pos[n][i] + rng.normal(0, 0.05, 2)
                sups[n].on_pose(pose(i, k, pos[n][i], team=n))
            outs[n] = sups[n].step(k * DT, k)
        for n in names:
            for m in names:
                if m != n:
                    sups[m].on_coverage(outs[n].increment)
                    sups[m].on_claims(outs[n].claims)
    # One more tick merges the last increments: both teams then hold the same A (A adds over teams).
    for n in names:
        sups[n].step(60 * DT, 60)
    a, b = (sups[n].field.a for n in names)
    assert np.allclose(a, b, rtol=1e-12, atol=1e-15)
    assert grid.shape == a.shape and a.max() > 0
    # And the statistics agree with a full recompute on each side.
    for s in sups.values():
        e, cov = s.field.recompute()
        assert s.field.e == pytest.approx(e, rel=1e-9) and s.field.covered_fraction == pytest.approx(cov)


def test_peer_claims_are_excluded_from_planning():
    sc = load_scenario("two-teams")
    a_name, b_name = (t.name for t in sc.teams)
    sup = make(sc, team=b_name, peers=[a_name, b_name])
    grid = make_grid(sc)
    c = grid.centres()
    blob1, blob2 = np.array([38.0, 15.0]), np.array([52.0, 15.0])
    a = np.full(grid.shape, 1.01 * sc.coverage.a_star)
    for centre in (blob1, blob2):
        a[((c - centre) ** 2).sum(-1) <= 1.5 ** 2] = 0.0
    sup.field.load(a)
    from supcov.messages import Claims
    sup.on_claims(Claims(t=0.0, k=0, team=a_name, targets=blob1[None].copy(), covering=np.zeros((0, 2))))
    n = int(round(sc.policy.tau_stuck / sc.run.dt))
    p = np.array([42.0, 15.0])      # nearer to blob 1, which team a has claimed
    for k in range(1, n + 2):
        sup.on_pose(pose(0, k, p, lhat=0.0, sense=0.0, team=b_name, dt=sc.run.dt))
        sup.step(k * sc.run.dt, k)
    assert np.linalg.norm(sup.tracks[0].target - blob2) <= 1.5


# --- the switching baseline ---------------------------------------------------------------

def test_switching_baseline_jumps_straight_to_tracking_a_set_point():
    sup = make(strategy="switching")
    sup.field.load(covered_except(HOLE))
    rows = drive_cycle(sup, lambda t, ref: ref.p1, 600)
    tr = transitions(rows)
    assert [m for _, m in tr[:3]] == [Mode.COVERAGE, Mode.TRACKING, Mode.COVERAGE]
    ref = rows[tr[1][0]][4]
    assert ref.p0 == ref.p1           # a step to the target, no smooth reference


def test_dwell_planner_keeps_an_agent_while_uncovered_ground_is_within_reach():
    """Planner `dwell`: ℓ̂ < ε for τ_stuck is not enough while an uncovered cell lies within dwell·R."""
    from supcov.planners import REGISTRY as PLANNERS

    dwell = PLANNERS["dwell"].dwell * SC.sensor.R
    assert dwell > 0
    sc = SC.with_policy(planner="dwell")
    p = np.array([12.0, 21.0])
    speck = p + (0.6 * dwell, 0.0)                   # one uncovered spot within the dwell radius
    n = int(round(PO.tau_stuck / DT))
    for with_speck in (True, False):
        sup = make(sc)
        holes = [HOLE, (speck, 0.2)] if with_speck else [HOLE]
        sup.field.load(covered_except(*holes))
        modes = []
        for k in range(3 * n):
            sup.on_pose(pose(0, k, p, lhat=0.0, sense=0.0))
            modes.append(guidance_of(sup.step(k * DT, k), 0).mode)
        assert (Mode.TO_TRACKING in modes) == (not with_speck)


@pytest.mark.parametrize("planner", ["swift", "richest", "ends", "partition", "nearest"])
def test_deployment_reference_peaks_at_the_planners_speed(planner):
    """`swift`'s, `richest`'s and `ends`' minimum-jerk references peak at v_max, the paper's planners' at v_ref, and never beyond."""
    from supcov.planners import REGISTRY as PLANNERS

    peak = PLANNERS[planner].peak * SC.robot.v_max or PO.v_ref
    p = np.array([12.0, 21.0])
    sup = make(SC.with_policy(planner=planner))
    sup.field.load(covered_except((np.array([12.0, 33.0]), 1.0)))   # the only uncovered ground, ~11 m away
    ref = None
    for k in range(3 * int(round(PO.tau_stuck / DT))):
        sup.on_pose(pose(0, k, p, lhat=0.0, sense=0.0))
        ref = guidance_of(sup.step(k * DT, k), 0).reference
        if ref is not None:
            break
    assert isinstance(ref, MinJerk)
    assert float(np.hypot(*(np.asarray(ref.p1) - p))) > 8.0
    speeds = [float(np.hypot(*ref.at(t)[1])) for t in np.linspace(ref.t0, ref.t_end, 2001)]
    assert max(speeds) <= peak + 1e-9 and max(speeds) == pytest.approx(peak, rel=1e-3)


def test_the_supervisor_tells_the_planner_what_a_deployment_costs():
    """The planner's PlanContext carries the deployment's peak speed, t_min and the two γ ramps (s)."""
    import dataclasses

    seen = []
    sup = make(SC.with_policy(planner="richest"))
    sup.planner = dataclasses.replace(sup.planner, choose=lambda c: seen.append(c) or None)
    sup.field.load(covered_except((np.array([12.0, 33.0]), 1.0)))
    p = np.array([12.0, 21.0])
    for k in range(3 * int(round(PO.tau_stuck / DT))):
        sup.on_pose(pose(0, k, p, lhat=0.0, sense=0.0))
        sup.step(k * DT, k)
        if seen:
            break
    assert seen
    c = seen[0]
    assert (c.v_peak, c.t_min, c.t_ramps) == (SC.robot.v_max, PO.t_min, 2 * SC.transition.tau_gamma)
    assert SC.robot.v_max != PO.v_ref and PO.t_min > 0 and SC.transition.tau_gamma > 0   # the check can tell


# --- the lawnmower baseline ----------------------------------------------------------------

def test_lawnmower_hands_out_lanes_once_every_agent_reported():
    from supcov.reference import Polyline
    from supervisor.lawnmower import lane_design

    sup = make(strategy="lawnmower")
    assert all(tr.mode == Mode.TRACKING for tr in sup.tracks)          # lanes are tracked, coverage law off
    starts = [np.array([18.0 + i, 20.0 - i]) for i in range(4)]
    for i in range(3):                                                 # one agent has not reported yet
        sup.on_pose(pose(i, 0, starts[i]))
    sup.step(0.0, 0)
    assert all(tr.reference is None for tr in sup.tracks)
    for i in range(4):
        sup.on_pose(pose(i, 1, starts[i]))
    sup.step(DT, 1)
    refs = [tr.reference for tr in sup.tracks]
    assert all(isinstance(r, Polyline) for r in refs)
    w, v = lane_design(SC.sensor.M, SC.sensor.R, A_STAR, SC.robot.v_max)
    for i, r in enumerate(refs):
        assert np.allclose(r.at(DT)[0], starts[i]) and r.speed == pytest.approx(v)
    # Together the routes pass within half a lane spacing (+ half a cell) of every cell of the domain.
    pts = np.concatenate([np.asarray(r.points) for r in refs])
    from supcov.grid import distance_to_polyline
    d = np.full(GRID.shape, np.inf)
    for r in refs:
        d = np.minimum(d, distance_to_polyline(CENTRES, np.asarray(r.points)))
    assert d[PHI > 0].max() <= w / 2 + GRID.h / 2 + 1e-9
    assert len(pts) > 8
