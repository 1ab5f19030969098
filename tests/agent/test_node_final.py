"""An agent's final report names the world's last clock, whatever it stepped after it.

Its supervisor takes the agent's departure for the end of the run only once it has handled the clock
that report names (supcov.node.Alive): an agent behind the world that stepped an older state after the
last clock reported that older tick, and a supervisor that had handled a clock past it called the
agent lost.
"""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import numpy as np
import pytest

from agent.node import AgentNode
from supcov import wire
from supcov.messages import AgentState, Clock
from supcov.node import NodeConfig, Runtime

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.toml"

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fake_zenoh import FakeNode  # noqa: E402


@pytest.mark.timeout(30)
def test_the_final_report_names_the_last_clock_even_after_stepping_an_older_state():
    rt = Runtime(NodeConfig(scenario=str(TINY), run_id="r", mode="realtime"), "agent", "t0/0")
    z = FakeNode()
    node = AgentNode(rt, z, "t0", 0)
    keys = rt.keys
    x, y, th = 2.0, 2.0, 0.0    # m, m, rad: inside tiny's 16 m square, no neighbours
    msgs = [(keys.clock(), Clock(t=0.25, k=5, dt=0.05)),
            (keys.state("t0", 0), AgentState(t=0.25, k=5, team="t0", agent=0, x=x, y=y, theta=th,
                                             neighbours=np.zeros((0, 2)))),
            (keys.clock(), Clock(t=0.35, k=7, dt=0.05, done=True))]   # behind: states 6 and 7 never came

    async def go() -> int:
        for seq, (key, m) in enumerate(msgs):
            node.inbox.on_sample(key, wire.encode(m, seq))
        return await asyncio.wait_for(node.run(asyncio.Event()), timeout=20)

    assert asyncio.run(go()) == 0
    poses = z.publishers[keys.pose("t0", 0)].payloads
    assert [wire.decode("pose", p, wire.WireContext.from_scenario(rt.sc))[0].k for p in poses] == [5]
    final = rt.stats(final=True)
    assert final.final and final.k == 7 and final.t == pytest.approx(0.35)
