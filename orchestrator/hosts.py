"""The processes that hold plugins: a world host per worker, one retrieval host, one selection host.

Hosts are plain classes (the runner wraps them in Ray actors), so they work the same in a test or a
notebook. Each builds its own plugin Registry: pluggy managers and most implementations do not pickle, so
only plugin names and configs cross process boundaries. Everything a host returns is JSON-able data,
checked against the role's contract here, so a plugin's malformed output fails its episode with a reason
instead of surfacing later as a confusing error somewhere else.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from orchestrator.episode import EpisodeSpec, PluginChoice
from orchestrator.maps import DEFAULT_MAPPER, load_or_build
from plugins import Registry, config_hash
from plugins.roles.selection import SelectionRequest
from plugins.roles.skills import RobotView, Sighting
from plugins.seeding import seed_episode
from plugins.types import ContractError, Exploration, Pose2D, Query, Ranking, Selection, SkillResult


class _Plugins:
    """Implementations built on first use and kept, one per (role, name, config)."""

    def __init__(self) -> None:
        self.registry = Registry()
        self._built: dict[tuple[str, str, str], Any] = {}

    def get(self, role: str, choice: dict[str, Any]) -> Any:
        key = (role, choice["name"], config_hash(choice.get("config", {})))
        if key not in self._built:
            self._built[key] = self.registry.create(role, choice["name"], choice.get("config", {}))
        return self._built[key]

    def reads_ground_truth(self, role: str, name: str) -> bool:
        """Whether the plugin's entry declares it reads simulator ground truth (`Provided.ground_truth`)."""
        return self.registry.get(role, name).provided.ground_truth


