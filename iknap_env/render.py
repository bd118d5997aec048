"""pygame-ce renderer of the warehouse (imported lazily; never used to build observations).

Draws shelves (brown), interior walls (grey), the perimeter (black), every robot (disc, heading,
planned path, goal cross), humans (red discs), lines of sight (thin lines robot -> human it
sees), the messages delivered in the latest cycle as arcs sender -> receiver, and the 2-sigma
position ellipses of the beliefs of one robot (``belief_robot=i``), of all robots
(``"all"``) or none (``None``). An ellipse wider than ``belief_cap_m`` (an old, uncertain
belief) is drawn as a dashed circle of that radius, so that stale beliefs mark where a human
was last believed to be without burying the scene. A legend strip below the map names every
mark (``legend=False`` leaves the frame the size of the map).

``rgb_array`` frames are drawn on an off-screen surface, so no display (and no
``SDL_VIDEODRIVER``) is needed for them; ``human`` mode opens a window. Both need pygame-ce
(``pip install -e ".[render]"``): without it, an ImportError says so.

:func:`save_episode_gif` writes frames to a GIF with imageio; ``iknap_bench.record_episode``
records an episode's frames through the benchmark's one episode loop. This module imports no
env (the env imports it, lazily, for ``render()``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from iknap_env.config import ENV_NAME, EnvConfig

if TYPE_CHECKING:  # pragma: no cover
    from iknap_env.simulation import Simulation

__all__ = ["Renderer", "save_episode_gif", "require_pygame", "RENDER_EXTRA"]

#: How to install what rendering needs.
RENDER_EXTRA = 'pip install -e ".[render]"  (or: pip install pygame-ce)'
LEGEND_HEIGHT = 38  # [px] the legend strip below the map
LEGEND_COLOR = (60, 60, 60)

BACKGROUND = (245, 245, 240)
BOX_COLORS = {0: (160, 120, 80), 1: (110, 110, 110), 2: (30, 30, 30)}
HUMAN_COLOR = (220, 40, 40)
MESSAGE_COLOR = (0, 170, 90)
ROBOT_COLORS = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75),
    (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207), (57, 59, 121),
]


def require_pygame() -> Any:
    """The ``pygame`` module, or ImportError naming the extra to install."""
    try:
        import pygame
    except ImportError as exc:
        raise ImportError(f"rendering (render_mode 'rgb_array' or 'human', iknap_env.render) "
                          f"needs pygame-ce: {RENDER_EXTRA}") from exc
    return pygame


def _robot_color(i: int) -> tuple[int, int, int]:
    return ROBOT_COLORS[i % len(ROBOT_COLORS)]


def _light(c: tuple[int, int, int], f: float = 0.6) -> tuple[int, int, int]:
    return tuple(int(v + (255 - v) * f) for v in c)  # type: ignore[return-value]


class Renderer:
    """Draws a :class:`~iknap_env.simulation.Simulation` with pygame.

    Parameters
    ----------
    config: the env config (radii, sizes).
    scale: pixels per metre.
    belief_robot: whose belief ellipses to draw: a robot index, ``"all"`` or ``None``.
    sight_lines: draw the lines of sight.
    belief_cap_m: the largest 2-sigma radius drawn as an ellipse [m]; wider beliefs are drawn
        as a dashed circle of this radius (``math.inf``: draw every ellipse at its size).
    legend: draw the legend strip below the map (``LEGEND_HEIGHT`` px).
    """

    def __init__(self, config: EnvConfig, scale: float = 20.0,
                 belief_robot: int | str | None = "all", sight_lines: bool = True,
                 belief_cap_m: float = 1.0, legend: bool = True):
        require_pygame()
        if not (isinstance(scale, int | float) and math.isfinite(scale) and scale > 0):
            raise ValueError(f"scale = {scale!r} is not allowed; allowed: a number > 0 "
                             f"[px/m]")
        if not (isinstance(belief_cap_m, int | float) and not isinstance(belief_cap_m, bool)
                and belief_cap_m > 0):
            raise ValueError(f"belief_cap_m = {belief_cap_m!r} is not allowed; allowed: a "
                             f"number > 0 [m] (math.inf: no cap)")
        if not (belief_robot is None or belief_robot == "all"
                or (isinstance(belief_robot, int) and 0 <= belief_robot < config.n_robots)):
            raise ValueError(f"belief_robot = {belief_robot!r} is not allowed; allowed: None, "
                             f"'all' or a robot index in [0, {config.n_robots - 1}]")
        self.config = config
        self.scale = float(scale)
        self.belief_robot = belief_robot
        self.sight_lines = sight_lines
        self.belief_cap_m = float(belief_cap_m)
        self.legend = bool(legend)
        self._window: Any = None
        self._clock: Any = None
        self._font: Any = None

    # -- geometry
    def _size(self, sim: Simulation) -> tuple[int, int]:
        """(width, height) of the map in pixels (the frame adds the legend strip below)."""
        layout = sim.layout
        assert layout is not None
        w = int(math.ceil(layout.width * self.scale))
        h = int(math.ceil(layout.height * self.scale))
        return w + (w % 2), h + (h % 2)  # even sizes suit video encoders

    def frame_size(self, sim: Simulation) -> tuple[int, int]:
        """(width, height) of a frame in pixels: the map plus the legend strip."""
        w, h = self._size(sim)
        return w, h + (LEGEND_HEIGHT if self.legend else 0)

    def _px(self, sim: Simulation, p: np.ndarray) -> tuple[int, int]:
        """World point [m] (y up) -> screen pixel (y down)."""
        h = self._size(sim)[1]
        return int(round(p[0] * self.scale)), int(round(h - p[1] * self.scale))

    # -- drawing
    def draw(self, sim: Simulation, delivered: bool = True) -> Any:
        """A pygame Surface with the current state of ``sim``; ``delivered``: whether the latest
        cycle delivered messages (``sim.last_delivered`` is drawn only then)."""
        pygame = require_pygame()

        layout = sim.layout
        if layout is None:
            raise RuntimeError("the simulation has not been reset; nothing to draw")
        surf = pygame.Surface(self.frame_size(sim))
        surf.fill(BACKGROUND)
        s = self.scale
        h_px = self._size(sim)[1]
        for box, kind in zip(layout.boxes, layout.kinds, strict=True):
            x0, y0, x1, y1 = (float(v) for v in box)
            rect = pygame.Rect(int(round(x0 * s)), int(round(h_px - y1 * s)),
                               max(1, int(round((x1 - x0) * s))), max(1, int(round((y1 - y0) * s))))
            pygame.draw.rect(surf, BOX_COLORS.get(int(kind), BOX_COLORS[1]), rect)
        n, m = sim.n, sim.m
        rpos, hpos = sim.world.robot_pos, sim.world.human_pos
        # paths and goals
        for i in range(n):
            col = _light(_robot_color(i), 0.5)
            k = int(sim.paths.count[i])
            pts = [self._px(sim, p) for p in sim.paths.points[i, :k]]
            if len(pts) >= 2:
                pygame.draw.lines(surf, col, False, pts, 1)
            gx, gy = self._px(sim, sim.goal[i])
            r = max(3, int(0.3 * s))
            pygame.draw.line(surf, _robot_color(i), (gx - r, gy - r), (gx + r, gy + r), 2)
            pygame.draw.line(surf, _robot_color(i), (gx - r, gy + r), (gx + r, gy - r), 2)
        # lines of sight
        if self.sight_lines and m:
            for i, j in zip(*np.nonzero(sim.tracks.visible), strict=True):
                pygame.draw.line(surf, _light(_robot_color(int(i)), 0.75),
                                 self._px(sim, rpos[i]), self._px(sim, hpos[j]), 1)
        # belief ellipses (2 sigma)
        if self.belief_robot is not None and m:
            who = range(n) if self.belief_robot == "all" else [int(self.belief_robot)]
            for i in who:
                for j in np.nonzero(sim.beliefs.has[i])[0]:
                    self._ellipse(surf, sim, sim.beliefs.mean[i, j, 0:2],
                                  sim.beliefs.cov[i, j, 0:2, 0:2], _light(_robot_color(i), 0.3))
        # humans
        hr = max(2, int(round(self.config.humans.radius * s)))
        for j in range(m):
            pygame.draw.circle(surf, HUMAN_COLOR, self._px(sim, hpos[j]), hr)
        # robots
        rr = max(2, int(round(self.config.robots.radius * s)))
        for i in range(n):
            c = self._px(sim, rpos[i])
            pygame.draw.circle(surf, _robot_color(i), c, rr)
            if sim.at_goal[i]:
                pygame.draw.circle(surf, (0, 0, 0), c, rr, 2)
            th = float(sim.pose[i, 2])
            tip = rpos[i] + 1.6 * self.config.robots.radius * np.array([math.cos(th), math.sin(th)])
            pygame.draw.line(surf, (0, 0, 0), c, self._px(sim, tip), 2)
        # messages delivered in the latest cycle: arcs sender -> receiver
        if delivered:
            senders, receivers, _subjects = sim.last_delivered
            for a, b in {(int(a), int(b)) for a, b in zip(senders, receivers, strict=True)}:
                self._arc(surf, sim, rpos[a], rpos[b])
        self._caption(surf, sim)
        if self.legend:
            self._legend(surf, sim)
        return surf

    def _ellipse(self, surf: Any, sim: Simulation, mean: np.ndarray, cov: np.ndarray,
                 color: tuple[int, int, int]) -> None:
        import pygame

        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
            return
        vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
        radii = 2.0 * np.sqrt(np.maximum(vals, 0.0))
        t = np.linspace(0.0, 2 * math.pi, 32, endpoint=False)
        unit = np.stack([np.cos(t), np.sin(t)])
        if radii.max() > self.belief_cap_m:  # uncertain: a dashed circle of the cap radius
            pix = [self._px(sim, p) for p in (mean[:, None] + self.belief_cap_m * unit).T]
            faint = _light(color, 0.5)
            for k in range(0, len(pix), 2):
                pygame.draw.line(surf, faint, pix[k], pix[(k + 1) % len(pix)], 1)
            return
        pts = mean[None, :] + (vecs @ (radii[:, None] * unit)).T
        pix = [self._px(sim, p) for p in pts]
        if len(set(pix)) >= 3:
            pygame.draw.polygon(surf, color, pix, 1)

    def _arc(self, surf: Any, sim: Simulation, p0: np.ndarray, p1: np.ndarray) -> None:
        """A quadratic Bezier arc from p0 to p1, bent to the left, with a dot at the receiver."""
        import pygame

        d = p1 - p0
        ctrl = 0.5 * (p0 + p1) + 0.25 * np.array([-d[1], d[0]])
        t = np.linspace(0.0, 1.0, 16)[:, None]
        curve = (1 - t) ** 2 * p0 + 2 * (1 - t) * t * ctrl + t ** 2 * p1
        pygame.draw.lines(surf, MESSAGE_COLOR, False, [self._px(sim, p) for p in curve], 2)
        pygame.draw.circle(surf, MESSAGE_COLOR, self._px(sim, p1), 3)

    def _text(self, surf: Any, text: str, at: tuple[int, int]) -> int:
        """Blit ``text`` at ``at``; its width in pixels (0 when no font is available)."""
        import pygame

        try:
            if self._font is None:
                pygame.font.init()
                self._font = pygame.font.Font(None, 18)
            img = self._font.render(text, True, (0, 0, 0))
        except (pygame.error, FileNotFoundError, OSError):  # no font available: skip the text
            self._font = None
            return 0
        surf.blit(img, at)
        return int(img.get_width())

    def _caption(self, surf: Any, sim: Simulation) -> None:
        self._text(surf, f"t = {sim.t:6.1f} s   at goal {int(sim.at_goal.sum())}/{sim.n}",
                   (6, 4))

    def _legend(self, surf: Any, sim: Simulation) -> None:
        """The legend strip below the map: one sample mark and its name per kind of mark."""
        import pygame

        w, h = self._size(sim)
        pygame.draw.rect(surf, (255, 255, 255), pygame.Rect(0, h, w, LEGEND_HEIGHT))
        pygame.draw.line(surf, LEGEND_COLOR, (0, h), (w, h), 1)
        robot = _robot_color(0)
        cap = ("beyond" if math.isfinite(self.belief_cap_m) else "")

        def mark(kind: str, x: int, y: int) -> None:
            if kind == "robot":
                pygame.draw.circle(surf, robot, (x + 6, y), 6)
                pygame.draw.line(surf, (0, 0, 0), (x + 6, y), (x + 14, y), 2)
            elif kind == "goal":
                pygame.draw.line(surf, robot, (x + 1, y - 5), (x + 11, y + 5), 2)
                pygame.draw.line(surf, robot, (x + 1, y + 5), (x + 11, y - 5), 2)
            elif kind == "path":
                pygame.draw.line(surf, _light(robot, 0.5), (x, y), (x + 14, y), 1)
            elif kind == "human":
                pygame.draw.circle(surf, HUMAN_COLOR, (x + 5, y), 5)
            elif kind == "sight":
                pygame.draw.line(surf, _light(robot, 0.75), (x, y + 4), (x + 14, y - 4), 1)
            elif kind == "message":
                pygame.draw.line(surf, MESSAGE_COLOR, (x, y), (x + 12, y), 2)
                pygame.draw.circle(surf, MESSAGE_COLOR, (x + 13, y), 3)
            elif kind == "belief":
                pygame.draw.ellipse(surf, _light(robot, 0.3), pygame.Rect(x, y - 4, 14, 8), 1)
            elif kind == "stale":
                for k in range(0, 12, 2):
                    a0, a1 = 2 * math.pi * k / 12, 2 * math.pi * (k + 1) / 12
                    pygame.draw.line(surf, _light(_light(robot, 0.3), 0.5),
                                     (x + 7 + 6 * math.cos(a0), y + 6 * math.sin(a0)),
                                     (x + 7 + 6 * math.cos(a1), y + 6 * math.sin(a1)), 1)
            elif kind == "shelf":
                pygame.draw.rect(surf, BOX_COLORS[0], pygame.Rect(x, y - 5, 12, 10))
            elif kind == "wall":
                pygame.draw.rect(surf, BOX_COLORS[1], pygame.Rect(x, y - 5, 12, 10))

        items = [("robot", "robot (colour = id)"), ("goal", "its goal"), ("path", "its path"),
                 ("human", "human"), ("sight", "line of sight"), ("message", "message sent"),
                 ("belief", "belief 2σ"),
                 ("stale", f"belief {cap} {self.belief_cap_m:g} m".replace("  ", " ")),
                 ("shelf", "shelf"), ("wall", "wall")]
        x, y = 6, h + 11
        for kind, label in items:
            label_w = (self._font.size(label)[0] if self._font is not None else 6 * len(label))
            if x + 20 + label_w > w and x > 6:  # wrap to the second row
                x, y = 6, y + 17
            mark(kind, x, y)
            used = self._text(surf, label, (x + 18, y - 6))
            x += 18 + (used or label_w) + 12

    # -- outputs
    def rgb_array(self, sim: Simulation, delivered: bool = True) -> np.ndarray:
        """H x W x 3 uint8 frame (no display needed); H includes the legend strip."""
        pygame = require_pygame()

        surf = self.draw(sim, delivered)
        return np.ascontiguousarray(pygame.surfarray.array3d(surf).transpose(1, 0, 2),
                                    dtype=np.uint8)

    def show(self, sim: Simulation, delivered: bool = True, fps: float | None = None) -> None:
        """Draw to a window (opened on first use), at most ``fps`` frames per second."""
        pygame = require_pygame()

        surf = self.draw(sim, delivered)
        if self._window is None:
            pygame.display.init()
            self._window = pygame.display.set_mode(surf.get_size())
            pygame.display.set_caption(ENV_NAME)
            self._clock = pygame.time.Clock()
        pygame.event.pump()
        self._window.blit(surf, (0, 0))
        pygame.display.flip()
        if fps:
            self._clock.tick(fps)

    def close(self) -> None:
        if self._window is not None:
            import pygame

            pygame.display.quit()
            self._window = None
            self._clock = None


# ---------------------------------------------------------------------------- GIFs
def save_episode_gif(frames: Sequence[np.ndarray] | np.ndarray, path: str | os.PathLike[str],
                     fps: float = 5.0) -> str:
    """Write ``frames`` (H x W x 3 uint8, e.g. from ``iknap_bench.record_episode``) to a GIF at
    ``path`` and return the path. ``fps``: frames per second (the config's ``comm_hz`` plays an
    episode in real time)."""
    import imageio.v2 as imageio

    if isinstance(frames, str | bytes) or not isinstance(frames, Sequence | np.ndarray):
        raise ValueError(f"frames = {type(frames).__name__} is not allowed; allowed: a sequence "
                         "of H x W x 3 uint8 frames (iknap_bench.record_episode records an "
                         "episode's)")
    frames = list(frames)
    if not frames:
        raise ValueError("no frames to write; allowed: a non-empty sequence of H x W x 3 frames")
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps = {fps!r} is not allowed; allowed: a number > 0 [frames/s]")
    arr: list[Any] = [np.asarray(f, dtype=np.uint8) for f in frames]
    imageio.mimsave(os.fspath(path), arr, duration=1000.0 / fps, loop=0)
    return os.fspath(path)
