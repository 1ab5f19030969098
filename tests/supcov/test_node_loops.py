"""The node loops' shared parts in supcov.node: pump, Stall, Ticker (no Zenoh: Inbox fed by hand)."""

from __future__ import annotations

import asyncio
import threading

import pytest

from supcov.node import Stall, Ticker, pump
from supcov.zenoh_io import Inbox


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_stall_is_due_once_per_period_and_restarts_on_progress():
    clock = FakeClock()
    s = Stall(5.0, clock=clock)
    clock.now += 4.9
    assert not s.due()
    clock.now += 0.2
    assert s.due() and not s.due()        # reported, and the count restarted
    clock.now += 5.1
    assert s.due()                        # a stall that goes on is reported again after another period
    clock.now += 3.0
    s.progress()
    clock.now += 4.0
    assert not s.due() and s.waited == pytest.approx(4.0)


def test_stall_once_reports_a_stall_a_single_time_but_keeps_counting():
    clock = FakeClock()
    s = Stall(5.0, once=True, clock=clock)
    clock.now += 6.0
    assert s.due()
    clock.now += 30.0
    assert not s.due() and s.waited == pytest.approx(36.0)   # the lost-timeout check reads this
    s.progress()
    clock.now += 6.0
    assert s.due()


@pytest.mark.timeout(30)
def test_pump_hands_over_a_burst_from_another_thread_in_order_and_times_out_when_idle():
    async def main():
        inbox = Inbox()
        got = []
        assert not await pump(inbox, got.append, timeout=0.01)
        producer = threading.Thread(target=lambda: [inbox.on_sample(f"k/{i}", bytes([i])) for i in range(50)])
        producer.start()
        while len(got) < 50:
            assert await pump(inbox, got.append, timeout=10.0), "no message within 10 s"
        producer.join()
        assert [m.key for m in got] == [f"k/{i}" for i in range(50)]

    asyncio.run(main())


@pytest.mark.timeout(30)
def test_ticker_waits_out_each_period_and_handles_what_arrives_meanwhile():
    async def main():
        loop = asyncio.get_running_loop()
        inbox = Inbox()
        got = []
        t = Ticker(0.05)
        start = t.deadline
        arrived: list[float] = []   # when the loop ran the arrival (loop clock)

        def arrive() -> None:
            arrived.append(loop.time())
            inbox.on_sample("a", b"1")

        loop.call_later(0.01, arrive)
        await t.wait_period(inbox, got.append)
        assert loop.time() >= start + 0.05            # never returns before the period's end
        # Whatever arrived by the time the period is waited out is handed over, once. Judged on whether
        # the loop really ran the 0.01 s arrival: a test thread descheduled for the whole period (beside
        # CPU hogs) is back after its deadline before the loop ever ran it, and then nothing had come yet.
        assert [m.key for m in got] == ["a"] * len(arrived)
        await t.wait_period(inbox, got.append)
        assert loop.time() >= start + 0.10 and t.deadline == pytest.approx(start + 0.10)
        assert [m.key for m in got] == ["a"] * len(arrived)

    asyncio.run(main())


@pytest.mark.timeout(30)
def test_a_caller_back_after_its_deadline_still_gets_what_is_queued():
    """A world that overran its period (or got no CPU) must still take the commands that came meanwhile:
    before, wait_period returned at once past its deadline, so they were counted as misses and then
    dropped as stale."""
    async def main():
        loop = asyncio.get_running_loop()
        inbox = Inbox()
        got = []
        t = Ticker(0.05)
        inbox.on_sample("cmd", b"1")              # came in time, while the caller was busy
        t.deadline = loop.time() - 0.2            # the caller is back 0.15 s after this period's end
        await t.wait_period(inbox, got.append)
        assert [m.key for m in got] == ["cmd"]
        assert t.overran() >= 2                   # and its lateness is still counted as before

    asyncio.run(main())


@pytest.mark.timeout(30)
def test_ticker_counts_overrun_periods_and_starts_afresh():
    async def main():
        loop = asyncio.get_running_loop()
        t = Ticker(0.05)
        t.deadline = loop.time() - 0.26      # as if the caller's work ran 0.26 s past the deadline
        lost = t.overran()
        assert lost >= 5                     # 0.26 s behind: at least 5 whole periods of 0.05 s
        assert loop.time() - t.deadline < 0.05 or lost > 5   # resynchronised to now
        t.deadline = loop.time() + 1.0       # ahead of time: nothing lost, deadline kept
        assert t.overran() == 0 and t.deadline > loop.time()

    asyncio.run(main())
