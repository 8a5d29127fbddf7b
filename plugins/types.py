"""Data that crosses role boundaries: exploration images, queries, rankings, selections, skill results.

Everything here is plain data that round-trips through JSON (`to_dict` / `from_dict`), because it travels
between Ray actors and is stored in Redis, where only JSON is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

Mode = Literal["target", "receptacle"]
MODES: tuple[Mode, ...] = ("target", "receptacle")


class ContractError(ValueError):
    """A plugin returned something that breaks its role's contract (wrong type, missing field, NaN)."""


def _from_dict(cls, data: dict[str, Any]):
    """Build a dataclass from a dict, ignoring unknown keys so newer writers don't break older readers."""
    if not isinstance(data, dict):
        raise ContractError(f"{cls.__name__}: expected an object, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    try:
        return cls(**{k: v for k, v in data.items() if k in names})
    except TypeError as exc:
        raise ContractError(f"{cls.__name__}: {exc}") from None


@dataclass(frozen=True)
class Pose2D:
    """A base pose on the floor plane: metres and radians, world frame."""

    x: float
    y: float
    yaw: float

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Pose2D:
        pose = _from_dict(cls, data)
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in (pose.x, pose.y, pose.yaw)):
            raise ContractError(f"Pose2D: non-finite or non-numeric value in {data!r}")
        return pose


@dataclass(frozen=True)
class ImageRecord:
    """One pre-exploration image and what is known about where it was taken.

    `visible` maps an entity id (object or receptacle) to its visible pixel count and `bbox` to its box;
    both are ground truth from the simulator's segmentation. Retrievers never get them
    (`without_ground_truth`); selectors like `oracle` and the evaluation may read them.
    """

    image_id: str
    path: str
    base_pose: Pose2D
    waypoint: str = ""
    camera_pose: tuple[float, ...] = ()
    visible: dict[str, int] = field(default_factory=dict)
    bbox: dict[str, tuple[int, int, int, int]] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def shows(self, entity_id: str, min_pixels: int = 1) -> bool:
        return self.visible.get(entity_id, 0) >= min_pixels

    def without_ground_truth(self) -> ImageRecord:
        """The record as the robot knows it: `visible` and `bbox` emptied."""
        return dataclasses.replace(self, visible={}, bbox={})

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["camera_pose"] = list(self.camera_pose)
        d["bbox"] = {k: list(v) for k, v in self.bbox.items()}
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ImageRecord:
        rec = _from_dict(cls, data)
        return dataclasses.replace(
            rec,
            base_pose=Pose2D.from_dict(rec.base_pose) if isinstance(rec.base_pose, dict) else rec.base_pose,
            camera_pose=tuple(rec.camera_pose),
            bbox={k: tuple(v) for k, v in rec.bbox.items()},
        )


@dataclass(frozen=True)
class Exploration:
    """All images a pre-exploration collected in one world."""

    world_id: str
    images: tuple[ImageRecord, ...]

    def by_id(self) -> dict[str, ImageRecord]:
        return {im.image_id: im for im in self.images}

    def without_ground_truth(self) -> Exploration:
        """Every record without `visible` / `bbox` (what a retriever may be given)."""
        return dataclasses.replace(self, images=tuple(im.without_ground_truth() for im in self.images))

    def to_dict(self) -> dict[str, Any]:
        return {"world_id": self.world_id, "images": [im.to_dict() for im in self.images]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Exploration:
        if not isinstance(data, dict) or not isinstance(data.get("images"), list):
            raise ContractError("Exploration: expected {'world_id': str, 'images': [...]}")
        return cls(world_id=str(data.get("world_id", "")),
                   images=tuple(ImageRecord.from_dict(im) for im in data["images"]))


@dataclass(frozen=True)
class Query:
    """What a retriever ranks for: the whole instruction plus the phrase of one mode (when known)."""

    instruction: str
    mode: Mode
    phrase: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Ranked:
    image_id: str
    score: float


@dataclass(frozen=True)
class Ranking:
    """Images for one query, best first, cut at K."""

    mode: Mode
    items: tuple[Ranked, ...]

    def image_ids(self) -> list[str]:
        return [r.image_id for r in self.items]

    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, "items": [[r.image_id, r.score] for r in self.items]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Ranking:
        try:
            items = tuple(Ranked(str(i), float(s)) for i, s in data["items"])
            mode = data["mode"]
        except (KeyError, TypeError, ValueError) as exc:
            raise ContractError(f"Ranking: malformed ({exc})") from None
        if mode not in MODES:
            raise ContractError(f"Ranking: unknown mode {mode!r}")
        return cls(mode=mode, items=items)


@dataclass(frozen=True)
class Selection:
    """The images a user (or a simulated one) picked; None means "none of these is right".

    `target_pixel` / `receptacle_pixel`: (u, v) in the chosen image where the user points at the object /
    the receptacle, when they do; None leaves the choice of segment to the skill (plugins/roles/skills.py).
    """

    target_image: str | None
    receptacle_image: str | None
    info: dict[str, Any] = field(default_factory=dict)
    target_pixel: tuple[int, int] | None = None
    receptacle_pixel: tuple[int, int] | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Selection:
        sel = _from_dict(cls, data)
        pixels = {}
        for name in ("target_pixel", "receptacle_pixel"):
            v = getattr(sel, name)
            if v is None:
                continue
            if not (isinstance(v, list | tuple) and len(v) == 2
                    and all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in v)):
                raise ContractError(f"Selection: {name} must be two non-negative integers (u, v), got {v!r}")
            pixels[name] = (int(v[0]), int(v[1]))
        return dataclasses.replace(sel, **pixels) if pixels else sel


@dataclass(frozen=True)
class SkillResult:
    """Outcome of one manipulation skill. `reason` says why it failed; `detail` holds measurements."""

    success: bool
    reason: str = ""
    detail: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SkillResult:
        return _from_dict(cls, data)
