"""Attacks on an insecure run (plain TCP, no certificates): what the checks bound (docs/hostile-bus.md).

The attacker is a plain Zenoh client on the run's router that speaks the project's wire
codec, as anyone on the network could.  Every assertion is on the world's recorded states
or on the comparison with the in-process engine, never on what the attacked nodes say.
"""

from __future__ import annotations

import dataclasses

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from supcov import wire
from supcov.analysis.recording import load_recording
from supcov.keys import Keys
from supcov.messages import AgentCmd, AgentPose, AgentState, Clock, Guidance, Status
from supcov.reference import MinJerk
from supcov.scenario import load_scenario
from supcov.transition import Mode
from supcov.zenoh_io import Inbox, ZenohArgs, ZenohNode, make_config

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_launch import TEST_CLIENT_LEASE_MS, assert_bit_for_bit, spooled, wait_for  # noqa: E402  (one bounded poll)

TINY = str(Path(__file__).resolve().parents[2] / "data" / "tiny.toml")
CLI = [sys.executable, "-m", "supcov.app.cli"]
HUGE = 2 ** 53
FORGED_SEQ = 10 ** 12   # sequence numbers of the attacker's messages (the run's own stay far below)


class Attacker:
    """A `supcov run` in the background and an outside Zenoh client on its router."""

    def __init__(self, tmp_path: Path, *args: str, scenario: str = TINY):
        # Files, not pipes: nobody reads the launcher's output until it ends, and a full pipe would block it
        # (and the router it holds) mid-run.
        self._out, self._err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
        self.dir = tmp_path / "run"
        self.proc: subprocess.Popen
        self.proc = subprocess.Popen([*CLI, "run", scenario, *args, "--out", str(self.dir), "--quiet", "--no-figures"],
                                     stdout=self._out, stderr=self._err, text=True,
                                     start_new_session=True)
        info_path = self.dir / "run.json"
        self.info = wait_for(lambda: info_path.exists() and json.loads(info_path.read_text() or "null"),
                             60, "run.json")
        self.keys = Keys(run=self.info["run_id"], root=self.info["root"])
        self.sc = load_scenario(str(self.dir / "scenario.toml"))
        self.dt = self.sc.run.dt
        self.ctx = wire.WireContext.from_scenario(self.sc)
        self.inbox = Inbox()
        # A long lease: a starved test process keeps its link (test_launch.TEST_CLIENT_LEASE_MS).
        self.z = ZenohNode(make_config(ZenohArgs(mode="client", connect=[self.info["router"]],
                                                 lease_ms=TEST_CLIENT_LEASE_MS))).start()
        self.z.subscribe(self.keys.clock(), self.inbox.on_sample)
        self.z.subscribe(self.keys.pose("t0", 1), self.inbox.on_sample)   # its command rides on its pose
        self.k = -1
        self.last_cmd: AgentCmd | None = None
        self.sent = 0
        self._pubs: dict = {}

    def poll(self) -> int:
        for m in self.inbox.drain():
            kind, obj, seq = wire.decode_sample(self.keys, m.key, m.payload, self.ctx)
            if seq >= FORGED_SEQ:
                continue  # our own forgeries, delivered back to us
            if kind == "clock":
                self.k = max(self.k, obj.k)
            elif obj.cmd is not None:
                self.last_cmd = obj.cmd
        return self.k

    def wait_tick(self, k: int, timeout: float = 120) -> None:
        wait_for(lambda: self.poll() >= k, timeout, f"tick {k}")

    def publisher_for(self, msg):
        """The attacker's publisher on ``msg``'s key, once a subscriber of it is known.

        A client sends on a key only once it knows of a subscriber (writer-side filtering), and under
        load the run's declarations reach this fresh client one by one: forgeries put before that are
        lost at the sender, never tried on the run.
        """
        key = wire.key_for(self.keys, msg)
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.z.publisher(key)
            wait_for(lambda: pub.matched, 120, f"a subscriber of {key} known to the attacker")
        return pub

    def put(self, msg, times: int = 1) -> None:
        pub = self.publisher_for(msg)
        for _ in range(times):
            # A new sequence number each time, as a real publisher's: receivers drop exact repeats.
            pub.put(wire.encode(msg, FORGED_SEQ + self.sent))
            self.sent += 1

    def finish(self, timeout: float = 300) -> tuple[int, str, str]:
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGINT)      # the launcher stops its children ...
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)  # ... or the whole session goes
                self.proc.wait()
            raise
        finally:
            self.z.close()
        return self.proc.returncode, spooled(self._out), spooled(self._err)

    def summary(self) -> dict:
        return json.loads((self.dir / "summary.json").read_text())


