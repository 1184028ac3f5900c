"""Pictures of a navigation environment's state, for Gymnasium's and PettingZoo's ``render()``.

``rgb_array`` draws off screen (matplotlib's Agg canvas, no pyplot, no global backend change) and
returns the picture; ``human`` shows the same picture in a matplotlib window when there is a display,
and only draws off screen when there is none, so that a test or a job on a server never blocks.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .lattice import Cell, world_position

RENDER_MODES = ("human", "rgb_array")
MOVER_COLOURS = ("crimson", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive")


def check_render_mode(render_mode: str | None) -> str | None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {', '.join(RENDER_MODES)} or None, got {render_mode!r}")
    return render_mode


def _xyz(cells: Iterable[Cell]) -> np.ndarray:
    return np.array([world_position(c, 1.0) for c in cells], dtype=float).reshape(-1, 3)


def has_display() -> bool:
    """A window can be opened: not Linux/BSD, or an X or Wayland display is set."""
    return not sys.platform.startswith(("linux", "freebsd")) or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )


@dataclass(frozen=True)
class RenderConfig:
    """How an environment's picture looks and how fast ``human`` mode plays."""

    width_px: int = 480
    height_px: int = 480
    fps: int = 4  # frames per second of ``human`` mode (also the environments' ``metadata["render_fps"]``)
    elevation_deg: float = 22.0
    azimuth_deg: float = -60.0

    def __post_init__(self) -> None:
        if self.width_px < 64 or self.height_px < 64 or self.fps < 1:
            raise ValueError("a picture is at least 64x64 pixels, at 1 frame per second or more")


@dataclass
class Frame:
    """What one picture shows: the still structure, the moving Catoms (one colour each), their goals and paths."""

    static: Sequence[Cell]
    movers: Sequence[Cell]
    goals: Sequence[Cell] = ()
    paths: Sequence[Sequence[Cell]] = ()
    title: str = ""
    faulty: Sequence[Cell] = ()  # cells of faulty cells and dead modules


class EnvRenderer:
    """Draws :class:`Frame` s on one figure, kept between calls."""

    def __init__(self, mode: str, config: RenderConfig | None = None) -> None:
        self.mode = mode
        self.config = config or RenderConfig()
        self._figure: Any = None
        self._window = False

    def _open(self) -> Any:
        cfg = self.config
        size, dpi = (cfg.width_px / 100, cfg.height_px / 100), 100
        if self.mode == "human" and has_display():
            import matplotlib.pyplot as plt

            self._window = True
            figure = plt.figure(figsize=size, dpi=dpi)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            figure = Figure(figsize=size, dpi=dpi)
            FigureCanvasAgg(figure)
        return figure

    def render(self, frame: Frame) -> np.ndarray | None:
        """The picture as an (H, W, 3) uint8 array in ``rgb_array`` mode; None in ``human`` mode (shown)."""
        if self._figure is None:
            self._figure = self._open()
        figure = self._figure
        figure.clear()
        self._draw(figure.add_subplot(projection="3d"), frame)
        if self.mode == "rgb_array":
            figure.canvas.draw()
            return np.asarray(figure.canvas.buffer_rgba())[..., :3].copy()
        if self._window:
            import matplotlib.pyplot as plt

            plt.pause(1.0 / self.config.fps)
        else:
            figure.canvas.draw()  # no display: drawn off screen, nothing to wait for
        return None

    def _draw(self, ax: Any, frame: Frame) -> None:
        static = _xyz(frame.static)
        if len(static):
            ax.scatter(*static.T, s=90, c="lightgrey", edgecolors="dimgrey", alpha=0.45, label="Catoms")
        if frame.faulty:
            ax.scatter(*_xyz(frame.faulty).T, s=110, c="black", marker="x", label="faults")
        for k, path in enumerate(frame.paths):
            pts = _xyz(path)
            if len(pts) > 1:
                ax.plot(*pts.T, "-", color=MOVER_COLOURS[k % len(MOVER_COLOURS)], lw=1.5, alpha=0.8)
        for k, cell in enumerate(frame.movers):
            colour = MOVER_COLOURS[k % len(MOVER_COLOURS)]
            ax.scatter(*_xyz([cell]).T, s=160, c=colour, edgecolors="black", label="mover" if k == 0 else None)
        if frame.goals:
            ax.scatter(*_xyz(frame.goals).T, s=140, c="gold", marker="*", edgecolors="black", label="goal")
        everything = _xyz([*frame.static, *frame.movers, *frame.goals])
        if len(everything):
            lo, hi = everything.min(axis=0) - 0.5, everything.max(axis=0) + 0.5
            ax.set_box_aspect(tuple(hi - lo))
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_zlim(lo[2], hi[2])
        ax.view_init(elev=self.config.elevation_deg, azim=self.config.azimuth_deg)
        ax.set_axis_off()
        if frame.title:
            ax.set_title(frame.title, fontsize=9)
        ax.legend(loc="upper left", fontsize=7)

    def close(self) -> None:
        if self._figure is not None and self._window:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
        self._figure = None
