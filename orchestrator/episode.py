"""Episode specs (what to do) and the phase machine an episode record moves through.

An episode is one instruction in one world: pre-explore, rank images for target and receptacle, let a
user select, then navigate, grasp and place. The spec is immutable input; the record (in the store) holds
each phase's outcome, wall time and output, so a rerun can skip the phases whose output is durable.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Any

from plugins.roles import ROLES

SCHEMA = 1
PHASES = ("pending", "exploring", "retrieving", "selecting", "navigating", "grasping", "placing", "done")
WORK_PHASES = PHASES[1:-1]
TERMINAL = ("done", "failed")
# The simulator's state does not survive a world host restart: a rerun starts these from their first one.
SIM_PHASES = ("navigating", "grasping", "placing")
MAX_INSTRUCTION_CHARS = 1000
LATIN = re.compile(r"[A-Za-z]")
# Episode and world ids become parts of Redis keys (':' separates them) and of file paths (caches,
# recordings): no separators, no '..', no spaces.
SAFE_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,199}")


class SpecError(ValueError):
    """An episode or batch spec is invalid (the message names the field)."""


@dataclass(frozen=True)
class PluginChoice:
    name: str
    config: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "config": self.config}


@dataclass(frozen=True)
class EpisodeSpec:
    """One fetch-and-carry task. `target` / `receptacle` are ground-truth entity ids in the world, used to
    judge the selection and the skills after the fact; they are never shown to a retriever, nor to a
    selector that does not declare it reads ground truth, and they decide nothing in the episode's course.
    Both None: an unscored episode (an instruction only, as a user gives it): it runs the same, its
    success is not judged, and its result says what the robot did to the world instead."""

    episode_id: str
    world_id: str
    instruction: str
    target: str | None
    receptacle: str | None
    plugins: dict[str, PluginChoice]
    k: int = 10
    target_phrase: str = ""
    receptacle_phrase: str = ""
    min_visible_pixels: int = 1
    record: bool = False  # write a video of the simulator phases (overview camera)

    @property
    def scored(self) -> bool:
        """Whether the episode has the ids its selection and skills are judged by."""
        return self.target is not None and self.receptacle is not None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["plugins"] = {role: c.to_dict() for role, c in self.plugins.items()}
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EpisodeSpec:
        return cls(**{**d, "plugins": {r: PluginChoice(**c) for r, c in d["plugins"].items()}})


def validate_spec(spec: EpisodeSpec) -> EpisodeSpec:
    """Reject what would fail later for a reason the user can fix now."""
    where = f"episode {spec.episode_id!r}"
    for name in ("episode_id", "world_id", "target", "receptacle"):
        value = getattr(spec, name)
        if name in ("target", "receptacle") and value is None:
            continue  # an unscored episode (both None, checked below)
        if not isinstance(value, str) or not value.strip():
            raise SpecError(f"{where}: {name} must be a non-empty string")
    if (spec.target is None) != (spec.receptacle is None):
        given, missing = ("target", "receptacle") if spec.receptacle is None else ("receptacle", "target")
        raise SpecError(f"{where}: has a {given} id but no {missing} id; give both (a scored episode) or "
                        "neither (an instruction only, unscored)")
    for name in ("episode_id", "world_id"):
        if not SAFE_ID.fullmatch(getattr(spec, name)):
            raise SpecError(f"{where}: {name} {getattr(spec, name)!r} may hold only letters, digits, '_', '.' "
                            "and '-' (starting with a letter or digit, at most 200)")
    for name in ("target_phrase", "receptacle_phrase"):
        if not isinstance(getattr(spec, name), str):
            raise SpecError(f"{where}: {name} must be a string, got {getattr(spec, name)!r}")
    mvp = spec.min_visible_pixels
    if isinstance(mvp, bool) or not isinstance(mvp, int) or mvp < 1:
        raise SpecError(f"{where}: min_visible_pixels must be an integer >= 1, got {mvp!r}")
    if not isinstance(spec.instruction, str) or not spec.instruction.strip():
        raise SpecError(f"{where}: instruction is empty")
    if not LATIN.search(spec.instruction):
        raise SpecError(f"{where}: instruction has no Latin letters; the phrase extractor and models read "
                        "English instructions")
    if len(spec.instruction) > MAX_INSTRUCTION_CHARS:
        raise SpecError(f"{where}: instruction has {len(spec.instruction)} characters "
                        f"(at most {MAX_INSTRUCTION_CHARS})")
    if isinstance(spec.k, bool) or not isinstance(spec.k, int) or spec.k <= 0:
        raise SpecError(f"{where}: k must be a positive integer, got {spec.k!r}")
    missing = [role for role in ROLES if role not in spec.plugins]
    if missing:
        raise SpecError(f"{where}: no plugin chosen for {', '.join(missing)}")
    return spec


def new_record(spec: EpisodeSpec) -> dict[str, Any]:
    return {"schema": SCHEMA, "episode_id": spec.episode_id, "phase": "pending", "phases": {},
            "failure": None}


def resume_phase(record: dict[str, Any]) -> str:
    """The first phase a new attempt must run: after the last phase with a durable output, and never in
    the middle of the simulator phases (their state died with the previous attempt)."""
    for phase in WORK_PHASES:
        if record["phases"].get(phase, {}).get("outcome") != "ok":
            return SIM_PHASES[0] if phase in SIM_PHASES else phase
    return "done"
