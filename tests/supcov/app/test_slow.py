"""Slow is not dead: starved and stopped processes, stalls, CPU hogs, realtime deadlines.

Faults are made with SIGSTOP/SIGCONT (a process that is alive but gets no CPU) and with
busy-loop CPU hogs, started and always killed by the fixture.  Every wait is bounded and
every run has a ``--timeout``; the sleeps below are the length of a fault, never a way to
wait for something.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from supcov import wire
from supcov.analysis.recording import load_recording
from supcov.app.launch import SILENT_AFTER
from supcov.mcap_io import read_records

sys.path.insert(0, str(Path(__file__).parent))
from test_launch import TINY, LiveRun, _quick_scenario, assert_bit_for_bit, run_cli  # noqa: E402


def _equals_engine(run_dir: Path) -> None:
    assert_bit_for_bit(run_dir / "run.mcap")


def _log(run: LiveRun, name: str) -> str:
    return (run.dir / "logs" / f"{name}.log").read_text(errors="replace")


@pytest.fixture
def cpu_hogs():
    """More busy processes than cores (3 on the 2-core machines this runs on), killed afterwards."""
    n = (os.cpu_count() or 2) + 1
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True) for _ in range(n)]
    try:
        yield hogs
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait(timeout=10)


# ---------------------------------------------------------------------------
# Lockstep: a starved process is late, not lost.

@pytest.mark.timeout(300)
def test_agent_stopped_past_its_lease_is_waited_for_and_lockstep_still_equals_the_engine(tmp_path):
    # To a covered fraction of 0.6 (741 ticks, not 2,997): the stop is at 5 s, the rest of the run only has
    # to go on after it.
    run = LiveRun(tmp_path, _quick_scenario(tmp_path), "--timeout", "240")
    run.wait_sim_time(5.0)
    victim = run.info["children"]["agent/t0/1"]
    os.kill(victim, signal.SIGSTOP)
    try:
        time.sleep(6.0)  # the fault: twice the 3 s lease, well inside the 30 s lost timeout
    finally:
        os.kill(victim, signal.SIGCONT)
    code, out, err = run.finish(timeout=260)
    assert code == 0, err[-3000:]
    s = run.summary()
    assert s["lost_agents"] == [] and s["launcher_lost"] == []
    assert s["invalid_messages"] == 0
    _equals_engine(run.dir)


@pytest.mark.timeout(300)
def test_agent_declared_lost_then_continued_is_readmitted(tmp_path):
    run = LiveRun(tmp_path, TINY, "--timeout", "240", "--lost-timeout", "3")
    run.wait_sim_time(5.0)
    victim = run.info["children"]["agent/t0/1"]
    os.kill(victim, signal.SIGSTOP)
    try:
        time.sleep(8.0)  # the fault: past the lease (3 s) and the lost timeout (3 s of silence)
    finally:
        os.kill(victim, signal.SIGCONT)
    code, out, err = run.finish(timeout=260)
    assert code == 0, err[-3000:]
    world, sup = _log(run, "world"), _log(run, "supervisor-t0")
    assert "agent t0/1" in world and "re-admitted" in world, world[-2000:]
    assert "re-admitted" in sup, sup[-2000:]
    s = run.summary()
    assert s["goal_reached"] and s["collision_free"] and s["proximity_kept"]
    # It was declared lost once, and after it came back it publishes and moves again.
    lost_t = [a["t"] for a in s["lost_agents"] if a["agent"] == "t0/1"]
    assert lost_t, s["lost_agents"]
    arr = load_recording(run.dir / "run.mcap").log.arrays()
    later = np.isfinite(arr.p[:, 1, 0]) & (arr.t > lost_t[0] + 2.0)
    assert later.sum() > 20, "no poses from the re-admitted agent"
    p = arr.p[later, 1]
    assert float(np.linalg.norm(p[-1] - p[0])) > 0.1, "the re-admitted robot does not move"


# ---------------------------------------------------------------------------
# The launcher never hangs.

_ROW = re.compile(r"^    (\S+): (?:never reported|at tick (\d+) \(t=[-\d.]+ s\), last heard ([\d.]+) s ago)"
                  r"(?:  <- (behind|silent))?$")


def _waiting_report_rows(err: str) -> dict[str, dict]:
    """The stall report's rows: name → tick (None: never reported), silence in s (None: never), flag (or None)."""
    rows = {}
    for ln in err.splitlines():
        m = _ROW.match(ln)
        if m:
            never = m.group(2) is None
            rows[m.group(1)] = {"k": None if never else int(m.group(2)),
                                "silent": None if never else float(m.group(3)),
                                "flag": "silent" if never else m.group(4)}
    return rows