def _plain(value: Any, who: str) -> Any:
    """`value` as plain JSON data: numpy scalars and arrays (common in skill measurements) become Python
    numbers and lists; anything else that JSON cannot hold breaks the contract."""
    if isinstance(value, dict):
        return {str(k): _plain(v, who) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v, who) for v in value]
    if value is None or isinstance(value, str | bool | int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if hasattr(value, "tolist"):  # numpy scalar or array
        return _plain(value.tolist(), who)
    raise ContractError(f"{who} returned a {type(value).__name__}, which is not JSON data")


def _goes_on(belief: SkillResult, scored: SkillResult) -> SkillResult:
    """The grasp as the episode goes on with it. A grasp the grasper believes done goes on to the placement
    whatever ground truth says, as a robot that lifted a look-alike would: the world's verdict ("wrong
    object", "target not held") is kept in `detail["verdict"]` for the report, and the placement is judged
    at the end like any other (only the target resting on the receptacle is the task done)."""
    if belief.success and not scored.success:
        return SkillResult(True, "", {**scored.detail, "verdict": scored.reason})
    return scored


def _expect(value: Any, cls: type, who: str) -> Any:
    if not isinstance(value, cls):
        raise ContractError(f"{who} returned {type(value).__name__}, expected {cls.__name__}")
    return value


_NODE: dict[str, Any] = {}


def _node() -> dict[str, Any]:
    """This process's Ray node: id, address and name (`ray start --node-name`); the same fields, empty,
    outside Ray (a test or a notebook)."""
    if not _NODE:
        try:
            import ray

            if not ray.is_initialized():
                raise RuntimeError
            node_id = ray.get_runtime_context().get_node_id()
            info = next((n for n in ray.nodes() if n["NodeID"] == node_id), {})
            _NODE.update(id=node_id, ip=info.get("NodeManagerAddress") or ray.util.get_node_ip_address(),
                         name=info.get("NodeName", ""))
        except (ImportError, RuntimeError):
            return {"id": "", "ip": "", "name": ""}
    return dict(_NODE)


class WorldHost:
    """Holds one simulator (through the world plugin) and the plugins that need it in process."""

    def __init__(self, work_dir: str):
        self.work_dir = Path(work_dir)
        self.plugins = _Plugins()
        self.world: Any = None
        self.world_key: tuple | None = None

    def pid(self) -> int:
        return os.getpid()

    def where(self) -> dict[str, Any]:
        """The node this host runs on (recorded with each episode), and the runner's probe that a host
        answers again after its process or node died."""
        return {**_node(), "pid": os.getpid()}

    def _world(self, spec: EpisodeSpec, fresh: bool) -> Any:
        choice = spec.plugins["world"].to_dict()
        key = (choice["name"], config_hash(choice["config"]), spec.world_id)
        if fresh or self.world is None or key != self.world_key:
            self.world = self.plugins.get("world", choice).load(spec.world_id)
            self.world_key = key
        return self.world

    def _exploration(self, spec: EpisodeSpec) -> tuple[Exploration, Path]:
        """The world's exploration (the explorer's cache answers after the first time) and its folder."""
        choice = spec.plugins["explorer"].to_dict()
        world_choice = spec.plugins["world"]
        cache_dir = (self.work_dir / "explorations" / world_choice.name / config_hash(world_choice.config)
                     / spec.world_id / f"{choice['name']}-{config_hash(choice['config'])}")
        cache_dir.mkdir(parents=True, exist_ok=True)
        explorer = self.plugins.get("explorer", choice)
        exploration = _expect(explorer.explore(self._world(spec, fresh=False), str(cache_dir)), Exploration,
                              f"explorer {choice['name']!r}")
        if not exploration.images:
            raise ContractError(f"explorer {choice['name']!r} collected no images in world {spec.world_id!r}")
        return exploration, cache_dir

    def explore(self, spec_dict: dict[str, Any]) -> dict[str, Any]:
        exploration, _ = self._exploration(EpisodeSpec.from_dict(spec_dict))
        return _plain(exploration.to_dict(), f"explorer {spec_dict['plugins']['explorer']['name']!r}")

    def _install_map(self, spec: EpisodeSpec, world: Any) -> None:
        """Give `world` the robot map of the episode's mapper (`world.robot_map`, what the skills plan on),
        once per World object and mapper: read from beside the exploration where it was stored for this
        exploration, else built and stored (orchestrator/maps.py). A mapper without `ground_truth` is given
        no World, only the exploration."""
        choice = spec.plugins.get("mapper") or PluginChoice(DEFAULT_MAPPER)
        key = (choice.name, config_hash(choice.config))
        if getattr(world, "robot_map_key", None) == key:
            return
        exploration, cache_dir = self._exploration(spec)
        mapper = self.plugins.get("mapper", choice.to_dict())
        given = world if self.plugins.reads_ground_truth("mapper", choice.name) else None
        world.robot_map = load_or_build(mapper, choice.name, choice.config, exploration, given,
                                        cache_dir / "maps")
        world.robot_map_key = key

    def _given(self, spec: EpisodeSpec, world: Any, role: str, name: str) -> Any:
        """What the skill `name` of `role` acts on: the World for one registered with `ground_truth`, else
        the world's `RobotView` (plugins/roles/skills.py; one per World and map), with the map installed."""
        self._install_map(spec, world)
        if self.plugins.reads_ground_truth(role, name):
            return world
        view = getattr(world, "robot_view", None)
        if view is None or view.robot_map is not world.robot_map:
            view = RobotView(world, world.robot_map)
            world.robot_view = view
        return view

    def navigate(self, spec_dict: dict[str, Any], goal: dict[str, float], fresh: bool,
                 record_to: str | None = None) -> dict[str, Any]:
        """Drive to `goal`; `fresh` reloads the world first (a new attempt starts from the initial state).
        `record_to`: start a video there, if the world supports it (`world.start_recording(path)`).
        A fresh attempt also seeds the process's random streams from the episode id (plugins/seeding.py), so
        that what its skills plan does not depend on the episodes this host ran before."""
        spec = EpisodeSpec.from_dict(spec_dict)
        world = self._world(spec, fresh=fresh)
        if fresh:
            seed_episode(spec.episode_id)
        self.recorder = None
        if record_to and hasattr(world, "start_recording"):
            self.recorder = world.start_recording(record_to)
        choice = spec.plugins["navigator"].to_dict()
        result = self.plugins.get("navigator", choice).navigate(self._given(spec, world, "navigator", choice["name"]),
                                                                Pose2D.from_dict(goal))
        return _plain(_expect(result, SkillResult, f"navigator {choice['name']!r}").to_dict(), choice["name"])

    def stop_recording(self) -> str | None:
        """Write the episode's video; its path, or None when nothing was recorded."""
        recorder, self.recorder = getattr(self, "recorder", None), None
        return str(recorder.close()) if recorder is not None else None

    def grasp(self, spec_dict: dict[str, Any], sighting: dict[str, Any]) -> dict[str, Any]:
        """Grasp what the selected target image shows (`sighting`: plugins/roles/skills.py); the grasper sees
        no entity id. Its result is then scored from ground truth with the spec's target, where the world
        can (`world.score_grasp`; worlds/scoring.py): a look-alike lifted is "wrong object", kept as the
        grasp's `verdict` while the episode goes on with what the grasper believes it holds (`_goes_on`).
        An unscored episode (no ids) keeps the grasper's own verdict. Either way the result's detail gets
        what the world says happened (`outcome`, see `_described`)."""
        spec = EpisodeSpec.from_dict(spec_dict)
        world = self._world(spec, fresh=False)
        choice = spec.plugins["grasper"].to_dict()
        result = self.plugins.get("grasper", choice).grasp(self._given(spec, world, "grasper", choice["name"]),
                                                           Sighting.from_dict(sighting))
        result = _expect(result, SkillResult, f"grasper {choice['name']!r}")
        if spec.scored and hasattr(world, "score_grasp"):  # optional in the world contract (plugins/roles/worlds.py)
            result = _goes_on(result, world.score_grasp(result, spec.target))
        return _plain(self._described(world, result).to_dict(), choice["name"])

    @staticmethod
    def _described(world: Any, result: SkillResult) -> SkillResult:
        """`result` with `detail["outcome"]`: what the world says the episode did so far (which object is
        held, which were carried from where onto what), where the world can tell (`world.describe_outcome`,
        optional in plugins/roles/worlds.py). Ground truth read after the skill: it decides nothing."""
        if not hasattr(world, "describe_outcome"):
            return result
        return SkillResult(result.success, result.reason, {**result.detail, "outcome": world.describe_outcome()})

    def place(self, spec_dict: dict[str, Any], approach: dict[str, float], sighting: dict[str, Any]) -> dict[str, Any]:
        """Drive to the receptacle image's pose, then place: one phase, as the paper counts it. Scored from
        ground truth afterwards: the spec's target must rest on the spec's receptacle (an unscored episode
        keeps the placer's verdict); the detail gets the world's `outcome`, as for a grasp.

        A drive that stopped short (the carried arm against a wall in a corner) does not end the phase: the
        image's pose is only where the receptacle was seen from, and the placer goes on from where the base
        stopped to a stand-off of its own; its failure then names both."""
        spec = EpisodeSpec.from_dict(spec_dict)
        world = self._world(spec, fresh=False)
        nav_choice = spec.plugins["navigator"].to_dict()
        navigator = self.plugins.get("navigator", nav_choice)
        given = self._given(spec, world, "navigator", nav_choice["name"])
        moved = navigator.navigate(given, Pose2D.from_dict(approach))
        moved = _expect(moved, SkillResult, f"navigator {nav_choice['name']!r}")
        choice = spec.plugins["placer"].to_dict()
        result = self.plugins.get("placer", choice).place(self._given(spec, world, "placer", choice["name"]),
                                                          Sighting.from_dict(sighting))
        result = _expect(result, SkillResult, f"placer {choice['name']!r}")
        if not moved.success:
            reason = f"could not reach the receptacle ({moved.reason})"
            result = SkillResult(result.success, f"{reason}, then: {result.reason}" if not result.success else "",
                                 {**result.detail, "navigate": {"reason": moved.reason, **moved.detail}})
        if spec.scored and hasattr(world, "score_place"):
            result = world.score_place(result, spec.target, spec.receptacle)
        return _plain(self._described(world, result).to_dict(), choice["name"])


class RetrievalHost:
    """Holds the retriever (a model loaded once) and ranks both modes of an instruction in one call."""

    def __init__(self) -> None:
        self.plugins = _Plugins()

    def pid(self) -> int:
        return os.getpid()

    def rank(self, choice: dict[str, Any], queries: list[dict[str, Any]], exploration: dict[str, Any],
             k: int) -> list[dict[str, Any]]:
        # ground truth never reaches a retriever, whatever the caller sent
        images = Exploration.from_dict(exploration).without_ground_truth().images
        qs = [Query(**q) for q in queries]
        rankings = self.plugins.get("retriever", choice).rank(qs, images, k)
        who = f"retriever {choice['name']!r}"
        if not isinstance(rankings, list) or len(rankings) != len(qs):
            raise ContractError(f"{who} must return a list of {len(qs)} rankings, got {rankings!r:.200}")
        known = {im.image_id for im in images}
        for query, ranking in zip(qs, rankings, strict=True):
            _expect(ranking, Ranking, who)
            if ranking.mode != query.mode:
                raise ContractError(f"{who} answered mode {ranking.mode!r} for a {query.mode!r} query")
            if len(ranking.items) > k:
                raise ContractError(f"{who} returned {len(ranking.items)} images for k={k}")
            for item in ranking.items:
                if item.image_id not in known:
                    raise ContractError(f"{who} ranked unknown image {item.image_id!r}")
                if not math.isfinite(item.score):
                    raise ContractError(f"{who} gave image {item.image_id!r} a non-finite score")
        return [r.to_dict() for r in rankings]


class SelectionHost:
    """Holds the selector. Runs with several threads: a person may take minutes per episode.

    `store_url` / `store_prefix`: the batch's store, where selectors that ask a person meet the person's
    UI. An argument rather than an environment variable: the URL may hold a password, and Ray shows and
    logs actors' runtime environments (constructor arguments it does neither)."""

    def __init__(self, store_url: str = "", store_prefix: str = "fc") -> None:
        self.plugins = _Plugins()
        if store_url:
            from orchestrator.asks import attach_store

            attach_store(store_url, store_prefix)

    def pid(self) -> int:
        return os.getpid()

    def select(self, choice: dict[str, Any], request: dict[str, Any]) -> dict[str, Any]:
        """Run the chosen selector on `request`. A request that carries ground truth (ids, visibility) for a
        selector that does not declare it reads ground truth is refused: the runner must not send it
        (plugins/roles/selection.py), and a person's UI would show it."""
        req = SelectionRequest.from_dict(request)
        who = f"selector {choice['name']!r}"
        if req.has_ground_truth() and not self.plugins.reads_ground_truth("selector", choice["name"]):
            raise RuntimeError(f"{who} does not read ground truth, but its request carries ids or visibility")
        selection = _expect(self.plugins.get("selector", choice).select(req), Selection, who)
        for mode, chosen in (("target", selection.target_image), ("receptacle", selection.receptacle_image)):
            if chosen is not None and chosen not in req.rankings[mode].image_ids():
                raise ContractError(f"{who} chose {chosen!r}, which is not in the {mode} top-{req.k}")
        return _plain(selection.to_dict(), who)
