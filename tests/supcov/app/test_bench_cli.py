"""`supcov bench speed`, `distributed` and `view`, each run once at its smallest size through the CLI.

Not timings: the printed tables' structure, and that every ratio (and share) is a finite positive
number that follows from the measured columns it sits beside (within the rounding of what is printed),
so a ratio taken from the wrong column, inverted, or left out fails whatever the machine's speed.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
NUMBER = r"[0-9][0-9,]*(?:\.[0-9]+)?"


def bench(*args: str, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "supcov.app.cli", "bench", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def value(text: str) -> tuple[float, float]:
    """A printed number → (value, half of its last digit): the interval the unrounded value lies in."""
    text = text.replace(",", "")
    decimals = len(text.partition(".")[2])
    return float(text), 0.5 * 10.0 ** -decimals


def assert_ratio(printed: str, num: str, den: str, scale: float = 1.0) -> None:
    """``printed`` is num/den × scale as far as the rounding of all three allows, and finite and positive."""
    r, dr = value(printed)
    a, da = value(num)
    b, db = value(den)
    assert math.isfinite(r) and r > 0 and a > 0 and b > 0, (printed, num, den)
    lo, hi = (a - da) / (b + db) * scale, (a + da) / (b - db) * scale if b > db else math.inf
    assert lo - dr <= r <= hi + dr, f"ratio {printed} is not {num} / {den} (× {scale:g}): [{lo:.4g}, {hi:.4g}]"


@pytest.mark.timeout(240)
def test_bench_speed_prints_the_real_time_factor_and_each_domain_against_the_40_m_one():
    res = bench("speed", "--repeat", "1", "--ticks", "40", timeout=220)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stdout.splitlines()
    assert re.fullmatch(rf"host reference: np\.exp on a 33×33 window takes ({NUMBER}) µs", lines[0]), lines[0]
    m = re.fullmatch(rf"default, full run \((\d+) ticks\): ({NUMBER})× real time \(median of 1; runs: ({NUMBER})\)",
                     lines[1])
    assert m and int(m[1]) > 0 and float(m[2]) > 0 and m[2] == m[3], lines[1]
    m = re.fullmatch(rf"default, per CPU second of this process: ({NUMBER})× \(median of 1; runs: ({NUMBER})\)",
                     lines[2])
    assert m and float(m[1]) > 0 and m[1] == m[2], lines[2]
    # The two forms of the agents' step, each against the first (the (2,)-array step).
    top = lines.index(next(line for line in lines if line.startswith("path of the agents")))
    assert "CPU µs/tick" in lines[top] and "(default, first 40 ticks, median of 1, alternated)" in lines[top]
    paths = [re.fullmatch(rf"(.+?)\s+({NUMBER})\s+({NUMBER})\s+({NUMBER})", line) for line in lines[top + 1:top + 3]]
    assert all(paths), lines[top + 1:top + 3]
    assert [m[1] for m in paths] == ["agent step in (2,) arrays (before)", "agent step in floats (now)"]
    assert paths[0][3] == "1.00"
    for m in paths:
        assert_ratio(m[3], m[2], paths[0][2])                  # × before: µs/tick over the first path's
        assert_ratio(m[4], "50000", m[2])                      # simulated 0.05 s per tick over its CPU µs
    head = lines.index(next(line for line in lines if line.split()[:1] == ["domain"]))
    assert lines[head].split()[:5] == ["domain", "cells", "µs/tick", "×", "40"] and "(40 ticks" in lines[head]
    rows = [line.split() for line in lines[head + 1:] if line.strip()]
    assert [r[:2] for r in rows] == [["40", "m"], ["80", "m"], ["160", "m"]], rows
    for side, _, cells, us, factor in rows:
        assert int(cells.replace(",", "")) == (int(side) * 4) ** 2     # cells of 0.25 m
        assert_ratio(factor, us, rows[0][3])                           # µs/tick over the 40 m domain's
    assert rows[0][4] == "1.00"


@pytest.mark.timeout(300)
def test_bench_distributed_lockstep_table_follows_from_its_runs(tmp_path):
    out = tmp_path / "bench.json"
    # 200 ticks: enough for several of the 0.25 s /proc samples the CPU columns come from, even on a quiet machine.
    res = bench("distributed", "--agents", "1", "--ticks", "200", "--repeat", "1", "--no-realtime", "--no-secure",
                "--output", str(out), timeout=280)
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-3000:])
    lines = res.stdout.splitlines()
    head = next(i for i, line in enumerate(lines) if line.split()[:3] == ["agents", "domain", "ticks"])
    assert lines[head].split() == ["agents", "domain", "ticks", "distributed", "in-process", "ratio", "distributed",
                                   "in-process", "ratio", "startup", "s", "shutdown", "s", "end-to-end", "s",
                                   "misses", "lost"]
    row = lines[head + 1].split()
    assert len(row) == 15 and row[:4] == ["1", "20", "m", "201"], row   # ticks 0 … 200 of a 20 m square
    rate_d, rate_i, ratio, med_d, med_i, med_ratio = row[4:10]
    assert_ratio(ratio, rate_d, rate_i)              # ticks/s: distributed over in-process
    assert_ratio(med_ratio, med_d, med_i)            # median tick: distributed over in-process
    assert all(value(x)[0] > 0 for x in row[10:13]) and row[13:] == ["0", "0"]   # no misses, nobody lost
    # The distributed rate is the run's own: (ticks − 1) over the span of its recorded clocks.
    data = json.loads(out.read_text())
    run = next(r for r in data["runs"] if r["kind"] == "lockstep-distributed")
    assert run["ticks"] == 201 and run["rate"] == pytest.approx((run["ticks"] - 1) / run["span"])
    assert data["lockstep"]["1"]["dist_rate"] == pytest.approx(run["rate"])
    # Per process kind: the count of each, and its share of a core = CPU per tick × the run's tick rate.
    kinds = {}
    for line in lines:
        p = line.split()
        if p[:2] == ["lockstep", "N=1"]:
            kinds[p[2]] = p[3:]
    assert {k: int(v[0]) for k, v in kinds.items()} == {"agent": 1, "world": 1, "supervisor": 1, "recorder": 1,
                                                         "launcher": 1, "forkserver": 1}
    rate = data["per_role"]["lockstep-1"]["_rate"]
    for kind, (count, cpu, top, share, rss, private, pss, threads) in kinds.items():
        # The fork server only waits once it has forked the others: its CPU per tick may round to 0.
        assert 0 < value(cpu)[0] or kind == "forkserver"
        assert value(cpu)[0] <= value(top)[0] + value(top)[1], (kind, cpu, top)
        assert share.endswith("%") and value(rss)[0] > 0 and value(private)[0] > 0 and int(threads) > 0
        # PSS counts the private pages and a share of the shared ones: between private and RSS.
        assert value(private)[0] - 1 <= value(pss)[0] <= value(rss)[0] + 1, (kind, private, pss, rss)
        if value(cpu)[0] > 0:
            assert_ratio(share[:-1], cpu, "1000", scale=rate * 100)
    # Messages per tick, counted in the recording: an agent hears the clock, its state and one guidance (which
    # carries its supervisor's pose and its patch) a tick, plus the supervisor's one guidance before tick 0.
    head = next(i for i, line in enumerate(lines) if line.split()[:3] == ["mode", "agents", "published"])
    mode, n, published, agent, world, supervisor = lines[head + 1].split()
    assert (mode, n) == ("lockstep", "1") and 3.0 <= float(agent) < 3.1, lines[head + 1]
    assert data["lockstep"]["1"]["messages"]["agent"] == pytest.approx(float(agent), abs=0.01)
    # Published: clock, state, pose (carrying the command: no message of its own since wire schema 3), the
    # supervisor's pose, guidance and status a tick, and each process's stats every wall second (more of them
    # per tick the slower the loaded machine runs, so no upper bound holds under load).
    # The world hears the agent's pose and the status (its own clock and the stats besides), the supervisor
    # the agent's pose and the clock.
    assert float(published) >= 6.0 and float(world) >= 2.0 and float(supervisor) >= 2.0, lines[head + 1]


@pytest.mark.timeout(300)
def test_bench_view_prints_the_rate_with_and_without_the_view_and_their_ratio():
    res = bench("view", "--agents", "1", "--ticks", "40", "--repeat", "1", timeout=280)
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-3000:])
    lines = res.stdout.splitlines()
    assert lines[1].split() == ["agents", "ticks/s", "plain", "ticks/s", "view", "ratio", "view", "msgs"], lines
    rows = [line.split() for line in lines[2:] if line.strip()]
    assert len(rows) == 1 and rows[0][0] == "1" and len(rows[0]) == 5, rows
    _, plain, viewed, ratio, msgs = rows[0]
    assert_ratio(ratio, viewed, plain)               # with the view over without
    # The client's message count is a figure: on a loaded machine it may join after a 2 s run is over.
    assert msgs.isdigit()
