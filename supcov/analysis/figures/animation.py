"""The animation: agents over the evolving coverage map, as an animated GIF (Pillow) or an MP4 (ffmpeg)."""

from __future__ import annotations

import math
import shutil
import subprocess
import warnings
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from supcov.analysis.figures import maps as M
from supcov.analysis.figures import style as S
from supcov.analysis.log import RunArrays
from supcov.analysis.rebuild import Rebuild
from supcov.field import q_of_a
from supcov.scenario import Scenario, make_grid, make_importance
from supcov.transition import Mode

class Frame(NamedTuple):
    """One animation frame (plain 4- or 5-tuples in this order work too)."""

    t: float              # s
    field: np.ndarray     # (ny, nx) accumulated sensing A (or Q: see write_animation's ``field``)
    p: np.ndarray         # (N, 2) agent control points, m; NaN rows = agent missing
    ps: np.ndarray        # (T, 2) supervisor positions, m
    mode: np.ndarray | None = None   # (N,) int modes (supcov.transition.Mode; 0 = no sample), if known


def accumulate(sc: Scenario, arr: RunArrays, ticks: Iterable[int] | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """Rebuild A from the logged poses, yielding ``(tick index, A)`` after each requested index.

    A is the sum of every team's own sensing (:attr:`supcov.analysis.rebuild.Rebuild.total`),
    integrated as the supervisors do.  The yielded array is reused: copy it to keep it.
    Without ``ticks`` only the final A is yielded.
    """
    K = arr.p.shape[0]
    want = sorted({int(k) for k in ticks} if ticks is not None else {K - 1})
    want = [k for k in want if 0 <= k < K]
    rebuild = Rebuild(sc, arr)
    for k in want:
        while rebuild.i < k:
            rebuild.step()
        yield k, rebuild.total


def frames_from_arrays(sc: Scenario, arr: RunArrays, n_frames: int = 120) -> Iterator[Frame]:
    """``n_frames`` frames evenly spaced in time (the last at the final tick), A rebuilt from the poses."""
    K = len(arr.t)
    if K == 0:
        return
    targets = np.linspace(arr.t[0], arr.t[-1], max(1, n_frames))
    ticks = np.unique(np.minimum(np.searchsorted(arr.t, targets), K - 1))
    for k, a in accumulate(sc, arr, ticks):
        yield Frame(float(arr.t[k]), a.copy(), arr.p[k].copy(), arr.ps[k].copy(), arr.mode[k].copy())


def _thin(frames: Iterable, max_frames: int) -> Iterable:
    """A sized sequence is cut to ``max_frames`` evenly spaced frames (keeping the last); iterators pass."""
    if isinstance(frames, Sequence) and len(frames) > max_frames:
        idx = np.unique(np.linspace(0, len(frames) - 1, max_frames).round().astype(int))
        return [frames[i] for i in idx]
    return frames


def mode_counts_text(mode: np.ndarray | None, present: np.ndarray) -> str:
    """The per-frame line of mode counts, in words (agents without a sample are left out)."""
    if mode is None:
        return "modes not recorded"
    mode = np.asarray(mode).reshape(-1)
    return ",  ".join(f"{S.MODE_LABELS[m].split(' ', 1)[1]} {int(np.sum((mode == m) & present))}" for m in Mode)


class _AnimationCanvas:
    """One figure whose artists are updated in place for each frame (cheap per frame).

    Each agent is drawn in its own colour with the marker of its mode (:data:`style.MODE_MARKERS`);
    the title gives the time, the covered fraction and the mode counts; a legend under the map
    names the teams, the mode markers, the supervisor, the sensing range and the proximity circles.
    """

    def __init__(self, sc: Scenario, n_agents: int, n_teams: int, field: str, width: float,
                 dpi: int, trail: int):
        from matplotlib.collections import EllipseCollection
        from matplotlib.colors import to_rgba
        from matplotlib.lines import Line2D

        self.sc, self.field, self.dpi, self.trail = sc, field, dpi, trail
        grid = make_grid(sc)
        self.phi = make_importance(sc, grid)
        view = M.map_view(sc, *[np.asarray(t.supervisor.path) for t in sc.teams])
        handles = []   # the legend's entries are known before the layout: its rows set the room below
        colours = S.agent_colours(sc, n_agents)
        handles += self._team_handles(colours, n_agents)
        handles += self._mode_handles()
        layout = M.map_figure(width, view, top=0.6, below=0.15 + 0.17 * math.ceil((len(handles) + 4) / 3))
        self.fig, self.ax = layout.fig, layout.ax
        self.fig.set_dpi(dpi)   # pixels per inch of the frames
        ax = self.ax
        self.im = M.draw_q(layout, sc, np.zeros(grid.shape), self.phi)
        M.outline(ax, sc)
        self.colours = np.asarray([to_rgba(c) for c in colours]).reshape(-1, 4)
        fixed = [np.asarray(sc.teams[i].supervisor.path[0], dtype=float)
                 for i in range(min(n_teams, len(sc.teams))) if M.sup_fixed(sc, i)]
        circles = M.proximity_circles(ax, sc, fixed, view) if fixed else []
        diam = 2 * sc.sensor.R
        self.disks = EllipseCollection(np.full(n_agents, diam), np.full(n_agents, diam), np.zeros(n_agents),
                                       units="xy", offsets=np.zeros((n_agents, 2)), offset_transform=ax.transData,
                                       facecolors="none", edgecolors=colours, linewidths=0.8, alpha=0.6,
                                       zorder=S.Z_PATHS - 0.5)
        ax.add_collection(self.disks)
        self.trails = [ax.plot([], [], color=c, lw=1.0, alpha=0.9, zorder=S.Z_PATHS)[0] for c in colours]
        self.sups = ax.scatter(np.zeros(n_teams), np.zeros(n_teams), s=150, marker="*", c="gold",
                               edgecolors="k", linewidths=0.8, zorder=S.Z_SUPERVISOR)
        # One scatter per mode (a scatter has one marker shape), filled per frame with that mode's agents;
        # "unknown" holds every agent when the frames carry no modes.
        self.by_mode = {m: ax.scatter([], [], s=34, marker=S.MODE_MARKERS[m], edgecolors="k", linewidths=0.6,
                                      zorder=S.Z_AGENT_MARKERS) for m in Mode}
        self.unknown = ax.scatter([], [], s=28, marker="o", edgecolors="k", linewidths=0.6, zorder=S.Z_AGENT_MARKERS)
        self.history: list[np.ndarray] = []
        ax.set_xlim(view[0], view[1])
        ax.set_ylim(view[2], view[3])
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        self.title = ax.set_title("", fontsize=9, family="monospace")
        handles += [Line2D([], [], ls="", marker="*", ms=12, mfc="gold", mec="k",
                           label="supervisor" if n_teams <= 1 else "supervisors"),
                    Line2D([], [], ls="", marker="o", ms=11, mfc="none", mec="0.35", alpha=0.8,
                           label=f"sensing range R = {sc.sensor.R:g} m")] + circles
        self.legend = self.fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.01),
                                      ncols=3, fontsize=7.5, frameon=False, columnspacing=1.2, handletextpad=0.4)
        # Blitting: ticks, labels, the colour bar and the legend are drawn once into a background; per
        # frame only the axes' content is redrawn on top of it, in z-order.
        self.dynamic = sorted([*ax.images, *ax.patches, *ax.collections, *ax.lines, self.title],
                              key=lambda a: a.get_zorder())
        for a in self.dynamic:
            a.set_animated(True)
        self.fig.canvas.draw()
        self.background = self.fig.canvas.copy_from_bbox(self.fig.bbox)

    def _team_handles(self, colours: list, n_agents: int) -> list:
        from matplotlib.lines import Line2D

        ids = self.sc.agent_ids()
        teams = [t.name for t in self.sc.teams]
        if len(teams) > 1 and len(ids) == n_agents:
            first = [next(i for i, (team, _) in enumerate(ids) if team == name) for name in teams]
            return [Line2D([], [], color=colours[i], lw=1.0, marker="o", ms=5, mec="k", mew=0.5,
                           label=f"team {name} (agent, trail)") for name, i in zip(teams, first)]
        return [Line2D([], [], color=colours[0] if colours else "0.3", lw=1.0, marker="o", ms=5, mec="k", mew=0.5,
                       label="agent (own colour), trail")]

    @staticmethod
    def _mode_handles() -> list:
        from matplotlib.lines import Line2D

        return [Line2D([], [], ls="", marker=S.MODE_MARKERS[m], ms=5.5, mfc="0.75", mec="k", mew=0.6,
                       label=S.MODE_LABELS[m]) for m in Mode]

    def render(self, frame) -> np.ndarray:
        """Draw one frame; returns the RGBA pixels (h, w, 4) as uint8."""
        t, fld, p, ps = frame[0], frame[1], frame[2], frame[3]
        mode = frame[4] if len(frame) > 4 and frame[4] is not None else None
        cp = self.sc.coverage
        q = q_of_a(np.asarray(fld, dtype=float), cp) if self.field == "A" else np.asarray(fld, dtype=float)
        self.im.set_data(np.ma.masked_where(self.phi <= 0, q))
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        present = np.isfinite(p).all(axis=1)
        # Missing agents are moved far away instead of removed so the disks' colours stay aligned.
        self.disks.set_offsets(np.where(np.isfinite(p), p, -1e9))
        if mode is None:
            groups = [(self.unknown, present)] + [(sc_, np.zeros_like(present)) for sc_ in self.by_mode.values()]
        else:
            mode = np.asarray(mode).reshape(-1)
            groups = [(self.unknown, np.zeros_like(present))] + [(sc_, present & (mode == m))
                                                                  for m, sc_ in self.by_mode.items()]
        for scatter, sel in groups:
            scatter.set_offsets(p[sel] if sel.any() else np.zeros((0, 2)))
            scatter.set_facecolors(self.colours[sel] if sel.any() else np.zeros((0, 4)))
        self.history = (self.history + [p])[-self.trail - 1:]
        hist = np.stack(self.history)
        for n, line in enumerate(self.trails):
            line.set_data(hist[:, n, 0], hist[:, n, 1])
        ps = np.asarray(ps, dtype=float).reshape(-1, 2)
        self.sups.set_offsets(np.where(np.isfinite(ps), ps, -1e9))
        frac = S.covered_fraction(q, self.phi, cp.c_star)
        self.title.set_text(f"{self.sc.name}   t = {float(t):7.1f} s   covered {100 * frac:6.2f} %\n"
                            f"{mode_counts_text(mode, present)}")
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        for a in self.dynamic:
            self.ax.draw_artist(a)
        return np.asarray(canvas.buffer_rgba())


