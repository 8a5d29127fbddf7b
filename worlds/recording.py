"""Episode videos: an overview camera looking down on the whole home, sampled while the skills step the
simulator, written as an MP4 beside the episode (`fetchcarry run --record N`).

Why a top-down camera high above (the same trick as `worlds.overview`): one view shows the robot's path,
the grasp and the place without a camera rig per room; its near plane sits just below the ceiling's
distance, so the ceiling is clipped away.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

HEIGHT = 14.0  # metres above the floor
FPS = 15


class Recorder:
    """Captures a frame every `every` simulator steps of `world` until `close()` writes the video."""

    def __init__(self, world, out: Path, every: int = 4, pixels_per_metre: float = 36.0):
        import sapien

        from worlds.env import CEILING_HEIGHT

        self.world = world
        self.out = Path(out)
        self.every = max(1, int(every))
        self.frames: list[np.ndarray] = []
        self._count = 0
        spec = world.spec
        x0, x1 = min(r.x0 for r in spec.rooms) - 0.3, max(r.x1 for r in spec.rooms) + 0.3
        y0, y1 = min(r.y0 for r in spec.rooms) - 0.3, max(r.y1 for r in spec.rooms) + 0.3
        # Even sizes that are multiples of 16 keep video encoders happy.
        width = max(64, int((x1 - x0) * pixels_per_metre) // 16 * 16)
        height = max(64, int((y1 - y0) * pixels_per_metre) // 16 * 16)
        f = pixels_per_metre * HEIGHT
        self.camera = sapien.render.RenderCameraComponent(width, height)
        self.camera.set_perspective_parameters(HEIGHT - CEILING_HEIGHT + 0.05, HEIGHT + 1.0, f, f,
                                               width / 2, height / 2, 0.0)
        self.entity = sapien.Entity()
        self.entity.add_component(self.camera)
        # Camera x forward = world -z; image up = world +y (see worlds.overview).
        self.entity.set_pose(sapien.Pose([(x0 + x1) / 2, (y0 + y1) / 2, HEIGHT], [0.5, -0.5, 0.5, 0.5]))
        self.sub_scene = world.base.scene.sub_scenes[0]
        self.sub_scene.add_entity(self.entity)
        world.step_observers.append(self._on_step)
        self.capture()

    def _on_step(self) -> None:
        self._count += 1
        if self._count % self.every == 0:
            self.capture()

    def capture(self) -> None:
        self.sub_scene.update_render()
        self.camera.take_picture()
        rgb = self.camera.get_picture("Color")[..., :3]
        if rgb.dtype != np.uint8:
            rgb = (np.clip(rgb, 0, 1) * 255).astype(np.uint8)
        self.frames.append(np.ascontiguousarray(rgb))

    def close(self) -> Path:
        """Stop capturing and write the MP4 atomically (temp file, then rename); returns its path."""
        if self._on_step in self.world.step_observers:
            self.world.step_observers.remove(self._on_step)
            self.capture()
            self.sub_scene.remove_entity(self.entity)
        import imageio.v2 as imageio

        self.out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".rec-", suffix=".mp4", dir=self.out.parent)
        os.close(fd)
        try:
            with imageio.get_writer(tmp, fps=FPS, codec="libx264", macro_block_size=16) as writer:
                for frame in self.frames:
                    writer.append_data(frame)
            os.chmod(tmp, 0o644)
            os.replace(tmp, self.out)
        finally:
            Path(tmp).unlink(missing_ok=True)
        return self.out
