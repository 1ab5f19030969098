"""Pure core of a team supervisor (method §5, §8).

It integrates its agents' sensing into the team's field A (in agent order, so
the result does not depend on arrival order), merges other teams' increments,
runs its strategy's mode machine (supervisor/modes.py) for each agent, plans
targets from what it knows of the others, moves the supervisor, and
produces guidance, patches, its pose, status, and the increments and claims
for the other supervisors.  No Zenoh, msgpack, asyncio or files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from supcov.field import CoverageField, segment_increment
from supcov.grid import Grid, Window
from supcov.keys import Keys
from supcov.messages import (TIME_SLACK, AgentPose, Claims, CoverageIncrement, Guidance, Patch, Status,
                             SupervisorPose)
from supcov import strategy as strategies
from supcov.planners import REGISTRY as PLANNERS
from supcov.planners import PlanContext
from supcov.scenario import Scenario
from supcov.transition import Mode
from supervisor.modes import MACHINES, ModeMachine, Track
from supervisor.motion import PathMotion

__all__ = ["StepOutput", "SupervisorCore", "Track"]  # Track lives with the mode machines


@dataclass
class StepOutput:
    guidance: list[Guidance]
    patches: list[Patch]
    pose: SupervisorPose
    status: Status
    increment: CoverageIncrement | None
    claims: Claims | None
    events: list[str] = field(default_factory=list)

    def publish(self, send: Callable[[str, object], None], keys: Keys) -> None:
        """Hand every output to ``send(key, msg)`` in the one fixed order (pose first, status last)."""
        team = self.pose.team
        send(keys.supervisor_pose(team), self.pose)
        for p in self.patches:
            send(keys.patch(team, p.agent), p)
        for g in self.guidance:
            send(keys.guidance(team, g.agent), g)
        if self.increment is not None:
            send(keys.coverage(team), self.increment)
        if self.claims is not None:
            send(keys.claims(team), self.claims)
        send(keys.status(team), self.status)


class SupervisorCore:
    def __init__(self, sc: Scenario, team: str, strategy: str, grid: Grid, phi: np.ndarray,
                 peers: list[str] | None = None):
        self.sc, self.team, self.strategy, self.grid, self.phi = sc, team, strategy, grid, phi
        self._rules = strategies.get(strategy)
        self.machine: ModeMachine = MACHINES[strategy](sc)  # this strategy's mode machine (supervisor/modes.py)
        spec = sc.team(team)
        self.n = spec.size
        self.peers = sorted(p for p in (peers or []) if p != team)
        self.field = CoverageField(grid, phi, sc.coverage, track=True)
        self.tracks = [Track() for _ in range(self.n)]
        self.motion = PathMotion(np.asarray(spec.supervisor.path), spec.supervisor.speed, grid, phi,
                                 reach=sc.proximity.r_p)
        self.velocity = np.zeros(2)
        self.done = False
        self.planner = PLANNERS[sc.policy.planner]
        # Peak speed of the supervised scheme's deployment references, m/s (the planner may raise it to v_max).
        self.v_deploy = self.planner.peak * sc.robot.v_max if self.planner.peak > 0 else sc.policy.v_ref
        self._poses: dict[int, AgentPose] = {}
        self._increments: list[CoverageIncrement] = []
        self._claims: dict[str, list[Claims]] = {p: [] for p in self.peers}
        self._now = -math.inf

    # --- inputs -----------------------------------------------------------
    def inputs(self, keys: Keys) -> dict:
        """Key → handler: own agents' poses, and the other supervisors' increments and claims."""
        out = {keys.pose(self.team, i): self.on_pose for i in range(self.n)}
        for peer in self.peers:
            out[keys.coverage(peer)] = self.on_coverage
            out[keys.claims(peer)] = self.on_claims
        return out

    def on_pose(self, msg: AgentPose) -> None:
        """Buffer an own agent's pose; integrated at the next :meth:`step`, in agent order."""
        if 0 <= msg.agent < self.n and not self.tracks[msg.agent].lost:
            prev = self._poses.get(msg.agent)
            if prev is None or msg.t >= prev.t:
                self._poses[msg.agent] = msg

    def on_coverage(self, msg: CoverageIncrement) -> None:
        if msg.team in self._claims:
            self._increments.append(msg)

    def on_claims(self, msg: Claims) -> None:
        if msg.team in self._claims:
            lst = self._claims[msg.team]
            lst.append(msg)
            lst.sort(key=lambda c: c.t)  # in time order even if they came out of order (a restarted peer)
            if len(lst) > 4:
                del lst[0]

    def mark_lost(self, agent: int, t: float) -> None:
        """The agent's process is gone: free its target and stop counting it."""
        tr = self.tracks[agent]
        if not tr.lost:
            tr.lost, tr.lost_at = True, t
            tr.target, tr.reference = None, None
            self._poses.pop(agent, None)

    def readmit(self, agent: int, t: float) -> None:
        """A lost agent came back (its process was starved or stopped, not dead): cover again from where it is."""
        tr = self.tracks[agent]
        if tr.lost:
            tr.lost, tr.lost_at = False, None
            tr.mode, tr.t_switch, tr.stuck_since = Mode.COVERAGE, t, None
            tr.target, tr.reference = None, None
            tr.last = None            # its pose resumes the coverage integration; no segment across the gap
            tr.next_patch = -math.inf  # and it gets a fresh patch of the map at once

    # --- outputs ----------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        return self.motion.position()

    def initial(self) -> StepOutput:
        """Guidance before the first tick (k = −1): everyone covers (or waits for lanes)."""
        for tr in self.tracks:
            tr.mode = self.machine.initial_mode
        return self._outputs(t=-self.sc.run.dt, k=-1, patches=[], increment=None, events=[], here=self.position)

    def step(self, t: float, k: int) -> StepOutput:
        """Everything the supervisor does at tick ``k`` (time ``t`` s), after that tick's poses arrived."""
        self._now = t
        self._merge_peers(t)
        windows = self._integrate()
        events: list[str] = []
        fraction = self.field.covered_fraction
        e_goal = self.sc.run.e_goal
        if not self.done and (fraction >= self.sc.run.goal or (e_goal > 0 and self.field.e <= e_goal)):
            self.done = True
            events.append(f"t={t:.2f} s: task done (covered {fraction:.4f}, e={self.field.e:.4g})")
        for i, tr in enumerate(self.tracks):
            if tr.lost or tr.last is None:
                continue
            if self.done:
                tr.mode, tr.reference = Mode.DONE, None
                continue
            self.machine.step(self, i, tr, t, events)
        here = self.position
        self.velocity = self.motion.advance(self.field.a, self.field.a_star, self.sc.run.dt)
        patches = self._patches(t, k)
        increment = CoverageIncrement(t=t, k=k, team=self.team, windows=windows) if self.peers else None
        return self._outputs(t, k, patches, increment, events, here)

    # --- integration --------------------------------------------------------
    def _merge_peers(self, t: float) -> None:
        ready = [m for m in self._increments if m.t < t - TIME_SLACK]
        if not ready:
            return
        self._increments = [m for m in self._increments if not m.t < t - TIME_SLACK]
        for m in sorted(ready, key=lambda m: (m.t, m.team)):
            for i0, j0, inc in m.windows:
                rows, cols = inc.shape
                win = Window(i0, i0 + rows, j0, j0 + cols)
                if win.intersect(self.grid.full) != win:
                    continue
                self.field.add(win, inc)

    def _integrate(self) -> list[tuple[int, int, np.ndarray]]:
        M, R = self.sc.sensor.M, self.sc.sensor.R
        windows = []
        for i in sorted(self._poses):
            pose = self._poses[i]
            tr = self.tracks[i]
            p = np.asarray(pose.p, dtype=float)
            if tr.last is not None and pose.t > tr.last[0]:
                ta, pa, sa = tr.last
                win, inc = segment_increment(self.grid, pa, p, sa, pose.sense, pose.t - ta, M, R)
                if inc is not None:
                    self.field.add(win, inc)
                    windows.append((win.i0, win.j0, inc))
            if tr.last is None or pose.t > tr.last[0]:
                tr.last = (pose.t, p, pose.sense)
                tr.lhat = pose.lhat
        self._poses.clear()
        return windows

    # --- planning (the mode machines, supervisor/modes.py, call this) ----------
    def plan(self, i: int) -> np.ndarray | None:
        """The planner's target for agent ``i`` (m), given the other agents' and the peers' claims; None: nothing left."""
        tr = self.tracks[i]
        claimed, covering = [], []
        for j, o in enumerate(self.tracks):
            if j == i or o.lost or o.last is None:
                continue
            if o.target is not None and o.mode in (Mode.TO_TRACKING, Mode.TRACKING):
                claimed.append(o.target)
            elif o.mode in (Mode.COVERAGE, Mode.TO_COVERAGE):
                covering.append(o.last[1])
        for peer in self.peers:
            older = [c for c in self._claims[peer] if c.t < self._now - TIME_SLACK]
            if older:
                claimed.extend(older[-1].targets)
                covering.extend(older[-1].covering)
        ctx = PlanContext(grid=self.grid, a=self.field.a, phi=self.phi, cp=self.sc.coverage, R=self.sc.sensor.R,
                          r_p=self.sc.proximity.r_p, ps=self.position, p=tr.last[1],
                          claimed=np.asarray(claimed).reshape(-1, 2), covering=np.asarray(covering).reshape(-1, 2),
                          v_peak=self.v_deploy, t_min=self.sc.policy.t_min, t_ramps=2 * self.sc.transition.tau_gamma)
        return self.planner.choose(ctx)

    # --- messages ---------------------------------------------------------------
    def _patches(self, t: float, k: int) -> list[Patch]:
        po, R = self.sc.policy, self.sc.sensor.R
        rb = self.sc.robot
        # The control point moves at up to √(v_max² + (L ω_max)²), faster than the axle.
        top_speed = math.hypot(rb.v_max, rb.look_ahead * rb.omega_max)
        radius = R + top_speed * po.patch_period + po.patch_margin
        out = []
        for i, tr in enumerate(self.tracks):
            if tr.lost or tr.last is None or t < tr.next_patch - TIME_SLACK:
                continue
            if not self._rules.needs_potential(tr.mode):
                continue  # the coverage law is off: the patch would go unused
            tr.next_patch = t + po.patch_period
            p = tr.last[1]
            win = self.grid.disk_window(float(p[0]), float(p[1]), radius)
            if win.empty:
                continue
            tr.patch_k = k
            out.append(Patch(t=t, k=k, team=self.team, agent=i, epoch=tr.last[0], i0=win.i0, j0=win.j0,
                             a=self.field.a[win.index].copy()))
        return out

    def _outputs(self, t: float, k: int, patches: list[Patch], increment, events,
                 here: np.ndarray) -> StepOutput:
        guidance = [Guidance(t=t, k=k, team=self.team, agent=i, mode=tr.mode, t_switch=tr.t_switch,
                             reference=tr.reference, patch_k=tr.patch_k)
                    for i, tr in enumerate(self.tracks) if not tr.lost]
        modes: dict[int, int] = {}
        for tr in self.tracks:
            if not tr.lost:
                modes[int(tr.mode)] = modes.get(int(tr.mode), 0) + 1
        status = Status(t=t, k=k, team=self.team, covered_fraction=self.field.covered_fraction, e=self.field.e,
                        modes=modes, done=self.done, lost=[i for i, tr in enumerate(self.tracks) if tr.lost])
        pose = SupervisorPose(t=t, k=k, team=self.team, p=here, v=self.velocity.copy())
        claims = None
        if self.peers:
            targets = [tr.target for tr in self.tracks
                       if not tr.lost and tr.target is not None and tr.mode in (Mode.TO_TRACKING, Mode.TRACKING)]
            covering = [tr.last[1] for tr in self.tracks
                        if not tr.lost and tr.last is not None and tr.mode in (Mode.COVERAGE, Mode.TO_COVERAGE)]
            claims = Claims(t=t, k=k, team=self.team, targets=np.asarray(targets, dtype=float).reshape(-1, 2),
                            covering=np.asarray(covering, dtype=float).reshape(-1, 2))
        return StepOutput(guidance=guidance, patches=patches, pose=pose, status=status, increment=increment,
                          claims=claims, events=events)
