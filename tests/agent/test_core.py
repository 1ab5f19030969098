"""Agent core: from sensors and guidance to (v, ω), with its own copy of A (method §4–7, §9; architecture §1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.core import AgentCore
from supcov.field import coverage_gradient, normalised_potential, segment_increment
from supcov.messages import AgentState, Guidance, Patch, SupervisorPose
from supcov.reference import MinJerk
from supcov.scenario import load_scenario, make_grid, make_importance
from supcov.transition import Mode

SC = load_scenario("default")
GRID = make_grid(SC)
PHI = make_importance(SC, GRID)
TEAM = SC.teams[0].name
L = SC.robot.look_ahead
NONE = np.zeros((0, 2))


def agent(strategy="supervised", sc=SC, team=TEAM):
    return AgentCore(sc, team, 0, strategy, make_grid(sc), make_importance(sc, make_grid(sc)))


def state(t, k, p, theta, neighbours=NONE, team=TEAM):
    """AgentState whose control point is ``p``."""
    return AgentState(t=t, k=k, team=team, agent=0, x=p[0] - L * math.cos(theta), y=p[1] - L * math.sin(theta),
                      theta=theta, neighbours=np.asarray(neighbours, dtype=float).reshape(-1, 2))


def sup_pose(p, v=(0.0, 0.0), t=0.0, k=0, team=TEAM):
    return SupervisorPose(t=t, k=k, team=team, p=np.asarray(p, dtype=float), v=np.asarray(v, dtype=float))


def random_patch(rng, centre, half=30, k=0, epoch=-1.0):
    i, j = GRID.cell_of(*centre)
    i0, j0 = max(0, i - half), max(0, j - half)
    c = GRID.centres()[i0:i + half, j0:j + half]
    a = np.zeros(c.shape[:2])
    for _ in range(5):
        m = rng.uniform(centre - 4, centre + 4)
        a += rng.uniform(0.5, 2.5) * np.exp(-((c - m) ** 2).sum(-1) / (2 * rng.uniform(1, 3) ** 2))
    return Patch(t=0.0, k=k, team=TEAM, agent=0, epoch=epoch, i0=i0, j0=j0, a=a)


def control_point_velocity(theta, v, omega):
    return np.array([v * math.cos(theta) - L * omega * math.sin(theta),
                     v * math.sin(theta) + L * omega * math.cos(theta)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coverage_mode_command_is_the_coverage_law(seed):
    """In COVERAGE with no neighbours and the supervisor within r_p: u = k_c ∇ℓ, γ = 1, full sensing."""
    rng = np.random.default_rng(seed)
    p = np.array([20.0, 20.0]) + rng.uniform(-3, 3, 2)
    ag = agent()
    ag.on_supervisor_pose(sup_pose((20.0, 20.0)))
    ag.on_patch(random_patch(rng, p))
    theta = rng.uniform(-math.pi, math.pi)
    pose, cmd = ag.step(state(0.0, 0, p, theta))
    assert pose.mode == Mode.COVERAGE and pose.gamma == 1.0 and pose.sense == 1.0
    assert np.allclose(pose.p, p, atol=1e-12)
    # ∇ℓ by central differences of the ℓ the agent's own field gives.
    h = 1e-5
    fd = np.array([(coverage_gradient(GRID, ag.field.a, PHI, p + e, SC.sensor.M, SC.sensor.R, SC.coverage)[1]
                    - coverage_gradient(GRID, ag.field.a, PHI, p - e, SC.sensor.M, SC.sensor.R, SC.coverage)[1])
                   / (2 * h) for e in (np.array([h, 0.0]), np.array([0.0, h]))])
    assert np.linalg.norm(fd) > 1e-3                                 # a non-trivial field
    assert np.allclose(pose.u, SC.gains.k_c * fd, rtol=1e-5, atol=1e-9)
    _, ell = coverage_gradient(GRID, ag.field.a, PHI, p, SC.sensor.M, SC.sensor.R, SC.coverage)
    assert pose.lhat == pytest.approx(normalised_potential(ell, SC.sensor.M, SC.sensor.R, SC.coverage))
    assert 0 <= pose.lhat <= 1 + 1e-3
    # The command is the saturated feedback linearisation of u: parallel to u, within the limits.
    assert abs(cmd.v) <= SC.robot.v_max * (1 + 1e-12) and abs(cmd.omega) <= SC.robot.omega_max * (1 + 1e-12)
    pdot = control_point_velocity(theta, cmd.v, cmd.omega)
    assert abs(pdot[0] * pose.u[1] - pdot[1] * pose.u[0]) <= 1e-9 * np.linalg.norm(pose.u) ** 2
    assert float(pdot @ pose.u) > 0


def test_tracking_mode_command_is_the_tracking_law():
    ag = agent()
    ag.on_supervisor_pose(sup_pose((20.0, 20.0)))
    ref = MinJerk(p0=(18.0, 18.0), p1=(24.0, 21.0), t0=1.0, duration=8.0)
    ag.on_guidance(Guidance(t=0.0, k=0, team=TEAM, agent=0, mode=Mode.TRACKING, t_switch=0.0, reference=ref,
                            patch_k=-1))
    p = np.array([19.0, 17.5])
    pose, _ = ag.step(state(3.0, 60, p, 0.4))
    pd, vd = ref.at(3.0)
    assert pose.gamma == 0.0 and pose.sense == 0.0
    assert np.allclose(pose.u, vd - SC.gains.k_t * (p - pd), atol=1e-12)
    assert math.isnan(pose.lhat)  # not evaluated in TRACKING: the supervisor does not need it


def test_ramp_mode_blends_the_two_laws():
    """In TO_TRACKING at γ = ½ the command is the midpoint of the pure coverage and tracking commands."""
    rng = np.random.default_rng(5)
    p = np.array([21.0, 19.0])
    patch = random_patch(rng, p)
    ref = MinJerk(p0=(21.0, 19.0), p1=(25.0, 22.0), t0=1.0, duration=6.0)
    us = {}
    for mode, ts in ((Mode.COVERAGE, -math.inf), (Mode.TRACKING, 0.0), (Mode.TO_TRACKING, 0.0)):
        ag = agent()
        ag.on_supervisor_pose(sup_pose((20.0, 20.0)))
        ag.on_patch(patch)
        ag.on_guidance(Guidance(t=0.0, k=0, team=TEAM, agent=0, mode=mode, t_switch=ts, reference=ref, patch_k=0))
        pose, _ = ag.step(state(0.5 * SC.transition.tau_gamma, 10, p, 1.0))
        us[mode] = pose
    assert us[Mode.TO_TRACKING].gamma == pytest.approx(0.5)
    assert np.allclose(us[Mode.TO_TRACKING].u, 0.5 * (us[Mode.COVERAGE].u + us[Mode.TRACKING].u), atol=1e-12)


def test_neighbour_adds_a_repulsive_term():
    rng = np.random.default_rng(3)
    p = np.array([20.0, 20.0])
    patch = random_patch(rng, p)
    q = p + np.array([1.2, 0.5])  # within R_a = 2.5
    out = []
    for neighbours in (NONE, q[None]):
        ag = agent()
        ag.on_supervisor_pose(sup_pose((20.0, 20.0)))
        ag.on_patch(patch)
        out.append(ag.step(state(0.0, 0, p, 0.0, neighbours))[0].u)
    du = out[1] - out[0]
    assert float(du @ (p - q)) > 0                                            # away from the neighbour
    assert abs(du[0] * (p - q)[1] - du[1] * (p - q)[0]) <= 1e-9 * np.linalg.norm(du)  # along the line


def test_physical_supervisor_is_avoided_and_a_plain_one_is_not():
    sc = load_scenario("moving-supervisor")
    assert sc.teams[0].supervisor.physical
    team = sc.teams[0].name
    ps = np.array([30.0, 10.0])
    p = ps + np.array([1.5, 0.0])
    ag = AgentCore(sc, team, 0, "supervised", make_grid(sc), make_importance(sc, make_grid(sc)))
    ag.on_supervisor_pose(sup_pose(ps, team=team))
    near = ag.step(state(0.0, 0, p, 0.0, team=team))[0].u
    ag2 = AgentCore(sc, team, 0, "supervised", make_grid(sc), make_importance(sc, make_grid(sc)))
    ag2.physical_supervisor = False
    ag2.on_supervisor_pose(sup_pose(ps, team=team))
    plain = ag2.step(state(0.0, 0, p, 0.0, team=team))[0].u
    assert (near - plain)[0] > 0 and abs((near - plain)[1]) < 1e-12  # pushed straight away from it


def test_proximity_pulls_back_toward_the_supervisor():
    ag = agent()
    ag.on_supervisor_pose(sup_pose((20.0, 20.0)))
    ag.on_guidance(Guidance(t=0.0, k=0, team=TEAM, agent=0, mode=Mode.TRACKING, t_switch=0.0, reference=None,
                            patch_k=-1))
    p = np.array([20.0 + 28.0, 20.0])  # beyond r_p = 26.5, inside R_p = 30
    pose, _ = ag.step(state(0.0, 0, p, 0.0))
    assert pose.u[0] < 0 and abs(pose.u[1]) < 1e-12


def test_supervisor_position_is_extrapolated_with_its_velocity():
    ag = agent()
    assert ag.supervisor_position(1.0) is None
    ag.on_supervisor_pose(sup_pose((10.0, 10.0), v=(0.3, -0.1), t=2.0, k=40))
    assert np.allclose(ag.supervisor_position(4.0), (10.6, 9.8))
    ag.on_supervisor_pose(sup_pose((50.0, 50.0), t=1.0, k=20))   # older: ignored
    assert np.allclose(ag.supervisor_position(2.0), (10.0, 10.0))


def test_done_holds_still_and_stops_sensing():
    ag = agent()
    ag.on_supervisor_pose(sup_pose((20.0, 20.0)))
    ag.on_guidance(Guidance(t=0.0, k=5, team=TEAM, agent=0, mode=Mode.DONE, t_switch=0.0, reference=None,
                            patch_k=-1))
    pose, cmd = ag.step(state(0.3, 6, np.array([18.0, 21.0]), 0.2, neighbours=[[18.5, 21.0]]))
    assert not pose.u.any() and cmd.v == 0.0 and cmd.omega == 0.0 and pose.sense == 0.0
    # Older guidance does not override newer.
    ag.on_guidance(Guidance(t=0.0, k=4, team=TEAM, agent=0, mode=Mode.COVERAGE, t_switch=0.0, reference=None,
                            patch_k=-1))
    assert ag.guidance.mode == Mode.DONE


def test_own_sensing_accumulates_between_steps():
    ag = agent()
    path = [np.array([15.0, 15.0]) + 0.05 * k * np.array([1.0, 0.4]) for k in range(6)]
    expected = np.zeros(GRID.shape)
    for k, p in enumerate(path):
        ag.step(state(k * SC.run.dt, k, p, 0.38))
        if k:
            win, inc = segment_increment(GRID, path[k - 1], p, 1.0, 1.0, SC.run.dt, SC.sensor.M, SC.sensor.R)
            expected[win.index] += inc
    assert np.allclose(ag.field.a, expected, rtol=1e-12, atol=0)


@pytest.mark.parametrize("epoch_index", [-1, 0, 2, 4, 5])
def test_patch_with_lagging_epoch_readds_only_later_own_sensing(epoch_index):
    """A patch holds the team's A up to its epoch; the agent re-adds its own segments after it, once."""
    rng = np.random.default_rng(9)
    ag = agent()
    dt = SC.run.dt
    path = [np.array([25.0, 12.0]) + 0.06 * k * np.array([-1.0, 0.7]) for k in range(6)]
    segs = []
    for k, p in enumerate(path):
        ag.step(state(k * dt, k, p, 2.5))
        if k:
            segs.append((k * dt, segment_increment(GRID, path[k - 1], p, 1.0, 1.0, dt, SC.sensor.M, SC.sensor.R)))
    epoch = -1.0 if epoch_index < 0 else epoch_index * dt
    # The supervisor's A: its other agents' sensing X plus this agent's segments up to the epoch.
    patch = random_patch(rng, path[-1], half=40, k=7, epoch=epoch)
    win = (slice(patch.i0, patch.i0 + patch.a.shape[0]), slice(patch.j0, patch.j0 + patch.a.shape[1]))
    team_a = np.zeros(GRID.shape)
    team_a[win] = patch.a
    mine_later = np.zeros(GRID.shape)
    for t_end, (w, inc) in segs:
        if t_end <= epoch + 1e-12:
            team_a[w.index] += inc
        else:
            mine_later[w.index] += inc
    patch.a = team_a[win].copy()
    ag.on_patch(patch)
    assert np.allclose(ag.field.a[win], (team_a + mine_later)[win], rtol=1e-12, atol=1e-15)
    # An older patch afterwards is ignored.
    stale = Patch(t=0.0, k=3, team=TEAM, agent=0, epoch=0.0, i0=patch.i0, j0=patch.j0, a=np.zeros_like(patch.a))
    ag.on_patch(stale)
    assert np.allclose(ag.field.a[win], (team_a + mine_later)[win], rtol=1e-12, atol=1e-15)


