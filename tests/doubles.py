"""Test-double plugins for orchestrator tests: a fake world, and plugins that sleep, raise, hang, crash
their process or break their contract. Loaded through FETCHCARRY_PLUGINS=tests.doubles, the same way a
user adds an unpackaged plugin module.

Conventions of the fake world: world ids look like "w<N>"; its objects are obj0-obj3 and its receptacles
rec0-rec2 (`entities`); the explorer makes `images` records per world where image i shows entity
`obj<i % 4>` and `rec<i % 3>`; the `phrase` retriever ranks images that show the entity named by the query
phrase (without one, the first `obj<N>` / `rec<N>` the instruction names) first. Retrievers never get
`visible` (the hosts strip it), so it "sees" by that convention, from the image id's index. The fake
grasper holds the object the grasped image shows (`obj<i % 4>`), the fake placer puts it on the receptacle
its image shows (`rec<i % 3>`); the fake world scores both against the episode's ids, as the real one does
("wrong object"), and describes what it holds and where it put it (`describe_outcome`).
"""

from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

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


class RecordingRetriever:
    """Writes the records it is given to `config["out"]` (JSON), then ranks them in order: lets a test see
    what a retriever receives, across processes."""

    def __init__(self, config: dict[str, Any]):
        self.out = Path(config["out"])

    def rank(self, queries, images, k):
        self.out.write_text(json.dumps([im.to_dict() for im in images]))
        return [Ranking(q.mode, tuple(Ranked(im.image_id, 0.0) for im in images[:k])) for q in queries]


class RaisingRetriever:
    def __init__(self, config: dict[str, Any]):
        pass

    def rank(self, queries, images, k):
        raise ValueError("retriever exploded on purpose")


class MalformedRetriever:
    def __init__(self, config: dict[str, Any]):
        pass

    def rank(self, queries, images, k):
        return {"not": "a list of rankings"}


class HangingRetriever:
    def __init__(self, config: dict[str, Any]):
        pass

    def rank(self, queries, images, k):
        time.sleep(3600)


class HangingSelector:
    def __init__(self, config: dict[str, Any]):
        pass

    def select(self, request):
        time.sleep(3600)


class SlowSelector:
    """The oracle, after `sleep_s`: a selection that is still in flight when another worker's times out."""

    def __init__(self, config: dict[str, Any]):
        from orchestrator.selectors.automatic import OracleSelector

        self.sleep_s = float(config.get("sleep_s", 1.0))
        self.oracle = OracleSelector({})

    def select(self, request):
        time.sleep(self.sleep_s)
        return self.oracle.select(request)


class RecordingSelector:
    """Writes the request it is given to `config["out"]` (JSON), then takes rank 1 of each list like `top1`:
    lets a test see what a selector that reads no ground truth receives, across processes."""

    def __init__(self, config: dict[str, Any]):
        self.out = Path(config["out"])

    def select(self, request):
        from plugins.types import Selection

        self.out.write_text(json.dumps(request.to_dict()))
        return Selection(request.rankings["target"].image_ids()[0], request.rankings["receptacle"].image_ids()[0])


class Navigator:
    def __init__(self, config: dict[str, Any]):
        pass

    def navigate(self, world: FakeWorld, goal: Pose2D) -> SkillResult:
        world.base = goal
        return SkillResult(True, detail={"goal": goal.to_dict()})


class ShortNavigator:
    """Drives to the target image's pose; with something held (the drive to the receptacle), stops 0.25 m
    short of the goal and says so, as a base whose carried arm met a wall."""

    def __init__(self, config: dict[str, Any]):
        pass

    def navigate(self, world: FakeWorld, goal: Pose2D) -> SkillResult:
        if world.holding is None:
            world.base = goal
            return SkillResult(True)
        world.base = Pose2D(goal.x - 0.25, goal.y, goal.yaw)
        return SkillResult(False, "base stopped 0.250 m / 0.000 rad from the goal", {"final_error_m": 0.25})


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


class CrashOnceGrasper:
    """Kills its own process (SIGKILL) the first time, as a crashed simulator would."""

    def __init__(self, config: dict[str, Any]):
        self.marker = Path(config["marker"])

    def grasp(self, world: FakeWorld, target: Sighting) -> SkillResult:
        # exclusive create: two hosts grasping at once must not both see no marker and both crash
        try:
            os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            pass
        else:
            os.kill(os.getpid(), signal.SIGKILL)
        world.holding = target.image.image_id
        return SkillResult(True)


class HangingGrasper:
    def __init__(self, config: dict[str, Any]):
        pass

    def grasp(self, world: FakeWorld, target: Sighting) -> SkillResult:
        time.sleep(3600)
        return SkillResult(True)


class FailingGrasper:
    def __init__(self, config: dict[str, Any]):
        pass

    def grasp(self, world: FakeWorld, target: Sighting) -> SkillResult:
        return SkillResult(False, "object slipped")


class Placer:
    def __init__(self, config: dict[str, Any]):
        pass

    def place(self, world: FakeWorld, receptacle: Sighting) -> SkillResult:
        if world.holding is None:
            return SkillResult(False, "nothing held")
        world.placed_at = receptacle.image.image_id
        return SkillResult(True, detail={"on": receptacle.image.image_id})


class FailingPlacer:
    def __init__(self, config: dict[str, Any]):
        pass

    def place(self, world: FakeWorld, receptacle: Sighting) -> SkillResult:
        return SkillResult(False, "no free spot seen")


@hookimpl
def fetchcarry_worlds():
    return [Provided("fake", FakeWorlds)]


@hookimpl
def fetchcarry_explorers():
    return [Provided("fake", FakeExplorer)]


@hookimpl
def fetchcarry_retrievers():
    return [Provided("phrase", PhraseRetriever), Provided("raising", RaisingRetriever),
            Provided("recording", RecordingRetriever, required=("out",)),
            Provided("malformed", MalformedRetriever), Provided("hang", HangingRetriever)]


@hookimpl
def fetchcarry_selectors():
    return [Provided("hang", HangingSelector), Provided("slow", SlowSelector, ground_truth=True),
            Provided("recording", RecordingSelector, required=("out",))]


@hookimpl
def fetchcarry_navigators():  # the fake skills read and change the fake world's state: ground truth
    return [Provided("fake", Navigator, ground_truth=True), Provided("short", ShortNavigator, ground_truth=True)]


@hookimpl
def fetchcarry_graspers():
    return [Provided(name, cls, ground_truth=True) for name, cls in (
        ("fake", Grasper), ("crash-once", CrashOnceGrasper), ("hang", HangingGrasper), ("fail", FailingGrasper))]


@hookimpl
def fetchcarry_placers():
    return [Provided("fake", Placer, ground_truth=True), Provided("fail", FailingPlacer, ground_truth=True)]


class FakeMapper:
    """A map of nothing: the fake skills need none (they read the fake world)."""

    stored = False

    def __init__(self, config: dict[str, Any]):
        self.config = config

    def build(self, exploration: Exploration, world: Any) -> RobotMap:
        return RobotMap("fake", Occupancy(np.zeros((1, 1), np.int8), 0.0, 0.0), (), ())


@hookimpl
def fetchcarry_mappers():
    return [Provided("fake", FakeMapper)]
