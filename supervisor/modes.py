"""The supervisor's mode machines, one per strategy (method §5): pure, numpy only.

Each machine decides, once per tick and per agent that reported, the agent's next mode, its
target and reference, from the agent's :class:`Track` and what the supervisor knows (its field,
its position, the planner).  The supervisor core (supervisor/core.py) integrates coverage, checks
the task is done, calls the machine of its strategy for every live agent, and turns the tracks
into messages.  Machines are keyed by the names of supcov.strategy.REGISTRY (a test checks both
name the same strategies).

What a machine reads of the supervisor is the :class:`Supervisor` protocol below, so this module
does not import the core (which imports it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from supcov.field import CoverageField, uncovered_within
from supcov.grid import Grid, distance_to_polyline
from supcov.messages import TIME_SLACK
from supcov.planners import Planner
from supcov.reference import MinJerk, Polyline, minjerk_duration
from supcov.scenario import Scenario
from supcov.transition import Mode
from supervisor import lawnmower
from supervisor.motion import PathMotion


@dataclass
class Track:
    """What the supervisor knows and decides about one agent."""

    mode: Mode = Mode.COVERAGE
    t_switch: float = -math.inf     # s; start of the current mode's γ ramp (or of the mode)
    reference: MinJerk | Polyline | None = None
    target: np.ndarray | None = None   # m; the deployment's target p̄
    stuck_since: float | None = None   # s; when ℓ̂ first fell below ε_stuck (condition 1's timer)
    last: tuple[float, np.ndarray, float] | None = None  # (t s, p m, sense) of the last integrated pose
    lhat: float = 1.0
    lost: bool = False
    lost_at: float | None = None
    next_patch: float = -math.inf   # s
    patch_k: int = -1
    lanes_done: bool = False
    timeouts: int = 0               # deployments this agent ended by the tracking timeout (summary `timeouts`)


class Supervisor(Protocol):
    """What a mode machine reads of the supervisor core (and :meth:`plan`, the planner over its knowledge)."""

    sc: Scenario
    team: str
    grid: Grid
    phi: np.ndarray
    field: CoverageField
    tracks: list[Track]
    motion: PathMotion
    planner: Planner
    v_deploy: float   # peak speed of the supervised scheme's deployment references, m/s

    def plan(self, i: int) -> np.ndarray | None: ...


# --- the two boolean conditions ----------------------------------------------------

def stuck(sup: Supervisor, tr: Track, t: float) -> bool:
    """Boolean condition 1: ℓ̂ < ε_stuck for τ_stuck seconds (an unknown ℓ̂, NaN, never counts).

    A planner with a dwell radius also keeps the agent while uncovered ground lies that close.
    """
    po = sup.sc.policy
    if not tr.lhat < po.eps_stuck:
        tr.stuck_since = None
        return False
    if tr.stuck_since is None:
        tr.stuck_since = t
    if t - tr.stuck_since < po.tau_stuck - TIME_SLACK:
        return False
    dwell = sup.planner.dwell * sup.sc.sensor.R
    return dwell <= 0.0 or not uncovered_within(sup.field.a, sup.phi, sup.grid, tr.last[1], dwell,
                                                sup.field.a_star)


def arrived(sup: Supervisor, i: int, tr: Track, t: float, events: list[str]) -> bool:
    """Boolean condition 2: reference finished and within δ of the target, or the timeout (counted)."""
    ref, po = tr.reference, sup.sc.policy
    if ref is None:
        return True
    if t < ref.t_end - TIME_SLACK:
        return False
    dist = float(np.hypot(*(tr.last[1] - np.asarray(ref.target))))
    if dist <= po.delta:
        return True
    if t >= ref.t_end + po.timeout - TIME_SLACK:
        tr.timeouts += 1
        events.append(f"t={t:.2f} s: agent {sup.team}/{i} timed out {dist:.2f} m short of its target "
                      f"({ref.target[0]:.2f}, {ref.target[1]:.2f}); returning to coverage")
        return True
    return False


def _minjerk_to(sup: Supervisor, p: np.ndarray, target: np.ndarray, t0: float, *, jump: bool = False,
                speed: float | None = None) -> MinJerk:
    """A minimum-jerk reference from ``p`` to ``target`` starting at ``t0`` s, timed for a peak speed of
    ``speed`` m/s (default ``policy.v_ref``); ``jump``: a set-point at the target that "ends" when a
    minimum-jerk one of the same length would."""
    po = sup.sc.policy
    dist = float(np.hypot(*(target - p)))
    start = tuple(target) if jump else tuple(p)
    return MinJerk(p0=start, p1=tuple(target), t0=t0,
                   duration=minjerk_duration(dist, po.v_ref if speed is None else speed, po.t_min))


# --- the machines -------------------------------------------------------------------

class ModeMachine:
    """One strategy's decisions; :meth:`step` is called for each live agent that reported, task not done."""

    initial_mode = Mode.COVERAGE   # every agent's mode before the first tick

    def __init__(self, sc: Scenario):
        pass

    def step(self, sup: Supervisor, i: int, tr: Track, t: float, events: list[str]) -> None:
        raise NotImplementedError


