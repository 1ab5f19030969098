"""How Alive judges a token's disappearance: closed session (lost at once) or late process (absent).

Driven by hand: events are pushed into its bridges with a fake clock, as Zenoh's thread would.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import msgpack
import pytest

from supcov import wire
from supcov.keys import Keys
from supcov.messages import NodeStats
from supcov.node import CLOSED_SILENCE, GONE_GRACE, JUDGE_AWAY, NODE_LEASE_MS, Alive, NodeConfig, Runtime, stats_key_of

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.toml"


class FakeNode:
    """What Alive uses of a ZenohNode: declarations (recorded, never called) and the link state."""

    def __init__(self):
        self.stale = False
        self.generation = 0
        self.subscribed: list[str] = []

    def subscribe(self, key, cb):
        self.subscribed.append(key)

    def watch_liveliness(self, key, on_appeared, on_gone, history=True):
        pass


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def runtime() -> Runtime:
    """A world's runtime on tests/data/tiny.toml (run id "r"): the judge of the heartbeats, as in the world."""
    return Runtime(NodeConfig(scenario=str(TINY), run_id="r"), "world")


def make(lost_timeout=30.0, rt=None, **kw):
    rt = rt or runtime()
    keys, clock, z = rt.keys, Clock(), FakeNode()
    alive = Alive(z, keys, kw.pop("names", ["agent/t0/0", "supervisor/t0"]), lost_timeout=lost_timeout,
                  clock=clock, judge=rt.heartbeat, **kw)
    alive.rt = rt
    return alive, keys, clock, z


_SEQ = iter(range(10 ** 9))


def report(name: str, k: int = 0, seq: int | None = None, final: bool = False) -> bytes:
    """A valid stats report of the process with liveliness name ``name`` at tick ``k`` (``final``: its last)."""
    role, _, rest = name.partition("/")
    st = NodeStats(t=k * 0.05, k=k, role=role, name=rest, invalid=0, dropped=0, deadline_misses=0, final=final)
    return wire.encode(st, next(_SEQ) if seq is None else seq)


def beat(alive, keys, name, payload=None):
    alive.beats.on_sample(stats_key_of(keys, name), report(name) if payload is None else payload)


def look(alive, clock, seconds: float, k: int | None = None, step: float = 0.25) -> list[str]:
    """``seconds`` pass with the judge looking every ``step`` s, as the roles do (every node.POLL at least);
    the names it declared gone meanwhile."""
    lost, end = [], clock.t + seconds
    while clock.t < end:
        clock.t = min(end, clock.t + step)
        lost += alive.update(k)
    return lost


def test_heartbeats_are_the_stats_keys():
    alive, keys, _, z = make()
    assert z.subscribed == [keys.stats("agent", "t0/0"), keys.stats("supervisor", "t0")]


def test_a_token_gone_right_after_a_heartbeat_is_a_closed_session_and_lost_at_once():
    alive, keys, clock, _ = make()
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))
    beat(alive, keys, "agent/t0/0")
    assert alive.update() == []
    clock.t += 0.5
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))
    assert alive.update() == []            # not before the grace
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == ["agent/t0/0"]


def test_a_token_gone_after_a_long_silence_is_late_then_lost_after_the_timeout():
    alive, keys, clock, _ = make(lost_timeout=30.0)
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))
    beat(alive, keys, "agent/t0/0")
    alive.update()
    heard = clock.t
    assert look(alive, clock, CLOSED_SILENCE + 1.0) == []    # a lease expiry: silence before the DELETE
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == [] and "agent/t0/0" in alive.absent
    assert look(alive, clock, heard + 30.0 - 0.01 - clock.t) == []
    clock.t = heard + 30.0                 # 30 s since it was last heard
    assert alive.update() == ["agent/t0/0"]


def test_realtime_declares_a_late_process_lost_at_once():
    alive, keys, clock, _ = make(lost_timeout=0.0)
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))
    alive.update()
    assert look(alive, clock, 5.0) == []
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == ["agent/t0/0"]