def test_patch_partly_outside_the_grid_is_clipped():
    ag = agent()
    a = np.full((10, 10), 2.0)
    ag.on_patch(Patch(t=0.0, k=0, team=TEAM, agent=0, epoch=0.0, i0=GRID.ny - 4, j0=GRID.nx - 3, a=a))
    assert (ag.field.a[GRID.ny - 4:, GRID.nx - 3:] == 2.0).all()
    assert ag.field.a.sum() == pytest.approx(2.0 * 4 * 3)


def test_single_agent_copy_of_a_matches_its_supervisor_during_a_run():
    """With one agent, its local A around it equals the supervisor's A (patches + own sensing)."""
    from supcov.app.engine import Engine
    from supcov.scenario import parse_scenario

    text = SC.source.replace("count = 4 ", "count = 1 ")
    assert text != SC.source
    eng = Engine(parse_scenario(text))
    eng.run(max_ticks=0)   # initial guidance and the first tick
    ag, sup = eng.agents[0], eng.supervisors[0]
    for _ in range(300):
        eng.tick()
        p = eng.log.poses[(TEAM, 0)][-1][2:4]   # the pose this tick integrated
        win = GRID.disk_window(float(p[0]), float(p[1]), SC.sensor.R)
        assert np.allclose(ag.field.a[win.index], sup.field.a[win.index], rtol=1e-10, atol=1e-12)
    assert sup.field.a.max() > 0.5
