"""Drawing a Push-T state: walls, goal, block, agent, contact point and HDP's overlays."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from torchrl_hdp.envs.pusht_sim import (
    AGENT_RADIUS,
    GOAL_POSE,
    WALL_HI,
    WALL_LO,
    WALL_RADIUS,
    WINDOW_SIZE,
    block_polygons,
)

__all__ = ["render_pusht"]


def _rgb(name: str) -> tuple[int, int, int]:
    return {
        "white": (255, 255, 255),
        "wall": (211, 211, 211),  # LightGray
        "goal": (144, 238, 144),  # LightGreen
        "block": (119, 136, 153),  # LightSlateGray
        "agent": (65, 105, 225),  # RoyalBlue
        "contact": (220, 20, 60),
        "objective": (255, 140, 0),
        "trajectory": (148, 0, 211),
        "prompt": (255, 0, 255),
        "action": (255, 0, 0),
    }[name]


def render_pusht(
    agent_pos: Sequence[float],
    block_pose: Sequence[float],
    *,
    size: int = WINDOW_SIZE,
    contact_point: Sequence[float] | None = None,
    overlays: Mapping[str, Any] | None = None,
) -> np.ndarray:
    """Draw a Push-T state with PIL; returns uint8 ``(size, size, 3)``.

    Layers: walls, goal T (green), block (grey), agent (blue), the current contact point (red dot)
    if given, then ``overlays`` (all in world coordinates, pixels):

    * ``"objective_contact"``: ``(K, 2)`` or ``(K, 3)`` points (a third column is a flag; points
      with flag <= 0.5 are skipped), drawn as orange rings;
    * ``"trajectory"``: ``(N, 2)`` predicted agent positions, a purple polyline with dots;
    * ``"prompt"``: ``(2,)`` a magenta cross (a human prompt);
    * ``"action"``: ``(2,)`` a small red cross (the latest action, as the reference draws it).

    Example:
        >>> render_pusht((100, 100), (256, 256, 0.0), size=96).shape
        (96, 96, 3)
    """
    ss = 2  # supersample for smooth edges
    W = WINDOW_SIZE * ss
    img = Image.new("RGB", (W, W), _rgb("white"))
    d = ImageDraw.Draw(img)

    def px(p: Sequence[float]) -> tuple[float, float]:
        return (float(p[0]) * ss, float(p[1]) * ss)

    lo, hi = WALL_LO, WALL_HI
    for a, b in (
        ((lo, hi), (lo, lo)),
        ((lo, lo), (hi, lo)),
        ((hi, lo), (hi, hi)),
        ((lo, hi), (hi, hi)),
    ):
        d.line([px(a), px(b)], fill=_rgb("wall"), width=int(2 * WALL_RADIUS * ss))
    for piece in block_polygons(GOAL_POSE):
        d.polygon([px(p) for p in piece], fill=_rgb("goal"))
    for piece in block_polygons(block_pose):
        d.polygon([px(p) for p in piece], fill=_rgb("block"))
    ax, ay = px(agent_pos)
    r = AGENT_RADIUS * ss
    d.ellipse([ax - r, ay - r, ax + r, ay + r], fill=_rgb("agent"))
    if contact_point is not None:
        cx, cy = px(contact_point)
        d.ellipse([cx - 4 * ss, cy - 4 * ss, cx + 4 * ss, cy + 4 * ss], fill=_rgb("contact"))
    overlays = dict(overlays or {})
    unknown = set(overlays) - {"objective_contact", "trajectory", "prompt", "action"}
    if unknown:
        raise ValueError(f"unknown render overlays {sorted(unknown)}")
    if overlays.get("trajectory") is not None:
        traj = np.asarray(overlays["trajectory"], dtype=np.float64).reshape(-1, 2)
        pts = [px(p) for p in traj]
        if len(pts) > 1:
            d.line(pts, fill=_rgb("trajectory"), width=2 * ss)
        for x, y in pts:
            d.ellipse([x - 3 * ss, y - 3 * ss, x + 3 * ss, y + 3 * ss], fill=_rgb("trajectory"))
    if overlays.get("objective_contact") is not None:
        oc = np.asarray(overlays["objective_contact"], dtype=np.float64)
        oc = oc.reshape(-1, oc.shape[-1])
        for row in oc:
            if oc.shape[-1] >= 3 and row[2] <= 0.5:
                continue
            x, y = px(row[:2])
            rr = 7 * ss
            d.ellipse([x - rr, y - rr, x + rr, y + rr], outline=_rgb("objective"), width=3 * ss)
    for key, half, width in (("prompt", 12, 3), ("action", 6, 2)):
        if overlays.get(key) is not None:
            x, y = px(np.asarray(overlays[key], dtype=np.float64).reshape(2))
            h = half * ss
            d.line([(x - h, y - h), (x + h, y + h)], fill=_rgb(key), width=width * ss)
            d.line([(x - h, y + h), (x + h, y - h)], fill=_rgb(key), width=width * ss)
    img = img.resize((size, size), Image.Resampling.LANCZOS)
    return np.asarray(img, dtype=np.uint8)