def _assert_flagged_are_silent(err: str, processes, frozen: str) -> None:
    """The stall report flags ``frozen`` (behind or silent), and a live process only if the launcher really
    had not heard it for SILENT_AFTER; the unflagged ones are at the tick the world completed.

    On a loaded machine a live process can go that long unheard (3 s leases were seen to expire at load
    ~19), so "only the frozen one is flagged" would judge the machine, not the detector.
    """
    rows = _waiting_report_rows(err)
    assert set(rows) == set(processes), err[-3000:]
    assert rows[frozen]["flag"], err[-3000:]
    stuck = int(re.search(r"the run is stuck at tick (\d+)", err).group(1))
    for name, row in rows.items():
        if name == frozen:
            continue
        if row["flag"]:
            # The report prints the silence to 0.1 s: one just past 2.5 s may read "2.5".
            assert row["silent"] is None or row["silent"] >= SILENT_AFTER, (name, err[-3000:])
        else:
            assert row["k"] == stuck - 1, (name, err[-3000:])


def _freeze_supervisor_until_the_run_ends(run: LiveRun) -> tuple[int, str, float]:
    """SIGSTOP the supervisor 2 s into the run and wait for the launcher to end it; (status, stderr, when stopped)."""
    run.wait_sim_time(2.0)
    victim = run.info["children"]["supervisor/t0"]
    os.kill(victim, signal.SIGSTOP)
    stopped = time.monotonic()
    try:
        code, _, err = run.finish(timeout=120)
    finally:
        try:
            os.kill(victim, signal.SIGCONT)
        except ProcessLookupError:
            pass
    return code, err, stopped


@pytest.mark.timeout(180)
def test_stall_detector_fails_the_run_and_names_who_is_behind(tmp_path):
    run = LiveRun(tmp_path, TINY, "--timeout", "150", "--stall-timeout", "6", "--lost-timeout", "120")
    code, err, stopped = _freeze_supervisor_until_the_run_ends(run)
    assert code == 1, err[-3000:]
    assert "no tick completed" in err, err[-3000:]
    _assert_flagged_are_silent(err, run.info["children"], frozen="supervisor/t0")
    assert time.monotonic() - stopped < 6 + 60, "the stall was not reported within its timeout (plus shutdown)"


@pytest.mark.timeout(180)
def test_required_process_declared_gone_fails_the_run_at_once(tmp_path):
    run = LiveRun(tmp_path, TINY, "--timeout", "150", "--lost-timeout", "3", "--stall-timeout", "100", "--no-restart")
    code, err, stopped = _freeze_supervisor_until_the_run_ends(run)
    assert code == 1, err[-3000:]
    assert "supervisor/t0 is gone" in err, err[-3000:]
    assert "no tick completed" not in err
    assert time.monotonic() - stopped < 60


# ---------------------------------------------------------------------------
# Starvation: more busy CPU hogs than cores.

@pytest.mark.slow
@pytest.mark.timeout(600)
def test_lockstep_under_cpu_hogs_equals_the_engine(tmp_path, cpu_hogs):
    # tiny to a covered fraction of 0.6, not 0.999: every tick is starved the same way, and the hogs (which
    # slow the whole suite beside this test) run for a fraction of the time.
    out = tmp_path / "run"
    res = run_cli("run", _quick_scenario(tmp_path), "--out", str(out), "--quiet", "--no-figures", "--timeout", "540",
                  timeout=580)
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["lost_agents"] == [] and s["invalid_messages"] == 0
    _equals_engine(out)


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_realtime_under_cpu_hogs_completes_safely_and_reports_misses(tmp_path, cpu_hogs):
    out = tmp_path / "run"
    res = run_cli("run", _quick_scenario(tmp_path), "--time-mode", "realtime", "--speed", "2", "--out", str(out),
                  "--quiet", "--no-figures", "--timeout", "300", timeout=360)
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["goal_reached"] and s["collision_free"] and s["proximity_kept"]
    assert isinstance(s["deadline_misses"], int)
    assert "deadline misses" in res.stdout
    share = s["deadline_misses"] / (max(1, round(s["sim_time"] / 0.05)) * 3)  # tiny: 3 agents, dt 0.05 s
    # The launcher warns exactly when the misses exceed 3 % of agent-ticks.
    assert ("deadline misses" in res.stderr and "--speed" in res.stderr) == (share > 0.03), (share, res.stderr[-2000:])


# ---------------------------------------------------------------------------
# Realtime behaviour that can fail.

