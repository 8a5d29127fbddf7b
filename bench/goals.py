"""Every benchmark figure's goal and which way is better, in one place.

A rule is (bench, figure-name pattern, Goal); the first rule whose bench matches and whose pattern matches
the figure's name (`fnmatch`, so `*` spans any text) applies. Every figure a benchmark reports must match
one (tests/test_bench.py checks the figures of every module's smoke run): a new figure comes with its rule.

A goal's `target` is set only where the project has stated one, and `source` says where; the others carry
the direction alone (the table then shows the value beside "higher/lower is better" and no verdict).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fnmatch import fnmatchcase
from typing import Literal

Better = Literal["higher", "lower"]

ISSUE_RANKING = "issue #42: ranking with the text side under 20 ms at 100 images, 60 ms at 10,000"
PROTOCOL = "README, the protocol's goals (overall SR >= 0.60, grasp >= 0.85 per category, place >= 0.95)"
SKILLS_8S = "README, Skills: the four skills of an episode within 8 s"
SKILLS_6S = "issue #37: navigate + grasp + place within 6 s per episode on one core"
EXACTLY_ONCE = "README, Faults: no episode lost, none duplicated"
MAP = "issue #37: a world's map built in 5 s or less on one core"
FIRST_TOUCH = "issue #37: a home's first touch (features and map) within 20 s"
PART_BLIND = "worlds/README.md: part-blind oracles R@10 <= 0.5 (galleries hard enough)"


@dataclass(frozen=True)
class Goal:
    better: Better
    target: float | None = None  # None: no goal set, only the direction
    source: str = ""

    def met(self, value: float | None) -> bool | None:
        """Whether `value` meets the target; None where there is no value or no target."""
        if value is None or self.target is None or math.isnan(value):
            return None
        return value >= self.target if self.better == "higher" else value <= self.target

    def describe(self, unit: str = "") -> str:
        if self.target is None:
            return f"{self.better} is better"
        sign = "≥" if self.better == "higher" else "≤"
        return f"{sign} {self.target:g} {unit}".rstrip()


def _h(target: float | None = None, source: str = "") -> Goal:
    return Goal("higher", target, source)


def _l(target: float | None = None, source: str = "") -> Goal:
    return Goal("lower", target, source)


RULES: tuple[tuple[str, str, Goal], ...] = (
    # -- ranking: one instruction, both modes
    ("ranking", "latency incl. text, 100 images", _l(20, ISSUE_RANKING)),
    ("ranking", "latency incl. text, 10000 images", _l(60, ISSUE_RANKING)),
    ("ranking", "*", _l()),  # the other latencies (cached text, the old text path, text alone, smaller sizes)
    # -- success through the orchestrator, oracle skills
    ("success", "grasp success*", _h(0.85, PROTOCOL)),
    ("success", "place success*", _h(0.95, PROTOCOL)),
    ("success", "overall success", _h(0.60, PROTOCOL)),
    ("success", "batch wall", _l()),
    # -- the robot's map against the spec
    ("mapping", "surface height error*", _l()),
    ("mapping", "map build per world (mean)", _l(5, MAP)),
    ("mapping", "map build per world (max)", _l()),
    ("mapping", "first touch: * (mean)", _l(20, FIRST_TOUCH)),
    ("mapping", "first touch: *", _l()),
    ("mapping", "map build per world, wall*", _l()),
    ("mapping", "map size on disk*", _l()),
    ("mapping", "surfaces matching no receptacle*", _l()),
    ("mapping", "arm obstacle*", _l()),
    ("mapping", "footprints reaching too far", _l()),  # false obstacles, missed solid space, boxes per world
    ("mapping", "*", _h()),  # surfaces found, footprint IoU, occupancy agreement
    # -- explorers: the spec-free one beside the spec-planned one
    ("explorers", "*: surfaces found", _h()),
    ("explorers", "*: free floor found", _h()),
    ("explorers", "*", _l()),  # images and build time per world
    # -- skills alone
    ("skills", "* grasp success", _h(0.85, PROTOCOL)),
    ("skills", "* place success*", _h(0.95, PROTOCOL)),
    ("skills", "* episode skills wall (max)", _l(8, SKILLS_8S)),
    ("skills", "* episode skills wall*", _l()),
    # -- soak: every fault at once
    ("soak", "episodes lost", _l(0, EXACTLY_ONCE)),
    ("soak", "episodes duplicated", _l(0, EXACTLY_ONCE)),
    ("soak", "episodes done", _h()),
    ("soak", "*", _l()),  # attempts, latencies, memory, wall
    # -- orchestration and episodes
    ("orchestration", "throughput*", _h()),
    ("orchestration", "*", _l()),
    ("episodes", "perception: navigate + grasp + place (mean)", _l(6, SKILLS_6S)),
    ("episodes", "*throughput*", _h()),
    ("episodes", "*episodes done*", _h()),
    ("episodes", "*", _l()),  # walls and peak memory
    # -- features, training
    ("features", "*", _h()),  # images/s and the speed-up
    ("training", "*", _l()),
    # -- worlds and segmenters
    ("worlds", "oracle R@10 *", _l(0.5, PART_BLIND)),
    ("worlds", "*fps", _h()),
    ("worlds", "*", _l()),  # build, switch and dataset times
    ("segmenters", "* time", _l()),
    ("segmenters", "*", _h()),  # IoU figures
    ("labeler_accuracy", "*", _h()),  # precision and recall
)


def goal_for(bench: str, name: str) -> Goal | None:
    """The goal of figure `name` of benchmark `bench`, or None where no rule names it."""
    for b, pattern, goal in RULES:
        if fnmatchcase(bench, b) and fnmatchcase(name, pattern):
            return goal
    return None
