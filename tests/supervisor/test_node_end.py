"""A supervisor still behind when a realtime run ends does not take its agents leaving for losses.

Found in a 64-agent realtime run beside CPU hogs: the world sent its last clock (``done``), every agent
sent its final report and exited, and the supervisor — a tick behind, the last clock still in its inbox
— saw the tokens go, judged them after the grace and listed agents lost at t = 9.95 s of a 10 s run.
Driven here in-process with the node's own inboxes and a fake clock, in the order that run had.
"""

from __future__ import annotations

import sys
from pathlib import Path

from supcov import wire
from supcov.messages import Clock, NodeStats
from supcov.node import GONE_GRACE, NodeConfig, Runtime, agent_name, stats_key_of
from supcov.zenoh_io import Message
from supervisor.node import SupervisorNode

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.toml"

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fake_zenoh import FakeNode  # noqa: E402


class FakeClock:
    def __init__(self, t: float):
        self.t = t

    def __call__(self) -> float:
        return self.t


SEQ = iter(range(1, 10 ** 6))


def _clock(k: int, done: bool = False) -> bytes:
    return wire.encode(Clock(t=k * 0.05, k=k, dt=0.05, done=done), next(SEQ))


def _report(name: str, k: int, final: bool) -> bytes:
    role, _, rest = name.partition("/")
    return wire.encode(NodeStats(t=k * 0.05, k=k, role=role, name=rest, invalid=0, dropped=0,
                                 deadline_misses=0, final=final), next(SEQ))


def test_agents_leaving_after_the_last_clock_are_not_lost_but_a_killed_one_is():
    rt = Runtime(NodeConfig(scenario=str(TINY), run_id="r", mode="realtime"), "supervisor", "t0")
    sup = SupervisorNode(rt, FakeNode(), "t0")
    keys, alive = rt.keys, sup.alive
    t0 = alive.clock()
    clock = FakeClock(t0)
    alive.clock = alive.inbox.clock = alive.beats.clock = clock
    names = [agent_name("t0", i) for i in range(sup.core.n)]
    assert len(names) == 3
    for n in names:
        alive.inbox.on_appeared(keys.alive(*n.split("/")))
    # Ticks 0 … 198 handled (the world's clocks; the agents' reports as heartbeats).
    for k in range(199):
        sup.handle(Message(keys.clock(), _clock(k), clock.t))
        clock.t += 0.05
    for n in names:
        alive.beats.on_sample(stats_key_of(keys, n), _report(n, 198, final=False))
    sup._check_liveliness(sup.clock_t)
    assert sup.clock_k == 198 and not any(tr.lost for tr in sup.core.tracks)
    # The world's last clock (tick 199, done) reaches the inbox, but this node is behind: not handled yet.
    sup.inbox.on_sample(keys.clock(), _clock(199, done=True))
    # Agents 0 and 1 end their run on it: final report (naming tick 199), then their sessions close.
    # Agent 2 is SIGKILLed at the same moment: no report, only its token's DELETE.
    for n in names[:2]:
        alive.beats.on_sample(stats_key_of(keys, n), _report(n, 199, final=True))
    for n in names:
        alive.inbox.on_gone(keys.alive(*n.split("/")))
    clock.t += GONE_GRACE + 0.05
    sup._check_liveliness(sup.clock_t)                   # judged while tick 199 still waits in the inbox
    assert [tr.lost for tr in sup.core.tracks] == [False, False, True]
    for _ in range(3):                                   # however long it stays behind
        clock.t += 5.0
        sup._check_liveliness(sup.clock_t)
        assert [tr.lost for tr in sup.core.tracks] == [False, False, True]
    for m in sup.inbox.drain():                          # it catches up: the run is over
        sup.handle(m)
    assert sup.over
    sup._check_liveliness(sup.clock_t)
    assert [tr.lost for tr in sup.core.tracks] == [False, False, True]


def test_a_supervisor_far_behind_its_inbox_still_believes_reports_from_later_ticks():
    """Starved (seen at nice 19 beside CPU hogs): the supervisor had handled clock 23 while clocks up to the
    run's last (199) waited in its inbox; the agents' reports of tick ~195 were refused as "far ahead of the
    newest clock (tick 23)", so their final reports were not heard and every agent leaving at the end was
    called lost. Each message is judged at the time it arrived, as is each clock it accepts."""
    rt = Runtime(NodeConfig(scenario=str(TINY), run_id="r", mode="realtime"), "supervisor", "t0")
    sup = SupervisorNode(rt, FakeNode(), "t0")
    keys, alive = rt.keys, sup.alive
    clock = FakeClock(alive.clock() - 60.0)   # this run's wall time, in the past of the process's own
    alive.clock = alive.inbox.clock = alive.beats.clock = sup.inbox.clock = clock
    names = [agent_name("t0", i) for i in range(sup.core.n)]
    for n in names:
        alive.inbox.on_appeared(keys.alive(*n.split("/")))
    for k in range(200):                      # the world runs at 20 Hz: every clock arrives in time ...
        sup.inbox.on_sample(keys.clock(), _clock(k, done=k == 199))
        if k == 195:
            for n in names:
                alive.beats.on_sample(stats_key_of(keys, n), _report(n, 195, final=False))
        clock.t += 0.05
    for m in sup.inbox.drain(24):             # ... but this node has handled only ticks 0 … 23
        sup.handle(m)
    assert sup.clock_k == 23 and not sup.over
    for n in names[:2]:                       # agents 0 and 1 end their run on the last clock
        alive.beats.on_sample(stats_key_of(keys, n), _report(n, 199, final=True))
    for n in names:                           # agent 2 is killed as they leave
        alive.inbox.on_gone(keys.alive(*n.split("/")))
    clock.t += GONE_GRACE + 0.05
    sup._check_liveliness(sup.clock_t)
    assert rt.implausible == 0, "true reports from later ticks were refused"
    assert [tr.lost for tr in sup.core.tracks] == [False, False, True]
    for m in sup.inbox.drain():
        sup.handle(m)
    assert sup.over and rt.implausible == 0
