"""The recorder's end: after the last final report it records until the bus has been quiet for SETTLE
(a process's last poses can trail its final report, which travels ahead of the data), but never past the
drain deadline.  In-process: the recorder on a fake Zenoh node with a clock the test moves; samples are
handed to it as Zenoh's thread would, and the file it finishes is read back."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import pytest

from recorder.node import DRAIN_TIMEOUT, SETTLE, RecorderNode
from supcov import wire
from supcov.mcap_io import read_records
from supcov.messages import Clock, NodeStats
from supcov.node import NodeConfig, Runtime

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.toml"
WAIT = 60.0   # s: bound on every wait for the recorder (each ends when its event comes)

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fake_zenoh import FakeNode  # noqa: E402


class Node(FakeNode):
    def subscribe(self, key, cb, **kw):
        pass


class FakeClock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


class Run:
    """A recorder of tests/data/tiny.toml (run id "r") and the processes it waits for: world, t0's supervisor
    and agents (their tokens appear at once)."""

    def __init__(self, tmp_path: Path):
        self.rt = Runtime(NodeConfig(scenario=str(TINY), run_id="r"), "recorder")
        self.keys, self.clock = self.rt.keys, FakeClock()
        self.path = tmp_path / "run.mcap"
        self.rec = RecorderNode(self.rt, Node(), self.path, flush_interval=0.5, compression="zstd",
                                clock=self.clock)
        self.others = sorted(self.rt.alive_names())
        for name in self.others + ["recorder"]:
            self.rec.alive.inbox.on_appeared(self.keys.alive(*name.split("/")))
        self.seq = 0

    def put(self, key: str, payload: bytes) -> None:
        self.rec._on_sample(key, payload)   # what Zenoh's thread does with a sample

    def send(self, key: str, msg) -> None:
        self.put(key, wire.encode(msg, self.seq))
        self.seq += 1

    def end_of_run(self, k: int = 3) -> None:
        """The world's last clock, every process's final report, the world's token gone."""
        dt = self.rt.sc.run.dt
        for i in range(k + 1):
            self.send(self.keys.clock(), Clock(t=i * dt, k=i, dt=dt, done=i == k))
        for name in self.others:
            role, _, rest = name.partition("/")
            self.send(self.keys.stats(role, rest), NodeStats(t=k * dt, k=k, role=role, name=rest, invalid=0,
                                                             dropped=0, deadline_misses=0, final=True))
        for name in self.others:
            self.rec.alive.inbox.on_gone(self.keys.alive(*name.split("/")))

    def recorded(self) -> list[tuple[str, bytes]]:
        return [(r.key, r.payload) for r in read_records(self.path)]


async def _finished(task: asyncio.Task) -> bool:
    done, _ = await asyncio.wait({task}, timeout=WAIT)
    return task in done


async def _looked(run: Run, task: asyncio.Task) -> None:
    """Until the recorder has looked at the quiet again, on the clock as the test left it (or finished)."""
    seen = run.rec.settle_looks
    loop = asyncio.get_running_loop()
    deadline = loop.time() + WAIT
    while run.rec.settle_looks == seen and not task.done():
        assert loop.time() < deadline, "the recorder did not look again"
        await asyncio.sleep(0.01)


@pytest.mark.timeout(90)
def test_a_pose_that_trails_the_last_final_report_within_the_settle_is_recorded(tmp_path):
    run = Run(tmp_path)
    late_key = run.keys.pose("t0", 0)

    async def go():
        task = asyncio.create_task(run.rec.run(asyncio.Event()))
        run.end_of_run()
        await asyncio.wait_for(run.rec.settling.wait(), WAIT)   # every final report is in
        for late in (b"late pose 1", b"late pose 2"):
            run.clock.t += SETTLE * 0.8
            await _looked(run, task)
            assert not task.done()
            run.put(late_key, late)             # overtaken by its final report: quiet for less than SETTLE again
        run.clock.t += SETTLE * 0.8             # 2.4 SETTLE since the last report: a settle counted from the
        await _looked(run, task)                # reports would have finished before the second pose
        assert not task.done()
        run.clock.t += SETTLE * 0.3             # quiet for longer than SETTLE: the file is finished
        assert await _finished(task) and task.result() == 0

    asyncio.run(go())
    got = run.recorded()
    assert (late_key, b"late pose 1") in got and (late_key, b"late pose 2") in got
    assert sum(1 for k, _ in got if k.startswith(run.keys.stats(""))) == len(run.others)


@pytest.mark.timeout(90)
def test_a_flood_cannot_hold_the_recorder_past_its_drain_deadline(tmp_path):
    """Samples keep coming more often than SETTLE (a stranger flooding the run's keys): the recorder still
    finishes once DRAIN_TIMEOUT has passed since the world's end, and not before."""
    run = Run(tmp_path)
    key = run.keys.pose("t0", 1)

    async def go():
        task = asyncio.create_task(run.rec.run(asyncio.Event()))
        run.end_of_run()
        await asyncio.wait_for(run.rec.settling.wait(), WAIT)
        start = run.clock.t                      # the drain began no later than this (the clock stood still)
        n = 0
        while run.clock.t + SETTLE * 0.9 < start + DRAIN_TIMEOUT:
            run.put(key, b"flood %d" % n)
            n += 1
            run.clock.t += SETTLE * 0.9
            await _looked(run, task)
            assert not task.done(), f"finished {run.clock.t - start:.3f} s into the drain, before its deadline"
        run.put(key, b"flood last")
        run.clock.t = start + DRAIN_TIMEOUT       # the deadline, with the flood still going
        assert await _finished(task) and task.result() == 0
        return n

    n = asyncio.run(go())
    flood = [p for k, p in run.recorded() if k == key]
    assert len(flood) == n + 1 and n == int(DRAIN_TIMEOUT / (SETTLE * 0.9))
