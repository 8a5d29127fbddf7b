"""Material swatches: render one (material, colour) on a box, a cylinder and a sphere, the way the env builds
surfaces, to look at (`sheet`) and to measure (`swatch_stats`, used by the tests).

The swatch is placed high above a loaded world (the lights are directional and cast no shadows, so the home
below changes nothing), in front of a camera of the sensor cameras' shader, with the environment map behind;
it is removed afterwards.
"""

from __future__ import annotations

import numpy as np

SWATCH_Z = 20.0


def _shapes(material: str, colour: str):
    from worlds import textures, visuals

    mat = textures.render_material(material, colour)
    tile = visuals.tile_for(material, small=False)
    small = visuals.tile_for(material, small=True)
    return [
        visuals.primitive("box", (0.16, 0.16, 0.16), (0.0, -0.22, 0.0), mat, tile, (0.9238795, 0, 0, 0.3826834)),
        visuals.primitive("cylinder", (0.07, 0.12), (0.0, 0.1, -0.04), mat, small),
        visuals.primitive("sphere", (0.075,), (-0.05, 0.3, -0.08), mat, small),
    ]


def swatch_picture(world, material: str, colour: str, size: int = 192, distance: float = 1.0,
                   backdrop: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(RGB uint8, mask of the swatch's pixels) of `material` in `colour` seen from `distance` metres.

    With `backdrop`, a chequered plane stands 0.4 m behind the swatch (what translucent glass shows)."""
    import sapien

    from worlds import textures, visuals

    sub = world.base.scene.sub_scenes[0]
    body = sapien.render.RenderBodyComponent()
    for shape in _shapes(material, colour):
        body.attach(shape)
    entity = sapien.Entity()
    entity.add_component(body)
    entity.set_pose(sapien.Pose([0.0, 0.0, SWATCH_Z + 0.05]))
    entities = [entity]
    if backdrop:
        back = sapien.render.RenderBodyComponent()
        back.attach(visuals.primitive("box", (0.01, 0.8, 0.5), (-0.4, 0.0, 0.0),
                                      textures.checker_material(), 0.2))
        wall = sapien.Entity()
        wall.add_component(back)
        wall.set_pose(sapien.Pose([0.0, 0.0, SWATCH_Z]))
        entities.insert(0, wall)  # drawn first: translucent swatches blend over it
    for e in entities:
        sub.add_entity(e)
    camera = sapien.render.RenderCameraComponent(size, size)
    camera.set_perspective_parameters(0.05, 30.0, size * 1.1, size * 1.1, size / 2, size / 2, 0.0)
    eye = sapien.Entity()
    eye.add_component(camera)
    # Looking along -x, slightly down (x forward, y left, z up in SAPIEN's camera frame).
    tilt = 0.12
    eye.set_pose(sapien.Pose([distance * np.cos(tilt), 0.0, SWATCH_Z + distance * np.sin(tilt)],
                             _look_minus_x(tilt)))
    sub.add_entity(eye)
    label = entity.per_scene_id  # reset once the entity leaves the scene
    try:
        sub.update_render()
        camera.take_picture()
        rgb = camera.get_picture("Color")[..., :3]
        seg = camera.get_picture("PositionSegmentation")[..., 3]
    finally:
        for e in (eye, *entities):
            sub.remove_entity(e)
    if rgb.dtype != np.uint8:
        rgb = (np.clip(rgb, 0, 1) * 255).astype(np.uint8)
    mask = seg == label
    return np.ascontiguousarray(rgb), mask


def _look_minus_x(tilt: float) -> list[float]:
    """Quaternion (w, x, y, z): yaw 180 degrees, then pitch down by `tilt`."""
    c, s = np.cos(tilt / 2), np.sin(tilt / 2)
    # (0, 0, 0, 1) * (c, 0, s, 0)
    return [0.0, -s, 0.0, c]


def swatch_stats(rgb: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    """Statistics of the swatch's pixels (inner pixels only: edges against the background are left out):
    mean brightness and saturation, brightness std, mean local gradient (texture), bright-pixel share
    (highlights)."""
    import cv2

    inner = cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    f = rgb.astype(np.float32) / 255.0
    lum = f @ np.array([0.3, 0.59, 0.11], dtype=np.float32)
    gx = np.abs(np.diff(lum, axis=1))[:-1, :]
    gy = np.abs(np.diff(lum, axis=0))[:, :-1]
    both = inner[:-1, :-1] & inner[1:, :-1] & inner[:-1, 1:]
    grad = (gx + gy)[both]
    hi, lo = f.max(-1), f.min(-1)
    sat = np.where(hi > 1e-3, (hi - lo) / np.maximum(hi, 1e-3), 0.0)
    return {"pixels": float(inner.sum()), "brightness": float(lum[inner].mean()),
            "saturation": float(sat[inner].mean()), "std": float(lum[inner].std()),
            "gradient": float(grad.mean()) if grad.size else 0.0,
            "highlights": float((lum[inner] > 0.9).mean())}


def sheet(world, pairs, size: int = 192) -> np.ndarray:
    """RGB montage of swatches, one tile per (material, colour), labelled."""
    import cv2

    tiles = []
    for material, colour in pairs:
        rgb, _ = swatch_picture(world, material, colour, size)
        tile = np.ascontiguousarray(rgb[..., ::-1])
        cv2.putText(tile, f"{colour} {material}", (4, size - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 2,
                    cv2.LINE_AA)
        cv2.putText(tile, f"{colour} {material}", (4, size - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile[..., ::-1])
    cols = min(len(tiles), 6)
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i:i + cols], axis=1) for i in range(0, len(tiles), cols)]
    return np.concatenate(rows, axis=0)


def close_up(world, target, distance: float = 0.6, size: int = 320, heading: float = 0.0,
             tilt: float = 0.5) -> np.ndarray:
    """RGB uint8 of the world seen from `distance` metres away from point `target` (x, y, z), looking at it
    from direction `heading` (radians, world yaw of the viewing direction) and `tilt` down."""
    import sapien

    sub = world.base.scene.sub_scenes[0]
    camera = sapien.render.RenderCameraComponent(size, size)
    camera.set_perspective_parameters(0.02, 30.0, size * 1.2, size * 1.2, size / 2, size / 2, 0.0)
    eye = sapien.Entity()
    eye.add_component(camera)
    d = np.array([np.cos(heading) * np.cos(tilt), np.sin(heading) * np.cos(tilt), -np.sin(tilt)])
    cy, sy, ct, st = np.cos(heading / 2), np.sin(heading / 2), np.cos(tilt / 2), np.sin(tilt / 2)
    q = [cy * ct, -sy * st, cy * st, sy * ct]  # yaw(heading) * pitch(tilt down)
    eye.set_pose(sapien.Pose((np.asarray(target, dtype=float) - distance * d).tolist(), q))
    sub.add_entity(eye)
    try:
        sub.update_render()
        camera.take_picture()
        rgb = camera.get_picture("Color")[..., :3]
    finally:
        sub.remove_entity(eye)
    if rgb.dtype != np.uint8:
        rgb = (np.clip(rgb, 0, 1) * 255).astype(np.uint8)
    return np.ascontiguousarray(rgb)
