"""Export a supcov recording as an MCAP file that Foxglove opens with no extension.

Foxglove cannot decode msgpack, so the export is a second MCAP file whose channels
are JSON (``message_encoding="json"``) with JSON schemas (``schema_encoding="jsonschema"``):
Foxglove's well-known schemas for the 3D panel, and two small supcov schemas of plain
numbers for the Plot panel.  Topics (schema):

- ``/scene/domain`` (foxglove.SceneUpdate): the domain outline and holes, once.
- ``/scene/agents`` (foxglove.SceneUpdate): per agent a body sphere coloured by mode, a
  heading arrow, the control point, the sensing disk of radius R (opacity ∝ sensing), a
  label, and a line to the deployment target while deployed.
- ``/scene/supervisors`` (foxglove.SceneUpdate): per team the supervisor with its r_p
  (grey) and R_p (red) circles; sent again only when the supervisor moves.
- ``/poses/<team>`` (foxglove.PosesInFrame): the team's control points with heading.
- ``/tf`` (foxglove.FrameTransforms): ``world`` → ``<team>/<i>`` (agent body centre and
  heading) and ``world`` → ``<team>/supervisor``, to follow a robot in the 3D panel.
- ``/coverage`` (foxglove.Grid): coverage level Q, field ``q`` (float32; NaN where φ = 0),
  rebuilt from the recorded poses exactly as a supervisor integrates them.
- ``/status/<team>`` (supcov.TeamStatus): covered fraction, e, agents per mode, done,
  lost, every tick.
- ``/agent/<team>/<i>`` (supcov.AgentStatus): x, y, θ, mode, γ, sensing, ℓ̂, |u|.

Everything is in the frame ``world`` (the scenario's coordinates, m; z up).  Time base
(the same in the live view, :mod:`supcov.viewer`): every message of a tick is stamped
with one wall-clock time, ns since 1970 UTC — here the recording's log time of the tick
(the latest receive time among its source messages), live the time the view had the
tick complete.  That time is the message's ``log_time`` and ``publish_time`` *and* its
``timestamp`` fields, so Foxglove's timeline, plots and 3D panel agree; the simulation
time is the ``t`` field of the status schemas and the ``t``/``k`` metadata of each agent
entity.  Scenes, poses, transforms and agent scalars are written at ``scene_rate_hz``, the
grid at ``grid_rate_hz`` (simulated seconds; both always include the last tick).  The
schemas are written here from Foxglove's published schema definitions (field names,
types, enum values; every field required).

Pure of Zenoh: reads with :mod:`supcov.mcap_io` (plus a fast chunk reader), decodes
with :mod:`supcov.wire`.
"""

from __future__ import annotations

import base64
import bisect
import functools
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from mcap.writer import CompressionType, Writer

from supcov import wire
from supcov.analysis.figures import accumulate
from supcov.analysis.log import RunArrays, RunLog
from supcov.analysis.recording import scenario_from_metadata
from supcov.field import q_of_a
from supcov.invalid import peek
from supcov.mcap_io import (
    LIBRARY,
    FileOrderReader,
    read_metadata,
)
from supcov.messages import AgentPose, Guidance, Status, SupervisorPose
from supcov.scenario import Scenario, make_grid, make_importance
from supcov.transition import Mode

__all__ = ["SCHEMAS", "AgentView", "ExportStats", "Frames", "export_foxglove", "view_of_pose"]

FRAME = "world"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"

# ---------------------------------------------------------------------------
# JSON schemas.  Foxglove recognises a schema by its name; the bodies follow its
# published definitions (every field listed, all of them required).

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_UINT = {"type": "integer", "minimum": 0}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_BYTES = {"type": "string", "contentEncoding": "base64"}


def _obj(title: str, props: dict[str, Any], description: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"title": title, "type": "object", "properties": props, "required": list(props)}
    if description:
        out["description"] = description
    return out


