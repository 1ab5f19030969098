"""The factors of T_cov/T_LB that `supcov bench coverage --out` writes per run (supcov.app.bench.time_factors):
blind · outside · overshoot · short, the diagnosis of where a strategy's time goes (docs/choices.md); and the
agent-seconds not sensed and the deployments that the ratio's other form, outside · overshoot · short +
unsensed / (n T_LB), is read with."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from supcov.app.bench import _one, deployments, time_factors
from supcov.transition import Mode

TINY = str(Path(__file__).resolve().parents[1] / "data" / "tiny.toml")


def test_time_factors_of_a_hand_made_run():
    """Two agents over 2 s, a 2 × 2 grid of 0.5 m² cells, A* = 3: every factor worked out by hand."""
    t = np.array([0.0, 1.0, 2.0])
    sense = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, np.nan]])   # agent 1: off, on, then no pose
    masses = np.array([2.0, 4.0])                                 # m²·s per second at full intensity
    a = np.array([[3.0, 6.0], [5.0, 1.5]])
    phi = np.array([[1.0, 0.5], [0.0, 1.0]])                      # the 5.0 lies on φ = 0 ground
    f = time_factors(t, sense, masses, 2.0, a, phi, 0.5, 3.0)
    sensed = 2.0 * 2.0 + 4.0 * 0.5          # agent 1 ramps 0 → 1 over its one interval
    inside = (3.0 + 6.0 + 1.5) * 0.5
    useful = (3.0 + 3.0 + 1.5) * 0.5
    assert f["blind"] == pytest.approx(2.0 * 6.0 / sensed)
    assert f["outside"] == pytest.approx(sensed / inside)
    assert f["overshoot"] == pytest.approx(inside / useful)
    assert f["short"] == pytest.approx(3 * 3.0 * 0.5 / useful)
    assert f["unsensed"] == pytest.approx(0.0 + (2.0 - 0.5))   # agent 0 always on; agent 1 senses 0.5 s of 2


def test_deployments_count_each_departure_from_coverage():
    """COVERAGE → TO_TRACKING (the paper's ramp) or → TRACKING (no ramp) is one deployment; ticks without a
    pose (0) are skipped, and an agent that starts tracking (the lawnmower's lanes) has not been deployed."""
    c, down, track, up = (int(m) for m in (Mode.COVERAGE, Mode.TO_TRACKING, Mode.TRACKING, Mode.TO_COVERAGE))
    mode = np.array([[c, track], [down, 0], [down, track], [track, c], [up, 0], [c, track], [down, c]], dtype=np.int8)
    assert deployments(mode[:, :1]) == 2
    assert deployments(mode[:, 1:]) == 1
    assert deployments(mode) == 3
    assert deployments(np.zeros((0, 2), dtype=np.int8)) == 0


@pytest.mark.timeout(600)  # three tiny runs; a few seconds each on a quiet machine, minutes under heavy load
def test_bench_factors_multiply_to_the_ratio_and_follow_each_strategys_sensing():
    """On tiny.toml: the four factors multiply to the summary's T_cov/T_LB (computed apart, from T_LB); the
    lawnmower and supervised-sensing, which never switch their sensor off before the end, are not blind;
    the paper's scheme is, by between its share of agent-time in COVERAGE and that outside TRACKING."""
    from supcov.app.sim import simulate
    from supcov.scenario import make_grid, make_importance, resolve_run, sensing_masses

    for strategy, planner in (("lawnmower", None), ("supervised-sensing", "ends")):
        r = _one((TINY, strategy, planner, 0))
        assert r["goal_reached"], r
        assert r["blind"] * r["outside"] * r["overshoot"] * r["short"] == pytest.approx(r["ratio"], rel=1e-3)
        assert r["blind"] == pytest.approx(1.0, abs=1e-9)
        assert r["unsensed"] == pytest.approx(0.0, abs=1e-6)
        assert r["outside"] >= 1.0 and r["overshoot"] >= 1.0 and r["short"] >= 1.0

    spec = resolve_run(TINY, seed=0, strategy="supervised", planner="ends")
    result, s = simulate(spec)
    sc = spec.scenario
    grid = make_grid(sc)
    arr = result.log.arrays()
    f = time_factors(arr.t, arr.sense, np.asarray(sensing_masses(sc)), s["t_cover"], result.final_field,
                     make_importance(sc, grid), grid.cell_area, sc.coverage.a_star)
    assert f["blind"] * f["outside"] * f["overshoot"] * f["short"] == pytest.approx(s["ratio"], rel=1e-3)
    live = arr.mode[~np.isnan(arr.sense)]
    covering = np.mean(live == Mode.COVERAGE)
    not_tracking = np.mean(live != Mode.TRACKING)
    assert covering < 0.9                         # deployments took time, so the bounds below bite
    assert covering - 0.01 <= 1.0 / f["blind"] <= not_tracking + 0.01
    # The ratio's other form (agents of equal mass): what the sensed ground costs plus the unsensed time.
    masses = np.asarray(sensing_masses(sc))
    n = len(masses)
    assert np.ptp(masses) == 0
    t_lb = s["t_cover"] / s["ratio"]
    assert f["outside"] * f["overshoot"] * f["short"] + f["unsensed"] / (n * t_lb) == pytest.approx(s["ratio"], rel=1e-3)
    # Each finished deployment leaves at least τ_γ + t_min agent-seconds unsensed: two ramps that sense half
    # their length, and a blind reference that lasts at least t_min (one per agent may be cut off by the end).
    d = deployments(arr.mode)
    assert d > n
    floor = sc.transition.tau_gamma + sc.policy.t_min
    assert f["unsensed"] >= floor * (d - n)
