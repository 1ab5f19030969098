"""``supcov report``: rebuild a recorded run's coverage from its poses, check it, draw it (architecture §6).

The coverage field is rebuilt **independently** of the supervisors: from the recorded
agent poses (control point and sensing intensity per tick) with the field core
(:func:`supcov.field.segment_increment`), never from the supervisors' patches, fields or
increments.  The rebuild integrates exactly as a supervisor does
(:class:`supervisor.core.SupervisorCore`): per team, at tick k, first the other teams'
increments of earlier ticks (sorted by time, then team: the "one tick late" exchange of
method §8), then its own agents' segments from their previous pose, in agent order.  So
each team's rebuilt A is the very field its supervisor held at tick k, which the
recording can be checked against:

* every ``patch`` (team A on a window around an agent, sent at tick k) against the
  rebuilt team A on that window at tick k;
* ``status`` covered fraction and e against those recomputed on the whole grid from the
  rebuilt team A (at up to ``status_checks`` ticks, evenly spaced, the last always).

In a lockstep recording every number above is reproduced to rounding (the tolerance,
1e-9, applies to |ΔA|, |Δfrac| and |Δe|/e0; measured on the default scenario run as
processes: patches and fractions exact, e within 1.4e-15 of e0).  In a realtime recording a supervisor integrates whatever poses
had arrived at its step, so differences of the order of one tick's sensing are expected
and only reported.  With several teams each team is compared with its own rebuilt view:
the union of all teams' sensing (drawn in the figures) differs from any one supervisor's
field by the peers' increments of the current tick, merged one tick later.

Beside that rebuild, which shares the supervisors' integration code and so catches transport
and ordering faults but not an error in the integration itself, the report runs an
**independent** one (:mod:`supcov.analysis.quadrature`, method §13): each segment's sensing
integrated in closed form per cell, with its own sensing function, its own merge of the teams,
and a per-cell bound on how far the supervisors' sub-stepped midpoint rule may be from it.  In
a lockstep recording every patch, covered fraction and e must lie within that bound (plus 1e-12
relative rounding). Measured: on a lockstep ``supcov run`` of tests/data/tiny-two-teams.toml
through Zenoh, max |ΔA| 1.8e-4 s; on an engine recording of the same scenario with a gap in the
poses and a lost and re-admitted agent, 4.6e-3 s (the gap's long segment), patches at 0.98 of the
bound (which is attained: a cell at the rim of a disk moving radially).

Outputs (in ``out``): ``summary.json`` with the fields ``supcov run`` derives from its
recording (``launch.write_run_outputs``; the launcher's own extras are not in the file),
``consistency.json`` (the numbers above), the PNG figures and an animation of the agents
over the evolving coverage map (GIF, or MP4 with ffmpeg).
"""

from __future__ import annotations

import argparse
import heapq
import json
import shutil
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from supcov import wire
from supcov.flags import DeprecatedAlias
from supcov.analysis.donecheck import apply_done_check, check_done
from supcov.analysis.log import RunArrays
from supcov.analysis.quadrature import IndependentRebuild, coverage_numbers
from supcov.analysis.rebuild import Rebuild, coverage_stats
from supcov.analysis.recording import Recording, load_recording
from supcov.analysis.summary import summarise, summary_table
from supcov.app.rundir import write_summary
from supcov.mcap_io import FileOrderReader, McapError
from supcov.messages import Patch
from supcov.scenario import Scenario, make_importance

TOLERANCE = 1e-9        # largest difference a lockstep recording may show (A in s, fractions, e in m²)
# Outside lockstep: how far a published covered fraction may exceed the one rebuilt from the
# recorded poses.  A realtime supervisor integrates a subset of the poses (those that had
# arrived), so it may lag behind the rebuild by far more, but it cannot get ahead of the poses
# by more than the ordering of one tick's segments; more means coverage the poses do not explain.
COVERAGE_SLACK = 0.01
PATCH_LAG = 8           # ticks: patches are reordered within this many ticks of the newest one seen
STATUS_CHECKS = 200     # statuses recomputed on the whole grid (O(grid) each), evenly spaced
N_FRAMES = 120          # animation frames, evenly spaced in time


# --------------------------------------------------------------------------- the checks


