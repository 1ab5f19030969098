"""The floor of an agent process (docs/performance.md, "Round five").

Opens a router here, starts one floor process per argument (at most 4: the payloads are agents t0/0..3 of
`default`) at the same time, then the feeder.  An argument is VARIANT[+indirect][@ZENOH_RUNTIME][%PYTHONPATH].
First: python tools/agent-floor/payloads.py default /tmp/agent-floor.pkl  (FLOOR_PAYLOADS names another file)
E.g.:  python tools/agent-floor/run.py cb thread asyncio decode
"""
import json, os, subprocess, sys, time
HERE = os.path.dirname(os.path.abspath(__file__))
PAYLOADS = os.environ.get("FLOOR_PAYLOADS", "/tmp/agent-floor.pkl")
from supcov.zenoh_io import open_router
from supcov.app.bench_speed import host_reference_us
specs = []
for a in sys.argv[1:]:
    a, _, tree = a.partition("%")
    v, _, rt = a.partition("@")
    specs.append((v, rt, tree))
warm, measure = 100, 400
print("host reference µs", round(host_reference_us(), 1), "load", open("/proc/loadavg").read().split()[:3], flush=True)
with open_router() as r:
    procs = []
    for i, (variant, rt, tree) in enumerate(specs):
        env = dict(os.environ)
        if rt:
            env["ZENOH_RUNTIME"] = rt
        if tree:
            env["PYTHONPATH"] = tree
        v = variant.split("+")
        procs.append(subprocess.Popen([sys.executable, os.path.join(HERE, "floor.py"), r.endpoint, str(i), v[0], str(warm), str(measure), PAYLOADS] + v[1:], env=env, stdout=subprocess.PIPE, text=True))
    time.sleep(3)  # startup only: the measured window starts at the 100th tick
    feeder = subprocess.Popen([sys.executable, os.path.join(HERE, "feeder.py"), r.endpoint, str(len(specs)), PAYLOADS, str((warm + measure) / 20 + 10)])
    for p in procs:
        try:
            out, _ = p.communicate(timeout=120)
            print(specs[procs.index(p)][2] or "-", out.strip(), flush=True)
        except subprocess.TimeoutExpired:
            p.kill(); print("timeout", p.args)
    feeder.kill(); feeder.wait()
print("load", open("/proc/loadavg").read().split()[:3])
