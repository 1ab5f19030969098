"""The ceiling roles of `supcov bench ceiling` (supcov/app/ceiling.py): they put, per tick, what a run puts.

Here the roles run in this process (one asyncio loop, each role with its own Zenoh client session to a
router this test opens), on payloads the in-process engine makes for the bench's one-agent scenario, so
the message pattern they must reproduce is the engine's, counted independently of the roles' code.
The bench against a real `supcov run` is tests/supcov/app/test_bench_cli.py's ceiling test.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
from collections import Counter

import msgpack
import pytest

from supcov import wire
from supcov.app.bench_ceiling import ceiling_plan, pattern_problems
from supcov.app.bench_distributed import scenario_text
from supcov.app.ceiling import (Agent, Recorder, Supervisor, Template, World, _load_plan, _serve, templates_from_messages,
                                tick_of)
from supcov.app.engine import Engine
from supcov.scenario import load_scenario
from supcov.zenoh_io import open_router

TICKS = 20   # ticks 0 … 19 of the one-agent bench scenario


def engine_run(tmp_path, ticks: int):
    """(scenario path, scenario, its messages as a run puts them) of an in-process run of ``ticks`` ticks."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "n1.toml"
    path.write_text(scenario_text(1, ticks - 1), encoding="utf-8")
    sc = load_scenario(str(path))
    eng = Engine(sc, run_id="eng")
    on_wire = wire.OnTheWire(eng.keys)
    seq: Counter = Counter()
    msgs: list[tuple[str, bytes]] = []

    def tap(key, msg):
        for key, msg in on_wire(key, msg):
            msgs.append((key, wire.encode(msg, seq[key])))
            seq[key] += 1

    eng.bus.tap(tap)
    eng.run(max_ticks=ticks)
    return path, sc, msgs, eng.keys.prefix + "/"


def ceiling_run(tmp_path, mode: str, variant: str, classes: dict | None = None, stall_limit: float = 30.0):
    """Run world, supervisor, agent and recorder of a ceiling run here; (plan, counts, statuses, real counts)."""
    path, sc, msgs, prefix = engine_run(tmp_path, TICKS)
    tpl = templates_from_messages(msgs, prefix)
    templates = tmp_path / "templates.msgpack"
    templates.write_bytes(msgpack.packb(tpl, use_bin_type=True))
    run_dir = tmp_path / f"{mode}-{variant}"
    (run_dir / "counts").mkdir(parents=True)
    plan = ceiling_plan(sc, run_dir, path, templates, mode, variant, TICKS)
    del plan["processes"]["launcher"]   # no launcher here: this process hosts the router
    plan["stall_limit"] = stall_limit
    classes = {"recorder": Recorder, "supervisor-t0": Supervisor, "agent-t0-0": Agent, "world": World,
               **(classes or {})}
    with open_router() as router:
        plan["endpoint"] = router.endpoint
        (run_dir / "plan.json").write_text(json.dumps(plan), encoding="utf-8")
        loaded = _load_plan(str(run_dir / "plan.json"))

        async def main():
            return await asyncio.wait_for(asyncio.gather(*(_serve(loaded, ident, cls, signals=False)
                                                           for ident, cls in classes.items())), 120)

        statuses = dict(zip(classes, asyncio.run(main())))
    counts = {p.stem: json.loads(p.read_text()) for p in (run_dir / "counts").glob("*.json")}
    # What a distributed run puts is what the engine's bus carries but two things: the patch rides on its
    # guidance (the supervisor node attaches it), and the world ends the run with one more clock, done.
    real = {k: v["count"] for k, v in tpl.items() if not k.endswith("/patch")}
    real["world/clock"] += 1
    return plan, counts, statuses, real


def _rel(plan, counts):
    prefix = f"{plan['root']}/{plan['run_id']}/"
    return {ident: {what: {k[len(prefix):]: n for k, n in c[what].items() if not k[len(prefix):].startswith("stats/")}
                    for what in ("sent", "received")} for ident, c in counts.items()}