@pytest.mark.timeout(300)
def test_realtime_late_agent_zero_order_hold_drops_and_misses(tmp_path):
    run = LiveRun(tmp_path, _quick_scenario(tmp_path), "--time-mode", "realtime", "--speed", "1", "--timeout", "240")
    run.wait_sim_time(4.0)
    victim = run.info["children"]["agent/t0/1"]
    os.kill(victim, signal.SIGSTOP)
    t0 = run.sim_time()
    # The fault: the agent frozen for 40 periods of the world's (2 s of simulated time), or 2.5 s of wall
    # time on a machine so loaded that the world itself runs behind, whichever comes first. The wall
    # bound keeps the stop inside the agent's 3 s lease, so it is starved, not lost.
    wall_end = time.monotonic() + 2.5
    try:
        while run.sim_time() < t0 + 2.0 and time.monotonic() < wall_end:
            time.sleep(0.02)  # polling the world's clock; the stop itself is the fault being injected
    finally:
        os.kill(victim, signal.SIGCONT)
    t1 = run.sim_time()
    stopped = int(round((t1 - t0) / 0.05))  # world ticks published while the agent was frozen
    assert stopped >= 20, f"the world advanced only {stopped} ticks in 2.5 s of wall time"
    code, out, err = run.finish(timeout=260)
    assert code == 0, err[-3000:]
    s = run.summary()
    assert s["lost_agents"] == [] and s["collision_free"]
    rec = load_recording(run.dir / "run.mcap")
    cmd_ks = sorted(c[0] for c in rec.log.cmds[("t0", 1)])
    k_a, k_b = max(zip(cmd_ks, cmd_ks[1:]), key=lambda ab: ab[1] - ab[0])
    gap = k_b - k_a - 1  # ticks without a command from the frozen agent
    # On waking it takes in the states queued meanwhile in bursts, answering the newest of each burst, so
    # its commands resume before the world's clock is reached: the largest gap is part of the stop, how
    # much depends on how the burst was split (21 of a 40-tick stop seen at load 2).
    assert gap >= min(15, stopped // 3), f"no command gap for the {stopped}-tick stop (largest {k_a}..{k_b})"
    # Each tick of the stop is a deadline miss of that agent (no command of its own in the period; a late
    # one for an older tick does not count), charged to it by name, whatever the other agents' misses (the
    # machine's noise) were.
    world = _log(run, "world")
    per = dict(re.findall(r"(t0/\d)=(\d+)", world.split("deadline misses per agent:")[-1].splitlines()[0]))
    misses = {k: int(v) for k, v in per.items()}
    assert misses["t0/1"] >= stopped - 3, (misses, stopped)
    # Dropping of superseded states: it answered only the newest of each burst, not each queued state.
    assert rec.stats["agent/t0/1"].dropped >= stopped // 4, (rec.stats["agent/t0/1"], stopped)
    assert t0 / 0.05 - 40 <= k_a <= t1 / 0.05 + 40, (k_a, t0, t1)
    # Zero-order hold, then the watchdog: the command of tick k_a (the last before the stop) drives the
    # robot over ticks k_a … k_a + hold − 1 (robot.cmd_timeout), after which the world brakes it to a
    # standstill until the agent speaks again. Arcs are judged at the end of the hold (its last command
    # may itself have reached the world a tick or two late, the sender being frozen mid-flight).
    ctx = wire.WireContext.from_scenario(rec.scenario)
    states = {st.k: st for st in (wire.decode("state", r.payload, ctx)[0]
                                  for r in read_records(run.dir / "run.mcap", keys=[run.keys.state("t0", 1)]))}
    hold = int(round(rec.scenario.robot.cmd_timeout / 0.05))

    def arc(k: int) -> tuple[float, float]:
        """(speed m/s, turn rate rad/s) of the robot during tick k, from the world's states."""
        a, b = states[k], states[k + 1]
        dth = (b.theta - a.theta + np.pi) % (2 * np.pi) - np.pi
        return np.hypot(b.x - a.x, b.y - a.y) / (b.t - a.t), dth / (b.t - a.t)

    # The watchdog: the robot's last motion is within cmd_timeout of the agent's last command (one tick
    # more for a command that reached the world late), and from then on it stands still until k_b.
    ticks = [k for k in range(k_a - 5, k_b - 3) if k in states and k + 1 in states]
    moving = [k for k in ticks if np.hypot(*arc(k)) > 1e-12]
    last_move = max(moving, default=k_a - 5)
    assert last_move <= k_a + hold, f"the robot still moved {last_move - k_a} ticks after its last command"
    still = [k for k in ticks if k > last_move]
    # A standstill over the rest of the gap (ticks k_a + hold + 1 … k_b − 4 are judged: 8 on an unloaded
    # machine, fewer when the world published fewer ticks during the stop).
    assert len(still) >= min(8, gap - hold - 5), f"no standstill during the stop (last motion at {last_move}, next command {k_b})"
    # Zero-order hold: within the hold the robot kept one command (judged on the hold's last two ticks).
    if last_move - 1 > k_a:
        held = np.array([arc(k) for k in (last_move - 1, last_move)])
        assert np.ptp(held[:, 0]) < 1e-6 and np.ptp(held[:, 1]) < 1e-6, "the held motion changed within cmd_timeout"
