"""Episode videos: the top-down camera (worlds.topdown) sampled while the skills step the simulator, written
as an MP4 beside the episode (`fetchcarry run --record N`). One view shows the robot's path, the grasp and
the place without a camera rig per room.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plugins.files import atomic_write

FPS = 15


class Recorder:
    """Captures a frame every `every` simulator steps of `world` until `close()` writes the video."""

    def __init__(self, world, out: Path, every: int = 4, pixels_per_metre: float = 36.0):
        from worlds.topdown import TopDownCamera

        self.world = world
        self.out = Path(out)
        self.every = max(1, int(every))
        self.frames: list[np.ndarray] = []
        self._count = 0
        self.view = TopDownCamera(world, pixels_per_metre, multiple=16)  # video encoders like multiples of 16
        world.step_observers.append(self._on_step)
        self.capture()

    def _on_step(self) -> None:
        self._count += 1
        if self._count % self.every == 0:
            self.capture()

    def capture(self) -> None:
        self.frames.append(self.view.picture())

    def close(self) -> Path:
        """Stop capturing and write the MP4 atomically (temp file, then rename); returns its path."""
        if self._on_step in self.world.step_observers:
            self.world.step_observers.remove(self._on_step)
            self.capture()
            self.view.remove()
        import imageio.v2 as imageio

        def write(tmp: Path) -> None:
            with imageio.get_writer(tmp, fps=FPS, codec="libx264", macro_block_size=16) as writer:
                for frame in self.frames:
                    writer.append_data(frame)

        return atomic_write(self.out, write, suffix=".mp4")