@dataclass
class TeamConsistency:
    """How one team's published coverage compares with the rebuilt one (differences are absolute)."""

    team: str
    patches: int = 0                    # patches compared
    patch_cells: int = 0                # cells compared over all patches
    patch_max_abs: float = 0.0          # max |A_rebuilt − A_patch| (s)
    patch_max_rel: float = 0.0          # same, relative to max(1, |A|)
    patch_worst: dict | None = None     # {"k", "agent", "t"} of the largest difference
    patches_not_compared: int = 0       # patches on a tick without poses, or too far out of order
    statuses: int = 0                   # status messages at ticks ≥ 0
    statuses_checked: int = 0           # of those, recomputed on the whole grid
    frac_max_abs: float = 0.0           # max |Δ covered fraction|
    frac_excess: float = 0.0            # max (published − rebuilt) covered fraction: coverage not explained
    e_max_abs: float = 0.0              # max |Δe| (m²)
    e_max_rel: float = 0.0              # max |Δe| / e0: the supervisor tracks e by subtracting decreases
                                        # from e0, so its rounding error scales with e0, not with e
    final: dict | None = None           # {"k", "t", "frac_status", "frac_rebuilt", "e_status", "e_rebuilt"}
    # Against the independent quadrature (method §13): differences and their ratio to the per-cell
    # (patches) or per-status (fraction, e) bound; a ratio above 1 is an integration error.
    exact_patch_max_abs: float = 0.0    # max |A_patch − A_exact| (s)
    exact_frac_max_abs: float = 0.0     # max |Δ covered fraction|
    exact_e_max_abs: float = 0.0        # max |Δe| (m²)
    exact_ratio: float = 0.0            # max difference / bound over every patch cell and status
    exact_patch_ratio: float = 0.0      # the same over patch cells only (a covered fraction reaches 1
                                        # whenever one cell's A straddles A*: within the bound, but at it)
    exact_worst: dict | None = None     # {"what", "k", ...} of the largest ratio

    @property
    def max_difference(self) -> float:
        """The largest of max |ΔA| (s), max |Δfrac| and max |Δe| / e0: what the tolerance applies to."""
        return max(self.patch_max_abs, self.frac_max_abs, self.e_max_rel)


@dataclass
class Consistency:
    mode: str
    tolerance: float
    teams: list[TeamConsistency] = field(default_factory=list)
    ticks: int = 0
    undecodable_patches: int = 0
    missing_ticks: int = 0              # in a recording of several segments: ticks with no pose recorded (gaps)

    @property
    def max_difference(self) -> float:
        return max((t.max_difference for t in self.teams), default=0.0)

    @property
    def ok(self) -> bool:
        return self.max_difference <= self.tolerance

    @property
    def frac_excess(self) -> float:
        return max((t.frac_excess for t in self.teams), default=0.0)

    @property
    def exact_ratio(self) -> float:
        """Largest difference from the independent quadrature as a share of its bound (≤ 1: consistent)."""
        return max((t.exact_ratio for t in self.teams), default=0.0)

    def problems(self, slack: float = COVERAGE_SLACK) -> list[str]:
        """One line per way the published coverage is not explained by the recorded poses, in any mode.

        None when ticks are missing from the recording (the recorder was down between two segments):
        the supervisors integrated poses the rebuild never saw, so a difference proves nothing; those
        lines are :meth:`unjudged` instead.
        """
        return [] if self.missing_ticks else self._differences(slack)

    def unjudged(self, slack: float = COVERAGE_SLACK) -> list[str]:
        """The differences :meth:`problems` would report, had no ticks been missing."""
        return self._differences(slack) if self.missing_ticks else []

    def _differences(self, slack: float) -> list[str]:
        out = []
        if self.mode == "lockstep" and not self.ok:
            out.append(f"the recorded coverage does not follow from the recorded poses: largest difference "
                       f"{self.max_difference:.3g}, above the lockstep tolerance {self.tolerance:g}")
        if self.mode == "lockstep" and self.exact_ratio > 1.0:
            worst = max(self.teams, key=lambda t: t.exact_ratio)
            out.append(f"team {worst.team}'s published coverage is {self.exact_ratio:.3g} times farther from an "
                       f"independent quadrature of the recorded poses than the integration rule allows "
                       f"(worst: {worst.exact_worst})")
        excess = self.frac_excess
        if excess > (self.tolerance if self.mode == "lockstep" else slack):
            worst = max(self.teams, key=lambda t: t.frac_excess)
            out.append(f"team {worst.team} published a covered fraction {excess:.3g} above what its recorded poses "
                       f"explain (accepted: {self.tolerance if self.mode == 'lockstep' else slack:g})")
        return out

    def as_dict(self) -> dict:
        return {"mode": self.mode, "tolerance": self.tolerance, "coverage_slack": COVERAGE_SLACK,
                "frac_excess": self.frac_excess, "exact_ratio": self.exact_ratio, "problems": self.problems(),
                "ticks": self.ticks, "undecodable_patches": self.undecodable_patches,
                "missing_ticks": self.missing_ticks, "unjudged": self.unjudged(),
                "max_difference": self.max_difference, "within_tolerance": self.ok,
                "teams": {t.team: {k: v for k, v in asdict(t).items() if k != "team"} for t in self.teams}}


