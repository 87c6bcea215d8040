"""Top-down pygame rendering of the swarm on its course, plus a GIF writer.

The env builds a :class:`RenderState` snapshot each time it renders and hands it to a
:class:`Renderer`, which draws it with pygame either into an offscreen surface
(:meth:`Renderer.rgb_array`, no window) or into a window (:meth:`Renderer.human`).
pygame (the ``pygame-ce`` distribution) and Pillow are optional (the ``render`` extra), so they are
imported lazily, only when something is drawn or saved: importing this module never needs them.

World units are metres with y up; the picture is y-flipped, world x to the right. The course
(walls, layers, squares, obstacles) is drawn once into a cached surface, then every frame copies
it and adds the robots, so the same state always gives the same pixels.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled

from swarm_env.course import Course
from swarm_env.sensors.sectors import SectorReadings

Color = tuple[int, int, int]

BACKGROUND: Color = (245, 245, 240)
HEADER: Color = (225, 225, 220)
TEXT: Color = (30, 30, 30)
WALL: Color = (40, 40, 40)
LAYER: Color = (160, 160, 160)
OBSTACLE: Color = (128, 128, 128)
START_FILL: Color = (215, 225, 250)
START_EDGE: Color = (50, 90, 210)
TARGET_FILL: Color = (250, 218, 218)
TARGET_EDGE: Color = (210, 40, 40)
SOURCE: Color = (200, 0, 0)
ROBOT_ACTIVE: Color = (40, 90, 220)
ROBOT_COLLIDED: Color = (220, 40, 40)
COLLIDED_X: Color = (90, 0, 0)
GOLD: Color = (230, 170, 0)
SECTOR_RAY: tuple[int, int, int, int] = (0, 150, 60, 110)
SECTOR_TICK: tuple[int, int, int, int] = (90, 90, 90, 70)

HEADER_HEIGHT = 28
"""Pixel height of the text strip above the course."""

_PYGAME_MISSING = "pygame is not installed, run `pip install swarm_env[render]` (pygame-ce)"
_PILLOW_MISSING = "Pillow is not installed, run `pip install swarm_env[render]`"


def _pygame() -> Any:
    """Import pygame on first use (it is optional), or raise ``DependencyNotInstalled``."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as error:
        raise DependencyNotInstalled(_PYGAME_MISSING) from error
    return pygame


@dataclass(frozen=True)
class RenderState:
    """Everything one frame shows; built by the env, consumed by :class:`Renderer`.

    Attributes:
        positions: (N, 2) robot centres, m.
        active: (N,) bool, False for a collided (disabled) robot.
        global_best: (2,) the swarm's global-best position.
        global_best_index: index of the robot holding the global best (outlined in gold).
        step: controller step, shown in the header.
        fitness: shown in the header.
        n_collided: shown in the header.
        sectors: sensor readings, drawn only if the renderer has ``show_sectors``.
        source: where the cost field's minimum is now, if it moved from the course's source
            (``moving_source``); drawn as a cross over the static picture.
    """

    positions: np.ndarray
    active: np.ndarray
    global_best: np.ndarray
    global_best_index: int
    step: int
    fitness: float
    n_collided: int
    sectors: SectorReadings | None = None
    source: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        positions = np.asarray(self.positions, dtype=np.float64)
        active = np.asarray(self.active, dtype=bool)
        best = np.asarray(self.global_best, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 2:
            raise ValueError(f"RenderState.positions must be (N, 2), got {positions.shape}")
        if active.shape != (len(positions),):
            raise ValueError(f"RenderState.active must be ({len(positions)},), got {active.shape}")
        if best.shape != (2,):
            raise ValueError(f"RenderState.global_best must be (2,), got {best.shape}")
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "active", active)
        object.__setattr__(self, "global_best", best)