class Supervised(ModeMachine):
    """The paper's four modes: COVERAGE → TO_TRACKING (γ ramp down) → TRACKING → TO_COVERAGE (ramp up)."""

    def step(self, sup: Supervisor, i: int, tr: Track, t: float, events: list[str]) -> None:
        tau = sup.sc.transition.tau_gamma
        if tr.mode == Mode.COVERAGE:
            if stuck(sup, tr, t):
                target = sup.plan(i)
                if target is not None:
                    # The reference waits at its start for the ramp: it begins at t_switch + τ_γ.
                    tr.mode, tr.t_switch, tr.target = Mode.TO_TRACKING, t, target
                    tr.reference = _minjerk_to(sup, tr.last[1], target, t + tau, speed=sup.v_deploy)
                    tr.stuck_since = None
        elif tr.mode == Mode.TO_TRACKING:
            if t >= tr.t_switch + tau - TIME_SLACK:
                tr.mode, tr.t_switch = Mode.TRACKING, tr.t_switch + tau
        elif tr.mode == Mode.TRACKING:
            if arrived(sup, i, tr, t, events):
                tr.mode, tr.t_switch = Mode.TO_COVERAGE, t
        elif tr.mode == Mode.TO_COVERAGE:
            if t >= tr.t_switch + tau - TIME_SLACK:
                tr.mode, tr.t_switch, tr.target, tr.stuck_since = Mode.COVERAGE, tr.t_switch + tau, None, None


class Switching(ModeMachine):
    """The hard-switch baseline: COVERAGE ⇄ TRACKING of a set point, no ramps."""

    def step(self, sup: Supervisor, i: int, tr: Track, t: float, events: list[str]) -> None:
        if tr.mode == Mode.COVERAGE:
            if stuck(sup, tr, t):
                target = sup.plan(i)
                if target is not None:
                    tr.mode, tr.t_switch, tr.target = Mode.TRACKING, t, target
                    tr.reference = _minjerk_to(sup, tr.last[1], target, t, jump=True)
                    tr.stuck_since = None
        elif tr.mode == Mode.TRACKING:
            if arrived(sup, i, tr, t, events):
                tr.mode, tr.t_switch, tr.target, tr.reference = Mode.COVERAGE, t, None, None


class Lawnmower(ModeMachine):
    """The boustrophedon baseline: everyone tracks lanes over the team's share, then clean-up targets
    (dwelling at each until ℓ̂ says nothing is left)."""

    initial_mode = Mode.TRACKING

    def __init__(self, sc: Scenario):
        super().__init__(sc)
        self.lane_spacing, self.lane_speed = lawnmower.lane_design(  # m, m/s
            sc.sensor.M, sc.sensor.R, sc.coverage.a_star, sc.robot.v_max)

    def step(self, sup: Supervisor, i: int, tr: Track, t: float, events: list[str]) -> None:
        if tr.reference is None and not tr.lanes_done:
            self.plan_all_lanes(sup, t)
            return
        if tr.reference is None or t < tr.reference.t_end - TIME_SLACK:
            return
        if not tr.lanes_done:
            if arrived(sup, i, tr, t, events):
                tr.lanes_done, tr.reference, tr.target = True, None, None
        else:
            at_target = arrived(sup, i, tr, t, events) if tr.target is not None else True
            if not at_target:
                return
            if tr.target is not None and not stuck(sup, tr, t):
                return  # dwell and sense until nothing is left here
            tr.reference, tr.target = None, None
        if tr.lanes_done and tr.reference is None:
            target = sup.plan(i)
            if target is not None:
                tr.target, tr.stuck_since = target, None
                tr.reference = _minjerk_to(sup, tr.last[1], target, t)

    def plan_all_lanes(self, sup: Supervisor, t: float) -> None:
        """First step: lay the lanes over this team's share of the domain and hand them out."""
        tracks = sup.tracks
        idx = [i for i, tr in enumerate(tracks) if not tr.lost and tr.last is not None]
        if len(idx) < len([tr for tr in tracks if not tr.lost]):
            return  # wait until every agent has reported once
        share = team_share(sup)
        x0, y0, x1, y1 = sup.sc.domain.bounds
        moving = sup.motion.moving
        along_x = (x1 - x0) >= (y1 - y0)
        if moving:
            along_x = not along_x  # lanes across a strip, swept as the supervisor advances
        lanes = lawnmower.plan_lanes(sup.grid, share, self.lane_spacing, along_x)
        starts = np.array([tracks[i].last[1] for i in idx])
        groups = lawnmower.assign_lanes(lanes, starts, interleave=moving)
        for i, lanes_i in zip(idx, groups):
            tr = tracks[i]
            if not lanes_i:
                tr.lanes_done = True
                continue
            pts = lawnmower.route(tr.last[1], lanes_i)
            tr.reference = Polyline(points=tuple(map(tuple, pts)), t0=t, speed=self.lane_speed)
            tr.target = pts[-1]


def team_share(sup: Supervisor) -> np.ndarray:
    """φ restricted to cells nearer this team's supervisor path than any other team's."""
    sc = sup.sc
    if len(sc.teams) == 1:
        return sup.phi
    c = sup.grid.centres()
    d = {t.name: distance_to_polyline(c, np.asarray(t.supervisor.path)) for t in sc.teams}
    mine = np.ones(sup.grid.shape, dtype=bool)
    for name, dist in d.items():
        if name != sup.team:
            mine &= d[sup.team] <= dist
    return np.where(mine, sup.phi, 0.0)


# Strategy name → its mode machine; keyed like supcov.strategy.REGISTRY.
MACHINES: dict[str, type[ModeMachine]] = {"supervised": Supervised, "switching": Switching, "lawnmower": Lawnmower,
                                          # the same machine: only the agents' sensing differs
                                          "supervised-sensing": Supervised}
