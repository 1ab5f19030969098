"""`supcov bench distributed`'s per-process CPU and memory: the /proc sampler and the per-tick arithmetic."""

from __future__ import annotations

import math
import subprocess
import sys
import time

import pytest

from supcov.app.bench_distributed import ProcSampler, format_tables

# A grandchild that names itself an agent on its command line, starts 4 idle threads, burns 0.4 s
# of CPU, then waits for its stdin to close (so the test decides when it ends, not the machine's load).
BURN = ("import sys, threading, time\n"
        "for _ in range(4): threading.Thread(target=threading.Event().wait, daemon=True).start()\n"
        "t = time.process_time()\n"
        "while time.process_time() - t < 0.4: pass\n"
        "sys.stdin.read()\n")
PARENT = ("import subprocess, sys\n"
          f"subprocess.run([sys.executable, '-c', {BURN!r}, 'supcov.app.cli', 'agent'])\n")


@pytest.mark.timeout(90)
def test_sampler_finds_the_roles_under_a_launcher_and_reads_their_cpu():
    proc = subprocess.Popen([sys.executable, "-c", PARENT], stdin=subprocess.PIPE)
    try:
        with ProcSampler(proc.pid, period=0.05) as sampler:
            deadline = time.monotonic() + 60
            agent_cpu = 0.0
            while agent_cpu < 0.35 and time.monotonic() < deadline:
                agents = [s for s in list(sampler.samples.values()) if s[0] == "agent"]
                agent_cpu = agents[0][1][-1][1] if agents and agents[0][1] else 0.0
                time.sleep(0.05)  # polls a reading the sampler thread makes; orders nothing
            roles = {s[0] for s in sampler.samples.values()}
        assert agent_cpu >= 0.35, "the burning grandchild's CPU was never read"
        assert roles == {"launcher", "agent"}  # the parent is the root; nothing else is counted
        pid, agent = next((p, s) for p, s in sampler.samples.items() if s[0] == "agent")
        assert agent[2] > 1.0  # peak RSS of a Python process, MB
        assert sampler.threads[pid] == 5  # its main thread and the 4 it started
    finally:
        proc.stdin.close()
        proc.wait(timeout=30)


def test_per_tick_takes_the_cpu_between_the_first_and_last_tick_only():
    s = ProcSampler(0)
    # One process: 1 s CPU of startup before the first tick, then 2 ms per tick at 100 ticks/s, then 1 s at exit.
    series = [(9.0, 0.5), (9.9, 1.0), (10.05, 1.01), (11.05, 1.21), (12.05, 1.41), (12.5, 2.5)]
    s.samples = {1: ("agent", series, 50.0), 2: ("world", [(10.5, 3.0)], 60.0)}
    s.private = {1: 20.0}
    s.pss = {1: 31.0}
    ticks = {k: 10.0 + k * 0.01 for k in range(201)}  # ticks 0…200 from t = 10 s to 12 s
    out = s.per_tick(ticks)
    # The readings inside the ticks' span (10 s … 12 s) are those at 10.05 s and 11.05 s: 0.20 s of CPU
    # over the ticks that began between them; the startup and exit readings are left out.
    began = sum(1 for t in ticks.values() if 10.05 < t <= 11.05)
    assert out["agent"]["cpu_ms_per_tick"] == pytest.approx(0.20 / began * 1e3)
    assert 1.9 < out["agent"]["cpu_ms_per_tick"] < 2.1
    assert out["agent"]["rss_mb_max"] == 50.0 and out["agent"]["private_mb_max"] == 20.0
    assert out["agent"]["pss_mb_max"] == 31.0
    assert math.isnan(out["world"]["cpu_ms_per_tick"])  # a single reading inside the run: no figure, not a guess
    assert s.per_tick({0: 1.0}) == {}


def test_the_table_shows_every_kind_with_its_share_of_a_core():
    roles = {"_rate": 50.0, "agent": {"processes": 4, "cpu_ms_per_tick": 2.0, "cpu_ms_per_tick_max": 2.5,
                                      "rss_mb_max": 98.0, "private_mb_max": 35.0, "pss_mb_max": 47.0,
                                      "threads_max": 7}}
    text = format_tables({}, {}, 1, 20.0, False, None, {("lockstep", 4): roles}, 1.5)
    row = next(line for line in text.splitlines() if "lockstep N=4" in line)
    assert row.split() == ["lockstep", "N=4", "agent", "4", "2.00", "2.50", "10%", "98", "35", "47", "7"]
    assert "host reference (np.exp, 33×33) 1.50 µs" in text
