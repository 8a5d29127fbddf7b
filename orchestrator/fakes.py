"""The fake plugin set: a world, explorer, mapper, retriever and skills that need no simulator, no model and
no GPU, so the orchestrator (Ray hosts, Redis store, CLI) can be run and measured on its own. The tests
(tests/) and the orchestration benchmarks (bench/) both drive it; neither ships it as a default: it is
registered only where FETCHCARRY_PLUGINS names this module, the way a user adds an unpackaged plugin module.

Conventions of the fake world: world ids look like "w<N>"; its objects are obj0-obj3 and its receptacles
rec0-rec2 (`entities`); the explorer makes `images` records per world where image i shows entity
`obj<i % 4>` and `rec<i % 3>`; the `phrase` retriever ranks images that show the entity named by the query
phrase (without one, the first `obj<N>` / `rec<N>` the instruction names) first. Retrievers never get
`visible` (the hosts strip it), so it "sees" by that convention, from the image id's index. The fake
grasper holds the object the grasped image shows (`obj<i % 4>`), the fake placer puts it on the receptacle
its image shows (`rec<i % 3>`); the fake world scores both against the episode's ids, as the real one does
("wrong object"), and describes what it holds and where it put it (`describe_outcome`).

`fake_specs` builds episodes on these plugins (every role `fake`, retriever `phrase`, selector `oracle`);
`write_spec_file` writes them as the JSON spec file `fetchcarry run` reads.
"""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from orchestrator.episode import EpisodeSpec, PluginChoice
from plugins import Provided, hookimpl
from plugins.roles.mapping import Occupancy, RobotMap
from plugins.roles.skills import Sighting
from plugins.types import Exploration, ImageRecord, Pose2D, Ranked, Ranking, SkillResult

__version__ = "0.0-test"


class FakeWorld:
    def __init__(self, world_id: str, config: dict[str, Any]):
        self.world_id = world_id
        self.images = int(config.get("images", 12))
        self.loaded_at = time.time()
        self.holding: str | None = None  # the grasped image's id
        self.placed_at: str | None = None  # the receptacle image's id it was put down at
        self.base = Pose2D(0.0, 0.0, 0.0)

    def _held_object(self) -> str | None:
        return _shown(self.holding, "obj") if self.holding else None

    def score_grasp(self, result: SkillResult, target_id: str) -> SkillResult:
        if not result.success or self._held_object() == target_id:
            return result
        return SkillResult(False, "wrong object", {**result.detail, "scored": {"taken": [self._held_object()]}})

    def score_place(self, result: SkillResult, target_id: str, receptacle_id: str) -> SkillResult:
        if not result.success:
            return result
        if self._held_object() != target_id:
            return SkillResult(False, "wrong object", result.detail)
        if _shown(self.placed_at, "rec") != receptacle_id:
            return SkillResult(False, "wrong receptacle", result.detail)
        return result

    def describe_outcome(self) -> dict[str, Any]:
        held = self._held_object()
        if held is None:
            return {"held": None, "moved": [], "summary": "nothing moved"}
        onto = _shown(self.placed_at, "rec") if self.placed_at else None
        return {"held": None if onto else held, "moved": [{"object": held, "from": "", "onto": onto}],
                "summary": f"{held} carried onto {onto}" if onto else f"{held} held"}


class FakeWorlds:
    def __init__(self, config: dict[str, Any]):
        self.config = config

    def load(self, world_id: str) -> FakeWorld:
        if not world_id.startswith("w"):
            raise ValueError(f"fake world ids start with 'w', got {world_id!r}")
        return FakeWorld(world_id, self.config)

    def entities(self, world_id: str) -> dict[str, list[str]]:
        if not world_id.startswith("w"):
            raise ValueError(f"fake world ids start with 'w', got {world_id!r}")
        return {"objects": [f"obj{i}" for i in range(4)], "receptacles": [f"rec{i}" for i in range(3)]}

    def close(self) -> None:
        pass


class FakeExplorer:
    def __init__(self, config: dict[str, Any]):
        self.config = config

    def explore(self, world: FakeWorld, cache_dir: str) -> Exploration:
        images = []
        for i in range(world.images):
            path = Path(cache_dir) / f"{i:03d}.png"
            if not path.exists():  # a flat colour per image, so pages and contact sheets show something
                Image.new("RGB", (32, 32), ((60 * i) % 256, (100 + 40 * i) % 256, (200 - 30 * i) % 256)).save(path)
            images.append(ImageRecord(
                image_id=f"{world.world_id}-{i:03d}", path=str(path), base_pose=Pose2D(float(i), 0.0, 0.0),
                waypoint=f"wp{i // 4}", visible=fake_shows(f"{world.world_id}-{i:03d}")))
        return Exploration(world.world_id, tuple(images))


class PhraseRetriever:
    """Ranks by the query phrase read as an entity id; `sleep_s` adds CPU-bound work per call."""

    def __init__(self, config: dict[str, Any]):
        self.spin_s = float(config.get("spin_s", 0.0))
        self.pid_dir = config.get("pid_dir")

    def rank(self, queries, images, k):
        if self.pid_dir:  # lets a test find and kill -9 the retrieval host while it ranks
            Path(self.pid_dir, f"{os.getpid()}.pid").write_text(str(os.getpid()))
        end = time.perf_counter() + self.spin_s
        while time.perf_counter() < end:
            pass
        out = []
        for q in queries:
            phrase = q.phrase or _mentioned(q.instruction, "obj" if q.mode == "target" else "rec")
            score = {im.image_id: float(fake_shows(im.image_id).get(phrase, 0)) for im in images}
            scored = sorted(images, key=lambda im: (-score[im.image_id], im.image_id))
            out.append(Ranking(q.mode, tuple(Ranked(im.image_id, score[im.image_id]) for im in scored[:k])))
        return out


