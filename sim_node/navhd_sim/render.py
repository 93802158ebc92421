"""Pictures of the simulator: env frames (rgb_array) and trajectory PNGs.

Drawing only: this module reads an env's state but never builds or steps one (`episodes.py`
runs an episode and calls it), so env.py can import it for `render()` without a cycle. PIL
draws the frames, matplotlib the trajectory; both are imported only when used. The command
line is `navhd render`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from navhd.layout import SensorLayout

from .profiles import SimConfig

FRAME_PX = 400
_CHASER_COLOURS = ((214, 39, 40), (255, 127, 14), (148, 103, 189), (140, 86, 75))


def _sector(cx: float, cy: float, a0: float, a1: float, r: float, n: int = 12) -> list:
    return [(cx, cy)] + [
        (cx + r * math.cos(a), cy + r * math.sin(a)) for a in np.linspace(a0, a1, n)
    ]


def draw_frame(env, size: int = FRAME_PX) -> np.ndarray:
    """Top-down RGB image [H, W, 3] uint8 of a MicrobotEnv's current state, with sensor cones
    drawn to the range each sensor reads (grey: no echo, drawn to 0.5 m; red: too close)."""
    from PIL import Image, ImageDraw

    w = env.worlds
    cfg = env.config
    aw, ah = w.arena
    scale = (size - 20) / max(aw, ah)
    width, height = int(aw * scale) + 20, int(ah * scale) + 20

    def px(x: float, y: float) -> tuple[float, float]:
        return 10 + x * scale, height - 10 - y * scale

    img = Image.new("RGB", (width, height), (250, 250, 250))
    draw = ImageDraw.Draw(img)
    draw.rectangle(
        [px(0, ah), px(aw, 0)], outline=(40, 40, 40) if cfg.walls else (160, 160, 160), width=3
    )
    for x, y, r in w.statics[0]:
        draw.ellipse([px(x - r, y + r), px(x + r, y - r)], fill=(120, 120, 120))
    x, y, th = w.pose[0]
    arr = env.layout.as_arrays()
    ox, oy, axis = w.sensors.origins(w.pose[:1])
    for i in range(len(env.layout)):
        reading = w.ranges_m[0, i]
        hit = math.isfinite(reading)
        close = reading == -math.inf
        reach = reading if hit else arr["min_range"][i] if close else 0.5
        h = 0.5 * arr["fov"][i]
        pts = _sector(ox[0, i], oy[0, i], axis[0, i] - h, axis[0, i] + h, max(reach, 0.02))
        fill, line = (255, 230, 150), (230, 170, 40)  # an echo
        if close:
            fill, line = (250, 150, 150), (200, 40, 40)
        elif not hit:
            fill, line = (235, 235, 235), (200, 200, 200)
        draw.polygon([px(*p) for p in pts], fill=fill, outline=line)
    for k, (cx, cy, r) in enumerate(w.chasers[0]):
        colour = _CHASER_COLOURS[k % len(_CHASER_COLOURS)]
        draw.ellipse([px(cx - r, cy + r), px(cx + r, cy - r)], fill=colour)
    corners = _footprint(x, y, th, cfg.robot_length, cfg.robot_width)
    draw.polygon([px(*c) for c in corners], fill=(31, 119, 180), outline=(10, 50, 90))
    nose = (x + 0.6 * cfg.robot_length * math.cos(th), y + 0.6 * cfg.robot_length * math.sin(th))
    draw.line([px(x, y), px(*nose)], fill=(255, 255, 255), width=2)
    return np.asarray(img, dtype=np.uint8)


def _footprint(x: float, y: float, th: float, length: float, width: float) -> list:
    c, s = math.cos(th), math.sin(th)
    hx, hy = length / 2, width / 2
    return [(x + c * a - s * b, y + s * a + c * b) for a, b in ((hx, hy), (-hx, hy), (-hx, -hy),
                                                                 (hx, -hy))]  # fmt: skip


def what_was_hit(pose: Sequence[float], config: SimConfig, obstacles: np.ndarray | None = None,
                 chasers: np.ndarray | None = None) -> str:
    """The nearest thing to the robot's footprint at `pose`: what a collision there hit.

    'wall (left|right|bottom|top)', 'pillar k' or 'chaser k' (indices as in `obstacles` [K, 3]
    and `chasers` [C, 2] or [C, 3]; chasers have `config.chaser_radius`).
    """
    x, y, th = (float(v) for v in pose)
    corners = np.array(_footprint(x, y, th, config.robot_length, config.robot_width))
    gaps = {"wall (left)": corners[:, 0].min(), "wall (bottom)": corners[:, 1].min(),
            "wall (right)": config.arena_width - corners[:, 0].max(),
            "wall (top)": config.arena_height - corners[:, 1].max()}
    if not config.walls:
        gaps = {k.replace("wall", "edge"): v for k, v in gaps.items()}
    c, s = math.cos(th), math.sin(th)
    hx, hy = config.robot_length / 2, config.robot_width / 2

    def gap_to(cx: float, cy: float, r: float) -> float:
        # the circle's centre in the robot's frame, then its distance to the rectangle
        dx, dy = c * (cx - x) + s * (cy - y), -s * (cx - x) + c * (cy - y)
        return math.hypot(max(abs(dx) - hx, 0.0), max(abs(dy) - hy, 0.0)) - r

    for k, (cx, cy, r) in enumerate(np.asarray(obstacles if obstacles is not None
                                                else np.zeros((0, 3)))):
        gaps[f"pillar {k}"] = gap_to(cx, cy, r)
    for k, row in enumerate(np.asarray(chasers if chasers is not None else np.zeros((0, 2)))):
        gaps[f"chaser {k}"] = gap_to(row[0], row[1], config.chaser_radius)
    return min(gaps, key=lambda k: gaps[k])


def draw_trajectory(
    poses: Sequence[Sequence[float]] | np.ndarray,
    layout: SensorLayout,
    config: SimConfig,
    out_png: str | Path,
    chasers: np.ndarray | None = None,
    obstacles: np.ndarray | None = None,
    ranges_m: np.ndarray | None = None,
    title: str | None = None,
    hit: str | None = None,
) -> Path:
    """Top-down PNG of a run: walls, pillars, the robot's and every chaser's path, the
    footprint and sensor cones at the end, and the collision (if `hit`) marked with what was hit.

    Args:
        poses: [T, 3] (x, y, theta) in the arena frame (corner at the origin), m and rad.
        layout, config: the sensors and the world (arena size, footprint).
        out_png: where to write; parent folders are made.
        chasers: [T, C, 2] chaser paths (or [C, 2] final positions), optional.
        obstacles: [K, 3] pillars (x, y, r), optional.
        ranges_m: [d] the last frame's REP 117 readings: cones drawn to them (else to 0.5 m).
        hit: the episode ended in a collision with this (`what_was_hit`): marked at the end.
    """
    return draw_episodes([Episode(poses, chasers, obstacles, ranges_m, hit, title)], layout,
                         config, out_png)


@dataclass
class Episode:
    """What `draw_episodes` draws of one episode (the arguments of `draw_trajectory`)."""

    poses: Sequence[Sequence[float]] | np.ndarray
    chasers: np.ndarray | None = None
    obstacles: np.ndarray | None = None
    ranges_m: np.ndarray | None = None
    hit: str | None = None
    title: str | None = None


def draw_episodes(episodes: Sequence[Episode], layout: SensorLayout, config: SimConfig,
                  out_png: str | Path, title: str | None = None, columns: int = 3) -> Path:
    """One panel per episode (a row of up to `columns`), like `draw_trajectory`'s."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not episodes:
        raise ValueError("no episode to draw")
    cols = min(columns, len(episodes))
    rows = math.ceil(len(episodes) / cols)
    aspect = config.arena_height / config.arena_width
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, (6 * aspect + 0.3) * rows),
                             squeeze=False)
    for ax, episode in zip(axes.flat, episodes, strict=False):
        _draw_episode(ax, episode, layout, config)
    for ax in list(axes.flat)[len(episodes):]:
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=10)
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100 if len(episodes) == 1 else 70, bbox_inches="tight")
    plt.close(fig)
    return out