def test_a_token_that_comes_back_is_returned_once_whether_absent_or_lost():
    alive, keys, clock, _ = make(lost_timeout=3.0)
    key = keys.alive("agent", "t0", 0)
    alive.inbox.on_appeared(key)
    alive.update()
    assert look(alive, clock, 10.0) == []
    alive.inbox.on_gone(key)
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == ["agent/t0/0"]  # silent 10 s > 3 s: lost
    alive.inbox.on_appeared(key)
    alive.update()
    assert alive.take_returned() == ["agent/t0/0"] and alive.take_returned() == []
    assert "agent/t0/0" in alive.present


def test_deletes_seen_while_our_own_link_dropped_are_ignored():
    alive, keys, clock, z = make()
    alive.inbox.on_appeared(keys.alive("supervisor", "t0"))
    beat(alive, keys, "supervisor/t0")
    alive.update()
    alive.inbox.on_gone(keys.alive("supervisor", "t0"))  # Zenoh reports every token gone...
    alive.update()
    z.generation += 1                                     # ...because our session was replaced
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == [] and not alive.absent


def test_with_a_rejoin_grace_a_closed_session_is_waited_for_then_lost():
    alive, keys, clock, z = make(lost_timeout=30.0, names=["agent/t0/0"], closed_grace=8.0)
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))
    beat(alive, keys, "agent/t0/0")
    alive.update()
    clock.t += 0.2
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))   # killed: its session closed at once
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == [] and alive.waited_for("agent/t0/0")
    assert look(alive, clock, 7.0) == []
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))  # restarted within the grace
    assert alive.update() == [] and alive.take_returned() == ["agent/t0/0"]
    clock.t += 0.5
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))   # killed again, and this time not back
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == []
    seen = clock.t
    assert look(alive, clock, 8.0 - 0.01) == []
    clock.t = seen + 8.0                                # the grace counts from when the loss was seen
    assert alive.update() == ["agent/t0/0"]


def test_realtime_ignores_the_rejoin_grace():
    alive, keys, clock, z = make(lost_timeout=0.0, names=["agent/t0/0"], closed_grace=8.0)
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))
    alive.update()
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == ["agent/t0/0"]


def test_declared_gone_then_a_fresh_report_is_a_return_but_an_older_one_is_not():
    alive, keys, clock, _ = make()
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))
    beat(alive, keys, "agent/t0/0")
    alive.update()
    clock.t += 1.0
    beat(alive, keys, "agent/t0/0")          # a report already on its way...
    clock.t += 0.1
    alive.declare_gone("agent/t0/0")         # ... when the role judged it lost (silent at a barrier)
    alive.update()                           # the report arrived before the declaration: no return
    assert alive.take_returned() == [] and "agent/t0/0" in alive.gone_names
    clock.t += 5.0
    beat(alive, keys, "agent/t0/0")          # it reports again: it is back
    alive.update()
    assert alive.take_returned() == ["agent/t0/0"] and "agent/t0/0" not in alive.gone_names


def test_only_a_valid_report_of_the_named_process_is_a_heartbeat_and_the_rest_is_counted():
    """Garbage, a report of another process and a report from far ahead on agent t0/0's stats key are no
    sign of life: after them, its token's DELETE still follows a long silence (a late process, absent), and
    each is counted by kind and reason (or as implausible) like any bad input. A valid report is one."""
    alive, keys, clock, _ = make(lost_timeout=30.0)
    rt, name = alive.rt, "agent/t0/0"
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))
    beat(alive, keys, name)
    alive.update()
    heard = alive.last_heard[name]
    clock.t += CLOSED_SILENCE + 1.0
    good = msgpack.unpackb(report(name))
    forged = [b"\xc1junk", msgpack.packb({**good, "v": 0}), msgpack.packb({**good, "type": "pose"}),
              msgpack.packb({**good, "k": "seven"}),
              report("agent/t0/1"), report("supervisor/t0"), report("world"),   # valid, but of another process
              report(name, k=10 ** 6)]                                           # far ahead of any clock
    for payload in forged:
        beat(alive, keys, name, payload)
    alive.update()
    assert alive.last_heard[name] == heard
    assert Counter(rt.invalid_by) == {"stats/undecodable": 1, "stats/version": 1, "stats/type": 1, "stats/field": 4}
    assert rt.invalid == 7 and rt.implausible == 1
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == [] and name in alive.absent      # judged by its real silence: late, not closed
    beat(alive, keys, name)                                   # its own valid report: heard again
    alive.update()
    assert alive.last_heard[name] == clock.t