def _patch_stream(rec: Recording, cons: Consistency) -> Iterator[Patch]:
    """The recorded patches, decoded: a second pass over the file, patch and guidance channels only (a
    supervisor node sends a patch inside the agent's guidance of its tick), in file order (``check``
    reorders them by tick).  Undecodable ones are counted in ``cons``."""
    sc, keys = rec.scenario, rec.keys
    ctx = wire.WireContext.from_scenario(sc)
    topics = {k for team, i in sc.agent_ids() for k in (keys.patch(team, i), keys.guidance(team, i))}
    for key, payload, _ in FileOrderReader(rec.path, topics.__contains__):
        try:
            kind, obj, _ = wire.decode_sample(keys, key, payload, ctx)
        except wire.WireError:
            cons.undecodable_patches += 1
            continue
        if kind == "patch":
            yield obj
        elif obj.patch is not None:
            yield obj.patch


def _status_ticks(rec: Recording, n_checks: int) -> dict[str, dict[int, object]]:
    """Per team, the statuses (k ≥ 0) to recompute: ``n_checks`` evenly spaced (0 = all), the last always."""
    out = {}
    for team, sts in rec.log.statuses.items():
        by_k = {s.k: s for s in sts if s.k >= 0}
        ks = sorted(by_k)
        if n_checks and len(ks) > n_checks:
            idx = np.unique(np.linspace(0, len(ks) - 1, n_checks).round().astype(int))
            ks = [ks[j] for j in idx]
        out[team] = {k: by_k[k] for k in ks}
    return out


def frame_ticks(arr: RunArrays, n_frames: int) -> set[int]:
    """Tick indices of ``n_frames`` frames evenly spaced in time, the last at the final tick."""
    K = len(arr.t)
    if K == 0 or n_frames <= 0:
        return set()
    targets = np.linspace(arr.t[0], arr.t[-1], n_frames)
    return set(np.unique(np.minimum(np.searchsorted(arr.t, targets), K - 1)).tolist())


@dataclass
class ReportResult:
    recording: Recording
    arrays: RunArrays
    rebuild: Rebuild
    consistency: Consistency
    frames: list = field(default_factory=list)   # (t, A float32, p, ps, mode) for the animation
    final_team_a: dict[str, np.ndarray] = field(default_factory=dict)   # at each team's last status tick


