"""The world node's shell over its core, without a bus: what it takes from the messages handed to it."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from supcov import wire
from supcov.messages import AgentCmd, AgentPose
from supcov.node import NodeConfig, Runtime
from supcov.transition import Mode
from supcov.zenoh_io import Message
from world.node import WorldNode

TINY = "tests/data/tiny.toml"


class _Pub:
    def __init__(self):
        self.last = None
        self.puts: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.last = payload
        self.puts.append(payload)


class _Session:
    """What WorldNode.__init__ asks of a ZenohNode; the node is then fed by hand (no router, no threads)."""

    generation, stale = 0, False

    def __init__(self):
        self.subscribed: list[str] = []

    def subscribe(self, key, cb):
        self.subscribed.append(key)

    def publisher(self, key):
        return _Pub()

    def declare_token(self, key):
        pass

    def watch_liveliness(self, *args, **kwargs):
        pass


def _pose(rt: Runtime, k: int, cmd: AgentCmd | None) -> AgentPose:
    return AgentPose(t=k * rt.sc.run.dt, k=k, team="t0", agent=1, p=np.array([5.0, 5.0]), theta=0.0,
                     mode=Mode.COVERAGE, gamma=1.0, sense=1.0, u=np.zeros(2), lhat=0.5, cmd=cmd)


def test_the_world_takes_each_command_from_its_agents_pose_and_refuses_a_pose_without_one():
    """Wire schema 3: the world reads the agents' pose keys (and no command key) and takes the command a pose
    carries; a pose that carries none is counted as implausible and changes nothing."""
    rt = Runtime(NodeConfig(scenario=TINY), "world")
    z = _Session()
    node = WorldNode(rt, z)
    keys = rt.keys
    ids = rt.sc.agent_ids()
    assert {keys.pose(*a) for a in ids} <= set(z.subscribed)
    assert not {keys.cmd(*a) for a in ids} & set(z.subscribed)
    n = node.core.index[("t0", 1)]
    key = keys.pose("t0", 1)
    node.handle(Message(key, wire.encode(_pose(rt, 0, None), 0), time.monotonic()))
    assert rt.implausible == 1 and node.core.cmd_k[n] == -1
    cmd = AgentCmd(t=0.0, k=0, team="t0", agent=1, v=0.3, omega=-0.2)
    node.handle(Message(key, wire.encode(_pose(rt, 0, cmd), 1), time.monotonic()))
    assert node.core.cmd_k[n] == 0 and tuple(node.core.cmd[n]) == (0.3, -0.2) and rt.implausible == 1
    # A command beyond the robot's limits is clamped there, as one on its own key was.
    fast = dataclasses.replace(cmd, v=99.0)
    node.core.k = 1
    node.handle(Message(key, wire.encode(_pose(rt, 1, dataclasses.replace(fast, k=1, t=rt.sc.run.dt)), 2),
                        time.monotonic()))
    assert node.core.cmd_k[n] == 1 and node.core.cmd[n][0] == rt.sc.robot.v_max


class _Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


@pytest.mark.parametrize("arrives", [True, False], ids=["command-in-the-socket", "agent-silent"])
@pytest.mark.timeout(60)
def test_a_world_stopped_just_under_its_lease_at_a_barrier_does_not_declare_an_agent_whose_command_waits(
        monkeypatch, arrives):
    """Lockstep barrier, agent t0/1's command missing for just under --lost-timeout, then the world itself is
    stopped for just under its lease (its stall clock jumps past the timeout). The command sent meanwhile is
    still in its socket on the first looks back: the agent is not declared lost then, and the tick completes
    once the command is in; an agent that stays silent is declared lost a look or two later."""
    import asyncio

    import world.node as wn
    from supcov.node import GONE_GRACE, NODE_LEASE_MS, Stall, pump

    clock = _Clock()
    monkeypatch.setattr(wn, "Stall", lambda after, once=False: Stall(after, once=once, clock=clock))
    monkeypatch.setattr(wn, "pump", lambda inbox, handle: pump(inbox, handle, 0.001))  # the test moves the clock
    rt = Runtime(NodeConfig(scenario=TINY, lost_timeout=30.0), "world")
    node = WorldNode(rt, _Session())
    node.alive.clock = clock
    late = node.core.index[("t0", 1)]
    looks = asyncio.Queue()
    check = node._check_liveliness

    def looked():
        check()
        looks.put_nowait(clock.t)

    node._check_liveliness = looked

    async def go():
        stop = asyncio.Event()

        def commands_in_but_t0_1():
            for aid in node.core.ids:
                if aid != ("t0", 1):
                    node.core.cmd_k[node.core.index[aid]] = node.core.k
            for t in node.teams:
                node.status[t] = _status(t, node.core.k)

        task = asyncio.create_task(node._lockstep(stop))
        await asyncio.wait_for(looks.get(), 30)          # tick 0 published, the barrier waits
        commands_in_but_t0_1()
        while clock.t < 1000.0 + 30.0 - 1.0:             # the world looks every 0.25 s, t0/1 silent
            clock.t += 0.25
            await asyncio.wait_for(looks.get(), 30)
        assert not node.core.lost[late] and node.core.k == 0
        clock.t += NODE_LEASE_MS / 1000 - 0.1            # the world stopped just under its lease
        await asyncio.wait_for(looks.get(), 30)
        assert not node.core.lost[late], "declared lost on the world's first look back"
        if arrives:
            node.core.cmd_k[late] = 0                    # the command the socket held, handled now
            while node.core.k == 0:
                await asyncio.wait_for(looks.get(), 30)
            assert not node.core.lost[late]
        else:
            back = clock.t
            while clock.t < back + GONE_GRACE:
                assert not node.core.lost[late], f"lost {clock.t - back:.2f} s after the world came back"
                clock.t += 0.05
                await asyncio.wait_for(looks.get(), 30)
            await asyncio.wait_for(looks.get(), 30)
            assert node.core.lost[late]
        stop.set()
        await asyncio.wait_for(task, 30)

    asyncio.run(go())


def _status(team: str, k: int):
    from supcov.messages import Status

    return Status(t=0.0, k=k, team=team, covered_fraction=0.0, e=1.0, modes={}, done=False, lost=[])
