"""The run log: what a run published, collected from the bus or read back from MCAP.

:class:`RunLog` takes messages in any order (``add(key, msg)``) and
:meth:`RunLog.arrays` stacks them into per-tick arrays.  Array convention:
``K`` ticks (sorted by tick number), ``N`` agents in the scenario's global
order, ``T`` teams in file order; missing samples (a lost agent, a dropped
message) are NaN, and mode 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from supcov.messages import AgentCmd, AgentPose, AgentState, Guidance, Status, SupervisorPose
from supcov.scenario import Scenario


@dataclass
class RunArrays:
    k: np.ndarray          # (K,) tick numbers
    t: np.ndarray          # (K,) s
    p: np.ndarray          # (K, N, 2) control points, m
    theta: np.ndarray      # (K, N) rad
    gamma: np.ndarray      # (K, N) blend weight
    sense: np.ndarray      # (K, N) sensing intensity
    mode: np.ndarray       # (K, N) int Mode value, 0 = no sample
    u: np.ndarray          # (K, N, 2) m/s
    lhat: np.ndarray       # (K, N)
    cmd: np.ndarray        # (K, N, 2) (v, ω) in m/s, rad/s
    ps: np.ndarray         # (K, T, 2) supervisor positions, m
    status_t: list[np.ndarray]         # per team: times of status messages, s
    covered: list[np.ndarray]          # per team: covered fraction
    error: list[np.ndarray]            # per team: e
    done_t: list[float | None]         # per team: first time it reported done
    team_of: np.ndarray    # (N,) team index of each agent
    # The world's own states, on their own tick axis (Kw ticks): the truth the safety metrics use.
    # A robot the world stopped publishing (lost) holds its last state: it is still there.
    wk: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))   # (Kw,) ticks
    wstate: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))  # (Kw, N, 3) x, y m; θ rad
    wfresh: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))  # (Kw, N) published once (or identically)
    wps: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))     # (Kw, T, 2) supervisors, m
    wconflicts: int = 0    # (agent, tick) with two different recorded states: one of them forged
    sconflicts: int = 0    # (team, tick) with two different recorded statuses: one of them forged


@dataclass
class RunLog:
    sc: Scenario
    # Compact rows, not message objects: long many-agent runs stay small in memory.
    poses: dict[tuple[str, int], list[tuple]] = field(default_factory=dict)
    cmds: dict[tuple[str, int], list[tuple]] = field(default_factory=dict)
    statuses: dict[str, list[Status]] = field(default_factory=dict)
    sup_poses: dict[str, list[SupervisorPose]] = field(default_factory=dict)
    targets: dict[tuple[str, int], list[tuple[float, tuple[float, float]]]] = field(default_factory=dict)
    states: dict[tuple[str, int], list[tuple[int, float, float, float]]] = field(default_factory=dict)
    events: list[str] = field(default_factory=list)

    def add(self, key: str, msg) -> None:
        """Keep what the analysis needs of one message; any other type is ignored."""
        handler = _ADD.get(type(msg))
        if handler is not None:
            handler(self, msg)

    def _add_pose(self, msg: AgentPose) -> None:
        self.poses.setdefault((msg.team, msg.agent), []).append(
            (msg.k, msg.t, float(msg.p[0]), float(msg.p[1]), msg.theta, msg.gamma, msg.sense, msg.lhat,
             int(msg.mode), float(msg.u[0]), float(msg.u[1])))
        if msg.cmd is not None:   # a recorded pose carries its tick's command (wire schema 3)
            self._add_cmd(msg.cmd)

    def _add_state(self, msg: AgentState) -> None:
        self.states.setdefault((msg.team, msg.agent), []).append((msg.k, msg.x, msg.y, msg.theta))

    def _add_cmd(self, msg: AgentCmd) -> None:
        self.cmds.setdefault((msg.team, msg.agent), []).append((msg.k, msg.v, msg.omega))

    def _add_status(self, msg: Status) -> None:
        self.statuses.setdefault(msg.team, []).append(msg)

    def _add_supervisor_pose(self, msg: SupervisorPose) -> None:
        self.sup_poses.setdefault(msg.team, []).append(msg)

    def _add_guidance(self, msg: Guidance) -> None:
        if msg.reference is None:
            return
        lst = self.targets.setdefault((msg.team, msg.agent), [])
        tgt = tuple(float(x) for x in msg.reference.target)
        if not lst or lst[-1][1] != tgt:
            lst.append((msg.t, tgt))

    def arrays(self) -> RunArrays:  # noqa: C901 - one pass per array, kept together
        sc = self.sc
        ids = sc.agent_ids()
        teams = [t.name for t in sc.teams]
        ks = sorted({row[0] for lst in self.poses.values() for row in lst})
        kpos = {k: n for n, k in enumerate(ks)}
        K, N, T = len(ks), len(ids), len(teams)
        t = np.array([k * sc.run.dt for k in ks], dtype=float)
        p = np.full((K, N, 2), np.nan)
        theta = np.full((K, N), np.nan)
        gamma = np.full((K, N), np.nan)
        sense = np.full((K, N), np.nan)
        lhat = np.full((K, N), np.nan)
        mode = np.zeros((K, N), dtype=np.int8)
        u = np.full((K, N, 2), np.nan)
        cmd = np.full((K, N, 2), np.nan)
        for n, aid in enumerate(ids):
            rows = self.poses.get(aid)
            if rows:
                arr = np.array(rows, dtype=float)
                r = np.array([kpos[int(k)] for k in arr[:, 0]])
                t[r] = arr[:, 1]
                p[r, n] = arr[:, 2:4]
                theta[r, n], gamma[r, n], sense[r, n], lhat[r, n] = arr[:, 4], arr[:, 5], arr[:, 6], arr[:, 7]
                mode[r, n] = arr[:, 8].astype(np.int8)
                u[r, n] = arr[:, 9:11]
            for ck, v, w in self.cmds.get(aid, []):
                r = kpos.get(ck)
                if r is not None:
                    cmd[r, n] = (v, w)
        ps = np.full((K, T, 2), np.nan)
        status_t, covered, error, done_t = [], [], [], []
        sconflicts = 0
        for ti, name in enumerate(teams):
            for m in self.sup_poses.get(name, []):
                r = kpos.get(m.k)
                if r is not None:
                    ps[r, ti] = m.p
            sts, doubtful = self._team_statuses(name)
            sconflicts += doubtful
            status_t.append(np.array([s.t for s in sts]))
            covered.append(np.array([s.covered_fraction for s in sts]))
            error.append(np.array([s.e for s in sts]))
            done_t.append(next((s.t for s in sts if s.done), None))
        team_of = np.array([teams.index(tm) for tm, _ in ids], dtype=int)
        wk, wstate, wfresh, wps, wconflicts = self._world_arrays(ids, teams)
        return RunArrays(k=np.array(ks), t=t, p=p, theta=theta, gamma=gamma, sense=sense, mode=mode, u=u,
                         lhat=lhat, cmd=cmd, ps=ps, status_t=status_t, covered=covered, error=error,
                         done_t=done_t, team_of=team_of, wk=wk, wstate=wstate, wfresh=wfresh, wps=wps,
                         wconflicts=wconflicts, sconflicts=sconflicts)

    def _team_statuses(self, team: str) -> tuple[list[Status], int]:
        """One team's statuses of ticks ≥ 0 in tick order, one per tick, and how many ticks had two different ones.

        Two different statuses of one team and tick: one is forged (a supervisor publishes one per tick; a
        repeat is the identical payload), and the recording cannot say which, so that tick has none — a
        forged ``done`` that made the world end the run is not the team reaching its goal.
        """
        by_k: dict[int, Status] = {}
        doubtful: set[int] = set()
        for st in self.statuses.get(team, []):
            if st.k < 0:
                continue
            prev = by_k.setdefault(st.k, st)
            if prev is not st and prev != st:
                doubtful.add(st.k)
        return [by_k[k] for k in sorted(by_k) if k not in doubtful], len(doubtful)

    def _world_arrays(self, ids: list, teams: list[str]):
        """The world's states per tick; a robot not published at a tick holds its previous state."""
        wks = sorted({row[0] for lst in self.states.values() for row in lst})
        wpos = {k: n for n, k in enumerate(wks)}
        Kw, N = len(wks), len(ids)
        wstate = np.full((Kw, N, 3), np.nan)
        wfresh = np.zeros((Kw, N), dtype=bool)
        conflicts = 0
        doubtful = np.zeros((Kw, N), dtype=bool)
        for n, aid in enumerate(ids):
            for k, x, y, th in self.states.get(aid, []):
                r = wpos[k]
                if wfresh[r, n]:
                    if tuple(wstate[r, n]) != (x, y, th):
                        conflicts += 1
                        doubtful[r, n] = True
                    continue
                wstate[r, n] = (x, y, th)
                wfresh[r, n] = True
        # Two different states of one robot and tick: one is forged and the recording cannot say which
        # (the first to arrive need not be the world's under load), so that tick counts as unpublished.
        wfresh &= ~doubtful
        for r in range(1, Kw):  # hold the last state of a robot the world no longer publishes
            gap = ~wfresh[r]
            wstate[r, gap] = wstate[r - 1, gap]
        wps = np.full((Kw, len(teams), 2), np.nan)
        for ti, name in enumerate(teams):
            for m in self.sup_poses.get(name, []):
                r = wpos.get(m.k)
                if r is not None:
                    wps[r, ti] = m.p
        return np.array(wks, dtype=int), wstate, wfresh, wps, conflicts


_ADD = {AgentPose: RunLog._add_pose, AgentCmd: RunLog._add_cmd, Status: RunLog._add_status, AgentState: RunLog._add_state,
        SupervisorPose: RunLog._add_supervisor_pose, Guidance: RunLog._add_guidance}