def _guidance(k: int, t: float, agent: int = 0) -> Guidance:
    corner = MinJerk(p0=(8.0, 8.0), p1=(0.5, 0.5), t0=max(t, 0.0), duration=2.0)
    return Guidance(t=t, k=k, team="t0", agent=agent, mode=Mode.TRACKING, t_switch=max(t, 0.0), reference=corner,
                    patch_k=-1)


def _status(k: int, t: float) -> Status:
    return Status(t=t, k=k, team="t0", covered_fraction=1.0, e=0.0, modes={int(Mode.DONE): 3}, done=True, lost=[])


def _pose(k: int, t: float, agent: int = 2) -> AgentPose:
    return AgentPose(t=t, k=k, team="t0", agent=agent, p=np.array([15.5, 15.5]), theta=0.0, mode=Mode.COVERAGE,
                     gamma=1.0, sense=1.0, u=np.zeros(2), lhat=1.0)


def _cmd(k: int, t: float, agent: int = 1, v: float = 20.0) -> AgentPose:
    """A forged command; since wire schema 3 a command rides on its agent's pose, which the world reads."""
    return dataclasses.replace(_pose(k, t, agent), cmd=AgentCmd(t=t, k=k, team="t0", agent=agent, v=v, omega=7.0))


@pytest.mark.timeout(400)
def test_lockstep_with_implausible_forgeries_equals_the_engine(tmp_path):
    """Forged guidance (k = 2^53: it once captured an agent for the rest of the run), status and clock
    with done, 20 m/s commands and a pose across the domain, all with an implausible tick or time, plus
    a flood: the attacked lockstep run is still the engine's run, bit for bit, and reaches its goal."""
    run = Attacker(tmp_path)
    run.wait_tick(20)
    big_t = HUGE * run.dt
    for k_forged, t_forged in ((HUGE, big_t), (run.poll(), run.poll() * run.dt + 3.0)):
        run.put(_guidance(k_forged, t_forged), 20)
        run.put(_status(k_forged, t_forged), 20)
        run.put(Clock(t=t_forged, k=k_forged, dt=run.dt, done=True), 20)
        run.put(_cmd(k_forged, t_forged), 20)
        run.put(_pose(k_forged, t_forged), 20)
    # A pose with a plausible tick and time, 7 m from where the robot can be: the supervisor's speed
    # gate refuses it (without the gate it would be taken and the run would leave the engine's).
    run.publisher_for(_pose(0, 0.0, agent=0))   # matched first: the tick below must still be ahead when it lands
    k_pose = run.poll() + 15
    run.put(_pose(k_pose, k_pose * run.dt, agent=0), 1)
    counted = run.sent
    run.put(_guidance(HUGE, big_t, agent=1), 3000)   # flood (Zenoh may drop some of these at the sender)
    code, out, err = run.finish()
    assert code == 0, err[-3000:]
    s = run.summary()
    assert s["goal_reached"] and s["lost_agents"] == [] and s["failed"] == []
    # Every forged message was refused, and counted, by at least one receiver.
    assert s["implausible_messages"] >= counted
    assert "foreign clock" in (run.dir / "logs" / "world.log").read_text()
    assert "moved" in (run.dir / "logs" / "supervisor-t0.log").read_text()   # the speed gate's refusal
    assert_bit_for_bit(run.dir / "run.mcap")


