"""`lost_agents` tells an agent that came back from one that never did (summary.json, the table, bench).

Statuses are fed to an in-memory recording as the recorder's file would give them: per team, in file
order, with the repeats a stalled supervisor puts again.
"""

from __future__ import annotations

from pathlib import Path

from supcov.analysis.log import RunLog
from supcov.analysis.recording import Recording
from supcov.analysis.summary import lost_in_words, summary_table
from supcov.app.bench_distributed import losses_of
from supcov.keys import Keys
from supcov.messages import Status
from supcov.scenario import load_scenario

TWO = Path(__file__).resolve().parents[2] / "data" / "tiny-two-teams.toml"
DT = 0.05


def status(team: str, k: int, lost: list[int]) -> Status:
    return Status(t=k * DT, k=k, team=team, covered_fraction=0.1, e=1.0, modes={1: 3}, done=False, lost=lost)


def recording(statuses: list[Status]) -> Recording:
    sc = load_scenario(str(TWO))
    rec = Recording(path=Path("x.mcap"), scenario=sc, keys=Keys(run="r"), meta={}, log=RunLog(sc))
    for s in statuses:
        rec.log.add("status", s)
    return rec


def team_names() -> list[str]:
    return [t.name for t in load_scenario(str(TWO)).teams]


def test_an_agent_that_came_back_is_told_apart_from_one_lost_at_the_end():
    a, b = team_names()[:2]
    sts = []
    for k in range(0, 200):
        lost = []
        if 20 <= k < 60 or 120 <= k < 150:
            lost.append(1)           # lost twice, back twice
        if k >= 90:
            lost.append(0)           # lost at t = 4.5 s, never back
        sts.append(status(a, k, lost))
        if k == 100:
            sts.append(status(a, k, lost))   # a stalled supervisor puts its status again
        sts.append(status(b, k, [2] if k >= 199 else []))
    rec = recording(sts)
    got = {e["agent"]: e for e in rec.lost_agents()}
    assert got[f"{a}/1"] == {"agent": f"{a}/1", "t": 1.0, "at_end": False,
                             "spells": [{"lost": 1.0, "back": 3.0}, {"lost": 6.0, "back": 7.5}]}
    assert got[f"{a}/0"] == {"agent": f"{a}/0", "t": 4.5, "at_end": True, "spells": [{"lost": 4.5, "back": None}]}
    assert got[f"{b}/2"]["at_end"] and got[f"{b}/2"]["spells"] == [{"lost": 199 * DT, "back": None}]
    assert [e["agent"] for e in rec.lost_agents()] == [f"{a}/1", f"{a}/0", f"{b}/2"]   # by first loss
    # The bench: a/0 is lost for good, a/1 came back, b/2 is listed only from the final time on (shutdown).
    assert losses_of(rec.lost_agents(), t_end=199 * DT - DT / 2) == ([f"{a}/0"], 1, 1)


def test_a_clean_run_lists_nothing():
    a = team_names()[0]
    rec = recording([status(a, k, []) for k in range(50)])
    assert rec.lost_agents() == []
    assert lost_in_words([]) == "none"


def test_a_tick_with_two_different_statuses_is_not_read_as_a_loss_or_a_return():
    """One of two different statuses of a tick is forged, and the file cannot say which: that tick says nothing."""
    a = team_names()[0]
    sts = [status(a, k, [1] if k >= 10 else []) for k in range(30)]
    sts.append(status(a, 20, []))            # a forged status of tick 20 without the loss
    sts.append(status(a, 5, [0]))            # and one of tick 5 with a loss that never happened
    got = recording(sts).lost_agents()
    assert got == [{"agent": f"{a}/1", "t": 0.5, "spells": [{"lost": 0.5, "back": None}], "at_end": True}]


def test_the_table_says_when_each_agent_was_lost_and_back_and_how_many_are_still_lost_at_the_end():
    entries = [{"agent": "t0/1", "t": 1.0, "spells": [{"lost": 1.0, "back": 3.0}, {"lost": 6.0, "back": None}],
                "at_end": True},
               {"agent": "t0/2", "t": 2.5, "spells": [{"lost": 2.5, "back": 4.25}], "at_end": False}]
    assert lost_in_words(entries) == "t0/1 (lost 1 s, back 3 s; lost 6 s), t0/2 (lost 2.5 s, back 4.25 s)"
    s = {"scenario": "x", "strategy": "supervised", "planner": "nearest", "seed": 0, "goal_reached": True,
         "covered_fraction": 1.0, "goal": 0.999, "t_cover": 10.0, "t_lb": 5.0, "ratio": 2.0, "e0": 1.0,
         "e_final": 0.0, "min_pair_distance": 2.0, "r_a": 0.9, "collision_free": True,
         "max_supervisor_distance": 3.0, "R_p": 30.0, "proximity_kept": True, "max_du_dt": 1.0,
         "p99_du_dt": 0.5, "sim_time": 10.0, "wall_time": 1.0, "realtime_factor": 10.0,
         "lost_agents": entries, "lost_at_end": 1}
    rows = dict(ln.strip().split("  ", 1) for ln in summary_table(s).splitlines())
    assert rows["lost agents"].strip() == lost_in_words(entries) + "; still lost at the end: 1"
    assert dict(ln.strip().split("  ", 1) for ln in summary_table({**s, "lost_agents": []}).splitlines()
                )["lost agents"].strip() == "none"


def test_older_summaries_still_read():
    """summary.json files of earlier versions: bare names, or {"agent", "t"} without spells (never back)."""
    assert lost_in_words(["t0/1", "t1/0"]) == "t0/1, t1/0"
    assert lost_in_words([{"agent": "t0/1", "t": 3.5}]) == "t0/1 (lost 3.5 s)"
    assert losses_of([{"agent": "t0/1", "t": 3.5}, {"agent": "t0/2", "t": 9.0}], t_end=8.0) == (["t0/1"], 0, 1)