@pytest.mark.timeout(120)
@pytest.mark.parametrize("variant", ["null", "codec"])
def test_lockstep_ceiling_roles_put_and_receive_per_tick_what_a_run_does(tmp_path, variant):
    plan, counts, statuses, real = ceiling_run(tmp_path, "lockstep", variant)
    assert statuses == {"recorder": 0, "supervisor-t0": 0, "agent-t0-0": 0, "world": 0}
    c = _rel(plan, counts)
    # The run: clock(0 … 19) and the last one with done; state and pose of every tick; the supervisor's pose,
    # guidance and status of tick −1 (before the first) and of every tick.
    assert real["world/clock"] == TICKS + 1 and real["world/t0/0/state"] == real["agent/t0/0/pose"] == TICKS
    for key in ("supervisor/t0/pose", "supervisor/t0/status", "supervisor/t0/agent/0/guidance"):
        assert real[key] == TICKS + 1, key
    assert c["world"]["sent"] == {"world/clock": TICKS + 1, "world/t0/0/state": TICKS}
    assert c["agent-t0-0"]["sent"] == {"agent/t0/0/pose": TICKS}
    assert c["supervisor-t0"]["sent"] == {k: real[k] for k in real if k.startswith("supervisor/")}
    # An agent hears the clock, its state and its guidance; the supervisor its agent's pose and the clock.
    assert c["agent-t0-0"]["received"] == {k: real[k] for k in ("world/clock", "world/t0/0/state",
                                                                "supervisor/t0/agent/0/guidance")}
    assert c["supervisor-t0"]["received"] == {"agent/t0/0/pose": TICKS, "world/clock": TICKS + 1}
    assert c["recorder"]["received"] == {k: v for k, v in real.items() if not k.startswith("stats/")}
    assert pattern_problems(real, plan, counts, "lockstep") == []
    assert all(x["decode_errors"] == 0 for x in counts.values())
    # Each role's CPU per tick, measured between its first and last tick.
    assert all(x["cpu_ticks"] >= TICKS - 2 and x["cpu_ms_per_tick"] > 0 for x in counts.values()), counts


class SkippingAgent(Agent):
    """An agent that does not put its pose of tick 5 (and says nothing of it)."""

    def put(self, key, t, k, **kw):
        if k != 5:
            super().put(key, t, k, **kw)


@pytest.mark.timeout(120)
def test_a_ceiling_agent_that_skips_a_put_cannot_pass_for_one_that_exchanges_messages(tmp_path):
    # Lockstep: the world waits for that pose for ever, so the run stalls and fails (here after 2 s).
    plan, counts, statuses, real = ceiling_run(tmp_path / "l", "lockstep", "null", {"agent-t0-0": SkippingAgent},
                                               stall_limit=2.0)
    assert statuses["world"] == 3 and "world" in counts
    assert _rel(plan, counts)["world"]["sent"]["world/clock"] == 6   # ticks 0 … 5, stuck at 5
    # Realtime: the world goes on, but the pattern check finds the state answered by no pose.
    plan, counts, statuses, real = ceiling_run(tmp_path / "r", "realtime", "null", {"agent-t0-0": SkippingAgent})
    assert set(statuses.values()) == {0}
    problems = pattern_problems(real, plan, counts, "realtime")
    # (On a loaded machine a state may also have been superseded by the next one: then fewer are answered.)
    assert len(problems) == 1 and problems[0].startswith("agent-t0-0 answered "), problems
    # And the same run with the real ceiling agent passes.
    plan, counts, statuses, real = ceiling_run(tmp_path / "ok", "realtime", "null")
    assert set(statuses.values()) == {0}
    assert pattern_problems(real, plan, counts, "realtime") == []
    c = _rel(plan, counts)
    assert c["world"]["sent"] == {"world/clock": TICKS + 1, "world/t0/0/state": TICKS}


def test_a_null_payload_is_its_template_with_the_tick_time_and_number_in_place(tmp_path):
    _, sc, msgs, prefix = engine_run(tmp_path, 3)
    ctx = wire.WireContext.from_scenario(sc)
    from supcov.keys import Keys

    keys = Keys(run="eng")
    for key, payload in msgs:
        tpl = Template(payload)
        out = tpl.payload(12.5, 250, 7)
        kind, obj, seq = wire.decode_sample(keys, key, out, ctx)   # still a valid message of its kind
        assert (obj.t, obj.k, seq) == (12.5, 250, 7) and tick_of(out, tpl.k_off) == 250
        # Only those three fields differ from the template's message; the payload is a few bytes longer.
        _, orig, _ = wire.decode_sample(keys, key, payload, ctx)
        assert wire.encode(dataclasses.replace(obj, t=orig.t, k=orig.k), 0) == wire.encode(orig, 0), key
        assert 0 < len(out) - len(payload) <= 8, (key, len(out), len(payload))   # k and seq at 5 bytes each