def check(rec: Recording, *, n_frames: int = N_FRAMES, status_checks: int = STATUS_CHECKS,
          tolerance: float = TOLERANCE) -> ReportResult:
    """Rebuild coverage from ``rec``'s poses and compare it with its patches and statuses (one forward pass)."""
    sc, arr = rec.scenario, rec.log.arrays()
    lost = lost_array(rec, arr)
    rb = Rebuild(sc, arr, lost)
    grid, phi = rb.grid, make_importance(sc, rb.grid)
    ex = IndependentRebuild(grid.xc, grid.yc, sc.sensor.M, sc.sensor.R, arr.t, arr.p, arr.sense, arr.team_of,
                            lost, len(sc.teams))
    teams = {name: ti for ti, name in enumerate(rb.teams)}
    # Only a recording in several segments may lack ticks for a reason other than a fault: the recorder was
    # down between them (a realtime run can skip ticks too, and must still be judged).
    cons = Consistency(mode=rec.mode, tolerance=tolerance, ticks=len(arr.k), missing_ticks=missing_ticks(rec, arr),
                       teams=[TeamConsistency(name) for name in rb.teams])
    statuses = _status_ticks(rec, status_checks)
    for name, tc in zip(rb.teams, cons.teams, strict=True):
        tc.statuses = sum(1 for s in rec.log.statuses.get(name, []) if s.k >= 0)
    last_status_k = {name: max(sts) for name, sts in statuses.items() if sts}
    want_frames = frame_ticks(arr, n_frames)
    tick_of = {int(k): i for i, k in enumerate(arr.k)}
    res = ReportResult(rec, arr, rb, cons)

    def advance_to(index: int) -> None:
        while rb.i < index:
            rb.step()
            ex.step()
            k = rb.k
            for name, ti in teams.items():
                st = statuses.get(name, {}).get(k)
                if st is not None:
                    _check_status(cons.teams[ti], st, sc, rb.team_a[ti], phi, grid.cell_area)
                    _check_status_exact(cons.teams[ti], st, sc, ex, ti, phi, grid.cell_area)
                if last_status_k.get(name) == k:
                    res.final_team_a[name] = rb.team_a[ti].copy()
            if rb.i in want_frames:
                res.frames.append((float(arr.t[rb.i]), rb.total.astype(np.float32), arr.p[rb.i].copy(),
                                   arr.ps[rb.i].copy(), arr.mode[rb.i].copy()))

    def compare(p: Patch) -> None:
        tc = cons.teams[teams[p.team]]
        index = tick_of.get(p.k)
        if index is None or index < rb.i:
            tc.patches_not_compared += 1   # no poses at that tick, or arrived too late to be reordered
            return
        advance_to(index)
        _check_patch(tc, p, rb.team_a[teams[p.team]])
        _check_patch_exact(tc, p, ex, teams[p.team])

    heap: list[tuple[int, int, Patch]] = []   # (tick, arrival, patch): reordered within PATCH_LAG ticks
    newest = -1
    for n, p in enumerate(_patch_stream(rec, cons)):
        heapq.heappush(heap, (p.k, n, p))
        newest = max(newest, p.k)
        while heap and heap[0][0] <= newest - PATCH_LAG:
            compare(heapq.heappop(heap)[2])
    while heap:
        compare(heapq.heappop(heap)[2])
    advance_to(len(arr.k) - 1)
    return res


def _check_patch(tc: TeamConsistency, p: Patch, a: np.ndarray) -> None:
    rows, cols = p.a.shape
    mine = a[p.i0:p.i0 + rows, p.j0:p.j0 + cols]
    if mine.shape != p.a.shape:   # the codec keeps blocks inside the grid; never crash on it anyway
        tc.patches_not_compared += 1
        return
    tc.patches += 1
    if not p.a.size:
        return
    d = np.abs(mine - p.a)
    worst = float(d.max())
    tc.patch_cells += d.size
    if tc.patch_worst is None or worst > tc.patch_max_abs:
        tc.patch_max_abs = worst
        tc.patch_worst = {"k": p.k, "t": p.t, "agent": p.agent}
    tc.patch_max_rel = max(tc.patch_max_rel, float((d / np.maximum(1.0, np.abs(p.a))).max()))


def lost_array(rec: Recording, arr: RunArrays) -> np.ndarray:
    """(K, N) bool: agent n is listed lost in its team's status of tick arr.k[i]."""
    sc = rec.scenario
    lost = np.zeros(arr.sense.shape, dtype=bool)
    index = {aid: n for n, aid in enumerate(sc.agent_ids())}
    row = {int(k): i for i, k in enumerate(arr.k)}
    for team, sts in rec.log.statuses.items():
        for st in sts:
            i = row.get(st.k)
            if i is None:
                continue
            for agent in st.lost:
                n = index.get((team, int(agent)))
                if n is not None:
                    lost[i, n] = True
    return lost


def _worse(tc: TeamConsistency, ratio: float, worst: dict) -> None:
    if ratio > tc.exact_ratio or tc.exact_worst is None:
        tc.exact_ratio, tc.exact_worst = max(tc.exact_ratio, ratio), worst