def test_heartbeats_need_a_judge():
    with pytest.raises(TypeError, match="judge"):
        Alive(FakeNode(), Keys(run="r"), ["agent/t0/0"])
    Alive(FakeNode(), Keys(run="r"))          # no heartbeats (the recorder): nothing to judge


def test_a_report_from_before_the_first_tick_is_a_heartbeat_even_at_a_world_with_no_clock_yet():
    """Processes report from their start (tick 0); the world publishes tick 0 only once every process is up
    and allows no tick ahead of its own clock: a report of tick 0 is still true there, tick 1 is not."""
    rt = runtime()
    rt.watch.ahead, rt.watch.rate = 0, 0.0           # as the world sets its watch (world/node.py)
    keys = rt.keys
    key = keys.stats("agent", "t0/0")
    assert rt.heartbeat(key, report("agent/t0/0", k=0)) and rt.implausible == 0
    assert not rt.heartbeat(key, report("agent/t0/0", k=1)) and rt.implausible == 1


# ---------------------------------------------------------------------------
# A process that leaves by itself: its final report names the newest tick it knew (at the end of a run,
# the world's last clock), and its DELETE is judged against the clock the role has handled.

def _leaves(alive, keys, clock, k_final=3, overtaken=False):
    """agent t0/0 sends its final report at tick ``k_final`` and its session closes (``overtaken``: the
    DELETE arrives first and the report within the grace, as a router's queue can deliver them)."""
    key = keys.alive("agent", "t0", 0)
    alive.inbox.on_appeared(key)
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=1))
    assert alive.update(1) == []
    clock.t += 0.5
    final = report("agent/t0/0", k=k_final, final=True)
    if overtaken:
        alive.inbox.on_gone(key)
        assert alive.update(1) == []
        clock.t += GONE_GRACE / 2
        beat(alive, keys, "agent/t0/0", final)
    else:
        beat(alive, keys, "agent/t0/0", final)
        alive.inbox.on_gone(key)
    clock.t += GONE_GRACE + 0.01


@pytest.mark.parametrize("lost_timeout", [0.0, 30.0], ids=["realtime", "lockstep"])
@pytest.mark.parametrize("overtaken", [False, True], ids=["report-first", "delete-first"])
def test_a_process_leaving_after_the_last_clock_is_not_lost_by_a_judge_still_behind_it(lost_timeout, overtaken):
    """The judge has handled tick 2; the agent left after tick 3's clock (the run's last): however long the
    judge takes to handle that clock, the departure is no loss (the role stops judging once it has)."""
    alive, keys, clock, _ = make(lost_timeout=lost_timeout)
    _leaves(alive, keys, clock, k_final=3, overtaken=overtaken)
    for _ in range(5):
        assert alive.update(2) == [] and "agent/t0/0" in alive.leaving
        assert alive.waited_for("agent/t0/0") and "agent/t0/0" not in alive.gone_names
        clock.t += 10.0                     # a judge starved for long: still no verdict
    assert alive.update(3) == []            # the last clock itself: the role ends its run on it


@pytest.mark.parametrize("lost_timeout", [0.0, 30.0], ids=["realtime", "lockstep"])
def test_a_process_leaving_mid_run_is_lost_once_the_world_goes_on(lost_timeout):
    """Stopped mid-run (SIGTERM) it also sends a final report: the next clock past its tick shows the run
    goes on without it, and it is lost at once (a closed session)."""
    alive, keys, clock, _ = make(lost_timeout=lost_timeout)
    _leaves(alive, keys, clock, k_final=3)
    assert alive.update(3) == []
    assert alive.update(4) == ["agent/t0/0"] and "agent/t0/0" not in alive.leaving
    assert not alive.waited_for("agent/t0/0")
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=3, final=True))  # a repeat of its last report
    alive.update(5)
    assert alive.take_returned() == []      # saying it leaves is no return


def test_a_killed_process_sends_no_final_report_and_is_lost_at_once_whatever_the_clock():
    alive, keys, clock, _ = make(lost_timeout=0.0)
    key = keys.alive("agent", "t0", 0)
    alive.inbox.on_appeared(key)
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=1))
    alive.update(1)
    alive.inbox.on_gone(key)                # SIGKILL: its session closes, nothing said first
    clock.t += GONE_GRACE + 0.01
    assert alive.update(1) == ["agent/t0/0"]


