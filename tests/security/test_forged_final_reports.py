"""A stranger's final stats reports against the liveness judge (supcov.node.Alive), in process.

A process that leaves by itself sends a final report naming the newest tick it knows, and Alive judges its
token's DELETE only once the role has handled a clock past that tick (so a judge still behind the run's
last clock does not take the agents leaving at the end for losses).  On a plain bus anyone can put that
report on an agent's stats key.  Two holes were found this way (docs/hostile-bus.md, red-team findings):
a forged later tick kept a killed agent waited for at a lockstep barrier for ever, and a forged tick 0
undid a behind judge's wait.  Each test runs a control (no forgery) beside the forged case.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from supcov import wire
from supcov.messages import Clock, NodeStats
from supcov.node import GONE_GRACE, Alive, NodeConfig, Runtime, stats_key_of

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.toml"
AGENT = "agent/t0/1"


class _Node:
    stale, generation = False, 0

    def subscribe(self, key, cb):
        pass

    def watch_liveliness(self, key, on_appeared, on_gone, history=True):
        pass


class _Clock:
    t = 100.0

    def __call__(self):
        return self.t


def _supervisor(k: int, lockstep: bool = True):
    """A supervisor's judge that has handled the world's clock of tick ``k`` (its Alive fed by hand)."""
    rt = Runtime(NodeConfig(scenario=str(TINY), run_id="r", mode="lockstep" if lockstep else "realtime"),
                 "supervisor", "t0")
    clock = _Clock()
    for j in range(k + 1):   # the world's clocks of ticks 0..k, in order
        assert rt.take(rt.keys.clock(), wire.encode(Clock(t=j * 0.05, k=j, dt=0.05), j), clock.t) is not None
    alive = Alive(_Node(), rt.keys, [AGENT], lost_timeout=30.0 if lockstep else 0.0, clock=clock,
                  judge=rt.heartbeat)
    alive.inbox.on_appeared(rt.keys.alive("agent", "t0", 1))
    return rt, alive, clock


def _report(rt, k: int, final: bool, seq: int) -> None:
    """A report on the agent's stats key, as the agent or a stranger puts it (the same bytes either way)."""
    st = NodeStats(t=k * 0.05, k=k, role="agent", name="t0/1", invalid=0, dropped=0, deadline_misses=0, final=final)
    rt_key = stats_key_of(rt.keys, AGENT)
    return rt_key, wire.encode(st, seq)



@pytest.mark.parametrize("forged", [False, True], ids=["control", "forged"])
def test_a_forged_final_report_of_a_later_tick_keeps_a_killed_agent_waited_for_no_longer_than_a_silent_one(forged):
    """The agent reports at tick 100 (its own, ordinary report); a stranger puts a final report naming tick 120
    (20 ticks ahead: plausible at a lockstep supervisor); the agent is then SIGKILLed (its session closes, no
    final report of its own).  A killed process is lost at once; here it is 'leaving', waited for at the
    lockstep barrier while the clock stays short of tick 120, which it never passes (the world waits for
    this supervisor's status of tick 100, which waits for the dead agent's pose).  So the wait is bounded
    as a silent agent's is: lost once --lost-timeout (30 s) has passed since its DELETE."""
    rt, alive, clock = _supervisor(100)
    alive.beats.on_sample(*_report(rt, 100, False, 1))
    assert alive.update(100) == []
    clock.t += 0.1
    if forged:
        alive.beats.on_sample(*_report(rt, 120, True, 10 ** 6))   # the stranger's
    clock.t += 0.1
    alive.inbox.on_gone(rt.keys.alive("agent", "t0", 1))                      # SIGKILL
    clock.t += GONE_GRACE + 0.01
    t_kill = clock.t - GONE_GRACE - 0.01
    lost = alive.update(100)
    while not lost and clock.t < t_kill + 60:   # the clock still at tick 100; the judge looks as the roles do
        clock.t += 0.25
        lost += alive.update(100)
    if forged:
        # lost_timeout of the judge's looking on, counted from when the DELETE was judged (after the grace)
        assert alive.lost_timeout <= clock.t - t_kill <= alive.lost_timeout + GONE_GRACE + 0.25 + 0.01
    assert lost == [AGENT] and not alive.waited_for(AGENT)


@pytest.mark.parametrize("forged", [False, True], ids=["control", "forged"])
@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
def test_a_forged_final_report_of_tick_0_undoes_the_wait_of_a_judge_behind_the_last_clock(lockstep, forged):
    """The run ends at tick 200: the agent's own final report names it and it leaves.  This judge is behind
    (it has handled tick 199 only), which is why Alive waits for a clock past 200.  A stranger's final report
    of tick 0 at t = 0 (plausible at any receiver) put after the agent's own replaces its tick: the judge takes
    the departure for a loss at once, the symptom the final report's tick was made to stop (23 agents
    listed lost at the end of a loaded 64-agent realtime run)."""
    rt, alive, clock = _supervisor(199, lockstep)
    alive.beats.on_sample(*_report(rt, 199, False, 1))
    assert alive.update(199) == []
    clock.t += 0.05
    alive.beats.on_sample(*_report(rt, 200, True, 2))         # the agent's own, at the end
    clock.t += 0.01
    if forged:
        alive.beats.on_sample(*_report(rt, 0, True, 10 ** 6))     # the stranger's
    alive.inbox.on_gone(rt.keys.alive("agent", "t0", 1))
    clock.t += GONE_GRACE + 0.1
    assert alive.update(199) == [] and AGENT in alive.leaving
