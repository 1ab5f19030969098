"""The plausibility rules every node applies to incoming ticks and poses (docs/hostile-bus.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supcov.plausible import (AHEAD_TICKS, BEHIND_TICKS, Clockwatch, MotionGate, max_control_point_speed,
                              tick_rate, time_matches_tick)

DT = 0.05


def test_time_must_be_the_time_of_the_tick():
    assert time_matches_tick(123 * DT, 123, DT)
    assert time_matches_tick(-DT, -1, DT)                      # the supervisor's initial messages
    assert not time_matches_tick(123 * DT + 1e-6, 123, DT)
    assert not time_matches_tick(0.0, 1, DT)
    assert not time_matches_tick(-math.inf, -1, DT)
    assert not time_matches_tick(math.nan, 0, DT)


def test_a_huge_tick_is_refused_for_the_rest_of_the_run():
    w = Clockwatch(dt=DT, rate=tick_rate("lockstep", DT, 1.0))
    w.saw_clock(100, now=0.0)
    assert w.judge(101, 101 * DT, now=0.0) is None
    assert w.judge(100 + AHEAD_TICKS, (100 + AHEAD_TICKS) * DT, now=0.0) is None
    assert "ahead" in w.judge(101 + AHEAD_TICKS, (101 + AHEAD_TICKS) * DT, now=0.0)
    big = 2 ** 53
    assert "ahead" in w.judge(big, big * DT, now=0.0)
    # An hour of wall time later, with the real clock still arriving, it is still refused.
    for k in range(101, 200):
        w.saw_clock(k, now=k * 36.0)
    assert "ahead" in w.judge(big, big * DT, now=200 * 36.0)


def test_a_frozen_receiver_catches_up_with_a_clock_that_moved_on():
    w = Clockwatch(dt=DT, rate=tick_rate("realtime", DT, 1.0))
    w.saw_clock(100, now=10.0)
    later = 100 + int(30.0 / DT)                     # 30 s frozen in a realtime run at speed 1
    assert "ahead" in w.judge(later, later * DT, now=10.5)
    assert w.judge(later, later * DT, now=40.0) is None


def test_far_behind_is_refused_but_not_for_reports():
    w = Clockwatch(dt=DT, rate=1.0)
    w.saw_clock(5000, now=0.0)
    old = 5000 - BEHIND_TICKS - 1
    assert "behind" in w.judge(old, old * DT, now=0.0)
    assert w.judge(old, old * DT, now=0.0, behind=False) is None
    assert w.judge(old + 1, (old + 1) * DT, now=0.0) is None


def test_control_point_speed_bound_is_reached_and_never_exceeded():
    v_max, w_max, L = 1.0, 4.0, 0.3
    bound = max_control_point_speed(v_max, w_max, L)
    assert bound == pytest.approx(math.sqrt(1.0 + 1.2 ** 2))
    # Sample commands within the limits: the control point's speed never exceeds the bound,
    # and at the corner (v_max, ω_max) it is reached.
    rng = np.random.default_rng(0)
    v = rng.uniform(-v_max, v_max, 10000)
    w = rng.uniform(-w_max, w_max, 10000)
    th = rng.uniform(-math.pi, math.pi, 10000)
    vel = np.stack([v * np.cos(th) - L * w * np.sin(th), v * np.sin(th) + L * w * np.cos(th)], axis=-1)
    assert np.linalg.norm(vel, axis=-1).max() <= bound * (1 + 1e-12)
    assert math.hypot(v_max, L * w_max) == bound


def test_motion_gate_refuses_a_jump_and_checks_the_first_pose_against_the_start():
    s = max_control_point_speed(1.0, 4.0, 0.3)
    gate = MotionGate({0: (1.0, 1.0), 1: (5.0, 5.0)}, s, DT)
    assert gate.judge(0, 0, (1.0, 1.0)) is None
    assert "moved" in gate.judge(0, 0, (1.01, 1.0))            # tick 0 is where the scenario put it
    assert gate.judge(0, 1, (1.0 + s * DT, 1.0)) is None        # as fast as it can, for one tick
    assert "moved" in gate.judge(0, 1, (1.0 + s * DT * 1.001, 1.0))
    assert "moved" in gate.judge(1, 3, (39.0, 39.0))            # a forged pose across the domain
    gate.accept(0, 1, (1.0 + s * DT, 1.0))
    assert gate.judge(0, 11, (1.0 + 11 * s * DT, 1.0)) is None
    assert "moved" in gate.judge(0, 11, (1.0 + 11 * s * DT + 0.01, 1.0))
