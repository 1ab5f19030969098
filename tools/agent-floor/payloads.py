"""Real payloads for the floor harness: clock, and per agent its state, guidance (with the supervisor's pose and
its patch attached, as the supervisor node sends it) and pose, from tick 60 of an engine run.  argv: scenario out.pkl"""
import dataclasses, pickle, sys
from supcov.scenario import load_scenario
from supcov.app.engine import Engine
from supcov.keys import Keys
from supcov import wire
from supcov.messages import Guidance, Patch, SupervisorPose, AgentState, Clock

sc = load_scenario(sys.argv[1])
e = Engine(sc, run_id="floor")
got = {}
def tap(key, msg):
    got.setdefault(type(msg).__name__, {})[getattr(msg, "team", None), getattr(msg, "agent", None)] = msg
e.bus.tap(lambda key, msg: tap(key, msg))
for s in e.supervisors:
    s.initial().publish(e.bus.publish, e.keys)
for _ in range(61):
    e.tick()
keys = Keys(run="floor")
out = {"clock": (keys.clock(), wire.encode(got["Clock"][None, None], 1))}
sp = got["SupervisorPose"]["t0", None]
for (team, i), st in got["AgentState"].items():
    g = got["Guidance"][team, i]
    p = got["Patch"].get((team, i))
    g = dataclasses.replace(g, sup_p=tuple(map(float, sp.p)), sup_v=tuple(map(float, sp.v)), patch=p if p is not None and p.k == g.k else None)
    out[i] = {"state": (keys.state(team, i), wire.encode(st, 1)), "guidance": (keys.guidance(team, i), wire.encode(g, 1)),
              "pose": (keys.pose(team, i), wire.encode(dataclasses.replace(got["AgentPose"][team, i], cmd=got["AgentCmd"][team, i]), 1))}
    print(i, {k: len(v[1] or b"") for k, v in out[i].items()}, "patch", p is not None and p.k == g.k)
pickle.dump(out, open(sys.argv[2], "wb"))
