"""A stand-in for the parts of a ZenohNode that a role node's handlers use, for in-process node tests:
publishers record what is put, declarations do nothing."""


class FakePublisher:
    def __init__(self):
        self.last = None
        self.payloads: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.payloads.append(payload)
        self.last = payload


class FakeNode:
    """Declarations (publishers recorded by key), republishing and the link state of a ZenohNode."""

    def __init__(self):
        self.stale, self.generation = False, 0
        self.publishers: dict[str, FakePublisher] = {}

    def subscribe(self, key, cb):
        pass

    def watch_liveliness(self, key, on_appeared, on_gone, history=True):
        pass

    def declare_token(self, key):
        return object()

    def publisher(self, key, **kw):
        return self.publishers.setdefault(key, FakePublisher())

    def republish(self, keys=None):
        return 0
