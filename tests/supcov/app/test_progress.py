"""The progress line people watch: goal, wall time, an estimate of the end, modes in words."""

import io

import pytest

from supcov.analysis.summary import summary_table
from supcov.app import progress as progress_mod
from supcov.app.progress import LEGEND, EndEstimate, Progress, status_line
from supcov.messages import Status
from supcov.transition import Mode


def _status(team: str, covered: float, **modes: int) -> Status:
    return Status(t=1.0, k=20, team=team, covered_fraction=covered, e=1.0, done=False,
                  modes={int(Mode[m.upper()]): n for m, n in modes.items()})


def test_line_shows_goal_wall_time_and_modes_in_words():
    st = {"a": _status("a", 0.5, coverage=3, tracking=1), "b": _status("b", 0.25, to_coverage=2)}
    line = status_line(441.8, 0.999, st, wall=75.0, eta="end in ~30 s")
    assert "covered 0.2500 of 0.999" in line            # the slowest team counts
    assert "wall 1 min 15 s" in line and "end in ~30 s" in line
    assert "covering 3" in line and "tracking 1" in line and "to-covering 2" in line
    assert "→" not in line and "[" not in line and "3000" not in line  # no arrows, lists or t_max


def test_estimate_from_a_steady_coverage_rate():
    eta = EndEstimate(t_max=3000.0, goal=0.9)
    for wall in range(0, 11):                            # 0.05 of coverage per wall second, 10 s sim per s
        text = eta(float(wall), 10.0 * wall, 0.05 * wall)
    assert text == "end in ~8 s"                         # (0.9 − 0.5) / 0.05


def test_estimate_falls_back_to_t_max_when_coverage_stalls():
    eta = EndEstimate(t_max=1000.0, goal=0.999)
    for wall in range(0, 6):
        text = eta(float(wall), 100.0 * wall, 0.7)      # stuck at 0.7, 100 s sim per wall second
    assert text == "end in ≤ 5 s (t_max)"                # (1000 − 500) / 100


def test_pipe_output_has_the_legend_once_then_lines(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr("sys.stderr", err)
    clock = iter([0.0, 0.0, 20.0, 40.0])
    monkeypatch.setattr(progress_mod.time, "monotonic", lambda: next(clock))
    p = Progress(100.0, 0.99, every=10.0)
    st = {"a": _status("a", 0.5, coverage=4)}
    p(10.0, st)
    p(20.0, st)
    p(30.0, st)
    lines = err.getvalue().splitlines()
    assert lines[0] == LEGEND and lines.count(LEGEND) == 1
    assert len(lines) == 4 and all("covering 4" in ln for ln in lines[1:])


@pytest.mark.parametrize("lost, shown", [([], "none"), (["t0/1", "t1/0"], "t0/1, t1/0")])
def test_summary_prints_lists_in_words(lost, shown):
    s = {"scenario": "x", "strategy": "supervised", "planner": "nearest", "seed": 0, "goal_reached": True,
         "covered_fraction": 1.0, "goal": 0.999, "t_cover": 10.0, "t_lb": 5.0, "ratio": 2.0, "e0": 1.0,
         "e_final": 0.0, "min_pair_distance": 2.0, "r_a": 0.9, "collision_free": True,
         "max_supervisor_distance": 3.0, "R_p": 30.0, "proximity_kept": True, "max_du_dt": 1.0,
         "p99_du_dt": 0.5, "sim_time": 10.0, "wall_time": 1.0, "realtime_factor": 10.0, "lost_agents": lost}
    row = [ln for ln in summary_table(s).splitlines() if "lost agents" in ln][0]
    assert row.split("lost agents", 1)[1].strip() == shown
