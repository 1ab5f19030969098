"""The agent's step in its vector form: the reference the float path of :mod:`agent.core` must equal.

:meth:`AgentCore.step` evaluates the control laws of one agent in Python floats (a control point
is two numbers, and a numpy call on a (2,) array costs several times the arithmetic).  This subclass
keeps the same step written with the (2,) arrays and the vector laws of :mod:`supcov.control`, as it
was before that rewrite.  It is the readable statement of the step and the oracle of the test that
the float path gives the same run to the bit (tests/agent/test_float_step.py); ``supcov bench
speed`` runs it beside the float path.  ``Engine(..., reference=True)`` builds its agents from it.
"""

from __future__ import annotations

import math

import numpy as np

from agent.core import AgentCore
from supcov import control
from supcov.field import coverage_gradient, normalised_potential
from supcov.messages import AgentCmd, AgentPose, AgentState
from supcov.transition import Mode
from supcov.unicycle import feedback_linearise, saturate

_ZERO2 = np.zeros(2)
_ZERO2.flags.writeable = False


class VectorAgentCore(AgentCore):
    """:class:`AgentCore` with the step in (2,) numpy arrays (slower; the same results to the bit)."""

    def step(self, st: AgentState) -> tuple[AgentPose, AgentCmd]:
        sc = self.sc
        L = sc.robot.look_ahead
        c, s = math.cos(st.theta), math.sin(st.theta)
        p = np.array([st.x + L * c, st.y + L * s])
        g = self.guidance
        t = st.t
        rules = self._rules
        w_cov, sense = rules.weights(g.mode, g.t_switch, t, sc.transition.tau_gamma, sc.transition.shape)
        self._sense_own_segment(t, p, sense)

        gains = sc.gains
        if w_cov > 0.0 or rules.needs_potential(g.mode):
            M, R = sc.sensor.M, sc.sensor.R
            grad, ell = coverage_gradient(self.grid, self.field.a, self._phi_w, p, M, R, sc.coverage)
            lhat = normalised_potential(ell, M, R, sc.coverage)
            u_cov = gains.k_c * grad
        else:
            lhat, u_cov = math.nan, _ZERO2  # not evaluated: weight 0 and not needed (see needs_potential)
        if g.reference is not None and w_cov < 1.0:
            pd, vd = g.reference.at(t)
            u_track = control.tracking(p, pd, vd, gains.k_t)
        else:
            u_track = _ZERO2  # weight 0 in the blend, or nothing to track
        others = st.neighbours
        ps = self.supervisor_position(t)
        if self.physical_supervisor and ps is not None:
            others = np.vstack([others, ps[None, :]]) if len(others) else ps[None, :]
        if len(others):
            u_avoid = control.avoidance_gradient(p, others, sc.avoidance.r_a, sc.avoidance.R_a)
            u_avoid *= -gains.k_a
        else:
            u_avoid = _ZERO2
        if ps is not None:
            u_prox = control.proximity_gradient(p, ps, sc.proximity.r_p, sc.proximity.R_p)
            u_prox *= -gains.k_p
        else:
            u_prox = _ZERO2
        if g.mode == Mode.DONE:
            u = np.zeros(2)
        else:
            u = control.blend(w_cov, u_cov, u_track, u_avoid, u_prox)
        v, omega = feedback_linearise(u, st.theta, L)
        v, omega = saturate(v, omega, sc.robot.v_max, sc.robot.omega_max)
        pose = AgentPose(t=t, k=st.k, team=self.team, agent=self.agent, p=p, theta=st.theta, mode=g.mode,
                         gamma=w_cov, sense=sense, u=u, lhat=lhat)
        return pose, AgentCmd(t=t, k=st.k, team=self.team, agent=self.agent, v=v, omega=omega)