def _draw_episode(ax, episode: Episode, layout: SensorLayout, config: SimConfig) -> None:
    from matplotlib.patches import Circle, Polygon, Rectangle, Wedge

    p = np.asarray(episode.poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValueError(f"poses must be [T, 3] with T >= 1, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("poses must be finite")
    chasers, obstacles, ranges_m = episode.chasers, episode.obstacles, episode.ranges_m
    ax.add_patch(
        Rectangle(
            (0, 0), config.arena_width, config.arena_height, fill=False,
            lw=3 if config.walls else 1, ls="-" if config.walls else "--", color="0.2",
            label="walls" if config.walls else "arena edge (open)",
        )
    )  # fmt: skip
    for k, (x, y, r) in enumerate(np.asarray(obstacles if obstacles is not None
                                             else np.zeros((0, 3)))):
        ax.add_patch(Circle((x, y), r, color="0.5", label="pillars" if k == 0 else None))
    ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.5, label="robot")
    ax.plot(p[0, 0], p[0, 1], "o", color="tab:blue", ms=6)
    if chasers is not None:
        ch = np.asarray(chasers, dtype=np.float64)
        if ch.ndim == 2:
            ch = ch[None]
        for k in range(ch.shape[1]):
            colour = np.array(_CHASER_COLOURS[k % len(_CHASER_COLOURS)]) / 255
            ax.plot(ch[:, k, 0], ch[:, k, 1], ":", color=colour, lw=1, label=f"chaser {k}")
            ax.add_patch(Circle(ch[-1, k], config.chaser_radius, color=colour, alpha=0.8))
    x, y, th = p[-1]
    arr = layout.as_arrays()
    c, s = math.cos(th), math.sin(th)
    for i in range(len(layout)):
        ox = x + c * arr["x"][i] - s * arr["y"][i]
        oy = y + s * arr["x"][i] + c * arr["y"][i]
        axis = math.degrees(th + arr["yaw"][i])
        h = math.degrees(arr["fov"][i] / 2)
        reading = None if ranges_m is None else float(np.asarray(ranges_m)[i])
        hit = reading is not None and math.isfinite(reading)
        close = reading == -math.inf
        reach = max(reading, 0.02) if hit else arr["min_range"][i] if close else 0.5
        colour = "orange" if hit else "red" if close else "0.7"
        ax.add_patch(Wedge((ox, oy), reach, axis - h, axis + h, alpha=0.35, color=colour, lw=0))
    ax.add_patch(
        Polygon(_footprint(x, y, th, config.robot_length, config.robot_width), color="tab:blue")
    )
    if episode.hit:
        ax.plot(p[-1, 0], p[-1, 1], "X", color="crimson", ms=14, mec="white", zorder=5,
                label=f"collision: {episode.hit}")
        ax.annotate(f"hit {episode.hit}", (p[-1, 0], p[-1, 1]), xytext=(8, 8),
                    textcoords="offset points", color="crimson", fontsize=9, weight="bold")
    ax.set_xlim(-0.1, config.arena_width + 0.1)
    ax.set_ylim(-0.1, config.arena_height + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=7)
    if episode.title:
        ax.set_title(episode.title, fontsize=9)
