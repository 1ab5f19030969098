"""The in-process engine's bus messages as a distributed run puts them on the wire (:class:`OnTheWire`)."""

from __future__ import annotations

import dataclasses
from typing import Any

from supcov.keys import Keys
from supcov.messages import AgentCmd, AgentPose


class OnTheWire:
    """The in-process engine's bus messages as the processes put them on the wire (recordings made from it).

    Call it with each (key, message) the engine publishes; it returns the (key, message) pairs a distributed
    run would send for it: a pose waits for the command of its tick and then goes out carrying it (wire
    schema 3: the agent node does the same); a command without a pose of its tick has nothing to ride on
    and goes nowhere; every other message as it is.
    """

    def __init__(self, keys: Keys):
        self.keys = keys
        self._held: dict[tuple[str, int], AgentPose] = {}

    def __call__(self, key: str, msg: Any) -> list[tuple[str, Any]]:
        if isinstance(msg, AgentPose) and msg.cmd is None:
            self._held[msg.team, msg.agent] = msg
            return []
        if isinstance(msg, AgentCmd):
            pose = self._held.pop((msg.team, msg.agent), None)
            if pose is None or (pose.t, pose.k) != (msg.t, msg.k):
                return []
            return [(self.keys.pose(msg.team, msg.agent), dataclasses.replace(pose, cmd=msg))]
        return [(key, msg)]
