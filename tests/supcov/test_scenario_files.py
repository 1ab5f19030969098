"""Where scenario names are found (package data, $SUPCOV_SCENARIOS), `supcov scenarios`, and resolve_run:
the one place where a run's scenario, overrides and seed are decided."""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

import pytest

from supcov.app.cli import main as cli_main
from supcov.scenario import (ScenarioError, find_scenario, initial_poses, load_scenario, parse_scenario,
                             resolve_run, scenario_files, scenario_names)

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ["default", "irregular", "moving-supervisor", "two-teams"]


def package_scenarios() -> Path:
    return Path(str(files("supcov") / "scenarios"))


def test_the_shipped_scenarios_are_package_data_and_deploy_links_to_them(monkeypatch):
    monkeypatch.delenv("SUPCOV_SCENARIOS", raising=False)
    assert scenario_names() == SHIPPED
    for f in scenario_files():
        assert f.origin == "shipped" and Path(f.location).parent == package_scenarios()
    # One source of truth: the checkout's deploy/scenarios is that very folder, not a copy.
    assert (ROOT / "deploy" / "scenarios").resolve() == package_scenarios().resolve()
    assert load_scenario(str(ROOT / "deploy" / "scenarios" / "default.toml")) == load_scenario("default")


def test_names_are_found_whatever_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("SUPCOV_SCENARIOS", raising=False)
    monkeypatch.chdir(tmp_path)
    assert load_scenario("two-teams").name == "two-teams"


def test_scenarios_in_the_environment_come_first_and_hide_a_shipped_one(tmp_path, monkeypatch):
    mine, more = tmp_path / "mine", tmp_path / "more"
    mine.mkdir(), more.mkdir()
    text = find_scenario("default").read_text().replace('description = "', 'description = "MINE ', 1)
    (mine / "default.toml").write_text(text)
    (more / "extra.toml").write_text(text.replace('name = "default"', 'name = "extra"', 1))
    monkeypatch.setenv("SUPCOV_SCENARIOS", os.pathsep.join([str(mine), str(more)]))
    assert load_scenario("default").description.startswith("MINE ")
    assert load_scenario("extra").name == "extra"
    assert scenario_names() == ["default", "extra", "irregular", "moving-supervisor", "two-teams"]
    hidden = [f for f in scenario_files() if f.shadowed]
    assert [(f.name, f.origin) for f in hidden] == [("default", "shipped")]


def test_supcov_scenarios_lists_every_file_with_where_it_is(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SUPCOV_SCENARIOS", str(tmp_path))
    (tmp_path / "default.toml").write_text(find_scenario("default").read_text())
    (tmp_path / "broken.toml").write_text("[run]\ndt = -1\n")
    assert cli_main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in SHIPPED:
        assert f"{package_scenarios() / name}.toml" in out
    lines = out.splitlines()
    shipped_default = next(i for i, line in enumerate(lines) if line.strip().startswith(str(package_scenarios())))
    assert "not used: an earlier file has this name" in lines[shipped_default]
    assert "4 agents, 1 team: " in out and "8 agents, 2 teams: " in out   # words, not "team(s)"
    assert any(line.startswith("broken") and "INVALID" in line for line in lines)
    assert "supcov scenarios show default > mine.toml" in out


def test_scenarios_show_prints_a_file_that_loads_as_the_same_scenario(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("SUPCOV_SCENARIOS", raising=False)
    for name in SHIPPED:
        assert cli_main(["scenarios", "show", name]) == 0
        text = capsys.readouterr().out
        copy = tmp_path / f"copy-{name}.toml"
        copy.write_text(text)
        assert load_scenario(str(copy)) == load_scenario(name)
        assert cli_main(["scenarios", "show", name, "--path"]) == 0
        assert capsys.readouterr().out.strip() == str(package_scenarios() / f"{name}.toml")
    assert cli_main(["scenarios", "show", "nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("supcov: bad scenario: no scenario named 'nope'; known: default, irregular")
    assert len(err.splitlines()) == 1


def test_scenarios_help_describes_the_command(capsys):
    with pytest.raises(SystemExit):
        cli_main(["scenarios", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "List every scenario a name can stand for" in out and "the file it is read from" in out
    assert "show" in out and "list" in out


# --------------------------------------------------------------------------- resolve_run

def test_resolve_run_takes_the_scenario_seed_unless_one_is_given():
    sc = load_scenario("default")
    assert resolve_run("default").seed == sc.run.seed
    assert resolve_run(sc, seed=5).seed == 5
    bumped = parse_scenario(sc.source.replace("seed = 0 ", "seed = 9 ", 1))
    assert bumped.run.seed == 9 and resolve_run(bumped).seed == 9
    assert (initial_poses(bumped) == initial_poses(sc, 9)).all()


def test_resolve_run_applies_the_planner_override_and_nothing_else():
    sc = load_scenario("default")
    spec = resolve_run("default", planner="dwell", strategy="switching")
    assert spec.planner == spec.scenario.policy.planner == "dwell" and spec.strategy == "switching"
    assert spec.scenario == sc.with_policy(planner="dwell")
    assert resolve_run(sc).scenario is sc and resolve_run(sc, planner=sc.policy.planner).scenario is sc


@pytest.mark.parametrize("kw,words", [({"planner": "fastest"}, "planner must be one of"),
                                      ({"strategy": "random"}, "strategy must be one of"),
                                      ({"seed": -1}, "seed must be an integer ≥ 0"),
                                      ({"seed": 1.5}, "seed must be an integer ≥ 0"),
                                      ({"seed": True}, "seed must be an integer ≥ 0")])
def test_resolve_run_refuses_a_bad_override_naming_it(kw, words):
    with pytest.raises(ScenarioError, match=words):
        resolve_run("default", **kw)


def test_a_negative_seed_in_the_file_is_one_error_naming_the_key():
    text = find_scenario("default").read_text().replace("seed = 0 ", "seed = -1 ", 1)
    with pytest.raises(ScenarioError, match=r"^f\.toml: \[run\]: seed must be an integer ≥ 0, got -1$"):
        parse_scenario(text, origin="f.toml")


def test_sim_the_launcher_the_roles_and_a_recording_resolve_the_same_run(tmp_path):
    """The same arguments give the same scenario and seed in every place that starts or reads a run."""
    from supcov.analysis.recording import scenario_from_metadata
    from supcov.app.cli import build_parser
    from supcov.app.launch import build_children
    from supcov.node import node_config_from_namespace, resolve_node_run

    want = resolve_run("two-teams", planner="dwell")
    ns = build_parser().parse_args(["agent", "two-teams", "--team", "a", "--agent", "0", "--planner", "dwell"])
    assert resolve_node_run(node_config_from_namespace(ns)) == want
    # The launcher hands every child the resolved seed, so no child falls back on a default of its own.
    children = build_children(Path("s.toml"), tmp_path, run_id="r", endpoint="tcp/127.0.0.1:7447", mode="lockstep",
                              speed=1.0, seed=want.seed, strategy=want.strategy, planner="dwell", sc=want.scenario)
    for child in children:
        argv = child.argv
        assert argv[argv.index("--seed") + 1] == str(want.seed) and argv[argv.index("--planner") + 1] == "dwell"
    from supcov.wire import SCHEMA_VERSION

    sc, _ = scenario_from_metadata(tmp_path / "x.mcap", {"scenario": {"toml": want.scenario.source},
                                                           "supcov": {"planner": "dwell", "seed": "0",
                                                                      "wire_schema": str(SCHEMA_VERSION)}})
    assert sc == want.scenario
