"""What Zenoh's access control really does in our client star (measured; the ACL generator relies on it).

A real router on mutual TLS with a small ACL, two client identities.  Absence of data is
never concluded from a wait: after the puts under test the publisher puts once on a sentinel
key both may use, and the subscriber's view is read when that sentinel has arrived (one
publisher session, one path: in order).  Only "not matched" is concluded from a bounded wait.

The subscriber callbacks are direct (``indirect=False``): zenoh-python otherwise runs each
subscriber's Python callback on a thread of its own, so under load the sentinel's callback can
run before the callbacks of samples that arrived ahead of it (measured: 3 runs in 10 with four
CPU hogs saw the sentinel first).  Direct callbacks run on the link's receiving thread, in
arrival order.
"""

import threading

import pytest
import zenoh

from supcov.security.certs import write_certs
from supcov.zenoh_io import ZenohArgs, make_config, open_router

K, SENTINEL, TOKEN, OK_TOKEN = "r/a/x", "r/a/sentinel", "r/alive/w", "r/alive/ok"


def rule(rid, msgs, flow, keys):
    return {"id": rid, "permission": "allow", "flows": [flow], "messages": msgs, "key_exprs": keys}


def acl(pub_rules, sub_rules):
    # Both may always use the sentinel key and the OK token.
    pub_rules = [*pub_rules, rule("p-s", ["put"], "ingress", [SENTINEL]),
                 rule("p-sm", ["declare_subscriber"], "egress", [SENTINEL]),
                 rule("p-ok", ["liveliness_token"], "ingress", [OK_TOKEN])]
    sub_rules = [*sub_rules, rule("s-s", ["declare_subscriber"], "ingress", [SENTINEL]),
                 rule("s-sr", ["put"], "egress", [SENTINEL])]
    return {"enabled": True, "default_permission": "deny", "rules": [*pub_rules, *sub_rules],
            "subjects": [{"id": "pub", "cert_common_names": ["pub"]}, {"id": "sub", "cert_common_names": ["sub"]}],
            "policies": [{"rules": [r["id"] for r in pub_rules], "subjects": ["pub"]},
                         {"rules": [r["id"] for r in sub_rules], "subjects": ["sub"]}]}


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    write_certs(d, ["pub", "sub"])
    return str(d)


def client(router, certs, name):
    return zenoh.open(make_config(ZenohArgs(mode="client", connect=[router.endpoint], certs=certs, identity=name)))


def deliveries(certs, pub_rules, sub_rules, sub_key, n=5):
    """(matched, received on K) for n puts on K, read once the sentinel arrived."""
    got, sentinel = [], threading.Event()

    def on(sample):
        (sentinel.set() if str(sample.key_expr) == SENTINEL else got.append(1))

    with open_router(args=ZenohArgs(certs=certs, access_control=acl(pub_rules, sub_rules))) as router:
        s = client(router, certs, "sub")
        p = client(router, certs, "pub")
        try:
            subs = [s.declare_subscriber(key, zenoh.handlers.Callback(on, indirect=False))
                    for key in (sub_key, SENTINEL)]  # held until the answer is read
            pub, spub = p.declare_publisher(K), p.declare_publisher(SENTINEL)
            s_matched, k_matched = threading.Event(), threading.Event()
            spub.declare_matching_listener(lambda st: st.matching and s_matched.set())
            pub.declare_matching_listener(lambda st: st.matching and k_matched.set())
            assert s_matched.wait(10) or spub.matching_status.matching, "sentinel never matched"
            # Declarations reach the publisher one by one (seen under load): give K's a bounded
            # while. Where it is denied this wait runs out; the delivery count below does not
            # depend on it (it is read once the sentinel, put after K's messages, has arrived).
            is_matched = k_matched.wait(3) or pub.matching_status.matching
            for _ in range(n):
                pub.put(b"x")
            spub.put(b"s")
            assert sentinel.wait(10), "sentinel lost"
            del subs
            return is_matched, len(got)
        finally:
            p.close()
            s.close()