def test_a_report_after_the_final_one_means_it_is_running_again():
    """A final report followed by an ordinary one (the process was restarted): its next DELETE is judged at
    once again, and a token that returns while it is leaving makes it present, with nothing to re-admit."""
    alive, keys, clock, _ = make(lost_timeout=0.0)
    key = keys.alive("agent", "t0", 0)
    alive.inbox.on_appeared(key)
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=2, final=True))
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=2))
    alive.inbox.on_gone(key)
    clock.t += GONE_GRACE + 0.01
    assert alive.update(1) == ["agent/t0/0"]
    alive.inbox.on_appeared(key)
    alive.update(1)
    alive.take_returned()
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=2, final=True))
    alive.inbox.on_gone(key)
    clock.t += GONE_GRACE + 0.01
    assert alive.update(1) == [] and "agent/t0/0" in alive.leaving
    alive.inbox.on_appeared(key)
    assert alive.update(1) == [] and not alive.leaving and "agent/t0/0" in alive.present
    assert alive.take_returned() == []


def test_without_the_role_s_clock_a_departure_is_judged_as_before():
    """The world (the clock's source, which stops judging once its last clock is out) passes no tick."""
    alive, keys, clock, _ = make(lost_timeout=0.0)
    _leaves(alive, keys, clock, k_final=3)
    assert alive.update() == ["agent/t0/0"]


# ---------------------------------------------------------------------------
# The DELETE may overtake the final report sent before it (docs/choices.md, Losing a process: measured
# within 0.5 ms); the DELETE waits GONE_GRACE for it.  The worst orders on each side of that bound.

def _delete_then_wait(alive, keys, clock, wait):
    """agent t0/0 reports at tick 1; its DELETE arrives; the judge (at tick 2) updates at once and again just
    before ``wait`` s have passed; then its final report of tick 3 arrives ``wait`` s after the DELETE."""
    key = keys.alive("agent", "t0", 0)
    alive.inbox.on_appeared(key)
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=1))
    assert alive.update(1) == []
    clock.t += 0.5
    alive.inbox.on_gone(key)
    got = alive.update(2)
    clock.t += wait - 1e-4
    got += alive.update(2)
    clock.t += 1e-4
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=3, final=True))
    return got


@pytest.mark.parametrize("lost_timeout", [0.0, 30.0], ids=["realtime", "lockstep"])
def test_a_final_report_trailing_its_delete_by_just_under_the_grace_still_makes_a_departure(lost_timeout):
    alive, keys, clock, _ = make(lost_timeout=lost_timeout)
    assert _delete_then_wait(alive, keys, clock, GONE_GRACE - 1e-3) == []
    clock.t += 2e-3                          # the grace is over, the report is in: a departure
    assert alive.update(2) == [] and "agent/t0/0" in alive.leaving
    assert alive.update(3) == [] and alive.late_finals == [] and "agent/t0/0" not in alive.gone_names


@pytest.mark.parametrize("lost_timeout", [0.0, 30.0], ids=["realtime", "lockstep"])
def test_a_final_report_later_than_the_grace_leaves_the_loss_standing_and_is_said(lost_timeout):
    """Past the bound the DELETE is judged without the report (a closed session: lost at once); the report
    that comes after is neither a return nor silent: it is listed in ``late_finals`` with its delay."""
    alive, keys, clock, _ = make(lost_timeout=lost_timeout)
    assert _delete_then_wait(alive, keys, clock, GONE_GRACE + 0.1) == ["agent/t0/0"]
    assert alive.update(2) == [] and alive.take_returned() == []
    assert [(n, k) for n, k, _ in alive.late_finals] == [("agent/t0/0", 3)]
    assert alive.late_finals[0][2] == pytest.approx(GONE_GRACE + 0.1)
    assert "agent/t0/0" in alive.gone_names and not alive.waited_for("agent/t0/0")


def test_a_repeat_of_a_final_report_already_judged_is_not_called_late():
    """Left mid-run after its final report (lost once the world goes on): a repeat of that report is no news."""
    alive, keys, clock, _ = make(lost_timeout=0.0)
    _leaves(alive, keys, clock, k_final=3)
    assert alive.update(4) == ["agent/t0/0"]
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=3, final=True))
    alive.update(5)
    assert alive.late_finals == []


