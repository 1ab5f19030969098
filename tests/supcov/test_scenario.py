"""Scenario loading and validation (method §5 feasibility, §6–7 preconditions; architecture §9)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from supcov.scenario import (ScenarioError, check_initial_poses, initial_poses, load_scenario, make_grid,
                             make_importance, parse_scenario, resolve_scenario_path)
from supcov.unicycle import control_point

SCENARIO_DIR = Path(resolve_scenario_path("default")).parent
SHIPPED = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
DEFAULT = (SCENARIO_DIR / "default.toml").read_text()
MOVING = (SCENARIO_DIR / "moving-supervisor.toml").read_text()

START_BLOCK = re.compile(r"(\[teams\.start\]\n)(?:[^\[\n][^\n]*\n?)*")


def edit(text: str, old: str, new: str) -> str:
    """Replace ``old`` where it starts a line, exactly once (a silent no-op edit cannot pass a test)."""
    pattern = re.compile(r"(?m)^" + re.escape(old))
    n = len(pattern.findall(text))
    assert n == 1, f"{old!r} starts {n} lines"
    return pattern.sub(lambda m: new, text)


def set_key(text: str, key: str, value: str) -> str:
    """Set the value of the one line ``key = ...`` (keeping its comment), whatever the shipped value."""
    pattern = re.compile(r"(?m)^(" + re.escape(key) + r"\s*=\s*)(\[\[.*?\]\]|\[.*?\]|\"[^\"]*\"|[^#\s]+)")
    n = len(pattern.findall(text))
    assert n == 1, f"key {key!r} starts {n} lines"
    return pattern.sub(lambda m: m.group(1) + value, text)


def add_after(text: str, key: str, line: str) -> str:
    """Insert ``line`` right after the one line that sets ``key``."""
    pattern = re.compile(r"(?m)^(" + re.escape(key) + r"\s*=[^\n]*\n)")
    assert len(pattern.findall(text)) == 1
    return pattern.sub(lambda m: m.group(1) + line + "\n", text)


def with_poses(text: str, poses) -> str:
    """Replace the (single) team's drawn start by explicit body poses (x, y, θ)."""
    assert len(START_BLOCK.findall(text)) == 1
    body = "poses = [" + ", ".join(f"[{x}, {y}, {th}]" for x, y, th in poses) + "]\n"
    return START_BLOCK.sub(lambda m: m.group(1) + body, text)


def error_of(text: str) -> str:
    """The message of the one ScenarioError parsing ``text`` raises (any other exception fails)."""
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, origin="edited.toml")
    exc = info.value
    assert type(exc) is ScenarioError
    msg = str(exc)
    assert msg.startswith("edited.toml: ")
    assert exc.__cause__ is None and exc.__suppress_context__  # one error, not a chained traceback
    assert "\n" not in msg.strip() or "TOML" in msg
    return msg


# --- shipped scenarios -----------------------------------------------------------------