class Renderer:
    """Draws :class:`RenderState` frames of one course, offscreen or in a window.

    Args:
        course: the course drawn under the robots.
        robot_radius: robot disc radius, m (robots are drawn at their real size).
        sensor_range: sensor range on the free distance, m (length of the sector ticks).
        width: picture width in pixels; the height follows the world's aspect ratio plus the
            :data:`HEADER_HEIGHT` text strip.
        show_sectors: draw each operational robot's sector readings when the state has them.
        render_fps: frame rate :meth:`human` ticks at.
        title: window caption.
    """

    def __init__(
        self,
        course: Course,
        robot_radius: float,
        sensor_range: float,
        *,
        width: int = 1080,
        show_sectors: bool = False,
        render_fps: int = 10,
        title: str = "swarm_env",
    ) -> None:
        if width < 64:
            raise ValueError(f"Renderer width must be >= 64 pixels, got {width}")
        if render_fps <= 0:
            raise ValueError(f"Renderer render_fps must be > 0, got {render_fps}")
        if robot_radius <= 0 or sensor_range < 0:
            raise ValueError("Renderer needs robot_radius > 0 and sensor_range >= 0")
        self.course = course
        self.robot_radius = float(robot_radius)
        self.sensor_range = float(sensor_range)
        self.show_sectors = bool(show_sectors)
        self.render_fps = int(render_fps)
        self.title = title
        world_w = course.x_max - course.x_min
        world_h = 2.0 * course.half_height
        # A margin as wide as the wall line keeps the walls, drawn on the boundary, in view.
        self.wall_width = max(2, round(0.2 * width / world_w))
        self.margin = self.wall_width
        self.scale = (width - 2 * self.margin) / world_w
        """Pixels per metre."""
        self.width = int(width)
        self.height = HEADER_HEIGHT + 2 * self.margin + round(world_h * self.scale)
        self._static: Any = None
        self._overlay: Any = None
        self._font: Any = None
        self._font_tried = False
        self._window: Any = None
        self._clock: Any = None

    # --- geometry --------------------------------------------------------------------------
    def to_pixel(self, x: float, y: float) -> tuple[int, int]:
        """World point (m, y up) → integer pixel (column, row), y flipped below the header."""
        col = self.margin + (x - self.course.x_min) * self.scale
        row = HEADER_HEIGHT + self.margin + (self.course.half_height - y) * self.scale
        return round(col), round(row)

    def _pixels(self, metres: float) -> int:
        """A length in metres → pixels (at least 1)."""
        return max(1, round(metres * self.scale))

    # --- public API ------------------------------------------------------------------------
    def rgb_array(self, state: RenderState) -> np.ndarray:
        """The frame as an (H, W, 3) uint8 array, drawn offscreen (no window)."""
        pygame = _pygame()
        frame = self._draw(state)
        return np.ascontiguousarray(np.transpose(pygame.surfarray.array3d(frame), (1, 0, 2)))

    def human(self, state: RenderState) -> None:
        """Show the frame in a window (opened on the first call) at ``render_fps``."""
        pygame = _pygame()
        if self._window is None:
            pygame.display.init()
            pygame.display.set_caption(self.title)
            self._window = pygame.display.set_mode((self.width, self.height))
            self._clock = pygame.time.Clock()
        self._window.blit(self._draw(state), (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.render_fps)

    def close(self) -> None:
        """Close the window if one is open; safe to call any number of times."""
        if self._window is not None:
            _pygame().display.quit()
            self._window = None
            self._clock = None

    # --- drawing ---------------------------------------------------------------------------
    def _draw(self, state: RenderState) -> Any:
        """A new surface holding the whole frame of ``state``."""
        pygame = _pygame()
        if self._static is None:
            self._static = self._draw_course(pygame)
        frame = self._static.copy()
        if self.show_sectors and state.sectors is not None:
            self._draw_sectors(pygame, frame, state)
        self._draw_robots(pygame, frame, state)
        if state.source is not None and tuple(state.source) != tuple(self.course.source):
            self._draw_cross(pygame, frame, state.source)
        self._draw_header(pygame, frame, state)
        return frame

    def _draw_cross(self, pygame: Any, surface: Any, point: tuple[float, float]) -> None:
        sx, sy = self.to_pixel(*point)
        arm = max(3, self._pixels(0.4))
        pygame.draw.line(surface, SOURCE, (sx - arm, sy), (sx + arm, sy), 2)
        pygame.draw.line(surface, SOURCE, (sx, sy - arm), (sx, sy + arm), 2)

    def _draw_course(self, pygame: Any) -> Any:
        """The static picture: background, layers, squares, walls, obstacles, source."""
        c = self.course
        surface = pygame.Surface((self.width, self.height))
        surface.fill(BACKGROUND)
        pygame.draw.rect(surface, HEADER, pygame.Rect(0, 0, self.width, HEADER_HEIGHT))
        # Layers: dotted vertical lines between the walls (Figure 5's dotted lines).
        _, top = self.to_pixel(0.0, c.half_height)
        _, bottom = self.to_pixel(0.0, -c.half_height)
        for x in c.layer_x:
            col, _ = self.to_pixel(x, 0.0)
            for row in range(top, bottom, 8):
                pygame.draw.line(surface, LAYER, (col, row), (col, min(row + 3, bottom)))
        # Start square (blue) and target square (red) around the source.
        for center, size, fill, edge in (
            (c.start_center, c.start_size, START_FILL, START_EDGE),
            (c.source, c.target_size, TARGET_FILL, TARGET_EDGE),
        ):
            left, upper = self.to_pixel(center[0] - size / 2, center[1] + size / 2)
            side = self._pixels(size)
            rect = pygame.Rect(left, upper, side, side)
            pygame.draw.rect(surface, fill, rect)
            pygame.draw.rect(surface, edge, rect, width=2)
        for x1, y1, x2, y2 in c.walls:
            pygame.draw.line(
                surface, WALL, self.to_pixel(x1, y1), self.to_pixel(x2, y2), self.wall_width
            )
        for x, y, r in c.obstacles:
            pygame.draw.circle(surface, OBSTACLE, self.to_pixel(x, y), self._pixels(r))
        self._draw_cross(pygame, surface, c.source)
        return surface

    def _draw_sectors(self, pygame: Any, frame: Any, state: RenderState) -> None:
        """Faint rays to each detected body and sector-boundary ticks, operational robots only."""
        sectors = state.sectors
        assert sectors is not None
        n_sectors = sectors.distance.shape[1]
        if self._overlay is None:
            self._overlay = pygame.Surface((self.width, self.height), pygame.SRCALPHA)
        overlay = self._overlay
        overlay.fill((0, 0, 0, 0))
        r = self.robot_radius
        reach = r + self.sensor_range
        bounds = [2.0 * math.pi * k / n_sectors for k in range(n_sectors)]
        for i in np.flatnonzero(state.active):
            px, py = state.positions[i]
            centre = self.to_pixel(px, py)
            for angle in bounds:
                ux, uy = math.cos(angle), math.sin(angle)
                start = self.to_pixel(px + r * ux, py + r * uy)
                end = self.to_pixel(px + reach * ux, py + reach * uy)
                pygame.draw.line(overlay, SECTOR_TICK, start, end)
            for k in np.flatnonzero(sectors.present[i]):
                length = float(sectors.distance[i, k]) + r
                dx, dy = sectors.direction[i, k]
                end = self.to_pixel(px + length * dx, py + length * dy)
                pygame.draw.line(overlay, SECTOR_RAY, centre, end, 2)
                pygame.draw.circle(overlay, SECTOR_RAY, end, 3)
        frame.blit(overlay, (0, 0))

    def _draw_robots(self, pygame: Any, frame: Any, state: RenderState) -> None:
        """Robots at their real radius (blue, or red with an X if collided) and the global best."""
        radius = self._pixels(self.robot_radius)
        arm = max(1, round(radius * 0.7))
        for i, ((x, y), active) in enumerate(zip(state.positions, state.active, strict=True)):
            cx, cy = self.to_pixel(x, y)
            pygame.draw.circle(frame, ROBOT_ACTIVE if active else ROBOT_COLLIDED, (cx, cy), radius)
            if not active:
                pygame.draw.line(frame, COLLIDED_X, (cx - arm, cy - arm), (cx + arm, cy + arm), 2)
                pygame.draw.line(frame, COLLIDED_X, (cx - arm, cy + arm), (cx + arm, cy - arm), 2)
            if i == state.global_best_index:
                pygame.draw.circle(frame, GOLD, (cx, cy), radius + 2, width=3)
        # Global best: an outlined gold diamond, so a robot sitting on it stays visible.
        if not np.isfinite(state.global_best).all():
            return  # no best yet (e.g. an uninitialized memory): nothing to mark
        gx, gy = self.to_pixel(*state.global_best)
        d = radius + 4
        diamond = [(gx, gy - d), (gx + d, gy), (gx, gy + d), (gx - d, gy)]
        pygame.draw.polygon(frame, GOLD, diamond, width=3)

    def _draw_header(self, pygame: Any, frame: Any, state: RenderState) -> None:
        """Step, fitness and collided count in the header strip, if pygame.font works."""
        font = self._get_font(pygame)
        if font is None:
            return
        n = len(state.positions)
        text = (
            f"step {state.step}    fitness {state.fitness:.3f}    collided {state.n_collided}/{n}"
        )
        label = font.render(text, True, TEXT, HEADER)
        frame.blit(label, (8, (HEADER_HEIGHT - label.get_height()) // 2))

    def _get_font(self, pygame: Any) -> Any:
        """pygame's default font, or None (once and for all) if the font module is unusable."""
        if not self._font_tried:
            self._font_tried = True
            try:
                pygame.font.init()
                self._font = pygame.font.Font(None, 22)
            except Exception:  # any font failure just means no header text
                self._font = None
        return self._font


def save_gif(frames: Sequence[np.ndarray], path: str | Path, fps: int = 10) -> Path:
    """Write (H, W, 3) uint8 frames as a GIF looping forever; returns the path.

    Parent directories are created. Pillow merges identical consecutive frames into one
    longer frame, so ``n_frames`` of the file can be smaller than ``len(frames)``.
    """
    if len(frames) == 0:
        raise ValueError("save_gif needs at least one frame")
    if fps <= 0:
        raise ValueError(f"save_gif fps must be > 0, got {fps}")
    try:
        from PIL import Image
    except ImportError as error:
        raise DependencyNotInstalled(_PILLOW_MISSING) from error
    images = [Image.fromarray(np.asarray(frame, dtype=np.uint8)) for frame in frames]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")  # renamed when whole: an interrupt
    try:                                               # never leaves a truncated GIF
        images[0].save(
            partial,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=max(1, round(1000 / fps)),
            loop=0,
        )
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return path
