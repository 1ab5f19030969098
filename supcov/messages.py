"""Messages exchanged by the processes (architecture §2), as plain dataclasses.

These are the in-memory form used by the pure cores and the in-process engine;
:mod:`supcov.wire` maps each one to and from a msgpack payload.  Every message
carries the simulation time ``t`` (s) and the tick ``k`` it belongs to.
Agents are named by ``team`` (string) and ``agent`` (index within the team).
Arrays are float64 numpy arrays; positions in m, velocities in m/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from supcov.reference import MinJerk, Polyline
from supcov.transition import Mode


@dataclass(slots=True)
class Clock:
    """World → all: the simulation clock at tick k; ``done`` marks the world's last message of the run."""

    t: float
    k: int
    dt: float
    done: bool = False


@dataclass(slots=True)
class AgentState:
    """World → agent: what the robot's own sensors report at tick k."""

    t: float
    k: int
    team: str
    agent: int
    x: float            # body centre, m
    y: float            # m
    theta: float        # heading, rad
    neighbours: np.ndarray  # (M, 2) control points of agents within R_a (all teams), m


@dataclass(slots=True)
class AgentPose:
    """Agent → supervisor, world (and recorder): the agent's control point and what it applied."""

    t: float
    k: int
    team: str
    agent: int
    p: np.ndarray       # (2,) control point, m
    theta: float        # rad
    mode: Mode
    gamma: float        # blend weight γ of the coverage law (-)
    sense: float        # sensing intensity applied to S̃ (γ for the supervised law) (-)
    u: np.ndarray       # (2,) commanded control-point velocity before saturation, m/s
    lhat: float         # normalised local coverage potential ℓ̂ (-); NaN when not evaluated (TRACKING)
    # The agent's command of the same tick, attached by the agent node on the wire so that world and
    # supervisor read one message per agent and tick (see docs/messages.md).  None where nothing did:
    # the in-process engine hands the command over on its own key, as the pure cores make it.
    cmd: AgentCmd | None = None


@dataclass(slots=True)
class AgentCmd:
    """Agent → world: unicycle command held until the next one."""

    t: float
    k: int
    team: str
    agent: int
    v: float      # m/s
    omega: float  # rad/s


@dataclass(slots=True)
class Guidance:
    """Supervisor → agent: mode, switch time and reference (one message: a mode never arrives without its reference)."""

    t: float
    k: int
    team: str
    agent: int
    mode: Mode
    t_switch: float                          # s, when ``mode`` was entered
    reference: MinJerk | Polyline | None     # the trajectory to track, if any
    patch_k: int                             # tick of the newest patch sent to this agent (-1: none yet)
    # What the supervisor node attaches on the wire so that an agent gets its tick in one message (see
    # docs/messages.md): its pose of the same tick, and the agent's patch when this tick has one.  None
    # where nothing did (the in-process engine hands the pose and the patches over as messages of their own).
    sup_p: tuple[float, float] | None = None  # supervisor position, m
    sup_v: tuple[float, float] | None = None  # supervisor velocity, m/s
    patch: Patch | None = None                # the agent's patch of this tick (same t, k, team, agent)


@dataclass(slots=True)
class Patch:
    """Supervisor → agent: the team's accumulated sensing A around the agent.

    ``epoch`` is the time up to which the agent's own path is already included, so
    the agent re-adds only its own sensing after it.
    """

    t: float
    k: int
    team: str
    agent: int
    epoch: float
    i0: int               # first row of the window
    j0: int               # first column of the window
    a: np.ndarray         # (rows, cols) values of A


@dataclass(slots=True)
class SupervisorPose:
    """Supervisor → its team: where the supervisor is and how it moves."""

    t: float
    k: int
    team: str
    p: np.ndarray   # (2,) m
    v: np.ndarray   # (2,) m/s


@dataclass(slots=True)
class Status:
    """Supervisor → all: team status; in lockstep also the tick acknowledgement."""

    t: float
    k: int
    team: str
    covered_fraction: float
    e: float
    modes: dict[int, int]            # agents per Mode value
    done: bool
    lost: list[int] = field(default_factory=list)  # agents declared lost


@dataclass(slots=True)
class CoverageIncrement:
    """Supervisor → other supervisors: what this team sensed during tick k (increments of A add)."""

    t: float
    k: int
    team: str
    windows: list[tuple[int, int, np.ndarray]]  # (i0, j0, ΔA) blocks


@dataclass(slots=True)
class Claims:
    """Supervisor → other supervisors: active targets and where covering agents are."""

    t: float
    k: int
    team: str
    targets: np.ndarray    # (n, 2) claimed target points, m
    covering: np.ndarray   # (m, 2) control points of agents in COVERAGE, m


@dataclass(slots=True)
class NodeStats:
    """Any process → recorder: its health counters, periodically and once more (``final``) as it stops."""

    t: float
    k: int
    role: str              # world, agent, supervisor, recorder
    name: str              # e.g. "t0/3" for an agent, "t0" for a supervisor, "" for world and recorder
    invalid: int           # messages rejected by the codec
    dropped: int           # messages dropped as stale or by a full queue
    deadline_misses: int   # loop periods overrun (realtime) or ticks that stalled past the warning (lockstep)
    final: bool
    implausible: int = 0   # well-formed messages refused for an implausible tick/time or an impossible motion
    # ``invalid`` by the key's message kind and why (supcov.invalid): {"pose/field": 3, ...}
    invalid_by: dict[str, int] = field(default_factory=dict)


ROLES = ("world", "agent", "supervisor", "recorder")

# Times (s) are compared with this slack, so that the round-off of t = k·dt never moves a
# decision by a tick ("earlier than now", "ramp over", "reference ended").
TIME_SLACK = 1e-9

EMPTY2 = np.zeros((0, 2))
