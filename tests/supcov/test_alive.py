"""How Alive judges a token's disappearance: closed session (lost at once) or late process (absent).

Driven by hand: events are pushed into its bridges with a fake clock, as Zenoh's thread would.
"""

from __future__ import annotations

from supcov.keys import Keys
from supcov.node import CLOSED_SILENCE, GONE_GRACE, Alive, stats_key_of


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


def make(lost_timeout=30.0):
    keys, clock, z = Keys(run="r"), Clock(), FakeNode()
    alive = Alive(z, keys, ["agent/t0/0", "supervisor/t0"], lost_timeout=lost_timeout, clock=clock)
    return alive, keys, clock, z


def beat(alive, keys, name):
    alive.beats.on_sample(stats_key_of(keys, name), b"")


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
    clock.t += CLOSED_SILENCE + 1.0        # a lease expiry: silence before the DELETE
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == [] and "agent/t0/0" in alive.absent
    clock.t += 20.0
    assert alive.update() == []
    clock.t += 10.0                        # 30 s since it was last heard
    assert alive.update() == ["agent/t0/0"]


def test_realtime_declares_a_late_process_lost_at_once():
    alive, keys, clock, _ = make(lost_timeout=0.0)
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))
    alive.update()
    clock.t += 5.0
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == ["agent/t0/0"]


def test_a_token_that_comes_back_is_returned_once_whether_absent_or_lost():
    alive, keys, clock, _ = make(lost_timeout=3.0)
    key = keys.alive("agent", "t0", 0)
    alive.inbox.on_appeared(key)
    alive.update()
    clock.t += 10.0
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
    keys, clock, z = Keys(run="r"), Clock(), FakeNode()
    alive = Alive(z, keys, ["agent/t0/0"], lost_timeout=30.0, clock=clock, closed_grace=8.0)
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))
    beat(alive, keys, "agent/t0/0")
    alive.update()
    clock.t += 0.2
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))   # killed: its session closed at once
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == [] and alive.waited_for("agent/t0/0")
    clock.t += 7.0
    assert alive.update() == []
    alive.inbox.on_appeared(keys.alive("agent", "t0", 0))  # restarted within the grace
    assert alive.update() == [] and alive.take_returned() == ["agent/t0/0"]
    clock.t += 0.5
    alive.inbox.on_gone(keys.alive("agent", "t0", 0))   # killed again, and this time not back
    clock.t += GONE_GRACE + 0.01
    assert alive.update() == []
    clock.t += 8.0                                      # the grace counts from when the loss was seen
    assert alive.update() == ["agent/t0/0"]


def test_realtime_ignores_the_rejoin_grace():
    keys, clock, z = Keys(run="r"), Clock(), FakeNode()
    alive = Alive(z, keys, ["agent/t0/0"], lost_timeout=0.0, clock=clock, closed_grace=8.0)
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