def _check_patch_exact(tc: TeamConsistency, p: Patch, ex: IndependentRebuild, ti: int) -> None:
    rows, cols = p.a.shape
    win = (slice(p.i0, p.i0 + rows), slice(p.j0, p.j0 + cols))
    exact = ex.view(ti, win)
    if exact.shape != p.a.shape or not p.a.size:
        return
    d = np.abs(exact - p.a)
    ratio = d / ex.tolerance(exact, win)
    tc.exact_patch_max_abs = max(tc.exact_patch_max_abs, float(d.max()))
    r = float(ratio.max())
    tc.exact_patch_ratio = max(tc.exact_patch_ratio, r)
    _worse(tc, r, {"what": "patch", "k": p.k, "agent": p.agent, "abs": float(d.flat[int(ratio.argmax())])})


def _check_status_exact(tc: TeamConsistency, st, sc: Scenario, ex: IndependentRebuild, ti: int, phi: np.ndarray,
                        cell_area: float) -> None:
    """Covered fraction and e against the quadrature's, each within what the per-cell bound allows."""
    cp = sc.coverage
    a = ex.view(ti)
    tol = ex.tolerance(a)
    frac, e = coverage_numbers(a, phi, cell_area, cp.c_star, cp.c_max, cp.k_star)
    # A cell may be counted covered on one side only if its A is within the bound of A*.
    total = float(phi.sum())
    frac_tol = (float(phi[np.abs(a - cp.a_star) <= tol].sum()) / total if total > 0 else 0.0) + 1e-12
    # |d h(C* − Q(A)) / dA| ≤ 3 C*² k* C**, so e may differ by that times the bound, summed (plus rounding of e0).
    e0 = cp.c_star ** 3 * total * cell_area
    e_tol = 3.0 * cp.c_star ** 2 * cp.k_star * cp.c_max * float((tol * phi).sum()) * cell_area + 1e-12 * e0
    df, de = abs(frac - st.covered_fraction), abs(e - st.e)
    tc.exact_frac_max_abs = max(tc.exact_frac_max_abs, df)
    tc.exact_e_max_abs = max(tc.exact_e_max_abs, de)
    _worse(tc, df / frac_tol, {"what": "covered fraction", "k": st.k, "abs": df})
    _worse(tc, de / e_tol, {"what": "e", "k": st.k, "abs": de})


def _check_status(tc: TeamConsistency, st, sc: Scenario, a: np.ndarray, phi: np.ndarray, cell_area: float) -> None:
    frac, e = coverage_stats(sc, a, phi, cell_area)
    tc.statuses_checked += 1
    tc.frac_max_abs = max(tc.frac_max_abs, abs(frac - st.covered_fraction))
    tc.frac_excess = max(tc.frac_excess, st.covered_fraction - frac)
    de = abs(e - st.e)
    tc.e_max_abs = max(tc.e_max_abs, de)
    e0 = sc.coverage.c_star ** 3 * float(phi.sum()) * cell_area
    tc.e_max_rel = max(tc.e_max_rel, de / e0 if e0 > 0 else de)
    tc.final = {"k": st.k, "t": st.t, "frac_status": st.covered_fraction, "frac_rebuilt": frac,
                "e_status": st.e, "e_rebuilt": e}


# --------------------------------------------------------------------------- outputs


def missing_ticks(rec: Recording, arr: RunArrays) -> int:
    """Ticks a recording of several segments has no pose of (the recorder was down between them); 0 otherwise.

    Only such a recording may lack ticks for a reason other than a fault (a realtime run can skip ticks too,
    and must still be judged).
    """
    span = int(arr.k[-1] - arr.k[0] + 1) if len(arr.k) and "segments" in rec.meta else len(arr.k)
    return span - len(arr.k)


