"""Strategies and planners each have one registry; every consumer takes its names from it.

The registries are ``supcov.strategy.REGISTRY`` and ``supcov.planners.REGISTRY``. Scenario
validation, every command's ``--strategy``/``--planner`` choices and help, the bench rows, the
supervisor's mode machines and the docs must agree with them: a name known in one place and not
in another is what these tests catch.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from supcov import planners, strategy
from supcov.app.bench import parse_row
from supcov.app.cli import build_parser
from supcov.scenario import ScenarioError, load_scenario, parse_scenario
from supcov.transition import Mode
from supervisor.modes import MACHINES

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_TOML = (ROOT / "deploy/scenarios/default.toml").read_text(encoding="utf-8")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise AssertionError("supcov has no sub-commands")


def _option(parser: argparse.ArgumentParser, flag: str) -> argparse.Action | None:
    return next((a for a in parser._actions if flag in a.option_strings), None)


def test_every_command_offers_exactly_the_registered_names_with_their_help():
    seen = {"--strategy": 0, "--planner": 0}
    for name, sub in _subparsers(build_parser()).items():
        for flag, registry in (("--strategy", strategy.REGISTRY), ("--planner", planners.REGISTRY)):
            action = _option(sub, flag)
            if action is None:
                continue
            seen[flag] += 1
            assert tuple(action.choices) == tuple(registry), (name, flag)
            for entry in registry:
                assert entry in action.help, (name, flag, entry)
    # sim, run and the four process roles take both
    assert seen["--strategy"] >= 6 and seen["--planner"] >= 6


@pytest.mark.parametrize("name", list(planners.REGISTRY))
def test_scenario_validation_accepts_every_registered_planner(name):
    text = DEFAULT_TOML.replace('planner = "nearest"', f'planner = "{name}"', 1)
    assert parse_scenario(text, origin="t").policy.planner == name
    assert load_scenario("default").with_planner(name).policy.planner == name


def test_an_unregistered_planner_is_refused_everywhere_naming_the_choices():
    text = DEFAULT_TOML.replace('planner = "nearest"', 'planner = "greedy"', 1)
    with pytest.raises(ScenarioError) as file_error:
        parse_scenario(text, origin="t")
    with pytest.raises(ScenarioError) as override_error:
        load_scenario("default").with_planner("greedy")
    with pytest.raises(ScenarioError) as bench_error:
        parse_row("supervised/greedy")
    for err in (file_error, override_error, bench_error):
        assert "greedy" in str(err.value)
        assert all(n in str(err.value) for n in planners.REGISTRY)


def test_bench_rows_take_every_registered_pair():
    for s in strategy.REGISTRY:
        assert parse_row(s) == (s, None)
        for p in planners.REGISTRY:
            assert parse_row(f"{s}/{p}") == (s, p)
    with pytest.raises(ScenarioError, match="strategy"):
        parse_row("wander/nearest")


def test_every_strategy_has_a_supervisor_machine_and_refuses_unknown_names():
    assert set(MACHINES) == set(strategy.REGISTRY)
    with pytest.raises(ValueError, match="lawnmower"):
        strategy.get("wander")


def test_switching_and_lawnmower_share_the_hard_switch_and_differ_in_lhat_use():
    sw, lm, sup = (strategy.REGISTRY[n] for n in ("switching", "lawnmower", "supervised"))
    for mode in Mode:
        assert sw.weights(mode, 0.0, 0.3, 1.0, "smoothstep") == lm.weights(mode, 0.0, 0.3, 1.0, "smoothstep")
    assert sw.weights(Mode.TRACKING, 0.0, 5.0, 1.0, "smoothstep") == (0.0, 1.0)   # sensing stays on
    assert sup.weights(Mode.TRACKING, 0.0, 5.0, 1.0, "smoothstep") == (0.0, 0.0)  # γ = 0: sensing off
    assert not sw.needs_potential(Mode.TRACKING) and lm.needs_potential(Mode.TRACKING)
    assert all(s.needs_potential(Mode.COVERAGE) for s in strategy.REGISTRY.values())


def test_supervised_sensing_blends_like_supervised_but_senses_while_tracking():
    """The one difference of `supervised-sensing` from the paper's `supervised`: sensing is 1, not γ, in
    TRACKING and the ramps (still 0 once DONE); the blend weight and the use of ℓ̂ are the same."""
    sup, sens = strategy.REGISTRY["supervised"], strategy.REGISTRY["supervised-sensing"]
    for mode in Mode:
        for t in (0.0, 0.3, 0.7, 5.0):
            (w, s), (w2, s2) = sup.weights(mode, 0.0, t, 1.0, "smoothstep"), sens.weights(mode, 0.0, t, 1.0, "smoothstep")
            assert w2 == w and s == w * (mode != Mode.DONE)
            assert s2 == (0.0 if mode == Mode.DONE else 1.0)
        assert sens.needs_potential(mode) == sup.needs_potential(mode)
    assert MACHINES["supervised-sensing"] is MACHINES["supervised"]


@pytest.mark.parametrize("doc", ["README.md", "docs/choices.md"])
def test_the_docs_name_every_strategy_and_planner(doc):
    text = (ROOT / doc).read_text(encoding="utf-8")
    for name in (*strategy.REGISTRY, *planners.REGISTRY):
        assert any(f in text for f in (f"`{name}`", f"--strategy {name}", f"--planner {name}")), (doc, name)
