"""Pictures of a world for a person: a top-down overview (furniture and objects labelled, waypoints marked)
and a montage of exploration images. Used by `fetchcarry worlds show`.

The overview camera looks straight down from high above; its near plane is set just below the ceiling's
distance, which clips the ceiling away without a second scene.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from plugins.types import Exploration


def overview_image(world, pixels_per_metre: float = 60.0, waypoints=()) -> np.ndarray:
    """RGB top-down render of `world` with entity labels and waypoint markers."""
    import cv2

    from worlds.topdown import TopDownCamera

    spec = world.spec
    view = TopDownCamera(world, pixels_per_metre)
    try:
        rgb = view.picture()
    finally:
        view.remove()
    img = np.ascontiguousarray(rgb[..., ::-1])  # BGR for cv2 drawing
    px = view.pixel

    font = cv2.FONT_HERSHEY_SIMPLEX
    for room in spec.rooms:
        at = px(room.x0 + 0.15, room.y1 - 0.3)
        cv2.putText(img, room.name, at, font, 0.5, (40, 40, 40), 1, cv2.LINE_AA)
    for rec in spec.receptacles:
        u, v = px(rec.position[0], rec.position[1], rec.top_height)
        cv2.putText(img, f"{rec.id} {rec.kind}", (u - 30, v), font, 0.33, (0, 0, 0), 1, cv2.LINE_AA)
    for obj in spec.objects:
        u, v = px(obj.position[0], obj.position[1], obj.position[2] + obj.height)
        cv2.circle(img, (u, v), 2, (0, 0, 0), -1)
        cv2.putText(img, obj.id, (u + 3, v - 3), font, 0.28, (20, 20, 20), 1, cv2.LINE_AA)
    for wp in waypoints:
        u, v = px(wp.x, wp.y)
        cv2.drawMarker(img, (u, v), (0, 0, 255), cv2.MARKER_TILTED_CROSS, 10, 2)
        cv2.putText(img, wp.id, (u + 5, v + 12), font, 0.3, (0, 0, 200), 1, cv2.LINE_AA)
    sx, sy, syaw = spec.robot_start
    u, v = px(sx, sy)
    cv2.arrowedLine(img, (u, v), (int(u + 20 * math.cos(syaw)), int(v - 20 * math.sin(syaw))), (200, 0, 0), 2)
    return img[..., ::-1]


def montage(exploration: Exploration, world_dir: Path, columns: int = 8, tile: int = 160,
            limit: int = 96) -> np.ndarray:
    """Exploration images in a grid, each captioned with its waypoint, heading and tilt: up to half of
    `limit` close views first, then room sweeps in exploration order up to `limit`."""
    import cv2

    close = [im for im in exploration.images if im.meta.get("view") == "close"][:limit // 2]
    sweeps = [im for im in exploration.images if im.meta.get("view") != "close"]
    images = (close + sweeps)[:limit]
    rows = max(1, math.ceil(len(images) / columns))
    sheet = np.full((rows * tile, columns * tile, 3), 255, np.uint8)
    for n, rec in enumerate(images):
        im = cv2.imread(str(Path(world_dir) / rec.path))
        im = cv2.resize(im, (tile, tile), interpolation=cv2.INTER_AREA)
        heading = "" if rec.meta.get("heading") is None else f" h{rec.meta['heading']}"
        caption = f"{rec.waypoint}{heading} t{rec.meta.get('head_tilt')}"
        cv2.putText(im, caption, (3, tile - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (255, 255, 255), 1,
                    cv2.LINE_AA)
        r, c = divmod(n, columns)
        sheet[r * tile:(r + 1) * tile, c * tile:(c + 1) * tile] = im
    return sheet[..., ::-1]


def png_bytes(rgb: np.ndarray) -> bytes:
    """An RGB image [H, W, 3] as PNG bytes (for `plugins.files.atomic_write_bytes`)."""
    import cv2

    ok, png = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise ValueError(f"cannot encode an image of shape {rgb.shape} as PNG")
    return png.tobytes()