def test_all_four_documented_scenarios_are_shipped():
    assert {"default", "moving-supervisor", "two-teams", "irregular"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_loads_and_is_self_consistent(name):
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.source == (SCENARIO_DIR / f"{name}.toml").read_text()
    again = parse_scenario(sc.source)
    assert again == sc and again.digest() == sc.digest()
    assert sc.avoidance.r_a < sc.avoidance.R_a and sc.proximity.r_p < sc.proximity.R_p
    assert sc.coverage.c_star < sc.coverage.c_max
    # method §9: body clearance needs r_a ≥ body diameter + 2L.
    assert sc.avoidance.r_a >= sc.robot.body_diameter + 2 * sc.robot.look_ahead - 1e-12
    poses = initial_poses(sc)
    assert poses.shape == (sc.n_agents, 3)
    # The start respects the guarantees to be verified (d > r_a, d < R_p).
    cps = control_point(poses, sc.robot.look_ahead)
    d = np.linalg.norm(cps[:, None] - cps[None], axis=-1)
    assert d[np.triu_indices(len(cps), 1)].min() > sc.avoidance.r_a
    for n, (team, _) in enumerate(sc.agent_ids()):
        assert np.linalg.norm(cps[n] - sc.team(team).supervisor.path[0]) < sc.proximity.R_p
    # Feasibility (method §5): every φ > 0 cell within r_p + R/2 of the supervisor's positions.
    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    assert ((phi >= 0) & (phi <= 1)).all() and (phi > 0).any()


def test_drawn_poses_are_deterministic_and_spaced():
    sc = load_scenario("default")
    a, b, c = initial_poses(sc, 0), initial_poses(sc, 0), initial_poses(sc, 1)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    st = sc.teams[0].start
    for poses in (a, c):
        cps = control_point(poses, sc.robot.look_ahead)
        d = np.linalg.norm(cps[:, None] - cps[None], axis=-1)
        assert d[np.triu_indices(len(cps), 1)].min() >= st.min_spacing
        assert (np.linalg.norm(poses[:, :2] - st.center, axis=1) <= st.radius + 1e-12).all()
        assert ((poses[:, 2] >= -math.pi) & (poses[:, 2] <= math.pi)).all()


def test_irregular_importance_masks_hole_and_outside():
    sc = load_scenario("irregular")
    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    c = grid.centres()
    hole = np.asarray(sc.domain.holes[0])
    from supcov.grid import points_in_polygon
    in_hole = points_in_polygon(c, hole)
    in_poly = points_in_polygon(c, np.asarray(sc.domain.polygon))
    assert in_hole.any() and (~in_poly).any()
    assert (phi[in_hole] == 0).all() and (phi[~in_poly] == 0).all()
    assert (phi[in_poly & ~in_hole] > 0).all()
    # φ = min(1, base + Σ bumps): never above 1, never below the base inside the domain.
    assert phi.max() <= 1.0
    assert phi[in_poly & ~in_hole].min() >= sc.domain.importance_base - 1e-12
    b = sc.domain.bumps[0]
    i, j = grid.cell_of(*b.center)
    assert phi[i, j] == pytest.approx(min(1.0, sc.domain.importance_base + b.weight), abs=2e-3)


# --- one clear error per bad input -------------------------------------------------------

BAD = {
    "unknown key": (add_after(DEFAULT, "seed", "speedup = 2"), ["[run]", "speedup"]),
    "unknown key in a team": (add_after(DEFAULT, "physical", "colour = 1"), ["teams.t0.supervisor", "colour"]),
    "unknown section": (DEFAULT + "\n[sensors]\nM = 1.0\n", ["top level", "sensors"]),
    "wrong type": (set_key(DEFAULT, "dt", '"fast"'), ["[run]", "dt", "number"]),
    "wrong type bool": (set_key(DEFAULT, "physical", "0"), ["physical", "true or false"]),
    "wrong type integer": (set_key(DEFAULT, "count", "4.5"), ["count", "integer"]),
    "wrong type string": (set_key(DEFAULT, "planner", "3"), ["planner", "string"]),
    "wrong vector": (set_key(DEFAULT, "center", "[20.0]"), ["center"]),
    "non-finite nan": (set_key(DEFAULT, "dt", "nan"), ["dt", "finite"]),
    "non-finite inf": (set_key(DEFAULT, "k_c", "inf"), ["k_c", "finite"]),
    "non-finite -inf": (set_key(DEFAULT, "R", "-inf"), ["[sensor]", "R", "finite"]),
    "non-finite in a vector": (set_key(DEFAULT, "bounds", "[0.0, 0.0, inf, 40.0]"), ["bounds", "finite"]),
    "r_a = R_a": (set_key(set_key(DEFAULT, "r_a", "1.5"), "R_a", "1.5"), ["[avoidance]", "r_a", "R_a"]),
    "r_a > R_a": (set_key(set_key(DEFAULT, "r_a", "3.0"), "R_a", "2.5"), ["[avoidance]", "r_a", "R_a"]),
    "r_p = R_p": (set_key(set_key(DEFAULT, "r_p", "29.0"), "R_p", "29.0"), ["[proximity]", "r_p", "R_p"]),
    "r_p > R_p": (set_key(set_key(DEFAULT, "r_p", "31.0"), "R_p", "30.0"), ["[proximity]", "r_p", "R_p"]),
    "c_star = c_max": (set_key(set_key(DEFAULT, "c_star", "1.0"), "c_max", "1.0"), ["[coverage]", "c_star", "c_max"]),
    "c_star > c_max": (set_key(set_key(DEFAULT, "c_star", "2.0"), "c_max", "1.05"), ["[coverage]", "c_star", "c_max"]),
    "bad planner": (set_key(DEFAULT, "planner", '"greedy"'), ["planner", "greedy", "nearest"]),
    "bad ramp shape": (set_key(DEFAULT, "shape", '"cubic"'), ["shape", "cubic"]),
    "r_a below body clearance": (set_key(set_key(DEFAULT, "r_a", "0.7"), "body_diameter", "0.3"), ["r_a", "body_diameter"]),
    "grid not whole cells": (set_key(DEFAULT, "cell", "0.3"), ["cell"]),
    "cmd_timeout below one tick": (set_key(DEFAULT, "cmd_timeout", "0.01"), ["[robot]", "cmd_timeout", "dt"]),
    "cmd_timeout not finite": (set_key(DEFAULT, "cmd_timeout", "inf"), ["cmd_timeout", "finite"]),
    "cmd_timeout negative": (set_key(DEFAULT, "cmd_timeout", "-1.0"), ["[robot]", "cmd_timeout"]),
    "section not a table": (edit(DEFAULT, "[run]\n", "[run.extra]\n"), ["[run]", "extra"]),
    "invalid TOML": (set_key(DEFAULT, "dt", "= 0.05"), ["TOML", "line "]),
    "duplicate key (invalid TOML)": (add_after(DEFAULT, "dt", "dt = 0.1"), ["TOML"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_gives_one_error_naming_the_key(case):
    text, expected = BAD[case]
    msg = error_of(text)
    for part in expected:
        assert part in msg, (case, msg)


def test_invalid_toml_names_the_line():
    line = next(n for n, l in enumerate(DEFAULT.splitlines(), 1) if re.match(r"dt\s*=", l))
    assert f"line {line}" in error_of(set_key(DEFAULT, "dt", "= 0.05"))


SC_DEFAULT = load_scenario("default")
PS = np.asarray(SC_DEFAULT.teams[0].supervisor.path[0])
HALF_R = SC_DEFAULT.sensor.R / 2


def far_cells(ps, reach, sc=SC_DEFAULT):
    grid = make_grid(sc)
    c = grid.centres()
    phi = make_importance(sc, grid)
    return c[(np.linalg.norm(c - ps, axis=-1) > reach) & (phi > 0)]


def named_region(msg):
    m = re.search(r"(\d+) cells.*x ∈ \[([-\d.e]+), ([-\d.e]+)\] m, y ∈ \[([-\d.e]+), ([-\d.e]+)\] m", msg)
    assert m, msg
    return int(m[1]), tuple(map(float, m.group(2, 3, 4, 5)))


@pytest.mark.parametrize("shrink", [2.0, 10.0])
def test_infeasible_r_p_names_the_uncovered_region(shrink):
    """Cut r_p until the farthest cells lie beyond r_p + R/2: the message names exactly those cells."""
    corner = np.linalg.norm(far_cells(PS, 0.0) - PS, axis=1).max()
    r_p = round(corner - HALF_R - shrink, 3)
    msg = error_of(set_key(DEFAULT, "r_p", str(r_p)))
    assert "r_p" in msg and f"{r_p + HALF_R:g} m" in msg
    n, (x0, x1, y0, y1) = named_region(msg)
    pts = far_cells(PS, r_p + HALF_R)
    assert n == len(pts) > 0
    assert (x0, x1) == pytest.approx((pts[:, 0].min(), pts[:, 0].max()), abs=1e-3)
    assert (y0, y1) == pytest.approx((pts[:, 1].min(), pts[:, 1].max()), abs=1e-3)


def test_infeasible_region_of_a_single_corner():
    """A supervisor off-centre leaves only the far corner out of reach: the named box is that corner."""
    ps = PS - 2.0
    text = set_key(DEFAULT, "path", f"[[{ps[0]}, {ps[1]}]]")
    text = set_key(text, "center", f"[{ps[0]}, {ps[1]}]")
    msg = error_of(text)
    n, (x0, x1, y0, y1) = named_region(msg)
    pts = far_cells(ps, SC_DEFAULT.proximity.r_p + HALF_R)
    assert n == len(pts) > 0
    assert (x0, x1, y0, y1) == pytest.approx((pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max()),
                                              abs=1e-3)
    x_lo, y_lo, x_hi, y_hi = SC_DEFAULT.domain.bounds
    assert x0 > (x_lo + x_hi) / 2 and y0 > (y_lo + y_hi) / 2      # only the corner away from the supervisor


def test_feasible_moving_supervisor_but_not_when_fixed():
    """The 120 m strip is feasible only because the supervisor drives along it."""
    sc = parse_scenario(MOVING)
    assert sc.teams[0].supervisor.speed > 0
    p0 = sc.teams[0].supervisor.path[0]
    text = set_key(set_key(MOVING, "path", f"[[{p0[0]}, {p0[1]}]]"), "speed", "0.0")
    msg = error_of(text)
    assert "r_p" in msg and "x ∈ [" in msg


def test_agents_too_close_rejected():
    L = SC_DEFAULT.robot.look_ahead
    poses = [(*(PS - (L, 0.0)), 0.0), (*(PS + (0.5 - L, 0.0)), 0.0), (*(PS + (-5.0, -5.0)), 1.0)]
    msg = error_of(with_poses(DEFAULT, poses))
    assert "t0/0" in msg and "t0/1" in msg and "r_a" in msg and "0.500 m" in msg


def test_control_points_not_bodies_are_checked_for_avoidance():
    """Bodies 1.1 m apart facing each other have control points 0.5 m apart (L = 0.3): rejected."""
    L = SC_DEFAULT.robot.look_ahead
    gap = 0.5 + 2 * L
    text = with_poses(DEFAULT, [(*PS, 0.0), (*(PS + (gap, 0.0)), math.pi)])
    assert "r_a" in error_of(text)
    text = with_poses(DEFAULT, [(*PS, math.pi), (*(PS + (gap, 0.0)), 0.0)])  # facing away: 0.5 + 4L apart
    assert parse_scenario(text).n_agents == 2


def test_agent_too_far_from_supervisor_rejected():
    L, R_p = SC_DEFAULT.robot.look_ahead, SC_DEFAULT.proximity.R_p
    text = with_poses(DEFAULT, [(*PS, 0.0), (*(PS + (R_p + 0.1 - L, 0.0)), 0.0)])  # control point R_p + 0.1 away
    msg = error_of(text)
    assert "R_p" in msg and "agent 1" in msg and "[teams.t0.start]" in msg
    # Within R_p but off the 40 m square: refused for that reason, not for proximity.
    msg = error_of(with_poses(DEFAULT, [(*PS, 0.0), (*(PS + (R_p - 0.1 - L, 0.0)), 0.0)]))
    assert "outside the domain bounds" in msg and "R_p" not in msg and "agent 1" in msg


def test_physical_supervisor_too_close_rejected():
    sc = parse_scenario(MOVING)
    assert sc.teams[0].supervisor.physical
    ps, L = np.asarray(sc.teams[0].supervisor.path[0]), sc.robot.look_ahead
    # An agent whose control point is 0.2 m from the supervisor vehicle is a collision at t = 0 ...
    text = with_poses(MOVING, [(*(ps - (0.2 + L, 0.0)), 0.0), (*(ps - (5.0, 0.0)), 0.0)])
    msg = error_of(text)
    assert "supervisor" in msg and "r_a" in msg and "agent 0" in msg
    # ... and fine when the supervisor is not a vehicle.
    assert parse_scenario(set_key(text, "physical", "false")).n_agents == 2


def test_check_initial_poses_direct():
    sc = load_scenario("default")
    good = initial_poses(sc)
    check_initial_poses(sc, good)
    bad = good.copy()
    bad[1] = bad[0]
    with pytest.raises(ScenarioError, match="r_a"):
        check_initial_poses(sc, bad)


def test_unplaceable_drawn_start_rejected():
    msg = error_of(set_key(DEFAULT, "count", "40"))
    assert "cannot place 40 agents" in msg


def test_bumps_not_a_list_gives_scenario_error():
    msg = error_of(add_after(DEFAULT, "base", "bumps = 5"))
    assert "bumps" in msg


@pytest.mark.parametrize("key", ["k_a", "k_p"])
def test_negative_gain_names_the_key(key):
    msg = error_of(set_key(DEFAULT, key, "-0.5"))
    assert key in msg


IRREGULAR = (SCENARIO_DIR / "irregular.toml").read_text()


def test_empty_file_says_it_is_empty():
    for text in ("", "  \n", "# only a comment\n"):
        assert "the file is empty" in error_of(text)


def test_negative_bump_that_makes_phi_negative_is_refused_naming_the_bump():
    text = add_after(DEFAULT, "base", "bumps = [{ center = [10.0, 10.0], sigma = 3.0, weight = -0.5 }, "
                                      "{ center = [30.0, 30.0], sigma = 3.0, weight = -1.5 }]")
    msg = error_of(text)
    assert "[domain.importance.bumps[1]] weight" in msg and "φ" in msg
    # A negative bump that only lowers the importance is a legitimate "less important" zone.
    ok = add_after(DEFAULT, "base", "bumps = [{ center = [10.0, 10.0], sigma = 3.0, weight = -0.5 }]")
    sc = parse_scenario(ok)
    assert make_importance(sc, make_grid(sc)).min() >= 0


def test_start_outside_polygon_or_in_a_hole_is_refused():
    sc = parse_scenario(IRREGULAR)
    hole_centre = np.asarray(sc.domain.holes[0]).mean(axis=0)
    team = sc.teams[0].name
    msg = error_of(with_poses(IRREGULAR, [(*hole_centre, 0.0)]))
    assert f"[teams.{team}.start]" in msg and "inside hole 0" in msg and "agent 0" in msg
    msg = error_of(with_poses(IRREGULAR, [(1.0, 1.0, 0.0)]))  # in the bounding box, outside the hexagon
    assert "outside the domain polygon" in msg