def _arr(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


def _enum(title: str, names: list[str]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


def _num(description: str) -> dict[str, Any]:
    return {"type": "number", "description": description}


_TIME = _obj("time", {"sec": _UINT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_DURATION = _obj("duration", {"sec": _INT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_XYZ = {"x": _NUM, "y": _NUM, "z": _NUM}
_VECTOR2 = _obj("foxglove.Vector2", {"x": _NUM, "y": _NUM})
_VECTOR3 = _obj("foxglove.Vector3", _XYZ)
_POINT3 = _obj("foxglove.Point3", _XYZ)
_QUATERNION = _obj("foxglove.Quaternion", {**_XYZ, "w": _NUM})
_POSE = _obj("foxglove.Pose", {"position": _VECTOR3, "orientation": _QUATERNION})
_COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_KEY_VALUE = _obj("foxglove.KeyValuePair", {"key": _STR, "value": _STR})

_ARROW = _obj("foxglove.ArrowPrimitive", {"pose": _POSE, "shaft_length": _NUM, "shaft_diameter": _NUM,
                                          "head_length": _NUM, "head_diameter": _NUM, "color": _COLOR})
_CUBE = _obj("foxglove.CubePrimitive", {"pose": _POSE, "size": _VECTOR3, "color": _COLOR})
_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VECTOR3, "color": _COLOR})
_CYLINDER = _obj("foxglove.CylinderPrimitive", {"pose": _POSE, "size": _VECTOR3, "bottom_scale": _NUM,
                                                "top_scale": _NUM, "color": _COLOR})
_LINE_TYPES = ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]
_LINE = _obj("foxglove.LinePrimitive", {
    "type": _enum("foxglove.LineType", _LINE_TYPES), "pose": _POSE, "thickness": _NUM, "scale_invariant": _BOOL,
    "points": _arr(_POINT3), "color": _COLOR, "colors": _arr(_COLOR), "indices": _arr(_UINT)})
_TRIANGLES = _obj("foxglove.TriangleListPrimitive", {"pose": _POSE, "points": _arr(_POINT3), "color": _COLOR,
                                                     "colors": _arr(_COLOR), "indices": _arr(_UINT)})
_TEXT = _obj("foxglove.TextPrimitive", {"pose": _POSE, "billboard": _BOOL, "font_size": _NUM,
                                        "scale_invariant": _BOOL, "color": _COLOR, "text": _STR})
_MODEL = _obj("foxglove.ModelPrimitive", {"pose": _POSE, "scale": _VECTOR3, "color": _COLOR, "override_color": _BOOL,
                                          "url": _STR, "media_type": _STR, "data": _BYTES})
_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": _TIME, "frame_id": _STR, "id": _STR, "lifetime": _DURATION, "frame_locked": _BOOL,
    "metadata": _arr(_KEY_VALUE), "arrows": _arr(_ARROW), "cubes": _arr(_CUBE), "spheres": _arr(_SPHERE),
    "cylinders": _arr(_CYLINDER), "lines": _arr(_LINE), "triangles": _arr(_TRIANGLES), "texts": _arr(_TEXT),
    "models": _arr(_MODEL)})
_DELETION = _obj("foxglove.SceneEntityDeletion", {
    "timestamp": _TIME, "type": _enum("foxglove.SceneEntityDeletionType", ["MATCHING_ID", "ALL"]), "id": _STR})
_NUMERIC_TYPES = ["UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "FLOAT32", "FLOAT64"]
_PACKED_FIELD = _obj("foxglove.PackedElementField", {
    "name": _STR, "offset": _UINT, "type": _enum("foxglove.NumericType", _NUMERIC_TYPES)})
_FRAME_TRANSFORM = _obj("foxglove.FrameTransform", {
    "timestamp": _TIME, "parent_frame_id": _STR, "child_frame_id": _STR, "translation": _VECTOR3,
    "rotation": _QUATERNION})

_MODE_COUNTS = _obj("modes", {m.name.lower(): {"type": "integer", "minimum": 0} for m in Mode},
                    "agents of the team in each mode")

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.SceneUpdate": _obj("foxglove.SceneUpdate", {"deletions": _arr(_DELETION), "entities": _arr(_ENTITY)},
                                 "An update to the entities displayed in a 3D scene"),
    "foxglove.Grid": _obj("foxglove.Grid", {
        "timestamp": _TIME, "frame_id": _STR, "pose": _POSE, "column_count": _UINT, "cell_size": _VECTOR2,
        "row_stride": _UINT, "cell_stride": _UINT, "fields": _arr(_PACKED_FIELD), "data": _BYTES},
        "A 2D grid of data"),
    "foxglove.PosesInFrame": _obj("foxglove.PosesInFrame", {"timestamp": _TIME, "frame_id": _STR,
                                                            "poses": _arr(_POSE)},
                                  "An array of timestamped poses for an object or reference frame in 3D space"),
    "foxglove.FrameTransforms": _obj("foxglove.FrameTransforms", {"transforms": _arr(_FRAME_TRANSFORM)},
                                     "An array of FrameTransform messages"),
    "supcov.TeamStatus": _obj("supcov.TeamStatus", {
        "timestamp": _TIME, "t": _num("simulation time, s"), "k": _INT, "team": _STR,
        "covered_fraction": _num("φ-weighted share of the domain with Q ≥ C*, -"),
        "e": _num("coverage error, m²"), "modes": _MODE_COUNTS, "done": _BOOL,
        "lost": {"type": "integer", "minimum": 0, "description": "agents declared lost"}},
        "A team's status as its supervisor published it"),
    "supcov.AgentStatus": _obj("supcov.AgentStatus", {
        "timestamp": _TIME, "t": _num("simulation time, s"), "k": _INT, "team": _STR, "agent": _UINT,
        "x": _num("control point x, m"), "y": _num("control point y, m"), "theta": _num("heading, rad"),
        "mode": {"type": "integer", "minimum": 1, "maximum": 5, "description": "1 coverage … 5 done"},
        "mode_name": _STR, "gamma": _num("blend weight γ, -"), "sense": _num("sensing intensity, -"),
        "lhat": {"type": ["number", "null"], "description": "normalised local potential ℓ̂ (null: not evaluated)"},
        "speed": _num("|u|, commanded control-point speed before saturation, m/s")},
        "One agent's pose message as plain numbers"),
}