PUB_PUT = rule("pp", ["put"], "ingress", [K])
PUB_TOLD = rule("pt", ["declare_subscriber"], "egress", [K])
SUB_DECL = rule("sd", ["declare_subscriber"], "ingress", [K])
SUB_RECV = rule("sr", ["put"], "egress", [K])


@pytest.mark.timeout(60)
def test_exact_key_rules_in_both_directions_deliver_everything(certs):
    assert deliveries(certs, [PUB_PUT, PUB_TOLD], [SUB_DECL, SUB_RECV], K) == (True, 5)


@pytest.mark.timeout(60)
def test_a_publisher_not_told_of_the_subscriber_sends_nothing(certs):
    # Clients filter on the writer's side: without egress declare_subscriber, no match, no data.
    assert deliveries(certs, [PUB_PUT], [SUB_DECL, SUB_RECV], K) == (False, 0)


@pytest.mark.timeout(60)
def test_a_wildcard_subscription_is_not_covered_by_exact_key_rules(certs):
    assert deliveries(certs, [PUB_PUT, PUB_TOLD], [SUB_DECL, SUB_RECV], "r/*/x") == (False, 0)


@pytest.mark.timeout(60)
def test_the_router_drops_puts_the_publisher_may_not_make(certs):
    # Told of the subscriber (so the client sends), but no ingress put: the router drops them.
    assert deliveries(certs, [PUB_TOLD], [SUB_DECL, SUB_RECV], K) == (True, 0)


@pytest.mark.timeout(60)
def test_the_router_sends_only_what_the_subscriber_may_receive(certs):
    assert deliveries(certs, [PUB_PUT, PUB_TOLD], [SUB_DECL], K)[1] == 0


def tokens_seen(certs, pub_rules, sub_rules, wait=30.0):
    """Tokens the watcher saw, read once the OK token (declared last, one session: in order) arrived;
    None if it did not within ``wait`` s.  Two TLS clients and a router get their handshakes and the
    liveliness declarations through in well under a second on a quiet machine, and were seen to need
    more than 5 s beside CPU hogs: the wait for a token that must come is long, and ends when it comes."""
    seen, ok = set(), threading.Event()

    def on(sample):
        if sample.kind == zenoh.SampleKind.PUT:
            seen.add(str(sample.key_expr))
            if str(sample.key_expr) == OK_TOKEN:
                ok.set()

    with open_router(args=ZenohArgs(certs=certs, access_control=acl(pub_rules, sub_rules))) as router:
        s = client(router, certs, "sub")
        p = client(router, certs, "pub")
        try:
            # Hold every handle until the answer is read: zenoh undeclares a dropped token at once,
            # so a watcher whose declaration reached the router after that would see nothing
            # (measured: 1 run in 40 beside CPU hogs, and every run when the tokens came first).
            held = [s.liveliness().declare_subscriber("r/alive/**", on, history=True),
                    p.liveliness().declare_token(TOKEN), p.liveliness().declare_token(OK_TOKEN)]
            found = seen if ok.wait(wait) else None
            del held
            return found
        finally:
            p.close()
            s.close()


WATCH = rule("w", ["declare_liveliness_subscriber"], "ingress", ["r/alive/**"])
SEEN = rule("ws", ["liveliness_token"], "egress", ["r/alive/**"])


@pytest.mark.timeout(120)  # three routers and six TLS clients on a loaded machine
def test_liveliness_holder_needs_its_token_and_watcher_its_pattern(certs):
    own = rule("t", ["liveliness_token"], "ingress", [TOKEN])
    assert tokens_seen(certs, [own], [WATCH, SEEN]) == {TOKEN, OK_TOKEN}
    assert tokens_seen(certs, [], [WATCH, SEEN]) == {OK_TOKEN}  # a token in a name it does not own
    # A watcher without egress sees nothing: absence concluded from a bounded wait (the one thing that must
    # be; a token late beyond it would let this pass, never fail).
    assert tokens_seen(certs, [own], [WATCH], wait=5.0) is None
