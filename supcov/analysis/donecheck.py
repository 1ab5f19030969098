"""Is each team's ``done`` explained by what its robots sensed?  The end of a run, checked against the poses.

A team's supervisor decides when its team is done, and the world ends the run once every team
is.  With ``--secure`` only that supervisor's certificate may publish the team's status, but the
holder of that certificate (a compromised supervisor) can still say ``done`` whenever it likes,
with any covered fraction it likes.  The recorded poses are the agents' own (their certificates,
not the supervisor's) and are checked against the world's states (:func:`supcov.analysis.summary.poses_off_world`),
so the coverage rebuilt from them (:class:`supcov.analysis.rebuild.Rebuild`, the supervisors'
own integration rule) is what the team can really have sensed.  A ``done`` at a tick where that
rebuilt coverage is short of the goal is refuted: the run's summary says so, lists it as
impossible, and the team's goal counts as not reached.

Tolerance: in lockstep the rebuild reproduces the supervisor's field exactly (``supcov report``
checks it to 1e-9), so a genuine ``done`` has rebuilt fraction ≥ goal to 1e-9 — when the recording
has every pose of every agent not listed lost (else as below).  In any other mode a supervisor integrates the poses that reached it in the order they arrived; the rebuild
may differ by the ordering and bridging of segments, accepted up to
:data:`DONE_SLACK` (the same 0.01 ``supcov report`` allows a published fraction above the rebuilt one).
A recording that lacks ticks (the recorder was down between two segments) cannot refute: the
supervisor saw poses the rebuild never did, so the verdict there is ``unjudged``.
"""

from __future__ import annotations

import numpy as np

from supcov.analysis.log import RunArrays
from supcov.analysis.rebuild import Rebuild, coverage_stats
from supcov.scenario import Scenario, make_importance

LOCKSTEP_TOL = 1e-9   # covered fraction (and e / e0) a lockstep rebuild may fall short by
DONE_SLACK = 0.01     # the same, in any other mode


def check_done(sc: Scenario, arr: RunArrays, lost: np.ndarray | None, *, mode: str,
               missing_ticks: int = 0) -> dict[str, dict]:
    """Per team that reported ``done``: its done time and tick, the rebuilt covered fraction and e there, the verdict.

    ``verdict`` is ``"confirmed"`` (the rebuilt coverage meets the goal, or e its ``e_goal``, within the
    tolerance), ``"refuted"`` (it does not) or ``"unjudged"`` (short, but ``missing_ticks`` > 0).  Teams
    without a ``done`` are absent.  Integrates the recording up to the latest done tick (O(ticks · agents)).
    """
    dt = sc.run.dt
    want: dict[int, tuple[int, int]] = {}   # team index → (done tick, row of the last pose tick ≤ it)
    for ti, t_done in enumerate(arr.done_t):
        if t_done is None:
            continue
        k_done = int(round(t_done / dt))
        row = int(np.searchsorted(arr.k, k_done, side="right")) - 1
        want[ti] = (k_done, row)
    if not want:
        return {}
    rb = Rebuild(sc, arr, lost)
    # Exact only for a lockstep recording with every pose of an agent not listed lost: a pose the recorder
    # dropped (or an agent that died before its supervisor listed it) is bridged by the rebuild, so it
    # integrates a chord where the supervisor integrated two segments (or the reverse).
    last_row = max(row for _, row in want.values())
    holes = int(np.count_nonzero(~rb.ok[:last_row + 1] & ~rb.lost[:last_row + 1]))
    tol = LOCKSTEP_TOL if mode == "lockstep" and not holes else DONE_SLACK
    phi = make_importance(sc, rb.grid)
    cell_area = rb.grid.cell_area
    e0 = sc.coverage.c_star ** 3 * float(phi.sum()) * cell_area
    goal, e_goal = sc.run.goal, sc.run.e_goal
    out: dict[str, dict] = {}
    for ti, (k_done, row) in sorted(want.items(), key=lambda w: w[1][1]):
        while rb.i < row:
            rb.step()
        if row >= 0:
            frac, e = coverage_stats(sc, rb.team_a[ti], phi, cell_area)
        else:   # done before any pose: nothing was sensed
            frac, e = 0.0, e0
        met = frac >= goal - tol or (e_goal > 0 and e <= e_goal + tol * e0)
        verdict = "confirmed" if met else ("unjudged" if missing_ticks else "refuted")
        out[sc.teams[ti].name] = {"t": float(arr.done_t[ti]), "k": k_done, "covered_rebuilt": frac, "e_rebuilt": e,
                                  "goal": goal, "tolerance": tol, "verdict": verdict}
    return out


def refuted_lines(checks: dict[str, dict]) -> list[str]:
    """One line per refuted ``done``, for the summary's ``impossible``."""
    return [f"team {team} reported done at t = {c['t']:.4g} s, but the coverage rebuilt from its agents' recorded "
            f"poses is {c['covered_rebuilt']:.4f} there, short of the goal {c['goal']:g}: that done is not what "
            "its robots sensed (a lying supervisor, or another team's forged increments)"
            for team, c in checks.items() if c["verdict"] == "refuted"]


def apply_done_check(summary: dict, checks: dict[str, dict]) -> dict:
    """Put ``checks`` in ``summary`` (``done_check``); a refuted team's goal is not reached. Returns ``summary``."""
    summary["done_check"] = checks
    lines = refuted_lines(checks)
    if lines:
        summary["goal_reached"] = False
        summary["t_cover"] = None
        summary["ratio"] = None
        summary["impossible"] = list(summary.get("impossible", [])) + lines
    return summary
