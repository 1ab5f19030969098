"""World core: kinematics of all robots and their neighbour sensor (architecture §1, method §6, §9)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supcov.messages import AgentCmd
from supcov.scenario import load_scenario
from supcov.unicycle import control_point, integrate_arc
from world.core import WorldCore

SC = load_scenario("two-teams")  # 8 robots in two teams: neighbours span teams (method §6, §8)
R_A = SC.avoidance.R_a
L = SC.robot.look_ahead


def random_poses(rng, n, spread):
    return np.column_stack([rng.uniform(0, spread, (n, 2)), rng.uniform(-math.pi, math.pi, n)])


@settings(max_examples=40, deadline=None, database=None)
@given(seed=st.integers(0, 2 ** 31 - 1), spread=st.sampled_from([2.0, 5.0, 12.0]))
def test_neighbours_are_exactly_the_control_points_within_r_a(seed, spread):
    rng = np.random.default_rng(seed)
    poses = random_poses(rng, SC.n_agents, spread)
    world = WorldCore(SC, poses)
    states = world.sense()
    cps = control_point(poses, L)
    assert [(s.team, s.agent) for s in states] == SC.agent_ids()
    for n, s in enumerate(states):
        assert (s.x, s.y, s.theta) == tuple(poses[n])
        d = np.linalg.norm(cps - cps[n], axis=1)
        expected = {tuple(cps[m]) for m in range(len(cps)) if m != n and d[m] < R_A}
        got = {tuple(q) for q in s.neighbours}
        assert got == expected
        assert len(s.neighbours) == len(expected)
        assert s.neighbours.shape[1:] == (2,)
        assert s.t == world.t and s.k == world.k


def test_neighbour_range_boundary_and_self():
    poses = np.zeros((SC.n_agents, 3))
    poses[:, 0] = np.arange(SC.n_agents) * 100.0        # all far apart ...
    poses[1, :2] = poses[0, :2] + (R_A - 1e-6, 0.0)     # ... except 1 just inside R_a of 0 ...
    poses[2, :2] = poses[0, :2] + (0.0, R_A + 1e-6)     # ... and 2 just outside
    states = WorldCore(SC, poses).sense()
    cps = control_point(poses, L)
    assert len(states[0].neighbours) == 1 and np.allclose(states[0].neighbours[0], cps[1])
    assert len(states[1].neighbours) == 1 and np.allclose(states[1].neighbours[0], cps[0])
    assert len(states[2].neighbours) == 0
    assert all(len(s.neighbours) == 0 for s in states[3:])


def test_advance_is_exact_arc_with_zero_order_hold():
    rng = np.random.default_rng(0)
    poses = random_poses(rng, SC.n_agents, 20.0)
    world = WorldCore(SC, poses)
    cmds = np.column_stack([rng.uniform(-1, 1, SC.n_agents), rng.uniform(-4, 4, SC.n_agents)])
    for (team, agent), (v, w) in zip(SC.agent_ids(), cmds):
        assert world.apply(AgentCmd(t=0.0, k=0, team=team, agent=agent, v=float(v), omega=float(w)))
    expected = poses.copy()
    for k in range(3):       # commands are held until replaced
        world.advance()
        expected = integrate_arc(expected, cmds, SC.run.dt)
        assert np.allclose(world.state, expected, atol=1e-12)
    assert world.k == 3 and world.t == pytest.approx(3 * SC.run.dt)
    assert world.clock().k == 3 and world.clock().dt == SC.run.dt


def test_unknown_agent_command_refused():
    world = WorldCore(SC, np.zeros((SC.n_agents, 3)))
    assert not world.apply(AgentCmd(t=0.0, k=0, team="nobody", agent=0, v=1.0, omega=0.0))
    assert not world.apply(AgentCmd(t=0.0, k=0, team=SC.teams[0].name, agent=99, v=1.0, omega=0.0))
    assert not world.cmd.any()


def test_lost_agent_keeps_still_and_remains_an_obstacle():
    rng = np.random.default_rng(1)
    poses = random_poses(rng, SC.n_agents, 3.0)
    world = WorldCore(SC, poses)
    ids = SC.agent_ids()
    for team, agent in ids:
        world.apply(AgentCmd(t=0.0, k=0, team=team, agent=agent, v=0.5, omega=1.0))
    lost_team, lost_agent = ids[2]
    world.mark_lost(lost_team, lost_agent)
    # Its held command is gone and new ones are refused.
    assert not world.apply(AgentCmd(t=0.0, k=0, team=lost_team, agent=lost_agent, v=1.0, omega=0.0))
    for _ in range(20):
        world.advance()
    assert np.array_equal(world.state[2], poses[2])
    others = [n for n in range(SC.n_agents) if n != 2]
    assert not np.allclose(world.state[others], poses[others])
    # Others still see it as a neighbour when in range.
    cp_lost = control_point(world.state[2], L)
    seen = 0
    for n, s in enumerate(world.sense()):
        if n != 2 and np.linalg.norm(control_point(world.state[n], L) - cp_lost) < R_A:
            assert any(np.allclose(q, cp_lost) for q in s.neighbours)
            seen += 1
    assert seen >= 1


def test_wrong_number_of_poses_rejected():
    with pytest.raises(ValueError):
        WorldCore(SC, np.zeros((SC.n_agents - 1, 3)))


# --- a world that never trusts a command (docs/hostile-bus.md) ---------------------------------

def _cmd(world, n, k, v, w):
    team, agent = world.ids[n]
    return AgentCmd(t=k * world.dt, k=k, team=team, agent=agent, v=v, omega=w)


def test_commands_are_clamped_to_the_robots_limits():
    world = WorldCore(SC, np.zeros((SC.n_agents, 3)))
    rb = SC.robot
    assert world.take(_cmd(world, 0, 0, 20.0, -50.0)) is None
    assert world.take(_cmd(world, 1, 0, -20.0, 50.0)) is None
    assert world.take(_cmd(world, 2, 0, 0.5, 1.0)) is None
    assert tuple(world.cmd[0]) == (rb.v_max, -rb.omega_max)
    assert tuple(world.cmd[1]) == (-rb.v_max, rb.omega_max)
    assert tuple(world.cmd[2]) == (0.5, 1.0)  # within the limits: untouched, bit for bit
    before = world.state.copy()
    world.advance()
    moved = np.linalg.norm(world.state[:, :2] - before[:, :2], axis=1)
    assert moved.max() <= rb.v_max * world.dt * (1 + 1e-12)


def test_only_the_current_tick_is_taken_once():
    world = WorldCore(SC, np.zeros((SC.n_agents, 3)))
    for _ in range(10):
        world.advance()
    assert world.take(_cmd(world, 0, 11, 1.0, 0.0)) == "for a tick not yet published"
    assert world.take(_cmd(world, 0, 2 ** 53, 1.0, 0.0)) == "for a tick not yet published"
    assert world.take(_cmd(world, 0, 9, 1.0, 0.0)) == "stale"          # lockstep: only tick 10
    assert world.take(_cmd(world, 0, 10, 0.3, 0.0)) is None
    assert world.take(_cmd(world, 0, 10, 0.9, 0.0)) == "duplicate"     # the first one of a tick stands
    assert world.cmd[0, 0] == 0.3
    # Realtime: a late answer is taken while it is younger than cmd_timeout, never an older one.
    hold = world.hold_ticks
    assert hold == round(SC.robot.cmd_timeout / SC.run.dt)
    assert world.take(_cmd(world, 1, 10 - hold + 1, 0.2, 0.0), late=True) is None
    assert world.take(_cmd(world, 2, 10 - hold, 0.2, 0.0), late=True) == "stale"


def test_watchdog_brakes_a_robot_whose_commands_stop_after_cmd_timeout():
    world = WorldCore(SC, np.zeros((SC.n_agents, 3)))
    hold = world.hold_ticks
    assert world.take(_cmd(world, 0, 0, 1.0, 0.0)) is None
    xs = [world.state[0, 0]]
    for k in range(hold + 5):
        # robot 1 is commanded every tick: the watchdog must leave it alone
        assert world.take(_cmd(world, 1, world.k, 1.0, 0.0)) is None
        world.advance()
        xs.append(world.state[0, 0])
    steps = np.diff(xs)
    # Robot 0 drove for exactly cmd_timeout (hold ticks) after its one command, then stopped.
    assert np.allclose(steps[:hold], SC.robot.v_max * world.dt)
    assert (steps[hold:] == 0).all()
    assert xs[-1] == pytest.approx(SC.robot.v_max * SC.robot.cmd_timeout)
    assert world.state[1, 0] == pytest.approx(SC.robot.v_max * world.dt * (hold + 5))
