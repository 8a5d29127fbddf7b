"""Role `world`: builds or loads a simulated world by id.

The world object is opaque to the orchestrator. The world host (one Ray actor per worker) keeps it in
process and hands it to the explorer and skill plugins, which must know how to drive it.

Optional methods of the world object, which the world host calls where they exist:
- `start_recording(path)`: a recorder whose `close()` writes a video of the skills.
- `score_grasp(result, target_id)` / `score_place(result, target_id, receptacle_id)`: the skill's
  `SkillResult` as the world's ground truth judges it (the skills never see the episode's entity ids; a
  look-alike grasped is the failure "wrong object"). Called only for an episode with those ids.
- `describe_outcome()`: what the episode has done to the world so far, read from the simulator after a
  skill (JSON data: the object held, the objects carried from where onto what, and a one-line `summary`):
  how the report tells what happened in an episode without ids, which cannot be scored.
"""

from __future__ import annotations

from typing import Any, Protocol

from plugins.markers import hookspec
from plugins.provided import Provided


class WorldLoader(Protocol):
    def load(self, world_id: str) -> Any:
        """Return the world `world_id`, ready for exploration and skills.

        May reuse the previous world's simulator (switching worlds should not restart the renderer).
        Raises `WorldError` for an id it does not know or a world spec that is invalid.
        """

    def close(self) -> None:
        """Release simulator resources. Called once when the host shuts down."""

    def entities(self, world_id: str) -> dict[str, list[str]]:
        """Optional. `{"objects": [...], "receptacles": [...]}`: the entity ids of world `world_id`, without
        building it. Lets the CLI refuse an episode whose target or receptacle is not in its world before
        any work (else the mistake shows only after exploring, as "no target image selected"). Raises
        `WorldError` for an unknown world. The CLI builds the loader in its own process to ask this, so a
        loader's constructor should be cheap, leaving the simulator to `load`.
        """


class WorldError(ValueError):
    """The world cannot be built: unknown id, invalid spec, missing asset."""


@hookspec
def fetchcarry_worlds() -> list[Provided]:
    """Offer world loaders: `Provided(name, factory)` where `factory(config)` returns a `WorldLoader`."""
