"""The smooth transition signal γ_i(t) (method §1) and its continuity along real runs (method §4, §11)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supcov.strategy import STRATEGIES, needs_potential, weights
from supcov.transition import RAMP_SHAPES, Mode, gamma, ramp

# Analytic peak slopes on τ ∈ [0, 1]: smoothstep 6τ(1 − τ) → 3/2 at τ = ½; quintic 30τ²(1 − τ)² → 30/16.
MAX_SLOPE = {"smoothstep": 1.5, "quintic": 30.0 / 16.0}


def d1(f, x, h=1e-6):
    return (f(x + h) - f(x - h)) / (2 * h)


def d2(f, x, h=1e-4):
    return (f(x + h) - 2 * f(x) + f(x - h)) / (h * h)


@pytest.mark.parametrize("shape", RAMP_SHAPES)
def test_ramp_endpoints_monotone_and_symmetric(shape):
    tau = np.linspace(-0.5, 1.5, 2001)
    r = np.array([ramp(t, shape) for t in tau])
    assert ramp(0.0, shape) == 0.0 and ramp(1.0, shape) == 1.0
    assert (r[tau <= 0] == 0).all() and (r[tau >= 1] == 1).all()
    assert (np.diff(r) >= 0).all()
    assert ((r >= 0) & (r <= 1)).all()
    for t in np.linspace(0, 1, 21):
        assert ramp(1 - t, shape) == pytest.approx(1 - ramp(t, shape), abs=1e-12)


@pytest.mark.parametrize("shape", RAMP_SHAPES)
def test_ramp_is_c1_with_zero_slope_at_both_ends(shape):
    f = lambda t: ramp(t, shape)  # noqa: E731
    for end in (0.0, 1.0):
        # Central differences straddle the clip: continuous derivative means they tend to 0.
        assert abs(d1(f, end, 1e-4)) < 1e-3
        assert abs(d1(f, end, 1e-6)) < 1e-5
    # Peak slope is the analytic one (used below to bound per-tick jumps).
    slopes = [d1(f, t) for t in np.linspace(0.01, 0.99, 99)]
    assert max(slopes) == pytest.approx(MAX_SLOPE[shape], rel=1e-3)
    assert min(slopes) > 0


def test_quintic_is_c2_and_smoothstep_is_not():
    q = lambda t: ramp(t, "quintic")  # noqa: E731
    s = lambda t: ramp(t, "smoothstep")  # noqa: E731
    for end in (0.0, 1.0):
        # Second derivative from inside tends to 0 for the quintic ...
        inside = end + (1e-3 if end == 0 else -1e-3)
        assert abs(d2(q, inside, 1e-4)) < 0.1
        assert abs(d2(q, end, 1e-3)) < 0.1          # ... and across the clip
    # ... while smoothstep's second derivative jumps from 0 to ±6 at the ends (C¹ only).
    assert d2(s, 1e-3, 1e-4) == pytest.approx(6.0, rel=0.01)
    assert d2(s, 1 - 1e-3, 1e-4) == pytest.approx(-6.0, rel=0.01)


def test_gamma_stays_in_unit_interval_near_the_ramp_end():
    # method §1: γ ∈ [0, 1].  (4.999 − 4.0)/0.999 = 0.9999999999999997 in floating point.
    assert ramp(0.9999999999999997, "quintic") <= 1.0
    assert gamma(Mode.TO_TRACKING, 4.0, 4.999, 0.999, "quintic") >= 0.0
    assert gamma(Mode.TO_COVERAGE, 4.0, 4.999, 0.999, "quintic") <= 1.0
    taus = np.linspace(1 - 1e-6, 1.0, 10001)
    assert max(ramp(float(x), "quintic") for x in taus) <= 1.0


def test_unknown_shape_rejected():
    with pytest.raises(ValueError):
        ramp(0.5, "cubic")


@settings(max_examples=60, deadline=None, database=None)
@given(ts=st.floats(-100, 100), dt=st.floats(-3, 5), tau=st.floats(0.05, 5), shape=st.sampled_from(RAMP_SHAPES))
def test_gamma_values_per_mode(ts, dt, tau, shape):
    t = ts + dt
    assert gamma(Mode.COVERAGE, ts, t, tau, shape) == 1.0
    assert gamma(Mode.TRACKING, ts, t, tau, shape) == 0.0
    down = gamma(Mode.TO_TRACKING, ts, t, tau, shape)
    up = gamma(Mode.TO_COVERAGE, ts, t, tau, shape)
    assert -1e-14 <= down <= 1.0 + 1e-14 and -1e-14 <= up <= 1.0 + 1e-14
    assert down == pytest.approx(1.0 - up, abs=1e-15)
    # γ̇ ≤ 0 in mode 2, γ̇ ≥ 0 in mode 4.
    assert gamma(Mode.TO_TRACKING, ts, t + 0.01, tau, shape) <= down + 1e-14
    assert gamma(Mode.TO_COVERAGE, ts, t + 0.01, tau, shape) >= up - 1e-14
    if t - ts >= tau:
        assert down == 0.0 and up == 1.0
    if t - ts <= 0:
        assert down == 1.0 and up == 0.0


def supervisor_schedule(t_stuck: float, t_arrive: float, tau: float):
    """The supervisor's switch rule (method §1, supervisor/core.py): returns [(mode, t_switch, from_time)].

    COVERAGE → TO_TRACKING at t_stuck; → TRACKING with t_switch = t_stuck + τ; → TO_COVERAGE at
    arrival; → COVERAGE with t_switch = arrival + τ.
    """
    return [(Mode.COVERAGE, -np.inf, -np.inf), (Mode.TO_TRACKING, t_stuck, t_stuck),
            (Mode.TRACKING, t_stuck + tau, t_stuck + tau), (Mode.TO_COVERAGE, t_arrive, t_arrive),
            (Mode.COVERAGE, t_arrive + tau, t_arrive + tau)]


def scheduled_gamma(schedule, t, tau, shape):
    mode, ts = next((m, s) for m, s, start in reversed(schedule) if t >= start)
    return gamma(mode, ts, t, tau, shape)


@pytest.mark.parametrize("shape", RAMP_SHAPES)
@settings(max_examples=30, deadline=None, database=None)
@given(t_stuck=st.floats(0, 500), track=st.floats(0, 60), tau=st.floats(0.1, 3.0))
def test_gamma_continuous_across_every_switch(shape, t_stuck, track, tau):
    t_arrive = t_stuck + tau + track
    sch = supervisor_schedule(t_stuck, t_arrive, tau)
    eps = 1e-7 * max(1.0, t_arrive)
    for _, _, start in sch[1:]:
        before = scheduled_gamma(sch, start - eps, tau, shape)
        after = scheduled_gamma(sch, start + eps, tau, shape)
        assert abs(after - before) <= MAX_SLOPE[shape] * 2 * eps / tau + 1e-12
    # Sampled densely, γ never moves faster than the ramp allows.
    ts = np.linspace(t_stuck - 1, t_arrive + tau + 1, 4001)
    g = np.array([scheduled_gamma(sch, t, tau, shape) for t in ts])
    assert np.abs(np.diff(g)).max() <= MAX_SLOPE[shape] * (ts[1] - ts[0]) / tau * (1 + 1e-6) + 1e-12


def test_strategy_weights():
    tau, shape = 1.0, "smoothstep"
    for mode in (Mode.COVERAGE, Mode.TO_TRACKING, Mode.TRACKING, Mode.TO_COVERAGE):
        g = gamma(mode, 0.0, 0.4, tau, shape)
        assert weights("supervised", mode, 0.0, 0.4, tau, shape) == (g, g)   # blend and sensing are both γ
        w, s = weights("switching", mode, 0.0, 0.4, tau, shape)
        assert s == 1.0 and w == (1.0 if mode == Mode.COVERAGE else 0.0)   # hard switch, sensing always on
    for strat in STRATEGIES:
        assert weights(strat, Mode.DONE, 0.0, 5.0, tau, shape)[1] == 0.0    # done: nothing more is sensed
    with pytest.raises(ValueError):
        weights("random", Mode.COVERAGE, 0.0, 0.0, tau, shape)
    assert not needs_potential("supervised", Mode.TRACKING)
    assert needs_potential("supervised", Mode.TO_COVERAGE) and needs_potential("lawnmower", Mode.TRACKING)


# --- along real engine runs -----------------------------------------------------------------

TICKS = 650  # 32.5 s of a 20 m × 20 m copy of `default`: each agent goes through ≥ 2 full deployments


def small_scenario(shape: str):
    """The shipped default scenario on a quarter of its area (deployments start after ~15 s)."""
    from pathlib import Path

    from supcov.scenario import parse_scenario, resolve_scenario_path

    text = Path(resolve_scenario_path("default")).read_text()
    for old, new in [("bounds = [0.0, 0.0, 40.0, 40.0]", "bounds = [0.0, 0.0, 20.0, 20.0]"),
                     ("r_p = 26.5", "r_p = 13.0"), ("R_p = 30.0", "R_p = 16.0"),
                     ("path = [[20.0, 20.0]]", "path = [[10.0, 10.0]]"),
                     ("center = [20.0, 20.0]", "center = [10.0, 10.0]"), ("radius = 4.0 ", "radius = 3.0 "),
                     ('shape = "smoothstep"', f'shape = "{shape}"')]:
        assert old in text
        text = text.replace(old, new)
    return parse_scenario(text)


def engine_arrays(shape: str, strategy: str = "supervised"):
    from supcov.app.engine import Engine

    sc = small_scenario(shape)
    assert sc.transition.shape == shape
    return sc, Engine(sc, strategy=strategy).run(max_ticks=TICKS).log.arrays()


@pytest.fixture(scope="module", params=RAMP_SHAPES)
def run(request):
    return engine_arrays(request.param)


def full_cycles(mode_col: np.ndarray) -> int:
    """Number of complete COVERAGE→TO_TRACKING→TRACKING→TO_COVERAGE→COVERAGE sequences."""
    seq = [int(m) for k, m in enumerate(mode_col) if k == 0 or m != mode_col[k - 1]]
    pattern = [1, 2, 3, 4, 1]
    return sum(seq[i:i + 5] == pattern for i in range(len(seq) - 4))


def test_engine_gamma_never_jumps(run):
    sc, arr = run
    dt, tau = sc.run.dt, sc.transition.tau_gamma
    assert sum(full_cycles(arr.mode[:, n]) for n in range(arr.mode.shape[1])) >= 4   # not vacuous
    assert np.nanmin(arr.gamma) == 0.0 and np.nanmax(arr.gamma) == 1.0
    jump = np.abs(np.diff(arr.gamma, axis=0))
    assert np.isfinite(jump).all()
    assert jump.max() <= MAX_SLOPE[sc.transition.shape] * dt / tau + 1e-9
    # Under the supervised law the sensing intensity is γ too (method §2: S = γ S̃), until DONE.
    live = arr.mode != Mode.DONE
    assert np.array_equal(arr.sense[live], arr.gamma[live])


def switch_jumps(arr):
    """(‖Δu‖ at ticks where the mode changed, ‖Δu‖ at ticks within one mode); DONE excluded."""
    du = np.linalg.norm(np.diff(arr.u, axis=0), axis=-1)
    m0, m1 = arr.mode[:-1], arr.mode[1:]
    live = (m0 > 0) & (m1 > 0) & (m0 != Mode.DONE) & (m1 != Mode.DONE) & np.isfinite(du)
    return du[live & (m0 != m1)], du[live & (m0 == m1)]


def test_engine_blended_control_has_no_jump_at_switches(run):
    """Assertion: the largest tick-to-tick change of the blended u (pre-saturation, as logged) at any
    tick where an agent's mode changes is below the 90th percentile of the tick-to-tick changes within
    modes over the same run.  A switch must look like any ordinary tick, not like a jump."""
    _, arr = run
    at_switch, within = switch_jumps(arr)
    assert len(at_switch) >= 16
    assert at_switch.max() <= np.percentile(within, 90)


def test_switching_baseline_fails_the_same_criterion():
    """The criterion above can fail: the hard-switch baseline (method §11) jumps at its switches."""
    _, arr = engine_arrays("smoothstep", strategy="switching")
    at_switch, within = switch_jumps(arr)
    assert len(at_switch) >= 4
    assert at_switch.max() > 2 * np.percentile(within, 90)
    assert np.abs(np.diff(arr.gamma, axis=0)).max() == 1.0