def run_summary(rec: Recording, arr: RunArrays, *, wall_time: float | None = None, extra: dict | None = None) -> dict:
    """The summary of a recorded run, every team's ``done`` checked against the coverage its poses explain.

    What ``supcov run`` (launch.write_run_outputs) and ``supcov report`` both write; ``extra`` adds fields.
    """
    lost = rec.lost_agents()
    fields = {"lost_agents": lost, "lost_at_end": sum(1 for e in lost if e["at_end"]), **rec.health(), **(extra or {})}
    summary = summarise(rec.scenario, arr, strategy=rec.strategy, seed=rec.seed,
                        wall_time=rec.wall_time if wall_time is None else wall_time, mode=rec.mode, extra=fields)
    checks = check_done(rec.scenario, arr, lost_array(rec, arr), mode=rec.mode, missing_ticks=missing_ticks(rec, arr))
    return apply_done_check(summary, checks)


def write_summary_json(rec: Recording, arr: RunArrays, out: Path) -> dict:
    """summary.json with the same fields ``supcov run`` writes from a recording (launch.write_run_outputs)."""
    summary = run_summary(rec, arr)
    write_summary(out, summary)
    return summary


def write_animation_file(res: ReportResult, out: Path, fmt: str, fps: float = 12.0) -> Path | None:
    """coverage.gif (or .mp4 with ffmpeg) of the agents over the rebuilt map; None if no frames."""
    from supcov.analysis.figures import write_animation

    if not res.frames:
        return None
    path = out / f"coverage.{fmt}"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        written = write_animation(res.recording.scenario, res.frames, path, fps=fps, field="A")
    for w in caught:
        print(f"supcov report: {w.message}", file=sys.stderr)
    return written


def format_consistency(c: Consistency) -> str:
    """A readable block of the consistency numbers."""
    def g(x: float) -> str:
        return f"{x:.3g}"

    head = f"  consistency: coverage rebuilt from the poses vs what the supervisors published ({c.mode} " \
           f"recording, {c.ticks} ticks)"
    lines = [head]
    for t in c.teams:
        worst = (f" (worst at k={t.patch_worst['k']}, agent {t.patch_worst['agent']})"
                 if t.patch_worst and t.patch_max_abs > 0 else "")
        skipped = f", {t.patches_not_compared} not comparable" if t.patches_not_compared else ""
        lines.append(f"  team {t.team}: {t.patches} patches{skipped}: max |ΔA| {g(t.patch_max_abs)} s{worst}")
        lines.append(f"  team {t.team}: {t.statuses_checked} of {t.statuses} statuses recomputed: max |Δfrac| "
                     f"{g(t.frac_max_abs)}, max |Δe| {g(t.e_max_abs)} m² ({g(t.e_max_rel)} of e0)")
        if t.final:
            f = t.final
            lines.append(f"  team {t.team}: final status (k={f['k']}, t={f['t']:.2f} s): frac {f['frac_status']:.6f} "
                         f"published vs {f['frac_rebuilt']:.6f} rebuilt, e {f['e_status']:.6g} vs "
                         f"{f['e_rebuilt']:.6g} m²")
        lines.append(f"  team {t.team}: independent quadrature: max |ΔA| {g(t.exact_patch_max_abs)} s, |Δfrac| "
                     f"{g(t.exact_frac_max_abs)}, |Δe| {g(t.exact_e_max_abs)} m²: patches at {g(t.exact_patch_ratio)} "
                     f"of the integration rule's bound, all at {t.exact_ratio:.4f}")
    if c.undecodable_patches:
        lines.append(f"  {c.undecodable_patches} patches could not be decoded (not compared)")
    verdict = "within" if c.ok else "EXCEEDS"
    note = "" if c.mode == "lockstep" else (
        f" (not lockstep: a lag behind the poses is expected; published coverage may exceed the rebuilt one "
        f"by at most {COVERAGE_SLACK:g}, here {g(c.frac_excess)})")
    lines.append(f"  largest difference {g(c.max_difference)}: {verdict} tolerance {c.tolerance:g}{note}")
    return "\n".join(lines)


def default_out(path: Path) -> Path:
    """``runs/x/run.mcap`` (or the run folder ``runs/x``) → ``runs/x/run-report`` (never the run folder itself:
    its summary.json is the launcher's)."""
    from supcov.mcap_io.segments import first_segment

    path = first_segment(path)
    return path.with_name(path.stem + "-report")


SUMMARY_BY = "supcov report"   # summary.json's `summary_by` when report wrote a run folder's summary


