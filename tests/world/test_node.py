"""The world node's shell over its core, without a bus: what it takes from the messages handed to it."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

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