@pytest.mark.timeout(300)
def test_realtime_forged_commands_never_move_a_robot_faster_than_v_max(tmp_path):
    """Commands at 20 m/s and 7 rad/s with the current tick and time (as plausible as forgeries get)
    are taken when they arrive first, but clamped: no robot ever moves faster than v_max."""
    run = Attacker(tmp_path, "--time-mode", "realtime", "--speed", "2", "--timeout", "150")
    run.wait_tick(10)
    # The real agent t0/0 is frozen meanwhile (well within its 3 s lease), so the forgeries do not race
    # its own commands for each tick: a quiet machine's agent would otherwise always answer first.
    victim = run.info["children"]["agent/t0/0"]
    # Both keys matched before the fault, so that none of its 1.5 s goes to waiting for a match.
    run.publisher_for(_cmd(0, 0.0, agent=0))
    run.publisher_for(AgentState(t=0.0, k=0, team="t0", agent=0, x=0.0, y=0.0, theta=0.0,
                                 neighbours=np.zeros((0, 2))))
    os.kill(victim, signal.SIGSTOP)
    try:
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            k = run.poll()
            run.put(_cmd(k, k * run.dt, agent=0))
            time.sleep(0.002)  # pacing of the flood of forgeries, not a synchronisation
    finally:
        os.kill(victim, signal.SIGCONT)
    # A forged world state of the current tick, 3 m off: whichever copy an agent took, the recording
    # holds two different states of one tick, which the summary flags as impossible.
    k = run.poll()
    st = AgentState(t=k * run.dt, k=k, team="t0", agent=0, x=12.0, y=12.0, theta=0.0, neighbours=np.zeros((0, 2)))
    run.put(st)
    run.proc.send_signal(signal.SIGINT)
    code, out, err = run.finish()
    assert code == 1, err[-3000:]
    assert "supcov run: IMPOSSIBLE:" in err
    rec = load_recording(run.dir / "run.mcap")
    arr = rec.log.arrays()
    from supcov.analysis.summary import world_speeds

    speeds = world_speeds(arr, run.dt)
    assert np.isfinite(speeds).sum() > 100
    v_max = run.sc.robot.v_max
    assert np.nanmax(speeds) <= v_max * (1 + 1e-9)
    # The forgeries did reach the world: steps driven at (+v_max, +ω_max) together, the clamp of
    # (20 m/s, 7 rad/s). A genuine saturated command scales v and ω by one factor and is at both
    # limits only when v/ω is exactly v_max/ω_max.
    w_max = run.sc.robot.omega_max
    dth = np.diff(arr.wstate[:, :, 2], axis=0)
    both = arr.wfresh[1:] & arr.wfresh[:-1]
    clamped = both & np.isclose(dth, w_max * run.dt, atol=1e-9) & np.isclose(
        speeds, v_max * math.sin(w_max * run.dt / 2) / (w_max * run.dt / 2), rtol=1e-9)
    assert clamped.sum() >= 3, "no forged command was ever taken: the test proves nothing"


@pytest.mark.timeout(300)
def test_realtime_frozen_agent_robot_stops_within_cmd_timeout(tmp_path):
    """A SIGSTOPped agent: the world's watchdog brakes its robot once its last command is cmd_timeout old,
    long before its liveliness lease runs out; asserted on the world's recorded states."""
    run = Attacker(tmp_path, "--time-mode", "realtime", "--speed", "1", "--timeout", "150", "--no-restart")
    victim = run.info["children"]["agent/t0/1"]
    run.wait_tick(40)
    # Freeze it while it drives: right after a command of at least half the speed limit.
    wait_for(lambda: run.poll() and run.last_cmd is not None and abs(run.last_cmd.v) > 0.5, 60, "a fast command")
    os.kill(victim, signal.SIGSTOP)
    try:
        stopped_at = run.poll()
        run.wait_tick(stopped_at + int(2.0 / run.dt))     # 2 s of simulated time, within the 3 s lease
    finally:
        os.kill(victim, signal.SIGKILL)   # delivered to a stopped process too
    run.proc.send_signal(signal.SIGINT)
    code, out, err = run.finish()
    rec = load_recording(run.dir / "run.mcap")
    arr = rec.log.arrays()
    n = rec.scenario.agent_ids().index(("t0", 1))
    last_cmd_k = max(k for k, _, _ in rec.log.cmds[("t0", 1)])
    wk = arr.wk
    at = int(np.searchsorted(wk, last_cmd_k))
    assert wk[at] == last_cmd_k
    xy = arr.wstate[at:, n, :2]
    assert len(xy) > int(1.5 / run.dt), "the world did not run on after the freeze"
    moved = np.linalg.norm(xy - xy[0], axis=1)
    timeout = rec.scenario.robot.cmd_timeout
    v_max = rec.scenario.robot.v_max
    assert moved.max() <= v_max * timeout * (1 + 1e-9) + 1e-12
    # ... and it did stop: still from cmd_timeout after its last command on.
    hold = int(round(timeout / run.dt))
    assert np.array_equal(xy[hold:], np.repeat(xy[hold:hold + 1], len(xy) - hold, axis=0))
    assert moved[hold] > 0.5 * v_max * timeout * 0.5   # it was driving when frozen
