"""Worlds by id: the procedural world plugin's loader.

Apart from worlds/env.py so that a world's spec and entity ids can be had without importing the simulator
(seconds of SAPIEN, ManiSkill and torch imports): the CLI checks a batch's ids against its worlds before any
work. `load` imports the simulator on first use.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from plugins.roles.worlds import WorldError
from worlds.spec import WorldSpec, validate

if TYPE_CHECKING:
    from worlds.env import World

CAMERA_SIZE = 320  # square head images; see worlds/README.md (render cost vs pixels)
WORLD_ID = re.compile(r"^w(\d{1,12})$")


class WorldLoader:
    """Loads worlds by id into one long-lived env (built on first use).

    A world id is either found as `<dataset>/worlds/<id>/world.json` (config `dataset`), or is `w<seed>` and
    generated from that seed with the generator params in config `params`.
    """

    def __init__(self, config: dict[str, Any] | None = None):
        config = config or {}
        self.dataset = Path(config["dataset"]) if config.get("dataset") else None
        self.params = config.get("params") or {}
        self.camera_size = int(config.get("camera_size", CAMERA_SIZE))
        self.env = None
        self.world: World | None = None

    def spec(self, world_id: str) -> WorldSpec:
        """The world's spec, without a simulator: read from the dataset or generated from its seed."""
        if self.dataset is not None:
            path = self.dataset / "worlds" / world_id / "world.json"
            if path.is_file():
                return validate(WorldSpec.from_json(path.read_text()))
        m = WORLD_ID.match(world_id)
        if not m:
            where = f" in {self.dataset}" if self.dataset else ""
            raise WorldError(f"unknown world {world_id!r}{where}: expected a dataset world or 'w<seed>'")
        from worlds.generator import GeneratorParams, generate

        return generate(int(m.group(1)), world_id, GeneratorParams.from_dict(self.params))

    def entities(self, world_id: str) -> dict[str, list[str]]:
        """The ids of the world's objects and receptacles, without a simulator (see the role's contract)."""
        spec = self.spec(world_id)
        return {"objects": [o.id for o in spec.objects], "receptacles": [r.id for r in spec.receptacles]}

    def load(self, world_id: str) -> World:
        return self.load_spec(self.spec(world_id))

    def load_spec(self, spec: WorldSpec) -> World:
        """Build `spec` (validated first), reusing the env and its renderer when one exists."""
        import gymnasium as gym

        from worlds.env import ENV_ID, HEAD_CAMERA, World

        validate(spec)
        if self.env is None:

            self.env = gym.make(ENV_ID, world=spec, obs_mode="none", render_mode=None, sim_backend="cpu",
                                sensor_configs=dict(width=self.camera_size, height=self.camera_size))
            self.env.reset(seed=spec.seed)
            # First capture compiles the shaders (seconds on lavapipe): pay it here, once per process,
            # so that exploration timings are steady.
            self.env.unwrapped.scene.update_render(update_sensors=True, update_human_render_cameras=False)
            self.env.unwrapped._sensors[HEAD_CAMERA].camera._render_cameras[0].take_picture()
        else:
            self.env.reset(seed=spec.seed, options={"reconfigure": True, "world": spec})
        self.world = World(self.env, spec)
        return self.world

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None