def write_animation(sc: Scenario, frames: Iterable, out_path: str | Path, fps: float = 12.0, *,
                    field: str = "A", max_frames: int = 150, dpi: int = 80, trail: int = 6,
                    width: float = 6.4) -> Path:
    """Animate agents over the evolving coverage map; returns the path written.

    ``frames``: iterable of ``(t, field, p (N, 2), ps (T, 2))`` (e.g. :func:`frames_from_arrays`),
    with ``field`` the accumulated sensing A (``field="A"``) or the coverage level Q
    (``field="Q"``).  A sized sequence longer than ``max_frames`` is thinned evenly;
    an iterator is drawn as given.  Writes an MP4 when the path ends in ``.mp4`` and
    ``ffmpeg`` is on PATH, otherwise an animated GIF (an ``.mp4`` path without ffmpeg
    becomes ``.gif``, with a warning).  ``trail``: frames of path drawn behind each agent;
    ``width``: frame width in inches (height follows the domain's aspect), at ``dpi``.
    """
    if field not in ("A", "Q"):
        raise ValueError(f"field must be 'A' or 'Q', got {field!r}")
    if fps <= 0:
        raise ValueError("fps must be > 0")
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    ffmpeg = shutil.which("ffmpeg") if out.suffix.lower() == ".mp4" else None
    if out.suffix.lower() == ".mp4" and ffmpeg is None:
        out = out.with_suffix(".gif")
        warnings.warn(f"ffmpeg is not on PATH; writing an animated GIF to {out} instead", RuntimeWarning,
                      stacklevel=2)
    it = iter(_thin(frames, max_frames))
    first = next(it, None)
    if first is None:
        raise ValueError("write_animation needs at least one frame")
    n_agents = len(np.asarray(first[2]).reshape(-1, 2))
    n_teams = len(np.asarray(first[3]).reshape(-1, 2))
    canvas = _AnimationCanvas(sc, n_agents, n_teams, field, width, dpi, trail)
    pixels = (canvas.render(f) for f in _chain(first, it))
    if ffmpeg is not None:
        _write_mp4(ffmpeg, pixels, out, fps)
    else:
        _write_gif(pixels, out, fps)
    return out


