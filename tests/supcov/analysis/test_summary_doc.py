"""docs/summary.md names exactly the fields the code writes into summary.json, in every kind of run."""

from __future__ import annotations

import re
from pathlib import Path

from supcov.analysis.summary import summarise
from supcov.app.engine import Engine
from supcov.scenario import load_scenario

DOC = Path(__file__).resolve().parents[3] / "docs" / "summary.md"
TINY = Path(__file__).resolve().parents[2] / "data" / "tiny.toml"
ROW = re.compile(r"^\| ((?:`[A-Za-z0-9_]+`(?:, )?)+) \|", re.M)


def documented() -> tuple[set[str], set[str]]:
    """(fields of the first table: every run; fields of the second: `supcov run` and `supcov report`)."""
    first, _, second = DOC.read_text().partition("`supcov run` and `supcov report` add")
    names = [{n for m in ROW.finditer(part) for n in re.findall(r"`([A-Za-z0-9_]+)`", m.group(1))}
             for part in (first, second)]
    return names[0], names[1]


def test_every_field_of_a_sim_run_is_documented_and_nothing_more():
    sc = load_scenario(str(TINY))
    eng = Engine(sc)
    res = eng.run(max_ticks=40)
    summary = summarise(sc, res.log.arrays(), strategy="supervised", seed=eng.seed, wall_time=res.wall_time)
    summary["timeouts"] = 0   # what supcov sim adds (supcov.app.sim.simulate)
    every_run, _ = documented()
    assert set(summary) == every_run


def test_the_fields_a_recording_adds_are_documented_and_nothing_more(tmp_path):
    """`supcov run` / `supcov report` add the recording's health (plus the launcher's own three)."""
    from supcov.analysis.recording import Recording
    from supcov.analysis.log import RunLog
    from supcov.keys import Keys

    sc = load_scenario(str(TINY))
    rec = Recording(path=tmp_path / "x.mcap", scenario=sc, keys=Keys(run="r"), meta={}, log=RunLog(sc))
    # supcov.app.launch's extras, and the mark of a summary `supcov report` wrote for a killed launcher
    # and every team's done checked against the recorded poses (supcov.app.report.run_summary)
    added = {"lost_agents", "lost_at_end", *rec.health(), "launcher_lost", "failed", "interrupted", "restarts", "summary_by",
             "done_check"}
    _, recording_adds = documented()
    assert added == recording_adds

