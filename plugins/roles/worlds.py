"""Role `world`: builds or loads a simulated world by id.

The world object is opaque to the orchestrator. The world host (one Ray actor per worker) keeps it in
process and hands it to the explorer and skill plugins, which must know how to drive it.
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


class WorldError(ValueError):
    """The world cannot be built: unknown id, invalid spec, missing asset."""


@hookspec
def fetchcarry_worlds() -> list[Provided]:
    """Offer world loaders: `Provided(name, factory)` where `factory(config)` returns a `WorldLoader`."""