def _chain(first, rest: Iterator) -> Iterator:
    yield first
    yield from rest


def _write_gif(pixels: Iterator[np.ndarray], out: Path, fps: float) -> None:
    from PIL import Image

    # Quantise each frame as it comes (a handful of kB each) rather than holding RGB frames.
    images = [Image.fromarray(px[..., :3]).quantize(colors=255, method=Image.Quantize.FASTOCTREE,
                                                     dither=Image.Dither.NONE) for px in pixels]
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps),
                   loop=0)


def _write_mp4(ffmpeg: str, pixels: Iterator[np.ndarray], out: Path, fps: float) -> None:
    """Pipe raw RGBA frames to ffmpeg (H.264-compatible yuv420p needs even sizes: pad by a pixel)."""
    proc = None
    try:
        for px in pixels:
            if proc is None:
                h, w = px.shape[:2]
                proc = subprocess.Popen(
                    [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgba", "-s", f"{w}x{h}",
                     "-r", f"{fps:g}", "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p",
                     str(out)], stdin=subprocess.PIPE, stderr=subprocess.PIPE)
            proc.stdin.write(np.ascontiguousarray(px).tobytes())
    finally:
        if proc is not None:
            try:
                proc.stdin.close()
            except BrokenPipeError:   # ffmpeg died early: its own message below says why
                pass
            err = proc.stderr.read().decode(errors="replace")
            if proc.wait() != 0:
                raise RuntimeError(f"ffmpeg failed writing {out}: {err.strip()}")
