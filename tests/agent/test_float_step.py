"""The agent's step in Python floats gives the same runs, to the bit, as its (2,)-array form.

``AgentCore.step`` evaluates the laws component by component in floats; ``VectorAgentCore``
(agent/vector_core.py) keeps the step as it was written with (2,) arrays and the vector laws.  Each
scenario below runs through the in-process engine once with each and the two runs are compared as
raw float64 bytes (so the sign of a zero counts): poses, commands, world states, statuses, errors,
covered fractions, every supervisor's and agent's field, and the events.  The runs are long enough to
reach TRACKING and both γ ramps; between them they cover neighbours within R_a, a moving physical
supervisor, a non-uniform φ, two teams and the switching and lawnmower strategies.  A run stops once
its supervisors report done, so no engine tick steps an agent in DONE: a unit test compares the two
steps on drawn inputs in every mode, DONE included.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.vector_core import VectorAgentCore
from supcov.app.engine import Engine
from supcov.scenario import load_scenario, parse_scenario
from supcov.transition import Mode

DATA = Path(__file__).resolve().parents[1] / "data"
ARRAYS = ("p", "theta", "gamma", "sense", "mode", "u", "lhat", "cmd", "ps", "wstate")


def _scenario(name: str):
    if name.endswith(".toml"):
        path = DATA / name
        return parse_scenario(path.read_text(), origin=str(path))
    return load_scenario(name)


def _run(sc, strategy: str, ticks: int | None, reference: bool):
    eng = Engine(sc, strategy=strategy, reference=reference)
    assert all(isinstance(a, VectorAgentCore) == reference for a in eng.agents)
    sense, seen = eng.world.sense, [0]

    def counting_sense():
        states = sense()
        seen[0] += sum(len(st.neighbours) for st in states)
        return states

    eng.world.sense = counting_sense
    res = eng.run(max_ticks=ticks)
    arr = res.log.arrays()
    out = {name: np.ascontiguousarray(getattr(arr, name)).tobytes() for name in ARRAYS}
    out["error"] = b"".join(e.tobytes() for e in arr.error)
    out["covered"] = b"".join(c.tobytes() for c in arr.covered)
    out["fields"] = b"".join(s.field.a.tobytes() for s in res.supervisors)
    out["agent fields"] = b"".join(a.field.a.tobytes() for a in eng.agents)
    out["events"] = "\n".join(res.events).encode()
    return out, arr, seen[0]


# (scenario, strategy, ticks, whether agents come within R_a of each other in those ticks)
CASES = [
    ("tiny.toml", "supervised", 400, False),
    ("tiny.toml", "switching", 400, False),
    ("tiny.toml", "lawnmower", 400, False),
    ("tiny-two-teams.toml", "supervised", 300, False),
    ("moving-supervisor", "supervised", 240, True),   # a physical supervisor that moves: avoided, extrapolated
    ("irregular", "supervised", 520, False),          # φ not uniform
    ("default", "supervised", 780, True),
]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name,strategy,ticks,near", CASES, ids=[f"{n}-{s}" for n, s, _, _ in CASES])
def test_the_float_step_gives_the_vector_steps_run_bit_for_bit(name, strategy, ticks, near):
    sc = _scenario(name)
    fast, arr, neighbours = _run(sc, strategy, ticks, reference=False)
    ref, _, _ = _run(sc, strategy, ticks, reference=True)
    assert fast.keys() == ref.keys()
    for key in fast:
        assert fast[key] == ref[key], f"{key} differs between the float step and the vector step"
    # The runs went where the branches are: ramps both ways and tracking (the lawnmower tracks lanes).
    modes = set(np.unique(arr.mode).tolist())
    want = {int(Mode.TRACKING)} if strategy != "supervised" else {
        int(Mode.TO_TRACKING), int(Mode.TRACKING), int(Mode.TO_COVERAGE)}
    assert want <= modes, f"the run reached only modes {sorted(modes)}"
    assert np.isfinite(arr.lhat).any() and (np.abs(arr.cmd) > 0).any()
    if near:
        assert neighbours > 0, "no agent had a neighbour within R_a: the avoidance branch went untested"
    if sc.teams[0].supervisor.physical:
        ps = arr.ps[np.isfinite(arr.ps[:, 0, 0]), 0]
        assert np.ptp(ps[:, 0]) + np.ptp(ps[:, 1]) > 0.5  # the supervisor moved: its pose is extrapolated


@pytest.mark.timeout(60)
def test_the_float_step_equals_the_vector_step_on_drawn_inputs_in_every_mode():
    """Drawn states, guidance (every mode, with and without a reference), supervisor poses and neighbours."""
    from agent.core import AgentCore
    from supcov.messages import AgentState, Guidance, SupervisorPose
    from supcov.reference import MinJerk
    from supcov.scenario import make_grid, make_importance

    sc = _scenario("moving-supervisor")
    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    team = sc.teams[0].name
    rng = np.random.default_rng(11)
    fast, ref = AgentCore(sc, team, 0, "supervised", grid, phi), VectorAgentCore(sc, team, 0, "supervised", grid, phi)
    a = rng.random(grid.shape) * 3.0  # some sensing on the field, so the coverage law is not zero
    for core in (fast, ref):
        core.field.a[:] = a
    (x0, y0), (x1, y1) = (grid.x0, grid.y0), (grid.x1, grid.y1)
    seen_modes = set()
    for k in range(400):
        t = 0.05 * k
        mode = Mode(1 + k % 5)
        seen_modes.add(mode)
        reference = None if k % 3 == 0 else MinJerk(p0=tuple(rng.uniform(x0, x1, 2)), p1=tuple(rng.uniform(x0, x1, 2)),
                                                     t0=t - rng.uniform(0, 3), duration=rng.uniform(0, 4))
        g = Guidance(t=t - 0.05, k=k - 1, team=team, agent=0, mode=mode, t_switch=t - rng.uniform(0, 1.5),
                     reference=reference, patch_k=-1)
        sp = None if k % 7 == 0 else SupervisorPose(
            t=t - 0.05, k=k - 1, team=team, p=rng.uniform((x0, y0), (x1, y1)),
            v=np.zeros(2) if k % 2 else rng.normal(0, 0.5, 2))
        n = int(rng.integers(0, 3))
        pos = rng.uniform((x0, y0), (x1, y1))
        st = AgentState(t=t, k=k, team=team, agent=0, x=float(pos[0]), y=float(pos[1]),
                        theta=float(rng.uniform(-np.pi, np.pi)),
                        neighbours=pos + rng.normal(0, 1.5, (n, 2)) if n else np.zeros((0, 2)))
        outs = []
        for core in (fast, ref):
            core.guidance, core.supervisor = g, sp
            core._last = None  # the drawn poses jump: no sensing segment between them (the runs above sense)
            pose, cmd = core.step(st)
            outs.append((np.asarray(pose.p).tobytes(), np.asarray(pose.u).tobytes(),
                         np.array([pose.theta, pose.gamma, pose.sense, pose.lhat, cmd.v, cmd.omega]).tobytes(),
                         pose.mode, core.field.a.tobytes()))
        assert outs[0] == outs[1], f"tick {k}, mode {mode.name}: the float and vector steps differ"
    assert seen_modes == set(Mode)