# ---------------------------------------------------------------------------
# A judge that was itself stopped (SIGSTOP) or starved: what arrived meanwhile is still on its way to its
# inboxes when its loop runs again, so the silence it saw meanwhile is no one's but its own.

JUST_UNDER_LEASE = NODE_LEASE_MS / 1000 - 0.1   # s: its session survives, nothing tells it it was away


def _absent_until_just_before_the_timeout(alive, keys, clock, lost_timeout):
    """agent t0/0 goes silent, its token expires (absent), and the judge looks every 0.25 s until 1 s before
    the lost timeout; returns when it was last heard."""
    key = keys.alive("agent", "t0", 0)
    alive.inbox.on_appeared(key)
    beat(alive, keys, "agent/t0/0")
    alive.update()
    heard = clock.t
    clock.t += CLOSED_SILENCE + 1.0
    alive.inbox.on_gone(key)
    while clock.t < heard + lost_timeout - 1.0:
        clock.t += 0.25
        assert alive.update() == []
    assert "agent/t0/0" in alive.absent
    return heard


def test_a_judge_stopped_just_under_its_lease_does_not_take_an_absent_process_that_came_back_for_lost():
    alive, keys, clock, _ = make(lost_timeout=30.0)
    _absent_until_just_before_the_timeout(alive, keys, clock, 30.0)
    clock.t += JUST_UNDER_LEASE       # the judge stopped; meanwhile the agent came back, its token and report
    assert alive.update() == []       # still in the judge's socket when its loop runs again
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))
    beat(alive, keys, "agent/t0/0")
    clock.t += 0.01
    assert alive.update() == []
    assert "agent/t0/0" in alive.present and not alive.gone
    assert alive.take_returned() == ["agent/t0/0"]   # back from absent (the role sends it what it missed)


def test_a_judge_back_from_a_stop_still_declares_a_silent_process_lost_after_the_grace():
    """Nothing arrives after the judge's return: the process that stays silent is lost, but not before the
    judge has looked again GONE_GRACE after its return."""
    alive, keys, clock, _ = make(lost_timeout=30.0)
    _absent_until_just_before_the_timeout(alive, keys, clock, 30.0)
    clock.t += JUST_UNDER_LEASE
    back = clock.t
    assert alive.update() == []
    while clock.t + 0.05 < back + GONE_GRACE:
        clock.t += 0.05
        assert alive.update() == [], f"lost {clock.t - back:.2f} s after the judge came back"
    clock.t = back + GONE_GRACE
    assert alive.update() == ["agent/t0/0"]


def test_a_judge_that_is_always_slow_still_judges_every_other_look():
    """Looks always more than JUDGE_AWAY apart (a starved judge, not a stopped one): a killed process is
    still declared lost, at the second look after its DELETE at the latest."""
    alive, keys, clock, _ = make(lost_timeout=30.0)
    key = keys.alive("agent", "t0", 0)
    alive.inbox.on_appeared(key)
    beat(alive, keys, "agent/t0/0")
    alive.update()
    for _ in range(3):
        clock.t += JUDGE_AWAY + 0.5
        alive.update()                        # looks of a slow judge
    beat(alive, keys, "agent/t0/0")
    alive.inbox.on_gone(key)                  # killed right after a report: a closed session
    verdicts = []
    for _ in range(2):
        clock.t += JUDGE_AWAY + 0.5
        verdicts += alive.update()
    assert verdicts == ["agent/t0/0"]


def test_a_judge_stopped_right_after_a_delete_waits_the_grace_for_the_final_report_after_it_comes_back():
    """The DELETE reached the judge's inbox just before it stopped, the final report only after: the judge
    gives the report GONE_GRACE from its return, not from the DELETE's arrival."""
    alive, keys, clock, _ = make(lost_timeout=0.0)
    key = keys.alive("agent", "t0", 0)
    alive.inbox.on_appeared(key)
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=1))
    assert alive.update(1) == []
    clock.t += 0.5
    alive.inbox.on_gone(key)
    clock.t += JUST_UNDER_LEASE
    assert alive.update(2) == []              # the report is still in the socket
    clock.t += 0.01
    beat(alive, keys, "agent/t0/0", report("agent/t0/0", k=3, final=True))
    clock.t += GONE_GRACE
    assert alive.update(2) == [] and "agent/t0/0" in alive.leaving and alive.late_finals == []
