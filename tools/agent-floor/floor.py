"""A stripped agent: one Zenoh client session, 3 subscriptions, 1 put per received state; no control work.

argv: endpoint agent variant warm measure payloads.pkl [indirect]
variants: cb (put inside the state callback, on Zenoh's thread), thread (the main thread waits on a queue),
          asyncio (an event loop woken once per state; clock and guidance queued quietly), asyncio3 (woken by
          every message), decode (asyncio, and supcov.wire decodes all 3 and encodes the pose), agentimports
          (decode, with every module an agent process imports).  ``indirect``: callbacks on threads of their
          own.  Prints one JSON line: CPU ms per tick (all threads) over ticks warm..warm+measure, memory.
"""
import json, os, sys, time, threading, pickle, collections
import zenoh

ep, agent, variant, warm, measure, pk = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), int(sys.argv[5]), sys.argv[6]
indirect = len(sys.argv) > 7 and sys.argv[7] == "indirect"
P = pickle.load(open(pk, "rb"))
me = P[agent]
conf = zenoh.Config()
for k, v in {"mode": "client", "connect/endpoints": [ep], "listen/endpoints": [], "scouting/multicast/enabled": False}.items():
    conf.insert_json5(k, json.dumps(v))
if variant in ("decode", "agentimports"):
    from supcov import wire
    from supcov.keys import Keys
    from supcov.scenario import load_scenario
    sc = load_scenario("default")
    ctx = wire.WireContext.from_scenario(sc)
    keys = Keys(run="floor")
    pose_obj, _ = wire.decode("pose", me["pose"][1], ctx)
if variant == "agentimports":
    import agent.node  # noqa: F401  everything an agent process imports
    import supcov.node  # noqa: F401
    variant = "decode"

s = zenoh.open(conf)
pub = s.declare_publisher(me["pose"][0])
pose_payload = me["pose"][1]
n = 0
marks = {}
done = threading.Event()
seq = 0

def mark():
    global n
    n += 1
    if n == warm:
        marks["a"] = (time.process_time(), time.monotonic())
    elif n == warm + measure:
        marks["b"] = (time.process_time(), time.monotonic())
        done.set()

def handler(f):
    return zenoh.handlers.Callback(f, indirect=indirect)

subs = []
if variant == "cb":
    def on_state(sample):
        pub.put(pose_payload)
        mark()
    subs.append(s.declare_subscriber(me["state"][0], handler(on_state)))
    subs.append(s.declare_subscriber(P["clock"][0], handler(lambda sample: bytes(sample.payload))))
    subs.append(s.declare_subscriber(me["guidance"][0], handler(lambda sample: bytes(sample.payload))))
    done.wait()
elif variant == "thread":
    import queue
    q = queue.SimpleQueue(); quiet = collections.deque()
    subs.append(s.declare_subscriber(me["state"][0], handler(lambda sample: q.put(bytes(sample.payload)))))
    subs.append(s.declare_subscriber(P["clock"][0], handler(lambda sample: quiet.append(bytes(sample.payload)))))
    subs.append(s.declare_subscriber(me["guidance"][0], handler(lambda sample: quiet.append(bytes(sample.payload)))))
    while not done.is_set():
        q.get(); quiet.clear()
        pub.put(pose_payload); mark()
else:
    import asyncio
    loop = None
    box = collections.deque()
    waiter = [None]
    lock = threading.Lock()

    def wake(f):
        if not f.done():
            f.set_result(None)

    def push(key, wakes):
        def cb(sample):
            with lock:
                box.append((key, bytes(sample.payload)))
                if (wakes or variant == "asyncio3") and waiter[0] is not None:
                    f, waiter[0] = waiter[0], None
                    loop.call_soon_threadsafe(wake, f)
        return cb

    async def main():
        global loop
        loop = asyncio.get_running_loop()
        subs.append(s.declare_subscriber(me["state"][0], handler(push(me["state"][0], True))))
        subs.append(s.declare_subscriber(P["clock"][0], handler(push(P["clock"][0], False))))
        subs.append(s.declare_subscriber(me["guidance"][0], handler(push(me["guidance"][0], False))))
        pending = 0
        seqn = 0
        while not done.is_set():
            with lock:
                items = list(box); box.clear()
                if not items:
                    f = waiter[0] = loop.create_future()
            if not items:
                await f
                continue
            for key, payload in items:
                if variant == "decode":
                    wire.decode_sample(keys, key, payload, ctx)
                if key == me["state"][0]:
                    pending += 1
            while pending:
                pending -= 1
                if variant == "decode":
                    seqn += 1
                    pub.put(wire.encode(pose_obj, seqn))
                else:
                    pub.put(pose_payload)
                mark()
    asyncio.run(main())

def status():
    d = {}
    for line in open("/proc/self/status"):
        k, _, v = line.partition(":")
        if k in ("VmRSS", "VmHWM", "Threads"):
            d[k] = int(v.split()[0])
    for line in open("/proc/self/smaps_rollup"):
        k, _, v = line.partition(":")
        if k in ("Pss", "Private_Clean", "Private_Dirty"):
            d[k] = int(v.split()[0])
    return d

st = status()
(c0, w0), (c1, w1) = marks["a"], marks["b"]
print(json.dumps({"variant": sys.argv[3] + ("-indirect" if indirect else ""), "rt": os.environ.get("ZENOH_RUNTIME", ""),
                  "cpu_ms_per_tick": (c1 - c0) * 1e3 / measure, "hz": measure / (w1 - w0),
                  "rss_mb": st["VmRSS"] / 1024, "hwm_mb": st["VmHWM"] / 1024, "pss_mb": st["Pss"] / 1024,
                  "private_mb": (st["Private_Clean"] + st["Private_Dirty"]) / 1024, "threads": st["Threads"]}), flush=True)
for x in subs:
    x.undeclare()
pub.undeclare()
s.close()
