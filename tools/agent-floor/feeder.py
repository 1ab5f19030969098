"""Puts, at 20 Hz, the clock and then each agent's state and guidance (real payloads) for agents 0..n-1."""
import json, sys, time, pickle
import zenoh
ep, n, pk, seconds = sys.argv[1], int(sys.argv[2]), sys.argv[3], float(sys.argv[4])
P = pickle.load(open(pk, "rb"))
conf = zenoh.Config()
for k, v in {"mode": "client", "connect/endpoints": [ep], "listen/endpoints": [], "scouting/multicast/enabled": False}.items():
    conf.insert_json5(k, json.dumps(v))
s = zenoh.open(conf)
cong = zenoh.CongestionControl.BLOCK
pubs = [(s.declare_publisher(P["clock"][0], congestion_control=cong), P["clock"][1])]
for i in range(n):
    pubs.append((s.declare_publisher(P[i]["state"][0], congestion_control=cong), P[i]["state"][1]))
for i in range(n):
    pubs.append((s.declare_publisher(P[i]["guidance"][0], congestion_control=cong), P[i]["guidance"][1]))
t0 = time.monotonic(); k = 0
while time.monotonic() - t0 < seconds:
    for p, pl in pubs:
        p.put(pl)
    k += 1
    time.sleep(max(0.0, t0 + k * 0.05 - time.monotonic()))
for p, _ in pubs:
    p.undeclare()
s.close()