def write_missing_run_summary(path: Path, *, figures: bool = True) -> Path | None:
    """A run folder whose launcher died before writing ``summary.json``: write it (and the figures) there, as
    the launcher would have, from the recording.  Returns the file written, or None (not a run folder, or it
    already has a summary: the launcher's is never replaced).

    The launcher's own function does it (``launch.write_run_outputs``), so the fields are the launcher's, but
    for what only the launcher knew: ``wall_time`` is the recording's span, and ``launcher_lost``, ``failed``
    and ``interrupted`` are absent; ``summary_by`` says who wrote it.
    """
    if not path.is_dir() or (path / "summary.json").exists():
        return None
    from supcov.app.launch import write_run_outputs
    from supcov.mcap_io.segments import first_segment

    write_run_outputs(first_segment(path), path, figures=figures, extra={"summary_by": SUMMARY_BY})
    return path / "summary.json"


def report(path: str | Path, out: str | Path | None = None, *, figures: bool = True, animation: bool = True,
           animation_format: str = "gif", n_frames: int = N_FRAMES, status_checks: int = STATUS_CHECKS,
           tolerance: float = TOLERANCE, dpi: int | None = None,
           quiet: bool = False) -> tuple[dict, ReportResult, list[Path]]:
    """Check and draw one recording; returns (summary, result, files written)."""
    path = Path(path)
    out = Path(out) if out is not None else default_out(path)
    say = (lambda s: None) if quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    t0 = time.monotonic()
    say(f"supcov report: reading {path}")
    rec = load_recording(path)
    say(f"supcov report: {rec.messages} messages read in {time.monotonic() - t0:.1f} s")
    launcher_summary = write_missing_run_summary(path, figures=figures)
    if launcher_summary is not None:
        say(f"supcov report: {path} had no summary.json (no launcher wrote one: killed?): wrote {launcher_summary} "
            "and the run's figures there, as the launcher would have")
    say("supcov report: rebuilding coverage")
    res = check(rec, n_frames=n_frames if animation else 0, status_checks=status_checks, tolerance=tolerance)
    out.mkdir(parents=True, exist_ok=True)
    summary = write_summary_json(rec, res.arrays, out)
    files = [out / "summary.json", out / "consistency.json"]
    if launcher_summary is not None:
        files.append(launcher_summary)
    (out / "consistency.json").write_text(json.dumps(res.consistency.as_dict(), indent=2) + "\n", encoding="utf-8")
    if figures and len(res.arrays.t):
        from supcov.analysis.figures import write_figures

        say("supcov report: drawing figures")
        files += write_figures(rec.scenario, res.arrays, res.rebuild.total, out, **({"dpi": dpi} if dpi else {}))
    if animation:
        say(f"supcov report: writing the animation ({len(res.frames)} frames)")
        written = write_animation_file(res, out, animation_format)
        if written is not None:
            files.append(written)
    return summary, res, files


# --------------------------------------------------------------------------- command line


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="MCAP recording of a run (e.g. runs/<...>/run.mcap: its later "
                   "segments run.seg1.mcap, ... are read with it) or a run folder (its run.mcap; if the folder has "
                   "no summary.json, because its launcher died, that and the run's figures are written there as "
                   "the launcher would have)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="folder for summary.json, consistency.json, figures and animation "
                   "(default: next to FILE, <FILE stem>-report/; for a run folder, run-report/ in it)")
    # -o names an output file in every other command; here it was the folder.
    p.add_argument("-o", dest="out", action=DeprecatedAlias, new="--out", help=argparse.SUPPRESS)
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--dpi", type=int, default=None, help="resolution of the PNG figures (default: as `supcov run`)")
    p.add_argument("--no-animation", action="store_true", help="skip the animation")
    p.add_argument("--animation-format", choices=["gif", "mp4"], default="gif",
                   help="gif (Pillow, always available) or mp4 (needs ffmpeg on PATH; else a GIF is written)")
    p.add_argument("--frames", type=int, default=N_FRAMES, help=f"animation frames (default {N_FRAMES})")
    p.add_argument("--status-checks", type=int, default=STATUS_CHECKS, metavar="N",
                   help=f"statuses recomputed on the whole grid, evenly spaced, the last always (0 = all; "
                   f"default {STATUS_CHECKS})")
    p.add_argument("--tolerance", type=float, default=TOLERANCE,
                   help=f"largest difference accepted in a lockstep recording (default {TOLERANCE:g})")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--ca", metavar="FILE", default=None,
                   help="CA certificate to check a --secure run's recording signature against (default: certs/ca.pem "
                   "in the recording's folder); a tampered, untrusted or malformed signature exits 1")


