"""Pure core of one agent: from its sensors and its supervisor's guidance to a command.

No Zenoh, msgpack, asyncio or files.  The node (``agent.node``) and the
in-process engine feed it the same messages through the handlers below and call
:meth:`AgentCore.step` once per tick.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from supcov import control
from supcov import strategy as strategies
from supcov.field import CoverageField, coverage_gradient_xy, normalised_potential, segment_increment, uniform_value
from supcov.grid import Grid, Window
from supcov.keys import Keys
from supcov.messages import AgentCmd, AgentPose, AgentState, Guidance, Patch, SupervisorPose
from supcov.scenario import Scenario
from supcov.transition import Mode
from supcov.unicycle import saturate

# Own segments kept to re-add after a patch whose epoch lags behind (s of history).
_HISTORY_SECONDS = 30.0


def initial_guidance(team: str, agent: int) -> Guidance:
    """What an agent assumes before its supervisor has spoken: cover, no reference.

    Its tick, −2, is older than the supervisor's first guidance (−1), which a lockstep
    agent therefore waits for.
    """
    return Guidance(t=-math.inf, k=-2, team=team, agent=agent, mode=Mode.COVERAGE,
                    t_switch=-math.inf, reference=None, patch_k=-1)


class AgentCore:
    def __init__(self, sc: Scenario, team: str, agent: int, strategy: str, grid: Grid, phi: np.ndarray):
        self.sc, self.team, self.agent, self.strategy = sc, team, agent, strategy
        self.grid, self.phi = grid, phi
        self.field = CoverageField(grid, phi, sc.coverage, track=False)
        self.guidance = initial_guidance(team, agent)
        self.supervisor: SupervisorPose | None = None
        self.physical_supervisor = sc.team(team).supervisor.physical
        self._last: tuple[float, np.ndarray, float] | None = None  # (t, p, sense) of the previous pose
        self._history: deque[tuple[float, np.ndarray, float, float, np.ndarray, float]] = deque()
        self.patch_k = -1
        self._rules = strategies.get(strategy)
        # φ as coverage_gradient takes it: one float on a uniform grid (no per-tick slice of φ).
        uniform = uniform_value(phi)
        self._phi_w = phi if uniform is None else uniform

    # --- inputs -----------------------------------------------------------
    def inputs(self, keys: Keys) -> dict:
        """Key → handler for everything this agent listens to besides its own state."""
        return {keys.guidance(self.team, self.agent): self.on_guidance,
                keys.patch(self.team, self.agent): self.on_patch,
                keys.supervisor_pose(self.team): self.on_supervisor_pose}

    def on_guidance(self, msg: Guidance) -> None:
        if msg.k >= self.guidance.k:
            self.guidance = msg

    def on_supervisor_pose(self, msg: SupervisorPose) -> None:
        if self.supervisor is None or msg.k >= self.supervisor.k:
            self.supervisor = msg

    def on_patch(self, msg: Patch) -> None:
        """Adopt the supervisor's A on the patch window, then re-add own sensing after its epoch."""
        if msg.k < self.patch_k:
            return
        self.patch_k = msg.k
        rows, cols = msg.a.shape
        i0, j0, grid = msg.i0, msg.j0, self.grid
        if i0 >= 0 and j0 >= 0 and i0 + rows <= grid.ny and j0 + cols <= grid.nx:
            win, values = Window(i0, i0 + rows, j0, j0 + cols), msg.a  # inside the grid (every genuine patch)
        else:
            win = Window(i0, i0 + rows, j0, j0 + cols).intersect(grid.full)
            values = msg.a[win.i0 - i0:win.i1 - i0, win.j0 - j0:win.j1 - j0]
        if win.empty:
            return
        self.field.set(win, values)
        while self._history and self._history[0][3] <= msg.epoch:
            self._history.popleft()
        for ta, pa, sa, tb, pb, sb in self._history:
            seg_win, inc = segment_increment(self.grid, pa, pb, sa, sb, tb - ta, self.sc.sensor.M, self.sc.sensor.R)
            if inc is None:
                continue
            clip = seg_win.intersect(win)
            if not clip.empty:
                self.field.a[clip.index] += inc[clip.i0 - seg_win.i0:clip.i1 - seg_win.i0,
                                                clip.j0 - seg_win.j0:clip.j1 - seg_win.j0]

    # --- one tick ---------------------------------------------------------
    def supervisor_position(self, t: float) -> np.ndarray | None:
        """Latest supervisor pose extrapolated to ``t`` with its reported velocity (m)."""
        s = self.supervisor
        if s is None:
            return None
        if not (s.v[0] or s.v[1]):
            return s.p
        return s.p + s.v * (t - s.t)

    def step(self, st: AgentState) -> tuple[AgentPose, AgentCmd]:
        """Pose and command for tick ``st.k``: the blend of the laws at the control point.

        Every law is evaluated in Python floats, component by component: the same IEEE operations,
        in the same order and with the same signs of zero, as the (2,)-array form kept in
        agent/vector_core.py, which a test runs beside this one and compares bit for bit.
        """
        sc = self.sc
        L = sc.robot.look_ahead
        theta = st.theta
        c, s = math.cos(theta), math.sin(theta)
        px, py = st.x + L * c, st.y + L * s
        p = np.array([px, py])
        g = self.guidance
        t = st.t
        rules = self._rules
        w_cov, sense = rules.weights(g.mode, g.t_switch, t, sc.transition.tau_gamma, sc.transition.shape)
        self._sense_own_segment(t, p, sense)

        gains = sc.gains
        if w_cov > 0.0 or rules.needs_potential(g.mode):
            M, R = sc.sensor.M, sc.sensor.R
            gx, gy, ell = coverage_gradient_xy(self.grid, self.field.a, self._phi_w, px, py, M, R, sc.coverage)
            lhat = normalised_potential(ell, M, R, sc.coverage)
            ucx, ucy = gains.k_c * gx, gains.k_c * gy
        else:
            lhat, ucx, ucy = math.nan, 0.0, 0.0  # not evaluated: weight 0 and not needed (see needs_potential)
        if g.reference is not None and w_cov < 1.0:
            pd, vd = g.reference.at(t)
            k_t = gains.k_t  # u^track = ṗ^d − k_t (p − p^d)
            utx, uty = float(vd[0]) - k_t * (px - float(pd[0])), float(vd[1]) - k_t * (py - float(pd[1]))
        else:
            utx = uty = 0.0  # weight 0 in the blend, or nothing to track
        ps = self._supervisor_xy(t)
        others = st.neighbours
        if self.physical_supervisor and ps is not None:
            ps_row = np.array([ps])
            others = np.vstack([others, ps_row]) if len(others) else ps_row
        if len(others):  # a few neighbours at most: the vector law, then its two components
            u_avoid = control.avoidance_gradient(p, others, sc.avoidance.r_a, sc.avoidance.R_a)
            u_avoid *= -gains.k_a
            uax, uay = float(u_avoid[0]), float(u_avoid[1])
        else:
            uax = uay = 0.0
        if ps is not None:
            gpx, gpy = control.proximity_gradient_xy(px, py, ps[0], ps[1], sc.proximity.r_p, sc.proximity.R_p)
            k_p = -gains.k_p
            upx, upy = gpx * k_p, gpy * k_p  # a zero gradient becomes −0.0 here, as the vector form's *= does
        else:
            upx = upy = 0.0
        if g.mode == Mode.DONE:
            ux = uy = 0.0
        else:  # u = γ ū + (1 − γ) u^track + u^avoid + u^prox, left to right
            ux = w_cov * ucx + (1.0 - w_cov) * utx + uax + upx
            uy = w_cov * ucy + (1.0 - w_cov) * uty + uay + upy
        # Feedback linearisation (supcov.unicycle.feedback_linearise) with the c, s above.
        v, omega = saturate(c * ux + s * uy, (-s * ux + c * uy) / L, sc.robot.v_max, sc.robot.omega_max)
        pose = AgentPose(t=t, k=st.k, team=self.team, agent=self.agent, p=p, theta=theta, mode=g.mode,
                         gamma=w_cov, sense=sense, u=np.array([ux, uy]), lhat=lhat)
        return pose, AgentCmd(t=t, k=st.k, team=self.team, agent=self.agent, v=v, omega=omega)

    def _supervisor_xy(self, t: float) -> tuple[float, float] | None:
        """:meth:`supervisor_position` as two floats (m)."""
        s = self.supervisor
        if s is None:
            return None
        sx, sy = float(s.p[0]), float(s.p[1])
        vx, vy = float(s.v[0]), float(s.v[1])
        if not (vx or vy):
            return sx, sy
        dt = t - s.t
        return sx + vx * dt, sy + vy * dt

    def _sense_own_segment(self, t: float, p: np.ndarray, sense: float) -> None:
        """Add own sensing since the previous pose to the local copy of A."""
        if self._last is not None:
            ta, pa, sa = self._last
            win, inc = segment_increment(self.grid, pa, p, sa, sense, t - ta, self.sc.sensor.M, self.sc.sensor.R)
            if inc is not None:
                view = self.field.a[win.index]
                view += inc
            self._history.append((ta, pa, sa, t, p, sense))
            while self._history and self._history[0][3] < t - _HISTORY_SECONDS:
                self._history.popleft()
        self._last = (t, p, sense)