def fake_shows(image_id: str) -> dict[str, int]:
    """What image `<world>-<i>` of the fake explorer shows (its `visible`), known by construction."""
    i = int(image_id.rsplit("-", 1)[1])
    return {f"obj{i % 4}": 100, f"rec{i % 3}": 500}


def _mentioned(instruction: str, kind: str) -> str:
    """The first entity id of a kind ("obj", "rec") the instruction names: the fake's phrase extraction, for
    a query without a phrase (the real retrievers extract theirs from the instruction likewise)."""
    found = re.search(rf"\b{kind}\d+\b", instruction)
    return found.group(0) if found else ""


def _shown(image_id: str, kind: str) -> str:
    """The object ("obj") or the receptacle ("rec") that image `image_id` shows."""
    return next(e for e in fake_shows(image_id) if e.startswith(kind))


class Navigator:
    def __init__(self, config: dict[str, Any]):
        pass

    def navigate(self, world: FakeWorld, goal: Pose2D) -> SkillResult:
        world.base = goal
        return SkillResult(True, detail={"goal": goal.to_dict()})


class Grasper:
    """Grasps after `spin_s` of busy CPU (a CPU-bound skill for throughput benchmarks) and `sleep_s` of
    waiting (a skill that takes time without the CPU, for tests that need episodes in flight)."""

    def __init__(self, config: dict[str, Any]):
        self.spin_s = float(config.get("spin_s", 0.0))
        self.sleep_s = float(config.get("sleep_s", 0.0))
        self.pid_dir = config.get("pid_dir")

    def grasp(self, world: FakeWorld, target: Sighting) -> SkillResult:
        if self.pid_dir:  # lets a test find and kill -9 this process while it grasps
            Path(self.pid_dir, f"{os.getpid()}.pid").write_text(str(os.getpid()))
        end = time.perf_counter() + self.spin_s
        while time.perf_counter() < end:
            pass
        time.sleep(self.sleep_s)
        world.holding = target.image.image_id
        # numpy values, as real skills measure them: the host must hand back plain JSON
        return SkillResult(True, detail={"lifted": np.bool_(True), "height": np.float32(0.25),
                                         "path": np.zeros(2)})


class Placer:
    def __init__(self, config: dict[str, Any]):
        pass

    def place(self, world: FakeWorld, receptacle: Sighting) -> SkillResult:
        if world.holding is None:
            return SkillResult(False, "nothing held")
        world.placed_at = receptacle.image.image_id
        return SkillResult(True, detail={"on": receptacle.image.image_id})


class FakeMapper:
    """A map of nothing: the fake skills need none (they read the fake world)."""

    stored = False

    def __init__(self, config: dict[str, Any]):
        self.config = config

    def build(self, exploration: Exploration, world: Any) -> RobotMap:
        return RobotMap("fake", Occupancy(np.zeros((1, 1), np.int8), 0.0, 0.0), (), ())


@hookimpl
def fetchcarry_worlds():
    return [Provided("fake", FakeWorlds)]


@hookimpl
def fetchcarry_explorers():
    return [Provided("fake", FakeExplorer)]


@hookimpl
def fetchcarry_mappers():
    return [Provided("fake", FakeMapper)]


@hookimpl
def fetchcarry_retrievers():
    return [Provided("phrase", PhraseRetriever)]


@hookimpl
def fetchcarry_navigators():  # the fake skills read and change the fake world's state: ground truth
    return [Provided("fake", Navigator, ground_truth=True)]


@hookimpl
def fetchcarry_graspers():
    return [Provided("fake", Grasper, ground_truth=True)]


@hookimpl
def fetchcarry_placers():
    return [Provided("fake", Placer, ground_truth=True)]


def fake_plugins(**overrides: Any) -> dict[str, PluginChoice]:
    """All roles on the fake plugins; `grasper="hang"` or `grasper=("fake", {"spin_s": 1})` overrides."""
    names = {"world": "fake", "explorer": "fake", "mapper": "fake", "retriever": "phrase", "selector": "oracle",
             "navigator": "fake", "grasper": "fake", "placer": "fake"}
    choices = {}
    for role, name in names.items():
        given = overrides.get(role, name)
        name, config = (given, {}) if isinstance(given, str) else given
        choices[role] = PluginChoice(name, config)
    return choices


def fake_specs(n: int, worlds: int = 2, k: int = 5, **plugin_overrides: Any) -> list[EpisodeSpec]:
    plugins = fake_plugins(**plugin_overrides)
    return [EpisodeSpec(episode_id=f"e{i:03d}", world_id=f"w{i % worlds}",
                        instruction=f"bring obj{i % 4} to rec{i % 3}", target=f"obj{i % 4}",
                        receptacle=f"rec{i % 3}", plugins=plugins, k=k, target_phrase=f"obj{i % 4}",
                        receptacle_phrase=f"rec{i % 3}") for i in range(n)]


def write_spec_file(path: Path, specs: list[EpisodeSpec]) -> Path:
    """`specs` as the JSON spec file `fetchcarry run` reads (the plugins of the first spec for all)."""
    data = {"schema": 1, "k": 5,
            "plugins": {role: c.to_dict() for role, c in specs[0].plugins.items()},
            "episodes": [{"id": s.episode_id, "world_id": s.world_id, "instruction": s.instruction,
                          "target": s.target, "receptacle": s.receptacle, "target_phrase": s.target_phrase,
                          "receptacle_phrase": s.receptacle_phrase} for s in specs]}
    path.write_text(json.dumps(data))
    return path