# Strong hues matching the pale mode fills of the figures.
MODE_RGB = {Mode.COVERAGE: (0.17, 0.63, 0.17), Mode.TO_TRACKING: (1.0, 0.5, 0.05), Mode.TRACKING: (0.12, 0.47, 0.71),
            Mode.TO_COVERAGE: (0.58, 0.40, 0.74), Mode.DONE: (0.5, 0.5, 0.5)}
TEAM_RGB = [(0.12, 0.47, 0.71), (0.84, 0.15, 0.16), (0.17, 0.63, 0.17), (0.58, 0.40, 0.74), (0.55, 0.34, 0.29)]


# ---------------------------------------------------------------------------
# Message builders (plain dicts; json.dumps at the end).

def stamp(ns: int) -> dict[str, int]:
    """A wall-clock time (ns since 1970 UTC, ≥ 0: the time base of export and live view) as a Foxglove time."""
    ns = max(0, int(ns))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


_ZERO_DURATION = {"sec": 0, "nsec": 0}
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def _r(x: float) -> float:
    # 0.1 mm is far below anything drawn; shorter numbers keep the JSON small.
    return round(float(x), 4)


def _yaw(theta: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": round(math.sin(theta / 2), 6), "w": round(math.cos(theta / 2), 6)}


def _pose(x: float, y: float, z: float = 0.0, theta: float | None = None) -> dict[str, Any]:
    return {"position": {"x": _r(x), "y": _r(y), "z": _r(z)},
            "orientation": _IDENTITY if theta is None else _yaw(theta)}


def _colour(rgb: tuple[float, float, float], a: float = 1.0) -> dict[str, float]:
    return {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": round(a, 3)}


def _point(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": _r(x), "y": _r(y), "z": _r(z)}


def _line(points, rgb: tuple[float, float, float], *, loop: bool = False, thickness: float = 2.0,
          a: float = 1.0, at: tuple[float, float] = (0.0, 0.0)) -> dict[str, Any]:
    """A line of ``thickness`` screen pixels through ``points`` (relative to ``at``, m)."""
    return {"type": 1 if loop else 0, "pose": _pose(*at), "thickness": thickness, "scale_invariant": True,
            "points": list(points), "color": _colour(rgb, a), "colors": [], "indices": []}


@functools.lru_cache(maxsize=16)
def _circle(r: float, z: float, n: int = 72) -> tuple[dict[str, float], ...]:
    """Points of a circle of radius ``r`` (m) around the origin: place it with the line's pose (built once)."""
    return tuple(_point(r * math.cos(2 * math.pi * i / n), r * math.sin(2 * math.pi * i / n), z) for i in range(n))


def _text(x: float, y: float, z: float, text: str, rgb=(0.1, 0.1, 0.1)) -> dict[str, Any]:
    return {"pose": _pose(x, y, z), "billboard": True, "font_size": 12.0, "scale_invariant": True,
            "color": _colour(rgb), "text": text}


def _entity(ts: dict[str, int], eid: str, **prims: list) -> dict[str, Any]:
    out: dict[str, Any] = {"timestamp": ts, "frame_id": FRAME, "id": eid, "lifetime": _ZERO_DURATION,
                           "frame_locked": False, "metadata": prims.pop("metadata", [])}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        out[kind] = prims.pop(kind, [])
    assert not prims, prims
    return out


def _mode(value: int) -> Mode | None:
    """The Mode of a mode number; None for 0 (no sample) or anything unknown."""
    try:
        return Mode(value)
    except ValueError:
        return None


def _kv(**items: object) -> list[dict[str, str]]:
    return [{"key": k, "value": str(v)} for k, v in items.items()]


def domain_entity(sc: Scenario, ts: dict[str, int]) -> dict[str, Any]:
    """Outline of the domain (polygon, or the grid box) and its holes."""
    x0, y0, x1, y1 = sc.domain.bounds
    outer = sc.domain.polygon or ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
    lines = [_line([_point(x, y, 0.02) for x, y in outer], (0.2, 0.2, 0.2), loop=True)]
    lines += [_line([_point(x, y, 0.02) for x, y in hole], (0.2, 0.2, 0.2), loop=True) for hole in sc.domain.holes]
    return _entity(ts, "domain", lines=lines, metadata=_kv(scenario=sc.name, cell_m=sc.domain.cell))


@dataclass
class AgentView:
    """What one agent's scene entity shows at one tick."""

    k: int              # tick
    t: float            # simulation time, s
    team: str
    agent: int
    team_index: int
    x: float            # control point, m
    y: float
    theta: float        # rad
    mode: int
    gamma: float
    sense: float
    lhat: float
    target: tuple[float, float] | None
    speed: float = 0.0  # |u|, m/s


def view_of_pose(team_index: int, pose: AgentPose, target: tuple[float, float] | None) -> AgentView:
    """The :class:`AgentView` of an agent's pose message (the live view builds its scene from these)."""
    u = np.asarray(pose.u, dtype=float)
    speed = float(np.hypot(u[0], u[1])) if np.isfinite(u).all() else 0.0
    return AgentView(pose.k, float(pose.t), pose.team, pose.agent, team_index, float(pose.p[0]), float(pose.p[1]),
                     float(pose.theta), int(pose.mode), float(pose.gamma), float(pose.sense), float(pose.lhat),
                     target, speed)


def agent_entity(sc: Scenario, ts: dict[str, int], a: AgentView, disks: bool) -> dict[str, Any]:
    """Body sphere (mode colour) at the body centre, heading arrow through the control point, control-point dot,
    sensing disk of radius R (opacity ∝ sensing), label, and a line to the target while deployed."""
    d, L, R = sc.robot.body_diameter, sc.robot.look_ahead, sc.sensor.R
    c, s = math.cos(a.theta), math.sin(a.theta)
    bx, by = a.x - L * c, a.y - L * s            # body centre: the control point is L ahead of it
    mode = _mode(a.mode)
    rgb = MODE_RGB.get(mode, (0.0, 0.0, 0.0))
    team_rgb = TEAM_RGB[a.team_index % len(TEAM_RGB)]
    prims: dict[str, list] = {
        "spheres": [{"pose": _pose(bx, by, d / 2), "size": {"x": d, "y": d, "z": d}, "color": _colour(rgb)},
                    {"pose": _pose(a.x, a.y, d / 2), "size": {"x": _r(d / 3), "y": _r(d / 3), "z": _r(d / 3)},
                     "color": _colour((0.0, 0.0, 0.0))}],
        "arrows": [{"pose": _pose(bx, by, d / 2, a.theta), "shaft_length": L + d / 4, "shaft_diameter": d / 4,
                    "head_length": d / 2, "head_diameter": d / 2, "color": _colour(rgb)}],
        "texts": [_text(a.x, a.y, d + 0.6, f"{a.team}/{a.agent}")],
    }
    if disks and a.sense > 0:
        prims["cylinders"] = [{"pose": _pose(a.x, a.y, 0.01), "size": {"x": 2 * R, "y": 2 * R, "z": 0.02},
                               "bottom_scale": 1.0, "top_scale": 1.0,
                               "color": _colour(team_rgb, 0.25 * min(1.0, a.sense))}]
    if a.target is not None and a.mode in (Mode.TO_TRACKING, Mode.TRACKING):
        prims["lines"] = [_line([_point(a.x, a.y, 0.05), _point(*a.target, 0.05)], rgb, thickness=1.5)]
    lhat = "-" if math.isnan(a.lhat) else f"{a.lhat:.4g}"
    prims["metadata"] = _kv(k=a.k, t=f"{a.t:.6g}", mode=mode.name if mode is not None else str(a.mode),
                            gamma=f"{a.gamma:.4g}", sense=f"{a.sense:.4g}", lhat=lhat)
    return _entity(ts, f"{a.team}/{a.agent}", **prims)


def supervisor_entity(sc: Scenario, ts: dict[str, int], team: str, team_index: int, p: np.ndarray) -> dict[str, Any]:
    """Supervisor cube, its r_p (grey) and R_p (red) circles, and the team name."""
    x, y = float(p[0]), float(p[1])
    rgb = TEAM_RGB[team_index % len(TEAM_RGB)]
    lines = [_line(_circle(sc.proximity.r_p, 0.03), (0.45, 0.45, 0.45), loop=True, thickness=1.0, at=(x, y)),
             _line(_circle(sc.proximity.R_p, 0.03), (0.84, 0.15, 0.16), loop=True, thickness=1.0, at=(x, y))]
    return _entity(ts, f"{team}/supervisor",
                   cubes=[{"pose": _pose(x, y, 0.3), "size": {"x": 0.6, "y": 0.6, "z": 0.6}, "color": _colour(rgb)}],
                   lines=lines, texts=[_text(x, y, 1.2, f"supervisor {team}")])


def grid_message(sc: Scenario, ts: dict[str, int], q: np.ndarray) -> dict[str, Any]:
    """Q on the grid as float32 (row i = y, column j = x: Foxglove's row-major, bottom row first)."""
    grid = make_grid(sc)
    data = np.ascontiguousarray(q, dtype="<f4")
    return {"timestamp": ts, "frame_id": FRAME, "pose": _pose(grid.x0, grid.y0),
            "column_count": grid.nx, "cell_size": {"x": grid.h, "y": grid.h},
            "row_stride": 4 * grid.nx, "cell_stride": 4,
            "fields": [{"name": "q", "offset": 0, "type": _NUMERIC_TYPES.index("FLOAT32")}],
            "data": base64.b64encode(data.tobytes()).decode("ascii")}


def _transform(ts: dict[str, int], child: str, x: float, y: float, theta: float) -> dict[str, Any]:
    return {"timestamp": ts, "parent_frame_id": FRAME, "child_frame_id": child,
            "translation": {"x": _r(x), "y": _r(y), "z": 0.0}, "rotation": _yaw(theta)}


def _mode_counts(modes: dict[int, int]) -> dict[str, int]:
    return {m.name.lower(): int(modes.get(int(m), 0)) for m in Mode}


def team_status(ts: dict[str, int], st: Status) -> dict[str, Any]:
    return {"timestamp": ts, "t": st.t, "k": st.k, "team": st.team, "covered_fraction": st.covered_fraction,
            "e": st.e, "modes": _mode_counts(st.modes), "done": st.done, "lost": len(st.lost)}


def agent_status(ts: dict[str, int], a: AgentView) -> dict[str, Any]:
    mode = _mode(a.mode)
    name = mode.name.lower() if mode is not None else ""
    return {"timestamp": ts, "t": a.t, "k": a.k, "team": a.team, "agent": a.agent, "x": a.x, "y": a.y,
            "theta": a.theta, "mode": a.mode, "mode_name": name, "gamma": a.gamma, "sense": a.sense,
            "lhat": None if math.isnan(a.lhat) else a.lhat, "speed": a.speed}


# ---------------------------------------------------------------------------
# Reading the recording.

@dataclass
class _Collected:
    sc: Scenario
    meta: dict[str, dict[str, str]]
    log: RunLog
    log_ns: dict[int, int]              # tick → latest log time among its decoded messages, ns
    statuses: dict[str, dict[int, Status]]
    sup_poses: dict[str, dict[int, SupervisorPose]]
    messages: int = 0
    undecodable: int = 0


def _collect(path: Path, scene_stride: int) -> _Collected:
    """Decode what the export shows: every pose, status and supervisor pose; guidance only at scene ticks
    (decoding is the expensive part, and targets are drawn only there)."""
    meta = read_metadata(path)
    sc, keys = scenario_from_metadata(path, meta)
    ctx = wire.WireContext.from_scenario(sc)
    out = _Collected(sc=sc, meta=meta, log=RunLog(sc), log_ns={}, statuses={}, sup_poses={})
    kinds: dict[str, str | None] = {}
    wanted = {"pose", "status", "supervisor_pose", "guidance"}
    sparse = {"guidance"}   # the most numerous after poses, and only drawn (as targets) at scene ticks

    def want(key: str) -> bool:
        kind = kinds.get(key, "?")
        if kind == "?":
            info = wire.kind_of_key(keys, key)
            kind = kinds[key] = info.kind if info is not None and info.kind in wanted else None
        return kind is not None

    reader = FileOrderReader(path, want)
    for key, payload, log_ns in reader:
        kind = kinds[key]
        if kind in sparse and not _tick_is_scene(payload, scene_stride):
            continue
        try:
            _, obj, _ = wire.decode_sample(keys, key, payload, ctx)
        except wire.WireError:
            out.undecodable += 1
            continue
        if obj.k >= 0:
            out.log_ns[obj.k] = max(out.log_ns.get(obj.k, 0), log_ns)
        if isinstance(obj, (AgentPose, Guidance)):
            out.log.add(key, obj)
        elif isinstance(obj, Status):
            if obj.k >= 0:
                out.statuses.setdefault(obj.team, {})[obj.k] = obj
        elif isinstance(obj, SupervisorPose):
            out.sup_poses.setdefault(obj.team, {})[obj.k] = obj
    out.messages = reader.total
    return out


def _tick_is_scene(payload: bytes, stride: int) -> bool:
    """Peek at the tick of a payload without the full decode (the envelope's ``k``; bad payloads pass,
    so the codec still counts them)."""
    if stride <= 1:
        return True
    m = peek(payload)   # within the codec's limits: a stranger's recorded garbage is not unpacked whole
    k = m.get("k") if m is not None else None
    return not isinstance(k, int) or k % stride == 0 or k < 0


# ---------------------------------------------------------------------------
# Writing.

@dataclass(frozen=True)
class ExportStats:
    """What :func:`export_foxglove` wrote."""

    src_messages: int       # messages read from the recording
    undecodable: int        # of those, rejected by the wire codec (skipped)
    ticks: int              # ticks with at least one pose
    t_start: float          # sim time of the first and last exported tick, s
    t_end: float
    scene_ticks: int        # ticks with a scene update (scene_rate_hz)
    grid_ticks: int         # ticks with a coverage grid (grid_rate_hz)
    messages: int           # messages written
    topics: dict[str, int] = field(default_factory=dict)  # messages per topic
    dst_bytes: int = 0
    wall_s: float = 0.0     # time the export took, s


class _Out:
    """The JSON MCAP writer: one schema per name, one channel per topic (lazily)."""

    def __init__(self, fh, compression: str, chunk_size: int):
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        self.w = Writer(fh, chunk_size=chunk_size, compression=comp, enable_data_crcs=True)
        self.w.start(profile="", library=LIBRARY)
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.dumps: Callable[[Any], str] = json.JSONEncoder(separators=(",", ":"), allow_nan=False,
                                                            ensure_ascii=False).encode

    def write(self, topic: str, schema: str, msg: dict[str, Any], log_ns: int) -> None:
        cid = self.channels.get(topic)
        if cid is None:
            sid = self.schemas.get(schema)
            if sid is None:
                sid = self.schemas[schema] = self.w.register_schema(
                    schema, SCHEMA_ENCODING, json.dumps(SCHEMAS[schema], ensure_ascii=False).encode())
            cid = self.channels[topic] = self.w.register_channel(topic, MESSAGE_ENCODING, sid)
            self.counts[topic] = 0
        self.w.add_message(cid, log_time=log_ns, data=self.dumps(msg).encode(), publish_time=log_ns,
                           sequence=self.counts[topic] & 0xFFFFFFFF)
        self.counts[topic] += 1


def _stride(rate_hz: float, dt: float) -> int:
    """Ticks between two outputs at ``rate_hz`` (sim time); rate 0 or ≥ 1/dt = every tick."""
    if not rate_hz or rate_hz * dt >= 1.0:
        return 1
    return max(1, round(1.0 / (rate_hz * dt)))


def _views(sc: Scenario, arr: RunArrays, r: int, targets: dict[tuple[str, int], tuple[list, list]],
           t: float) -> list[AgentView]:
    """The agents with a pose at tick index ``r``; ``targets``: per agent (times, targets) of its guidance."""
    teams = [tm.name for tm in sc.teams]
    k = int(arr.k[r])
    out = []
    for n, (team, i) in enumerate(sc.agent_ids()):
        if not np.isfinite(arr.p[r, n]).all():
            continue  # no pose this tick (lost, or dropped)
        tg = None
        times, points = targets.get((team, i), ((), ()))
        j = bisect.bisect_right(times, t) - 1
        if j >= 0:
            tg = points[j]
        u = arr.u[r, n]
        speed = float(np.hypot(u[0], u[1])) if np.isfinite(u).all() else 0.0
        out.append(AgentView(k, t, team, i, teams.index(team), float(arr.p[r, n, 0]), float(arr.p[r, n, 1]),
                             float(arr.theta[r, n]), int(arr.mode[r, n]), float(arr.gamma[r, n]),
                             float(arr.sense[r, n]), float(arr.lhat[r, n]), tg, speed))
    return out


def export_foxglove(src: str | os.PathLike[str], dst: str | os.PathLike[str], *, scene_rate_hz: float = 10.0,
                    grid_rate_hz: float = 2.0, disks: bool = True, compression: str = "zstd",
                    chunk_size: int = 4 * 1024 * 1024, overwrite: bool = False) -> ExportStats:
    """Write ``dst``, a Foxglove-ready JSON MCAP file, from the supcov recording ``src`` (finished or not).

    :param scene_rate_hz: scene updates, poses and transforms per simulated second (0 = every tick).
    :param grid_rate_hz: coverage grids per simulated second (0 = every tick; the last tick always has one).
    :param disks: draw each agent's sensing disk.
    :raises FileNotFoundError, McapFormatError: bad ``src``.
    :raises FileExistsError: ``dst`` exists and not ``overwrite``.
    :raises ValueError: ``src`` is not a supcov recording (no scenario metadata), or ``src`` is ``dst``.
    """
    t0 = time.perf_counter()
    src, dst = Path(src), Path(dst)
    if dst.exists() and src.exists() and os.path.samefile(src, dst):
        raise ValueError(f"export: source and destination are the same file: {src}")
    if dst.exists() and not overwrite:
        raise FileExistsError(17, "export destination already exists (pass overwrite=True)", str(dst))
    if dst.is_dir():
        raise IsADirectoryError(21, "export destination is a directory", str(dst))
    for name, rate in (("scene_rate_hz", scene_rate_hz), ("grid_rate_hz", grid_rate_hz)):
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate >= 0):
            raise ValueError(f"{name} must be a finite number ≥ 0 Hz, got {rate!r}")
    meta = read_metadata(src)  # fails early, with a clear error, on a bad source
    sc, _ = scenario_from_metadata(src, meta)
    scene_stride, grid_stride = _stride(scene_rate_hz, sc.run.dt), _stride(grid_rate_hz, sc.run.dt)
    col = _collect(src, scene_stride)
    tmp = dst.with_name(dst.name + ".partial")
    try:
        with open(tmp, "wb") as fh:
            out = _Out(fh, compression, chunk_size)
            ticks, scenes, grids, t_first, t_last = _write_all(out, col, scene_stride, grid_stride, disks)
            _write_metadata(out, col, src, scene_rate_hz, grid_rate_hz)
            out.w.finish()
        os.replace(tmp, dst)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return ExportStats(src_messages=col.messages, undecodable=col.undecodable, ticks=ticks, t_start=t_first,
                       t_end=t_last, scene_ticks=scenes, grid_ticks=grids, messages=sum(out.counts.values()),
                       topics=dict(sorted(out.counts.items())), dst_bytes=dst.stat().st_size,
                       wall_s=time.perf_counter() - t0)


def _write_metadata(out: _Out, col: _Collected, src: Path, scene_rate_hz: float, grid_rate_hz: float) -> None:
    # The source's own records, so the export is as self-describing as the recording, plus provenance.
    for name in ("supcov", "scenario"):
        if name in col.meta:
            out.w.add_metadata(name, col.meta[name])
    out.w.add_metadata("export", {"source": src.name, "format": "foxglove", "library": LIBRARY,
                                  "scene_rate_hz": repr(float(scene_rate_hz)),
                                  "grid_rate_hz": repr(float(grid_rate_hz)), "frame": FRAME,
                                  "source_messages": str(col.messages), "undecodable": str(col.undecodable)})


def _write_all(out: _Out, col: _Collected, scene_stride: int, grid_stride: int,
               disks: bool) -> tuple[int, int, int, float, float]:
    """Every tick in order: statuses and agent scalars, then (at their rates) scenes, transforms, grid."""
    sc, arr = col.sc, col.log.arrays()
    teams = [tm.name for tm in sc.teams]
    K = len(arr.k)
    status_ks = {k for d in col.statuses.values() for k in d}
    all_ks = sorted(set(int(k) for k in arr.k) | status_ks)
    kpos = {int(k): r for r, k in enumerate(arr.k)}
    last_k = int(arr.k[-1]) if K else None
    grid_rows = [r for r in range(K) if int(arr.k[r]) % grid_stride == 0 or r == K - 1]
    grids = accumulate(sc, arr, grid_rows)
    next_grid = next(grids, None)
    targets = {aid: ([x[0] for x in lst], [x[1] for x in lst]) for aid, lst in col.log.targets.items()}
    frames = Frames(sc, out.write, disks=disks)
    n_scenes = n_grids = 0
    t_first = t_last = 0.0
    for i, k in enumerate(all_ks):
        r = kpos.get(k)
        t = float(arr.t[r]) if r is not None else next(col.statuses[tm][k].t for tm in col.statuses
                                                         if k in col.statuses[tm])
        if i == 0:
            t_first = t
        t_last = t
        log_ns = col.log_ns.get(k, 0)
        if i == 0:
            frames.domain(log_ns)
        for team in teams:
            st = col.statuses.get(team, {}).get(k)
            if st is not None:
                frames.status(st, log_ns)
        if r is None:
            continue
        if k % scene_stride == 0 or k == last_k:
            sups = {team: d[k] for team, d in col.sup_poses.items() if k in d}
            frames.scene(_views(sc, arr, r, targets, t), sups, log_ns)
            n_scenes += 1
        if next_grid is not None and next_grid[0] == r:
            frames.grid(next_grid[1], log_ns)
            n_grids += 1
            next_grid = next(grids, None)
    return K, n_scenes, n_grids, t_first, t_last


Emit = Callable[[str, str, dict[str, Any], int], None]
"""Where :class:`Frames` sends a message: ``emit(topic, schema name, message, time ns)``."""


class Frames:
    """The Foxglove messages of a run, tick by tick: one piece for the export and the live view.

    Every method takes the tick's time (wall clock, ns since 1970: the time base in the
    module docstring) and hands each message to ``emit``.  It remembers what the scene
    shows (entities persist in Foxglove until replaced or deleted): an agent that stopped
    reporting is deleted, a supervisor is drawn again only when it moved.
    """

    def __init__(self, sc: Scenario, emit: Emit, *, disks: bool = True):
        self.sc, self.emit, self.disks = sc, emit, disks
        self.teams = [tm.name for tm in sc.teams]
        self.phi_zero = make_importance(sc, make_grid(sc)) <= 0
        self.agents: set[str] = set()                          # entity ids on /scene/agents
        self.supervisors: dict[str, tuple[float, float]] = {}  # team → drawn position, m

    def domain(self, ns: int) -> None:
        """The domain outline (send once; a live view sends it again to each new client's time)."""
        self.emit("/scene/domain", "foxglove.SceneUpdate",
                  {"deletions": [], "entities": [domain_entity(self.sc, stamp(ns))]}, ns)

    def status(self, st: Status, ns: int) -> None:
        self.emit(f"/status/{st.team}", "supcov.TeamStatus", team_status(stamp(ns), st), ns)

    def grid(self, a: np.ndarray, ns: int) -> None:
        """The coverage grid of the summed sensing ``a`` (A, s): Q as float32, NaN where φ = 0."""
        q = q_of_a(a, self.sc.coverage).astype(np.float32)
        q[self.phi_zero] = np.nan   # outside the domain and in holes: Foxglove draws nothing there
        self.emit("/coverage", "foxglove.Grid", grid_message(self.sc, stamp(ns), q), ns)

    def scene(self, views: list[AgentView], sups: dict[str, SupervisorPose], ns: int) -> None:
        """Agent scalars, agent and supervisor entities, transforms and poses of one tick."""
        sc, ts, emit = self.sc, stamp(ns), self.emit
        for v in views:
            emit(f"/agent/{v.team}/{v.agent}", "supcov.AgentStatus", agent_status(ts, v), ns)
        entities = [agent_entity(sc, ts, v, self.disks) for v in views]
        ids = {e["id"] for e in entities}
        # An agent that stopped reporting (lost) disappears instead of standing still where it was last seen.
        gone = sorted(self.agents - ids)
        self.agents = ids
        emit("/scene/agents", "foxglove.SceneUpdate",
             {"deletions": [{"timestamp": ts, "type": 0, "id": g} for g in gone], "entities": entities}, ns)
        transforms = [_transform(ts, f"{v.team}/{v.agent}", v.x - sc.robot.look_ahead * math.cos(v.theta),
                                 v.y - sc.robot.look_ahead * math.sin(v.theta), v.theta) for v in views]
        drawn = []
        for ti, team in enumerate(self.teams):
            sp = sups.get(team)
            if sp is None:
                continue
            at = (round(float(sp.p[0]), 3), round(float(sp.p[1]), 3))
            if self.supervisors.get(team) != at:
                drawn.append(supervisor_entity(sc, ts, team, ti, sp.p))
                self.supervisors[team] = at
            heading = math.atan2(float(sp.v[1]), float(sp.v[0])) if np.hypot(*sp.v) > 0 else 0.0
            transforms.append(_transform(ts, f"{team}/supervisor", float(sp.p[0]), float(sp.p[1]), heading))
        if drawn:
            emit("/scene/supervisors", "foxglove.SceneUpdate", {"deletions": [], "entities": drawn}, ns)
        emit("/tf", "foxglove.FrameTransforms", {"transforms": transforms}, ns)
        for team in self.teams:
            poses = [_pose(v.x, v.y, 0.0, v.theta) for v in views if v.team == team]
            emit(f"/poses/{team}", "foxglove.PosesInFrame", {"timestamp": ts, "frame_id": FRAME, "poses": poses}, ns)
