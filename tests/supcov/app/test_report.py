"""``supcov report`` (architecture §6): coverage rebuilt from the recorded poses alone, checked, drawn.

Recordings come from the in-process engine (lockstep, the oracle of the distributed run),
its bus tapped and every message encoded as on the wire, so the supervisors' true fields
are at hand to compare the rebuilt ones with.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from supcov import wire
from supcov.analysis.figures import accumulate
from supcov.analysis.recording import load_recording
from supcov.app import report as rpt
from supcov.app.engine import Engine
from supcov.app.launch import write_run_outputs
from supcov.mcap_io import McapRecorder, read_metadata, read_records, run_metadata
from supcov.messages import Patch
from supcov.scenario import load_scenario

pytestmark = pytest.mark.xdist_group("report")  # one worker: the recorded runs are made once (tests/conftest.py)

TICK_NS = 50_000_000   # log time per tick
MSG_NS = 100_000       # between the messages of a tick


def make_recording(path: Path, scenario: str, ticks: int, run_id: str = "rec", mode: str = "lockstep"):
    """An engine run written as the recorder would; returns the engine (its supervisors hold the truth)."""
    sc = load_scenario(scenario)
    eng = Engine(sc, run_id=run_id)
    msgs: list[tuple[str, bytes]] = []
    seq: Counter = Counter()

    on_wire = wire.OnTheWire(eng.keys)

    def tap(key: str, msg) -> None:
        for key, msg in on_wire(key, msg):
            msgs.append((key, wire.encode(msg, seq[key])))
            seq[key] += 1

    eng.bus.tap(tap)
    eng.run(max_ticks=ticks)
    meta = run_metadata(scenario_name=sc.name, run_id=run_id, mode=mode, seed=eng.seed, scenario_toml=sc.source,
                        extra={"strategy": "supervised", "planner": sc.policy.planner, "root": "supcov"})
    write_mcap(path, meta, msgs)
    return eng


def write_mcap(path: Path, meta: dict, msgs: list[tuple[str, bytes]]) -> None:
    with McapRecorder(path, meta, fsync=False, overwrite=True) as rec:
        for n, (key, payload) in enumerate(msgs):
            rec.write(key, payload, 1_700_000_000 * 10**9 + n * MSG_NS)


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    path = tmp_path_factory.mktemp("report") / "run.mcap"
    return path, make_recording(path, "default", 120)


@pytest.fixture(scope="module")
def teams(tmp_path_factory):
    path = tmp_path_factory.mktemp("report2") / "run.mcap"
    return path, make_recording(path, "two-teams", 60)


def test_lockstep_report_reproduces_the_supervisors_final_map(single, tmp_path):
    path, eng = single
    out = tmp_path / "out"
    summary, res, files = rpt.report(path, out, n_frames=6, dpi=50, quiet=True)
    truth = eng.supervisors[0].field.a
    assert truth.max() > 1.0                                           # something was covered
    assert np.abs(res.rebuild.team_a[0] - truth).max() <= 1e-9         # the requirement (measured: 0)
    assert np.abs(res.final_team_a["t0"] - truth).max() <= 1e-9        # at the last status tick
    c = res.consistency
    (t0,) = c.teams
    n_patches = sum(1 for r in read_records(path) if r.key.endswith("/patch"))
    assert t0.patches == n_patches > 0 and t0.patches_not_compared == 0
    assert t0.patch_max_abs <= 1e-9 and t0.frac_max_abs <= 1e-9 and t0.e_max_rel <= 1e-9
    assert t0.final["k"] == max(s.k for s in eng.log.statuses["t0"])
    assert t0.final["frac_rebuilt"] == pytest.approx(t0.final["frac_status"], abs=1e-12)
    assert c.ok and c.mode == "lockstep"
    # summary.json is exactly what `supcov run` writes from the same recording.
    written = json.loads((out / "summary.json").read_text())
    (tmp_path / "run").mkdir()
    assert written == summary == write_run_outputs(path, tmp_path / "run", figures=False)
    assert json.loads((out / "consistency.json").read_text())["within_tolerance"] is True
    names = {f.name for f in files}
    assert {"summary.json", "consistency.json", "trajectories.png", "error.png", "gamma.png", "distances.png",
            "coverage.gif"} <= names
    assert all((out / n).stat().st_size > 0 for n in names)
    from PIL import Image

    with Image.open(out / "coverage.gif") as gif:
        assert gif.n_frames == len(res.frames) == 6


def test_rebuild_is_the_figures_accumulation_for_one_team(single):
    """One team: the rebuilt field, the sum over teams and figures.accumulate agree to the bit."""
    path, _ = single
    rec = load_recording(path)
    res = rpt.check(rec, n_frames=0)
    (_, a_acc), = list(accumulate(rec.scenario, rec.log.arrays()))
    assert np.array_equal(res.rebuild.total, a_acc) and np.array_equal(res.rebuild.team_a[0], a_acc)


def test_multi_team_report_compares_each_team_with_its_own_view(teams, tmp_path):
    """Each team's rebuilt field (own sensing + the others' one tick late) is that team's field exactly;
    the union of all sensing is not any supervisor's field, by the other teams' current tick."""
    path, eng = teams
    summary, res, files = rpt.report(path, tmp_path / "out", figures=False, animation=False, quiet=True)
    assert [t.team for t in res.consistency.teams] == ["a", "b"]
    for ti, sup in enumerate(eng.supervisors):
        assert np.abs(res.rebuild.team_a[ti] - sup.field.a).max() <= 1e-9
        tc = res.consistency.teams[ti]
        assert tc.patches > 0 and tc.patch_max_abs <= 1e-9 and tc.e_max_rel <= 1e-9 and tc.frac_max_abs <= 1e-9
        lag = np.abs(res.rebuild.total - sup.field.a).max()
        others = eng.sc.n_agents - eng.sc.teams[ti].size
        assert 1e-6 < lag <= others * eng.sc.sensor.M * eng.sc.run.dt   # at most one tick of the others' sensing
    assert summary["n_teams"] == 2 and {f.name for f in files} == {"summary.json", "consistency.json"}


def _tamper(src: Path, dst: Path, *, mode: str | None = None, delta: float = 1e-6) -> None:
    """Copy a recording, adding ``delta`` to one cell of one patch in the middle (and maybe another mode)."""
    meta = read_metadata(src)
    meta.pop("recorder", None)
    if mode:
        meta["supcov"]["mode"] = mode
    rec = load_recording(src)
    ctx = wire.WireContext.from_scenario(rec.scenario)
    records = list(read_records(src))
    patches = [n for n, r in enumerate(records) if r.key.endswith("/patch")]
    target = patches[len(patches) // 2]
    msgs = []
    for n, r in enumerate(records):
        payload = r.payload
        if n == target:
            _, p, seq = wire.decode_sample(rec.keys, r.key, r.payload, ctx)
            a = p.a.copy()
            a.flat[a.size // 2] += delta
            payload = wire.encode(Patch(t=p.t, k=p.k, team=p.team, agent=p.agent, epoch=p.epoch, i0=p.i0, j0=p.j0,
                                        a=a), seq)
        msgs.append((r.key, payload))
    write_mcap(dst, meta, msgs)


def _run_cli(*argv: str) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="supcov")
    rpt.register(parser.add_subparsers(dest="command", required=True))
    ns = parser.parse_args(["report", *argv])
    return ns.func(ns)


def test_a_patch_that_does_not_follow_from_the_poses_is_found(single, tmp_path, capsys):
    path, _ = single
    bad = tmp_path / "bad.mcap"
    _tamper(path, bad)
    assert _run_cli(str(bad), "--no-figures", "--no-animation", "--quiet") == 1
    out = capsys.readouterr()
    assert "EXCEEDS tolerance" in out.out and "does not follow" in out.err
    c = json.loads((tmp_path / "bad-report" / "consistency.json").read_text())   # default folder: next to FILE
    assert c["teams"]["t0"]["patch_max_abs"] == pytest.approx(1e-6, rel=1e-6)
    # In a realtime recording differences are expected: reported, not an error.
    rt = tmp_path / "rt.mcap"
    _tamper(path, rt, mode="realtime")
    assert _run_cli(str(rt), "--no-figures", "--no-animation", "--quiet", "--out", str(tmp_path / "rt")) == 0
    assert "not lockstep" in capsys.readouterr().out


def test_cli_prints_the_table_and_the_consistency(single, tmp_path, capsys):
    path, _ = single
    assert _run_cli(str(path), "--out", str(tmp_path / "o"), "--no-figures", "--no-animation", "--quiet") == 0
    out = capsys.readouterr().out
    assert "coverage time T_cov" in out and "max |ΔA| 0 s" in out and "within tolerance" in out
    assert _run_cli(str(tmp_path / "missing.mcap")) == 2
    assert "no such file" in capsys.readouterr().err
    assert _run_cli(str(path), "--frames", "0") == 2


# --------------------------------------------------------------------------- impossible results


def _rewrite(src: Path, dst: Path, change, *, mode: str | None = None) -> int:
    """Copy a recording, passing each decoded message through ``change(key, msg)`` (None: unchanged)."""
    meta = read_metadata(src)
    meta.pop("recorder", None)
    if mode:
        meta["supcov"]["mode"] = mode
    rec = load_recording(src)
    ctx = wire.WireContext.from_scenario(rec.scenario)
    msgs, changed = [], 0
    for r in read_records(src):
        payload = r.payload
        _, obj, seq = wire.decode_sample(rec.keys, r.key, r.payload, ctx)
        new = change(r.key, obj)
        if new is not None:
            payload, changed = wire.encode(new, seq), changed + 1
        msgs.append((r.key, payload))
    write_mcap(dst, meta, msgs)
    return changed


def _report_err(path: Path, out: Path, capsys) -> tuple[int, str]:
    code = _run_cli(str(path), "--no-figures", "--no-animation", "--quiet", "--out", str(out))
    return code, capsys.readouterr().err


def test_the_untouched_recording_has_no_impossible_result(single, tmp_path, capsys):
    path, _ = single
    code, err = _report_err(path, tmp_path / "ok", capsys)
    assert code == 0 and "IMPOSSIBLE" not in err
    s = json.loads((tmp_path / "ok" / "summary.json").read_text())
    assert s["safety_from"] == "world" and 0.5 < s["max_speed"] <= s["v_max"] * (1 + 1e-9)   # rounding only


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_pose_the_world_did_not_produce_is_flagged_in_every_mode(single, tmp_path, capsys, mode):
    path, _ = single
    from supcov.messages import AgentPose

    def forge(key, m):
        if isinstance(m, AgentPose) and m.agent == 1 and m.k == 60:
            m.p = m.p + np.array([0.5, 0.0])
            return m
    bad = tmp_path / "pose.mcap"
    assert _rewrite(path, bad, forge, mode=mode) == 1
    code, err = _report_err(bad, tmp_path / "pose", capsys)
    assert code == 1
    assert "1 recorded poses are not where the world's states put the robot" in err


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_robot_faster_than_v_max_in_the_world_states_is_flagged(single, tmp_path, capsys, mode):
    path, _ = single
    from supcov.messages import AgentState

    def forge(key, m):
        if isinstance(m, AgentState) and m.agent == 0 and m.k >= 80:
            m.x += 2.0   # a jump of 2 m in one tick: 40 m/s
            return m
    bad = tmp_path / "fast.mcap"
    assert _rewrite(path, bad, forge, mode=mode) > 0
    code, err = _report_err(bad, tmp_path / "fast", capsys)
    assert code == 1
    assert "m/s in the world's states, above v_max = 1 m/s" in err
    s = json.loads((tmp_path / "fast" / "summary.json").read_text())
    assert s["max_speed"] == pytest.approx(2.0 / 0.05, rel=0.05)


def test_coverage_time_below_the_lower_bound_is_flagged(single, tmp_path, capsys):
    path, _ = single
    from supcov.messages import Status

    def forge(key, m):
        if isinstance(m, Status) and m.k >= 10:
            m.done = True
            return m
    bad = tmp_path / "fast-cover.mcap"
    _rewrite(path, bad, forge, mode="realtime")
    code, err = _report_err(bad, tmp_path / "tlb", capsys)
    assert code == 1 and "is below the lower bound T_LB" in err


@pytest.mark.parametrize("excess, flagged", [(0.05, True), (rpt.COVERAGE_SLACK / 2, False)])
def test_realtime_coverage_the_poses_do_not_explain_is_flagged(single, tmp_path, capsys, excess, flagged):
    path, _ = single
    from supcov.messages import Status

    last = max(s.k for s in load_recording(path).log.statuses["t0"])

    def forge(key, m):
        if isinstance(m, Status) and m.k == last:
            m.covered_fraction += excess
            return m
    bad = tmp_path / "cov.mcap"
    assert _rewrite(path, bad, forge, mode="realtime") == 1
    code, err = _report_err(bad, tmp_path / "cov", capsys)
    assert (code == 1) == flagged
    assert ("above what its recorded poses explain" in err) == flagged


@pytest.mark.parametrize("old_version", [1, 2])
def test_a_recording_of_an_older_wire_schema_is_refused_naming_its_version(single, tmp_path, capsys, old_version):
    """A recording of an older schema (1: no wire_schema in its metadata, payloads of v = 1; 2: the command on
    its own key, wire_schema 2) is one clear error for every reader, not a report of nothing but undecodable
    messages."""
    import msgpack

    from supcov.app.replay import Source

    path, _ = single
    meta = read_metadata(path)
    meta.pop("recorder", None)
    assert meta["supcov"].pop("wire_schema") == str(wire.SCHEMA_VERSION) == "3"
    if old_version > 1:
        meta["supcov"]["wire_schema"] = str(old_version)
    old = tmp_path / "old.mcap"
    write_mcap(old, meta, [(r.key, msgpack.packb({**msgpack.unpackb(r.payload), "v": old_version}))
                           for r in read_records(path)])
    code, err = _report_err(old, tmp_path / "o", capsys)
    what = f"wire schema version {old_version}"
    assert code == 2 and what in err and "reads version 3 only" in err, err
    assert len(err.strip().splitlines()) <= 2 and "Traceback" not in err   # "reading ...", then the error
    with pytest.raises(ValueError, match=what):
        load_recording(old)
    with pytest.raises(ValueError, match=what):
        Source.open(old)
    from supcov.analysis.foxglove import export_foxglove

    with pytest.raises(ValueError, match=what):
        export_foxglove(old, tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()
