"""The live view's tick rule: a tick is integrated once it is whole; a lull before the run's end is not
the end (a lockstep run waits for its slowest process, and the pose still to come must be counted)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np

from supcov import viewer, wire
from supcov.analysis.rebuild import SensingTotal
from supcov.messages import AgentPose, Clock, Status
from supcov.node import NodeConfig, Runtime
from supcov.transition import Mode

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.toml"


class _NoBus:
    def subscribe(self, key, callback, **kw):
        return None


def _node() -> viewer.ViewNode:
    rt = Runtime(NodeConfig(scenario=str(TINY), run_id="r"), "view")
    return viewer.ViewNode(rt, _NoBus(), server=None, channels={}, scene_rate_hz=0, grid_rate_hz=0, linger=0)


def _pose(k: int, i: int) -> AgentPose:
    t = k * 0.05
    return AgentPose(t=t, k=k, team="t0", agent=i, p=np.array([5.0 + 2 * i + 0.04 * k, 5.0]), theta=0.0,
                     mode=Mode.COVERAGE, gamma=1.0, sense=1.0, u=np.zeros(2), lhat=0.5)


def _status(k: int) -> Status:
    return Status(t=k * 0.05, k=k, team="t0", covered_fraction=0.0, e=1.0, modes={int(Mode.COVERAGE): 3}, done=False)


def _feed(node: viewer.ViewNode, *msgs) -> None:
    keys = node.rt.keys
    for n, m in enumerate(msgs):
        key = {AgentPose: lambda m: keys.pose(m.team, m.agent), Status: lambda m: keys.status(m.team),
               Clock: lambda m: keys.clock()}[type(m)](m)
        node.inbox.on_sample(key, wire.encode(m, n))


def _lulls(node: viewer.ViewNode, monkeypatch, *phases, turns: int = 6) -> None:
    """For each phase (a function run first, e.g. feeding messages): the view's loop for a few turns, each a
    whole second apart on the view's clock (far past IDLE_FLUSH_S), with nothing more coming."""

    class Clock:   # the view's wall clock only (asyncio keeps the real one)
        t, until, stop = 0.0, 0.0, None

        @classmethod
        def monotonic(cls) -> float:
            cls.t += 1.0
            if cls.t >= cls.until:
                cls.stop.set()
            return cls.t

    monkeypatch.setattr(viewer, "time", Clock)

    async def run():
        for phase in phases:
            phase()
            Clock.until, Clock.stop = Clock.t + turns, asyncio.Event()
            await node.run(Clock.stop)

    asyncio.run(run())


def test_a_lull_mid_run_does_not_integrate_a_partial_tick(monkeypatch):
    node = _node()
    seen = {}
    # Tick 2 has agent 2's pose still to come (a lockstep run waits for it); then it comes.
    _lulls(node, monkeypatch,
           lambda: _feed(node, *[_pose(1, i) for i in range(3)], _status(1), _pose(2, 0), _pose(2, 1)),
           lambda: (seen.update(done_k=node.done_k, waiting=set(node.ticks)), _feed(node, _pose(2, 2), _status(2))))
    assert seen == {"done_k": 1, "waiting": {2}}
    assert node.done_k == 2
    # The grid is what every agent sensed, the late pose included.
    want = SensingTotal(node.sc)
    for k in (1, 2):
        for i in range(3):
            p = _pose(k, i)
            want.add(("t0", i), p.t, p.p, p.sense)
    np.testing.assert_array_equal(node.sensing.total, want.total)


def test_once_the_world_is_done_a_lull_ends_the_partial_tick(monkeypatch):
    node = _node()
    _lulls(node, monkeypatch, lambda: _feed(node, *[_pose(1, i) for i in range(3)], _status(1), _pose(2, 0),
                                            Clock(t=0.1, k=2, dt=0.05, done=True)))
    assert node.done_k == 2 and not node.ticks


def test_a_view_that_joins_a_run_mid_way_draws_from_the_first_whole_tick_it_sees(monkeypatch):
    """Before: a view whose first clock was past the plausibility window of a receiver with no clock yet
    (tick 20) refused every message for the rest of the run and drew nothing."""
    node = _node()
    k = 5000
    _lulls(node, monkeypatch,
           lambda: _feed(node, Clock(t=k * 0.05, k=k, dt=0.05), *[_pose(k, i) for i in range(3)], _status(k),
                         Clock(t=(k + 1) * 0.05, k=k + 1, dt=0.05), *[_pose(k + 1, i) for i in range(3)],
                         _status(k + 1)))
    assert node.done_k == k + 1 and node.rt.implausible == 0