def run_from_args(ns: argparse.Namespace) -> int:
    """Exit status: 0 done, 1 an impossible result (any mode; one line each on stderr), 2 bad input."""
    if ns.frames < 1 or ns.status_checks < 0 or not (ns.tolerance >= 0) or (ns.dpi is not None and ns.dpi < 10):
        print("supcov report: --frames must be ≥ 1, --status-checks ≥ 0, --tolerance ≥ 0, --dpi ≥ 10",
              file=sys.stderr)
        return 2
    from supcov.mcap_io.segments import input_problem

    problem = input_problem(ns.file)
    if problem:
        print(f"supcov report: {problem}", file=sys.stderr)
        return 2
    if ns.animation_format == "mp4" and not ns.no_animation and shutil.which("ffmpeg") is None:
        print("supcov report: ffmpeg is not on PATH: writing a GIF instead of an MP4", file=sys.stderr)
    try:
        summary, res, files = report(ns.file, ns.out, figures=not ns.no_figures, animation=not ns.no_animation,
                                     animation_format=ns.animation_format, n_frames=ns.frames,
                                     status_checks=ns.status_checks, tolerance=ns.tolerance, dpi=ns.dpi,
                                     quiet=ns.quiet)
    except (McapError, ValueError, OSError) as e:
        print(f"supcov report: {e}", file=sys.stderr)
        return 2
    print(summary_table(summary))
    print(format_consistency(res.consistency))
    print(f"  report folder                  {files[0].parent}")
    problems = summary["impossible"] + res.consistency.problems()
    if res.consistency.missing_ticks:
        print(f"supcov report: {res.consistency.missing_ticks} ticks have no recorded pose (the recorder was down "
              "between segments: `supcov info` lists the gaps); the consistency check is not judged",
              file=sys.stderr)
    for line in res.consistency.unjudged():
        print(f"supcov report: not judged: {line}", file=sys.stderr)
    for line in problems:
        print(f"supcov report: IMPOSSIBLE: {line}", file=sys.stderr)
    from supcov.security.signing import verify_segments, worst

    try:
        status, message = worst(verify_segments(ns.file, ns.ca))
    except ValueError as e:   # an unreadable --ca
        print(f"supcov report: {e}", file=sys.stderr)
        return 2
    print(f"  signature                      {status}: {message}")
    if status in ("tampered", "untrusted", "malformed"):
        print(f"supcov report: NOT AUTHENTIC: {message}", file=sys.stderr)
        return 1
    return 1 if problems else 0


def register(sub) -> argparse.ArgumentParser:
    """Add ``report`` to an argparse sub-parsers object; returns its parser."""
    p = sub.add_parser(
        "report", help="rebuild coverage from a recording's poses, check it against the supervisors, draw it",
        description="Rebuild every team's coverage field A from the recorded agent poses (independently of the "
        "supervisors), compare it with every recorded patch and status, and write summary.json (as `supcov run` "
        "does), consistency.json, the figures and an animation. Two rebuilds: one integrating as the supervisors "
        "do (a lockstep recording must match it within --tolerance), and an independent closed-form quadrature "
        "per cell (a lockstep recording must match it within the error bound of the supervisors' sub-stepped "
        "midpoint rule, docs/method.md §13). Exit status 1, with one line each, for an "
        "impossible result in any mode: T_cov below T_LB, a robot faster than v_max in the world's states, "
        "poses that are not where the world's states put the robot, a team's done its agents' recorded poses "
        "do not explain (summary.json's done_check), or published coverage the poses do not "
        "explain (lockstep: beyond --tolerance or the quadrature's bound; otherwise more than " f"{COVERAGE_SLACK:g}" " above the rebuilt "
        "covered fraction, since a realtime supervisor integrates only the poses that had arrived and may lag "
        "but not lead). Exit status 2 on bad input.")
    add_arguments(p)
    p.set_defaults(func=run_from_args)
    return p
