"""A stranger on an insecure bus forges a `done`: it must neither end the run early nor pass as "goal reached".

The attacker is tests/supcov/app/test_hostile_bus.py's: a plain Zenoh client on the run's router speaking
the wire codec.  It waits until the run is past the lower bound T_LB (so the T_cov < T_LB check cannot
catch it) and then sends, for the current tick, the status the team's supervisor would send once done.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "supcov" / "app"))
from test_hostile_bus import Attacker, _status  # noqa: E402


@pytest.mark.timeout(500)
def test_a_forged_done_status_neither_ends_the_run_nor_passes_as_a_goal(tmp_path):
    """Before the world's gate (world/donegate.py): the world took the forged done and ended the run at
    once (t ≈ 17 s; the genuine team needs 69 s of simulated time for this goal).  Before the done-status check,
    `supcov run` also exited 0 with goal_reached true at a T_cov of the attacker's choosing.  The world is
    SIGKILLed mid-forgery and restarted (`--restart`): before its gate's state was in its checkpoint, the
    restarted world took every done and the forgery ended the run right after the restart (t ≈ 21 s)."""
    # tests/data/tiny.toml to a covered fraction of 0.8 (honest: done at 69 s): a shorter run than to 0.999.
    scenario = tmp_path / "tiny-0.8.toml"
    scenario.write_text((Path(__file__).resolve().parents[1] / "data" / "tiny.toml").read_text()
                        .replace("goal = 0.999", "goal = 0.8"))
    run = Attacker(tmp_path, "--restart", scenario=str(scenario))
    t_lb = 15.6   # s: above tiny's T_LB of the whole square (15.51 s), so no T_LB check can catch it
    k0 = int(t_lb / run.dt) + 20
    run.wait_tick(k0)
    # The world overwrites a team's status with any later one of the same tick, so the forgery must land
    # after the supervisor's own: it is sent again and again for whatever tick is current, until the run ends.
    deadline = time.monotonic() + 400
    world_pid = None
    while run.proc.poll() is None and time.monotonic() < deadline:
        k = run.poll()
        run.put(_status(k, k * run.dt))
        if world_pid is None and k >= k0 + 40:   # 2 s into the forgery: the world dies, the launcher restarts it
            world_pid = json.loads((run.dir / "run.json").read_text())["children"]["world"]
            os.kill(world_pid, signal.SIGKILL)
        time.sleep(0.002)  # pacing of the stream of forgeries, not a synchronisation
    code, out, err = run.finish()
    s = run.summary()
    # The world refused the forgery while the robots' paths ruled it out: the run went on (in-process, the
    # bound allows a done of this goal from about 59 s on; at 20 s it covers 0.56 of the square).
    world_log = (run.dir / "logs" / "world.log").read_text()
    assert "refusing team t0's done at t=" in world_log and "the run goes on" in world_log, world_log[-2000:]
    assert s["sim_time"] > 40.0, s["sim_time"]
    assert world_pid is not None and [r["process"] for r in s["restarts"]] == ["world"], s["restarts"]
    assert "resumed from the checkpoint" in world_log and "takes every done" not in world_log, world_log[-2000:]
    # ... and the result still says what happened: no goal, an impossible result, exit 1.
    assert code == 1, err[-2000:]
    assert not s["goal_reached"] and s["t_cover"] is None
    assert s["implausible_messages"] > 0
    assert any("statuses were recorded twice" in line for line in s["impossible"]), s["impossible"]
    assert "supcov run: IMPOSSIBLE:" in err and "statuses were recorded twice" in err


@pytest.mark.timeout(300)
def test_a_forged_done_clock_mid_run_neither_ends_the_recording_nor_passes_as_the_end(tmp_path):
    """Before: the launcher took any clock with done on the world's key as the end of the run and the
    recorder closed its file on it (a stranger's at tick 0 once left no recording at all).  Now the end
    is a clock with done *and* the world's own exit (launcher) or departure (recorder): the agents and
    supervisor still believe the forgery (an insecure bus cannot tell it from the world's), so the run
    fails, with the reason, and the recording holds every tick up to the failure."""
    from supcov.messages import Clock

    run = Attacker(tmp_path)
    run.wait_tick(40)
    k = run.poll()
    run.put(Clock(t=k * run.dt, k=k, dt=run.dt, done=True), 20)
    code, out, err = run.finish()
    assert code == 1, err[-2000:]
    assert "it was not the world's (forged?)" in err, err[-2000:]
    s = run.summary()
    assert not s["goal_reached"]
    # The recording went on past the forgery: the world's states of later ticks were kept.
    assert s["sim_time"] >= k * run.dt, (s["sim_time"], k)
