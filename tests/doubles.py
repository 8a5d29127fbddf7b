"""Test-double plugins that misbehave, for orchestrator tests: plugins that sleep, raise, hang, crash their
process, break their contract or record what they are given. Loaded through
FETCHCARRY_PLUGINS=orchestrator.fakes,tests.doubles (tests/conftest.py), the same way a user adds an
unpackaged plugin module; the well-behaved fake world and skills they run beside are orchestrator/fakes.py's.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import Any

from orchestrator.fakes import FakeWorld
from plugins import Provided, hookimpl
from plugins.roles.skills import Sighting
from plugins.types import Pose2D, Ranked, Ranking, SkillResult

__version__ = "0.0-test"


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
        from orchestrator.selectors.oracle import OracleSelector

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


class FailingPlacer:
    def __init__(self, config: dict[str, Any]):
        pass

    def place(self, world: FakeWorld, receptacle: Sighting) -> SkillResult:
        return SkillResult(False, "no free spot seen")


@hookimpl
def fetchcarry_retrievers():
    return [Provided("raising", RaisingRetriever), Provided("recording", RecordingRetriever, required=("out",)),
            Provided("malformed", MalformedRetriever), Provided("hang", HangingRetriever)]


@hookimpl
def fetchcarry_selectors():
    return [Provided("hang", HangingSelector), Provided("slow", SlowSelector, ground_truth=True),
            Provided("recording", RecordingSelector, required=("out",))]


@hookimpl
def fetchcarry_navigators():  # the fake skills read and change the fake world's state: ground truth
    return [Provided("short", ShortNavigator, ground_truth=True)]


@hookimpl
def fetchcarry_graspers():
    return [Provided(name, cls, ground_truth=True) for name, cls in (
        ("crash-once", CrashOnceGrasper), ("hang", HangingGrasper), ("fail", FailingGrasper))]


@hookimpl
def fetchcarry_placers():
    return [Provided("fail", FailingPlacer, ground_truth=True)]
