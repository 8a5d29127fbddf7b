"""A camera looking straight down on the whole home from high above, for pictures a person looks at (the
`worlds show` overview, episode videos). Its near plane sits just below the ceiling's distance, which
clips the ceiling away without a second scene.
"""

from __future__ import annotations

import numpy as np

HEIGHT = 14.0  # metres above the floor


class TopDownCamera:
    """Added to the world's scene on creation; `remove()` takes it out again."""

    def __init__(self, world, pixels_per_metre: float, multiple: int = 4):
        import sapien

        from worlds.env import CEILING_HEIGHT

        spec = world.spec
        x0, x1 = min(r.x0 for r in spec.rooms) - 0.3, max(r.x1 for r in spec.rooms) + 0.3
        y0, y1 = min(r.y0 for r in spec.rooms) - 0.3, max(r.y1 for r in spec.rooms) + 0.3
        self.width = max(multiple * 4, int((x1 - x0) * pixels_per_metre) // multiple * multiple)
        self.height = max(multiple * 4, int((y1 - y0) * pixels_per_metre) // multiple * multiple)
        self.f = pixels_per_metre * HEIGHT  # the floor (distance HEIGHT) maps at pixels_per_metre
        self.cx, self.cy = (x0 + x1) / 2, (y0 + y1) / 2
        self.camera = sapien.render.RenderCameraComponent(self.width, self.height)
        self.camera.set_perspective_parameters(HEIGHT - CEILING_HEIGHT + 0.05, HEIGHT + 1.0, self.f, self.f,
                                               self.width / 2, self.height / 2, 0.0)
        self.entity = sapien.Entity()
        self.entity.add_component(self.camera)
        # SAPIEN camera axes: x forward, y left, z up. Forward = world -z, image up = world +y, left = world -x:
        # the rotation with columns (0,0,-1), (-1,0,0), (0,1,0), as a quaternion (w, x, y, z).
        self.entity.set_pose(sapien.Pose([self.cx, self.cy, HEIGHT], [0.5, -0.5, 0.5, 0.5]))
        self.sub_scene = world.base.scene.sub_scenes[0]
        self.sub_scene.add_entity(self.entity)

    def picture(self) -> np.ndarray:
        """RGB uint8 of the scene as it is now."""
        self.sub_scene.update_render()
        self.camera.take_picture()
        rgb = self.camera.get_picture("Color")[..., :3]
        if rgb.dtype != np.uint8:
            rgb = (np.clip(rgb, 0, 1) * 255).astype(np.uint8)
        return np.ascontiguousarray(rgb)

    def pixel(self, x: float, y: float, z: float = 0.0) -> tuple[int, int]:
        """Where the world point (x, y, z) appears in the picture."""
        d = HEIGHT - z
        return int(self.width / 2 + self.f * (x - self.cx) / d), int(self.height / 2 - self.f * (y - self.cy) / d)

    def remove(self) -> None:
        self.sub_scene.remove_entity(self.entity)
